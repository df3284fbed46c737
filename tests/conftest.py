"""What every test directory shares: finding a real ArduCopter SITL binary for the tests that fly one.

The binary is ``$HEXLINK_ARDUCOPTER`` if set, else ``arducopter`` in the ``shared/ardupilot`` directory beside this
checkout (where developers' and CI's machines keep one). Without it those tests skip and say how to get one.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
ARDUCOPTER_ENV = "HEXLINK_ARDUCOPTER"
SKIP_MESSAGE = ("no ArduCopter SITL binary: set HEXLINK_ARDUCOPTER=/path/to/arducopter or build one with "
                "`python tools/build_arducopter.py` (docs/ardupilot.md)")


def find_arducopter() -> Path | None:
    given = os.environ.get(ARDUCOPTER_ENV)
    path = Path(given).expanduser() if given else REPO_ROOT.parent / "shared" / "ardupilot" / "arducopter"
    return path if path.is_file() and os.access(path, os.X_OK) else None


@pytest.fixture(scope="session")
def arducopter_bin() -> Path:
    """The ArduCopter SITL binary, or the test is skipped with how to get one."""
    path = find_arducopter()
    if path is None:
        pytest.skip(SKIP_MESSAGE)
    return path
