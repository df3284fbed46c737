"""Ctrl-C on `hexlink campaign run`: the terminal's SIGINT (to the whole process group, the pool's workers too)
stops it without a traceback, exit 130, saying how many flights were kept; the same command flies only the rest.
Every wait bounded."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from hexlink.campaign.runner import _abandon
from tests.conftest import as_a_terminal_job

ROOT = Path(__file__).resolve().parents[2]
FLIGHTS = 24
pytestmark = pytest.mark.slow


def test_ctrl_c_keeps_the_flown_chunks_says_so_and_the_same_command_resumes(tmp_path):
    spec = tmp_path / "long.toml"
    masses = ", ".join(f"{1.7 + 0.02 * i:.2f}" for i in range(FLIGHTS))
    spec.write_text(f'name = "long"\nengine = "inprocess"\nchunk = 1\n[base]\nrate_hz = 400\nduration_s = 3.0\n'
                    f'[grid]\nmass_kg = [{masses}]\n')
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "hexlink", "campaign", "run", str(spec), "--out", str(out), "--workers", "2",
           "--quiet", "--no-plots"]
    run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                           preexec_fn=as_a_terminal_job)              # its own group, as a terminal's job
    try:
        end = time.monotonic() + 120
        while not any((out / "parts").glob("part-*.parquet")):           # a chunk written
            assert run.poll() is None and time.monotonic() < end, "no chunk was written"
            time.sleep(0.1)
        os.killpg(run.pid, signal.SIGINT)                              # Ctrl-C
        stdout, stderr = run.communicate(timeout=30)                   # stops promptly: no wait for the pool
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
            run.wait(timeout=10)
    assert run.returncode == 130, stdout + stderr
    assert "Traceback" not in stderr, stderr
    said = re.search(rf"interrupted: (\d+) of {FLIGHTS} flights kept in (.+); the same command resumes", stderr)
    assert said and Path(said.group(2)) == out, stderr
    kept = int(said.group(1))
    assert 1 <= kept < FLIGHTS
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert again.returncode == 0, again.stderr
    assert f"{FLIGHTS} flights, {kept} already done, {FLIGHTS - kept} flown" in again.stdout, again.stdout


def _sleep(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def test_abandoning_a_pool_waits_for_its_manager_thread():
    """The interpreter's exit hook writes to the pool's wake-up pipe unless the manager thread has closed it, and
    a write as it closes is the traceback after Ctrl-C: ``_abandon`` ends the workers and waits for that thread,
    which ``shutdown`` forgets, so it must be taken first."""
    pool = ProcessPoolExecutor(max_workers=2)
    futures = [pool.submit(_sleep, 30.0) for _ in range(4)]
    end = time.monotonic() + 30
    while not any(f.running() for f in futures):
        assert time.monotonic() < end, "no task started"
        time.sleep(0.01)
    manager = pool._executor_manager_thread
    joined, join = [], manager.join
    manager.join = lambda timeout=None: (joined.append(timeout), join(timeout))
    t0 = time.monotonic()
    _abandon(pool)
    assert joined and not manager.is_alive(), "the manager thread was not waited for"
    assert time.monotonic() - t0 < 15                  # the tasks were not waited for
