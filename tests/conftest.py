"""What every test directory shares: the real ArduCopter SITL binary for the tests that fly one.

The binary is the user's own, named by ``$HEXLINK_ARDUCOPTER``; the project neither builds nor looks for one. Without
it those tests skip and say where ArduPilot explains how to get one.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ARDUCOPTER_ENV = "HEXLINK_ARDUCOPTER"
SKIP_MESSAGE = ("no ArduCopter SITL binary: set HEXLINK_ARDUCOPTER=/path/to/arducopter (ArduPilot's \"Building the "
                "code\" guide and its SITL setup guide, on ardupilot.org, say how to get one; docs/ardupilot.md)")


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
