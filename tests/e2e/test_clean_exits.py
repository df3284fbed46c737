"""A clean pipe: `hexlink watch | head` ends quietly when its reader goes away (no BrokenPipeError traceback).
A free instance; every wait bounded."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import readline_within

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def test_watch_into_a_reader_that_leaves_ends_without_a_traceback(start_pair):
    n = start_pair(speedup=1.0, duration=60.0).opts.instance
    watch = subprocess.Popen([sys.executable, "-m", "hexlink", "watch", "--instance", str(n), "--seconds", "60"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert readline_within(watch, 30)                         # it prints: `head -1` has its line
        watch.stdout.close()                                      # ... and leaves
        _, err = watch.communicate(timeout=30)
    finally:
        if watch.poll() is None:
            watch.kill()
            watch.wait(timeout=10)
    assert watch.returncode == 141, err
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
