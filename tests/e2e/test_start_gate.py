"""`--wait-for-start`: a lockstep simulator that says ready and then holds its first frame until SIGUSR1, so a
harness's ground station connects before simulated time starts; the scenario runner starts its flights so. Real
processes on free instances; every wait bounded."""

from __future__ import annotations

import json
import time

import pytest

from hexlink.scenario import runner
from hexlink.scenario.spec import library_dir, load
from hexlink.sitl.launcher import make_pair
from hexlink.sitl.options import PairOptions

pytestmark = pytest.mark.slow
SLOW_STATION_S = 2.0


def test_a_pair_told_to_wait_runs_no_simulated_time_until_it_is_started(tmp_path, free_instance):
    opts = PairOptions.of(instance=free_instance(), reference="z=5", duration=5.0, speedup=0, log_dir=str(tmp_path),
                          wait_for_start=True, quiet=True)
    with make_pair(opts) as pair:
        pair.start()
        sim = pair.children["sim"]
        time.sleep(SLOW_STATION_S)                   # as fast as possible, 5 s would be flown by now
        assert not sim.wait_for("sim linked", 0.0), sim.lines
        assert sim.proc.poll() is None
        t0 = time.monotonic()
        pair.go()
        assert sim.proc.wait(60) == 0
        flown_wall = time.monotonic() - t0
    summary = json.loads((tmp_path / "sim_summary.json").read_text())
    assert summary["ticks"] == 2000 and summary["exit"] == "duration reached"
    assert summary["wall_time_s"] <= flown_wall + 0.5, summary     # the hold is not in the flight's wall time
    fc = json.loads((tmp_path / "fc_summary.json").read_text())
    assert fc["ticks"] == 2000


def test_a_stop_signal_while_waiting_ends_the_simulator_cleanly(tmp_path, free_instance):
    opts = PairOptions.of(instance=free_instance(), reference="z=5", speedup=0, log_dir=str(tmp_path),
                          wait_for_start=True, quiet=True)
    with make_pair(opts) as pair:
        pair.start()
        sim = pair.children["sim"]
        sim.stop()
        assert sim.proc.wait(30) == 0
    summary = json.loads((tmp_path / "sim_summary.json").read_text())
    assert summary["ticks"] == 0 and "before the start signal" in summary["exit"], summary


def test_the_option_is_refused_where_frames_do_not_make_the_time():
    with pytest.raises(ValueError, match="--wait-for-start"):
        PairOptions.of(clock="realtime", wait_for_start=True)


def test_a_ground_station_slow_to_connect_does_not_start_a_scenario_late(tmp_path, free_instance, monkeypatch):
    """The first step is due at 0.5 s. Connecting 2 s late without the gate, a pair flying several times real time
    would be 10 s or more into the flight (seen once on a busy machine: 12 s), and the land step's window would end
    after the flight."""
    connect = runner._connect

    def slow_connect(*args):
        time.sleep(SLOW_STATION_S)
        connect(*args)

    monkeypatch.setattr(runner, "_connect", slow_connect)
    sc = load(library_dir() / "takeoff-hold-land.toml")
    r = runner.run(sc, free_instance(), tmp_path)
    first_t, first_do, outcome = r.flown.steps[0]
    assert first_do == "mode GUIDED" and outcome == "accepted"
    assert 0.5 <= first_t < 3.0, r.flown.steps
    assert r.passed, [(c.description, c.measured) for c in r.checks if not c.passed]
