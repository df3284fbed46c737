"""The benches' floors and load: the busy floor holds the CPU as the pair does, ``--load`` starts and stops its
processes, and the JSON link's rows run without ArduCopter. Figures are printed, never asserted."""

from __future__ import annotations

import os
import time

import pytest

from hexlink.bench import json_link
from hexlink.bench.load import cpu_load
from hexlink.bench.lockstep import ping_pong, working_ping_pong
from hexlink.cli import main


def _children() -> set[int]:
    return {int(p) for p in os.listdir("/proc") if p.isdigit() and _parent(int(p)) == os.getpid()}


def _parent(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[1])
    except OSError:
        return -1


def test_the_load_runs_its_processes_busy_and_stops_them():
    before = _children()
    with cpu_load(2):
        time.sleep(0.3)
        spinning = _children() - before
        assert len(spinning) == 2
        for pid in spinning:
            with open(f"/proc/{pid}/stat") as f:
                assert f.read().rsplit(")", 1)[1].split()[0] == "R"      # running, not asleep
    time.sleep(0.2)
    assert not (_children() - before) & spinning
    with pytest.raises(ValueError):
        with cpu_load(-1):
            pass


def test_the_busy_floor_is_slower_by_the_cpu_it_holds():
    idle = ping_pong(300, codec_on=False)
    busy = working_ping_pong(300, (0.002, 0.002))          # 4 ms of holding per exchange: at most 250 a second
    assert busy < 260 and busy < idle / 2


def test_the_json_rows_run_without_arducopter(free_instance):
    m = {"raw": json_link.raw_ping_pong(300, 40, json_link.ANSWER_BYTES),
         "rates": {800: json_link.json_lockstep(800, 300, instance=free_instance())}}
    out = json_link.table(m)
    assert "simulator, SIM_RATE_HZ 800" in out and "work p50" in out and "target: the simulator's work" in out
    r = m["rates"][800]
    assert r["frames_per_s"] > 0 and r["sim_cpu_us"] > 0 and 0 < r["compute_p50_us"] <= r["compute_p99_us"]


def test_the_bench_wants_a_binary_or_sim_only(monkeypatch, capsys):
    monkeypatch.delenv("HEXLINK_ARDUCOPTER", raising=False)
    assert main(["bench", "ardupilot"]) == 2
    assert "--sim-only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["bench", "lockstep", "--load", "-1"])
