"""Ctrl-C on each long-running command, as a terminal sends it: SIGINT to the command's whole process group (its
pool workers and forked helpers too; a pair's processes have sessions of their own), once the command is really
working. Each stops within seconds, with its exit code (130; `hexlink sitl`: 0, docs/sitl.md), no traceback, a
line saying what was kept, and no process of its own left running. (`hexlink campaign run`:
tests/campaign/test_interrupt.py.) Free instances; every wait bounded."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from hexlink.testing.pytest_plugin import _instance_start
from tests.conftest import as_a_terminal_job

ROOT = Path(__file__).resolve().parents[2]
STOP_WITHIN_S = 15.0            # Ctrl-C to exit
START_WITHIN_S = 120.0          # start to really working
pytestmark = pytest.mark.slow


def descendants(pid: int) -> dict[int, str]:
    """Every live process below ``pid`` (children in sessions of their own too), pid -> command line."""
    parent: dict[int, int] = {}
    cmd: dict[int, str] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            if fields[0] == "Z":
                continue
            parent[int(d.name)] = int(fields[1])
            cmd[int(d.name)] = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, IndexError, ValueError):
            continue                                   # it ended while we looked
    found, todo = {}, [pid]
    while todo:
        p = todo.pop()
        for child, ppid in parent.items():
            if ppid == p and child not in found:
                found[child] = cmd[child]
                todo.append(child)
    return found


def alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


class Job:
    """A `hexlink` command started as a terminal starts a job (its own process group), its output read by threads."""

    def __init__(self, args: list[str], env: dict[str, str]):
        self.proc = subprocess.Popen([sys.executable, "-m", "hexlink", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, cwd=ROOT, env={**os.environ, **env},
                                     preexec_fn=as_a_terminal_job)
        self._out: list[str] = []
        self._err: list[str] = []
        self._readers = [threading.Thread(target=self._read, args=(s, into), daemon=True)
                         for s, into in ((self.proc.stdout, self._out), (self.proc.stderr, self._err))]
        for t in self._readers:
            t.start()
        self.children: dict[int, str] = {}

    @staticmethod
    def _read(stream, into: list[str]) -> None:
        for line in stream:                            # text mode: a progress bar's \r ends a line too
            into.append(line)

    @property
    def stdout(self) -> str:
        return "".join(self._out)

    @property
    def stderr(self) -> str:
        return "".join(self._err)

    def wait_until(self, ready: Callable[[], object], what: str) -> None:
        end = time.monotonic() + START_WITHIN_S
        while not ready():
            assert self.proc.poll() is None, f"it ended (exit {self.proc.returncode}) before {what}: {self.stderr}"
            assert time.monotonic() < end, f"no {what} within {START_WITHIN_S:g} s: {self.stderr[-2000:]}"
            time.sleep(0.05)

    def child(self, text: str) -> Callable[[], bool]:
        """``wait_until`` condition: a process below this one whose command line holds ``text``."""
        return lambda: any(text in c for c in descendants(self.proc.pid).values())

    def ctrl_c(self) -> int:
        """SIGINT to the job's process group; its exit code, within STOP_WITHIN_S; its output read to the end."""
        self.children = descendants(self.proc.pid)
        os.killpg(self.proc.pid, signal.SIGINT)
        try:
            rc = self.proc.wait(STOP_WITHIN_S)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"still running {STOP_WITHIN_S:g} s after Ctrl-C: {self.stderr[-2000:]}") from None
        for t in self._readers:
            t.join(5)
        return rc

    def assert_clean(self) -> None:
        """No traceback (nor a pool worker's "Process ...:" header), and every process it had is gone (bounded)."""
        assert "Traceback" not in self.stderr and not re.search(r"(?m)Process \S+:$", self.stderr), self.stderr
        end = time.monotonic() + 10
        while any(alive(p) for p in self.children) and time.monotonic() < end:
            time.sleep(0.1)
        left = {p: c for p, c in self.children.items() if alive(p)}
        assert not left, f"left running after Ctrl-C: {left}"

    def kill(self) -> None:
        for pid in [*descendants(self.proc.pid), *self.children]:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)


@pytest.fixture
def hexlink(request) -> Iterator[Callable[..., Job]]:
    """``hexlink(*args)``: the command started as a job (``--instance auto`` from the session's first instance);
    whatever it left is killed when the test ends."""
    env = {"HEXLINK_INSTANCE_START": str(_instance_start(request.config))}
    jobs: list[Job] = []

    def start(*args: str) -> Job:
        jobs.append(Job(list(args), env))
        return jobs[-1]

    yield start
    for job in jobs:
        job.kill()


def message(job: Job) -> str:
    """The command's last stderr line (where `hexlink` says what Ctrl-C kept)."""
    lines = [line.strip() for line in job.stderr.splitlines() if line.strip()]
    return lines[-1] if lines else ""


# --- the commands ------------------------------------------------------------------------------------------

def test_sitl_stops_the_pair_exits_0_and_says_what_it_logged(hexlink, tmp_path):
    logs = tmp_path / "logs"
    job = hexlink("sitl", "--instance", "auto", "--quiet", "--log-dir", str(logs))
    job.wait_until(lambda: "ready" in job.stdout, "the ready line")
    sim, fc = (int(p) for p in re.search(r"pids sim (\d+) fc (\d+)", job.stdout).groups())
    job.wait_until(lambda: (logs / "sim_states.f64").exists(), "the state log")
    assert job.ctrl_c() == 0, job.stderr                 # docs/sitl.md: the launcher exits 0 when stopped
    job.assert_clean()
    assert {sim, fc} <= set(job.children)
    assert re.search(rf"hexlink sitl: \d+ ticks, [\d.]+ s simulated, .*; summary {re.escape(str(logs))}/flight.json",
                     job.stdout), job.stdout
    assert (logs / "flight.json").exists()


def test_scenario_run_stops_the_flight_in_the_air_and_says_which_scenarios_finished(hexlink, tmp_path, request):
    (tmp_path / "quick.toml").write_text('name = "quick"\ndescription = "a second on the ground"\nduration_s = 1\n'
                                         '[sitl]\nspeedup = 0\n[[expect]]\nwhat = "landed"\n')
    (tmp_path / "long.toml").write_text(
        'name = "long"\ndescription = "a minute in real time"\nduration_s = 60\n[sitl]\nspeedup = 1\n'
        + "".join(f'[[timeline]]\nat_s = {t}\ndo = "{do}"\n'
                  for t, do in ((0.2, "mode GUIDED"), (0, "arm"), (0, "takeoff 5"), (50, "land")))
        + '[[expect]]\nwhat = "landed"\n')
    out = tmp_path / "out"
    job = hexlink("scenario", "run", str(tmp_path / "quick.toml"), str(tmp_path / "long.toml"), "--out", str(out),
                  "--instance-start", str(_instance_start(request.config)))
    job.wait_until(job.child("001-long --duration"), "the second scenario's simulator")   # the first one finished
    assert job.ctrl_c() == 130, job.stderr
    job.assert_clean()
    assert re.fullmatch(r"hexlink: interrupted: 1 of 2 scenarios finished \(1 PASS\); long stopped at [\d.]+ s of "
                        rf"60 s simulated, after [0-4] of 4 steps; logs kept in {re.escape(str(out))}",
                        message(job)), job.stderr
    assert "PASS  quick" in job.stderr
    assert {"sim_summary.json", "flight.json"} <= {p.name for p in (out / "001-long").iterdir()}  # its logs, whole


def test_tune_says_how_far_the_search_got_and_its_best_cost(hexlink, tmp_path):
    flights = tmp_path / "one.toml"
    flights.write_text('name = "one"\nengine = "auto"\n[base]\nreference = "paper"\nrate_hz = 400\n'
                       'fidelity = "rigid_body"\nduration_s = 2\n')
    out = tmp_path / "tune"
    job = hexlink("tune", "--robust", str(flights), "--held-out", str(flights), "--generations", "1000",
                  "--popsize", "1", "--out", str(out))
    job.wait_until(lambda: re.search(r"\| +[1-9]\d*/1000 \[", job.stderr), "a generation")
    assert job.ctrl_c() == 130, job.stderr
    job.assert_clean()
    said = re.fullmatch(r"hexlink: interrupted after (\d+) of 1000 generations \((\d+) gain sets flown\): the best "
                        r"so far costs ([\d.]+) over the robustness set \(the default gains ([\d.]+)\); not judged on "
                        r"the held-out set, nothing written \(fewer --generations end sooner\)", message(job))
    assert said, job.stderr
    done, flown, best, default = int(said[1]), int(said[2]), float(said[3]), float(said[4])
    assert 1 <= done < 1000 and flown >= 12 * done and best > 0 and default > 0
    assert not out.exists()


@pytest.mark.parametrize(("group", "runs", "workers"), [("tables", 25, 2), ("inertia", 6, 8)],
                         ids=["a-run-done", "idle-workers"])
def test_experiment_paper_ends_its_workers_and_says_how_many_runs_were_done(hexlink, tmp_path, group, runs, workers):
    """Two workers, stopped after a run is done; eight for six runs, two of them idle (an idle worker given the
    terminal's SIGINT would print its own traceback)."""
    js = tmp_path / "paper.json"
    job = hexlink("experiment", "paper", "--only", group, "--workers", str(workers), "--json", str(js))
    if workers == 2:
        job.wait_until(lambda: re.search(rf"\| +[1-9]\d*/{runs} \[", job.stderr), "a run done")
    else:
        job.wait_until(lambda: len(descendants(job.proc.pid)) >= workers, f"{workers} workers")
        time.sleep(0.5)                                                   # the runs under way
    assert job.ctrl_c() == 130, job.stderr
    job.assert_clean()
    assert len(job.children) >= workers                                   # the pool's workers, ended
    said = re.fullmatch(rf"hexlink: interrupted: (\d+) of {runs} runs done; nothing written \(the results are "
                        rf"written once all {runs} are done\)", message(job))
    assert said and (1 if workers == 2 else 0) <= int(said[1]) < runs, job.stderr
    assert not js.exists()


def test_experiment_link_sweep_says_how_many_cells_were_flown_not_a_temporary_campaign(hexlink):
    job = hexlink("experiment", "link-sweep", "--workers", "2")
    job.wait_until(lambda: re.search(r"\| +[1-9]\d*/32 \[", job.stderr), "a cell flown")
    assert job.ctrl_c() == 130, job.stderr
    job.assert_clean()
    said = re.fullmatch(r"hexlink: interrupted: (\d+) of 32 cells done; nothing written \(the results are written "
                        r"once all 32 are done\)", message(job))       # not "... kept in /tmp/...; resumes"
    assert said and 1 <= int(said[1]) < 32, job.stderr


def test_bench_lockstep_ends_its_echo_process_quietly(hexlink):
    job = hexlink("bench", "lockstep", "--seconds", "1", "--repeat", "1", "--exchanges", "10000000")
    job.wait_until(job.child("hexlink bench lockstep"), "the wire-limit echo process")    # forked: the same argv
    time.sleep(0.3)                                                       # the ping-pong under way
    assert job.ctrl_c() == 130, job.stderr
    job.assert_clean()
    assert job.stderr.strip() == "hexlink: interrupted" and not job.stdout   # a bench prints its figures at the end
