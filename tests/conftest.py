"""What every test directory shares: the real ArduCopter SITL binary for the tests that fly one, free instances
for processes a test starts on its own, and a bytecode cache for the processes the tests start.

The binary is the user's own, named by ``$HEXLINK_ARDUCOPTER``; the project neither builds nor looks for one. Without
it those tests skip and say where ArduPilot explains how to get one.
"""

from __future__ import annotations

import os
import queue
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from hexlink.link.endpoints import MAX_INSTANCE, InstanceClaim, claim_free_instance
from hexlink.testing.pytest_plugin import _instance_start

ARDUCOPTER_ENV = "HEXLINK_ARDUCOPTER"
SKIP_MESSAGE = ("no ArduCopter SITL binary: set HEXLINK_ARDUCOPTER=/path/to/arducopter (ArduPilot's \"Building the "
                "code\" guide and its SITL setup guide, on ardupilot.org, say how to get one; docs/ardupilot.md)")


BYTECODE_CACHE_ENV = "PYTHONPYCACHEPREFIX"


def pytest_configure(config) -> None:
    """Under ``PYTHONDONTWRITEBYTECODE`` (set on some CI machines) every process a test starts would compile the
    project from source again: about 0.4 s of CPU for a pair and its launcher. The test run's own processes (its
    workers and everything they start) share a bytecode cache in a temporary directory instead, removed at the end;
    nothing is written beside the sources."""
    if not sys.dont_write_bytecode or BYTECODE_CACHE_ENV in os.environ or hasattr(config, "workerinput"):
        return
    cache = tempfile.mkdtemp(prefix="hexlink-test-pycache-")
    config.add_cleanup(lambda: shutil.rmtree(cache, ignore_errors=True))
    os.environ[BYTECODE_CACHE_ENV] = cache
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)


def find_arducopter() -> Path | None:
    given = os.environ.get(ARDUCOPTER_ENV)
    if not given:
        return None
    path = Path(given).expanduser()
    return path if path.is_file() and os.access(path, os.X_OK) else None


@pytest.fixture(scope="session")
def arducopter_bin() -> Path:
    """The ArduCopter SITL binary, or the test is skipped with where to learn how to get one."""
    path = find_arducopter()
    if path is None:
        pytest.skip(SKIP_MESSAGE)
    return path


def as_a_terminal_job() -> None:
    """``preexec_fn`` for a command a test interrupts: its own process group, and SIGINT at its default, as a
    terminal's job has it. A test run started in the background (``pytest ... &`` in a shell without job control)
    ignores SIGINT, and a child inherits that: Python then never raises KeyboardInterrupt in it."""
    os.setpgrp()
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def readline_within(proc: subprocess.Popen, timeout: float) -> str:
    """The next line of ``proc``'s stdout (text mode), waiting at most ``timeout`` seconds: an AssertionError naming
    the wait when none came (a process that never prints must not hang the test)."""
    got: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: got.put(proc.stdout.readline()), daemon=True).start()
    try:
        return got.get(timeout=timeout)
    except queue.Empty:
        raise AssertionError(f"no line from pid {proc.pid} within {timeout:g} s") from None


@pytest.fixture
def free_instance(request) -> Iterator[Callable[[], int]]:
    """``free_instance()``: an instance whose ports are free, claimed until the test ends (as ``--instance auto``
    claims one), for processes the test starts itself on ``--instance N``; each call gives another one."""
    claims: list[InstanceClaim] = []
    first = _instance_start(request.config)

    def claim() -> int:
        c = claim_free_instance(first, MAX_INSTANCE)
        claims.append(c)
        return c.number

    yield claim
    for c in claims:
        c.release()
