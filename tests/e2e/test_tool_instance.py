"""A ground-station tool told only the instance (`tools/fly_pymavlink.py --instance N`) flies the pair of that
instance: takeoff, hold, land, on a free instance (never 0). Every wait bounded."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_fly_pymavlink_finds_the_pair_of_its_instance(start_pair):
    with start_pair(speedup=4.0) as run:
        n = run.opts.instance
        assert n != 0                                  # the default port would not be the instance's
        proc = subprocess.run([sys.executable, str(ROOT / "tools" / "fly_pymavlink.py"), "--instance", str(n),
                               "--hold", "0", "--timeout", "20"], capture_output=True, text=True, timeout=240,
                              cwd=ROOT)
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert proc.returncode == 0 and seen["ok"], (seen, proc.stderr[-2000:])
    assert seen["system"] == n + 1 and seen["max_altitude_m"] > 4.7 and seen["final_altitude_m"] < 0.1
