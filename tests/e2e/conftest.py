"""What the end-to-end tests share: starting the real pair (two OS processes on 127.0.0.1) and stopping it
whatever happens, and connecting a ground station to it.

Every pair runs on an instance (ports + 10 N) chosen free and claimed for it (``--instance auto``: the
fixtures pass ``instance=None``), and a process started alone on one claimed by ``free_instance`` (tests/conftest.py),
so tests run side by side (pytest -n) without sharing a port. Every wait is bounded.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from hexlink.gcs.client import Vehicle
from hexlink.sitl.launcher import fly, make_pair
from hexlink.sitl.options import PairOptions
from hexlink.sitl.pair import Pair
from hexlink.sitl.processes import Child, Flight
from hexlink.testing.pytest_plugin import _instance_start

ROOT = Path(__file__).resolve().parents[2]


def run_cli(args: list[str], **kw) -> subprocess.Popen:
    """``python -m hexlink ARGS`` from the repository, its stdout and stderr piped as text."""
    return subprocess.Popen([sys.executable, "-m", "hexlink", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, **kw)


def read_until(proc: subprocess.Popen, text: str, timeout: float) -> str:
    """Lines of proc's stdout until one contains ``text`` (bounded by ``timeout``)."""
    got: list[str] = []
    done = threading.Event()

    def reader():
        for line in proc.stdout:
            got.append(line)
            if text in line:
                done.set()
                return

    threading.Thread(target=reader, daemon=True).start()
    done.wait(timeout)
    return "".join(got)


def assert_flown_as_in_process(flight: Flight, ref) -> None:
    """A SITL flight's state log and IAE identical, bit for bit, to the in-process wire-mode run ``ref``."""
    states = flight.states
    np.testing.assert_array_equal(states[:, 0], ref.t)
    np.testing.assert_array_equal(states[:, 3], ref.y[:, 0])        # z
    np.testing.assert_array_equal(states[:, 7], ref.y[:, 1])        # roll
    assert flight.iae == ref.iae


def gcs_udp(instance: int) -> str:
    return f"udpin:127.0.0.1:{14550 + 10 * instance}"


def gcs_tcp(instance: int) -> str:
    return f"tcp:127.0.0.1:{5760 + 10 * instance}"


@pytest.fixture
def start_pair(tmp_path, request) -> Iterator[Callable[..., Pair]]:
    """``start_pair(controller="pid", ...)``: the pair started with ``PairOptions.of(...)`` on a free instance
    (``instance=None`` unless given; the instance chosen is ``pair.opts.instance``), logs in the test's tmp_path
    unless ``log_dir`` is given, running; every pair a test starts is stopped when it ends, passed or failed."""
    started: list[Pair] = []
    first = _instance_start(request.config)

    def start(**options) -> Pair:
        options.setdefault("instance", None)
        options.setdefault("log_dir", str(tmp_path / f"logs{len(started)}"))
        pair = make_pair(PairOptions.of(**options), instance_start=first)
        started.append(pair)
        pair.start()
        return pair

    yield start
    for pair in started:
        pair.stop()


@pytest.fixture
def fly_pair(tmp_path, request) -> Callable[..., Flight]:
    """``fly_pair(reference="z=5", duration=4)``: a whole lockstep flight (as fast as possible unless ``speedup`` is
    given) of ``duration`` simulated seconds on a free instance; returns what it left (summaries, states)."""
    first = _instance_start(request.config)
    flown = [0]

    def run(timeout_s: float = 120.0, **options) -> Flight:
        options.setdefault("speedup", 0.0)
        options.setdefault("instance", None)
        options.setdefault("log_dir", str(tmp_path / f"flight{flown[0]}"))
        flown[0] += 1
        return fly(PairOptions.of(**options), timeout_s=timeout_s, instance_start=first)

    return run


@pytest.fixture
def ground_station() -> Iterator[Callable[..., Vehicle]]:
    """``ground_station(instance)``: a pymavlink ground station (``hexlink.gcs.client.Vehicle``) on the instance's
    UDP port, sending its 1 Hz heartbeat; closed when the test ends."""
    opened: list[Vehicle] = []

    def connect(instance: int, url: str | None = None, **kw) -> Vehicle:
        v = Vehicle(url or gcs_udp(instance), **kw)
        opened.append(v)
        return v

    yield connect
    for v in opened:
        v.close()


@pytest.fixture
def process():
    """``process("fc", "--instance", str(free_instance()), ...)``: one process of the pair started alone (``python -m
    sim`` or ``python -m firmware_model``) as a ``hexlink.sitl.processes.Child``; every one started is stopped at the
    end."""

    started: list[Child] = []

    def start(key: str, *args: str) -> Child:
        module = {"sim": "sim", "fc": "firmware_model"}[key]
        child = Child(key, [sys.executable, "-m", module, *args], echo=False)
        started.append(child)
        return child

    yield start
    for child in started:
        child.stop()
        child.join(10)
