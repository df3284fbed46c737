"""Your process, our vehicle: tools/minimal_fc.py (raw pymavlink, written only against docs/sitl.md) flies the real
simulator (``python -m sim``) in lockstep and in realtime, takes off to its altitude and holds it; a restarted
simulator (time back to 0) is flown again by the same controller process. The truth is the simulator's state log.
Instances 217-218; every wait bounded, every process stopped at the end."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from hexlink.link.logs import STATE_COLUMNS, load_states
from hexlink.sitl.processes import Child

ROOT = Path(__file__).resolve().parents[2]
Z, ROLL, PITCH = (STATE_COLUMNS.index(c) for c in ("z", "roll", "pitch"))
ALT_M = 3.0


@pytest.fixture
def minimal_fc() -> Iterator[Callable[[int], Child]]:
    started: list[Child] = []

    def start(instance: int) -> Child:
        child = Child("fc", [sys.executable, str(ROOT / "tools" / "minimal_fc.py"), "--instance", str(instance),
                             "--alt", str(ALT_M)], echo=False)
        started.append(child)
        assert child.wait_for("minimal_fc ready", 30.0), "\n".join(child.lines)
        return child

    yield start
    for child in started:
        child.stop()
        child.join(10)


def fly(process, log_dir: Path, *args: str) -> tuple[np.ndarray, dict]:
    sim = process("sim", *args, "--log-dir", str(log_dir), "--quiet")
    sim.join(120)
    assert sim.proc.returncode == 0, sim.describe_exit()
    return load_states(log_dir / "sim_states.f64"), json.loads((log_dir / "sim_summary.json").read_text())


def assert_took_off_and_held(states: np.ndarray, duration_s: float, tolerance_m: float) -> None:
    t = states[:, 0]
    assert t[-1] == pytest.approx(duration_s, abs=0.01)
    assert states[t < 0.1, Z].max() < 0.1                        # it started on the ground
    hold = states[t > duration_s - 2.0]
    assert np.abs(hold[:, Z] - ALT_M).max() < tolerance_m, (hold[:, Z].min(), hold[:, Z].max())
    assert np.abs(hold[:, [ROLL, PITCH]]).max() < 0.05            # level


def test_the_minimal_controller_flies_the_simulator_in_lockstep_and_again_after_a_restart(process, minimal_fc,
                                                                                        tmp_path):
    minimal_fc(217)
    for run in ("first", "restarted"):
        states, summary = fly(process, tmp_path / run, "--instance", "217", "--duration", "8", "--speedup", "0")
        assert summary["answers"] == summary["frames_sent"] == summary["ticks"] == 3200, summary
        assert summary["dropped_frames"] == summary["rejected_answers"] == summary["resends"] == 0, summary
        assert_took_off_and_held(states, 8.0, 0.02)


@pytest.mark.slow
def test_the_minimal_controller_flies_the_simulator_in_realtime(process, minimal_fc, tmp_path):
    minimal_fc(218)
    states, summary = fly(process, tmp_path / "rt", "--instance", "218", "--clock", "realtime", "--duration", "8")
    assert summary["clock"] == "realtime" and summary["answers"] > 0.9 * summary["frames_sent"], summary
    assert summary["rejected_answers"] == 0, summary
    assert_took_off_and_held(states, 8.0, 0.15)
