"""Nothing lost: after SIGKILL of the writer, every log holds what was written up to its last flush
(``hexlink.link.logs.FLUSH_EVERY_S``) and parses (``mavlogdump.py`` for the .tlogs, numpy for the float64 logs).
After SIGTERM and SIGINT: tests/e2e/test_sitl.py. Instances 170-171; every wait bounded."""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hexlink.link.logs import FLUSH_EVERY_S, STATE_COLUMNS, load_states

ROOT = Path(__file__).resolve().parents[2]
STALL_MARGIN_S = 2.0          # these machines stall now and then; the bound is the flush interval plus this


def _mavlogdump(path: Path) -> list[dict]:
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--format", "json", str(path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-500:]
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]


def _float64_rows(path: Path, width: int) -> np.ndarray:
    raw = np.fromfile(path, dtype="<f8")
    return raw[: len(raw) // width * width].reshape(-1, width)


def _recent_enough(path: Path, killed_at: float) -> int:
    """The .tlog parses and its last record is at most a flush interval (and a stall) older than the kill."""
    records = _mavlogdump(path)
    assert records, f"{path.name} is empty"
    last = records[-1]["meta"]["timestamp"]
    assert last >= killed_at - FLUSH_EVERY_S - STALL_MARGIN_S, f"{path.name}: {killed_at - last:.2f} s lost"
    return len(records)


@pytest.mark.slow
@pytest.mark.parametrize("victim, instance", [("sim", 170), ("fc", 171)])
def test_a_writer_killed_with_sigkill_leaves_parseable_logs_up_to_its_last_flush(process, tmp_path, victim,
                                                                                 instance):
    rng = random.Random(instance)
    for round_ in range(3):
        log_dir = tmp_path / f"round{round_}"
        common = ["--instance", str(instance), "--log-dir", str(log_dir)]
        fc = process("fc", *common, "--reference", "z=3")
        assert fc.wait_for("fc ready", 30), fc.last_error()
        sim = process("sim", *common, "--speedup", "0")
        assert sim.wait_for("sim linked", 30), sim.last_error()
        time.sleep(rng.uniform(FLUSH_EVERY_S + 0.5, 3.5))
        killed = sim if victim == "sim" else fc
        killed_at = time.time()
        killed.proc.send_signal(signal.SIGKILL)
        killed.join(10)
        for child in (fc, sim):
            child.stop()
            child.join(20)
        if victim == "sim":
            _recent_enough(log_dir / "sim_link.tlog", killed_at)
            states = load_states(log_dir / "sim_states.f64")
            assert states.shape[1] == len(STATE_COLUMNS) and len(states) > 100
            assert np.isfinite(states).all()
            steps = np.diff(states[:, 0])
            assert states[0, 0] == 0.0 and np.allclose(steps, steps[0]), "rows missing or out of order"
        else:
            _recent_enough(next(log_dir.glob("gcs_udpout_*.tlog")), killed_at)
            loop = _float64_rows(log_dir / "fc_loop.f64", 4)
            assert len(loop) > 100 and np.isfinite(loop).all() and (np.diff(loop[:, 0]) >= 0).all()
        assert not (log_dir / ("sim_summary.json" if victim == "sim" else "fc_summary.json")).exists()
        partner = "fc_summary.json" if victim == "sim" else "sim_summary.json"
        json.loads((log_dir / partner).read_text())          # the partner ends cleanly and writes its own
