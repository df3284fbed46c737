"""The real flight-controller process and the parameter files it is given: ``--params FILE`` is read and never
written (a tuner's file keeps its comments), ``--params-save FILE`` is the store that keeps a ground station's
changes; the ready line says which gains fly. Every wait bounded."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from hexlink.gcs.client import Vehicle
from tests.e2e.conftest import gcs_tcp, read_until

ROOT = Path(__file__).resolve().parents[2]
TUNED = "# tuned by hand on 2024-05-01: a softer altitude loop\nSMC_Z_LAMBDA 2.5\nSMC_Z_KD 9\nLAND_SPEED 60\n"


def _fc(instance: int, *args: str) -> tuple[subprocess.Popen, str]:
    """The flight controller alone (no simulator), and its ready line."""
    proc = subprocess.Popen([sys.executable, "-m", "firmware_model", "--instance", str(instance), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    lines = read_until(proc, "fc ready", 60).splitlines()
    ready = [line for line in lines if "fc ready" in line]
    if not ready:
        proc.kill()
        raise AssertionError(f"no ready line: {lines} {proc.communicate(timeout=15)[1]}")
    return proc, ready[0]


def _set(instance: int, name: str, value: float) -> float:
    v = Vehicle(gcs_tcp(instance), timeout_s=20)
    try:
        return v.param_set(name, value)
    finally:
        v.close()


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    proc.communicate(timeout=15)


def test_the_given_params_file_survives_a_start_and_a_param_set_byte_for_byte(tmp_path, free_instance):
    parm = tmp_path / "tuned.parm"
    parm.write_text(TUNED)
    n = free_instance()
    proc, ready = _fc(n, "--params", str(parm))
    try:
        assert f"smc (preset default with 2 gains from {parm})" in ready, ready
        assert _set(n, "SMC_Z_LAMBDA", 3.0) == 3.0
    finally:
        _stop(proc)
    assert parm.read_text() == TUNED
    assert not (tmp_path / "tuned.parm.tmp").exists()


def test_params_save_keeps_the_changes_and_the_next_start_loads_them(tmp_path, free_instance):
    parm, store = tmp_path / "tuned.parm", tmp_path / "store.parm"
    parm.write_text(TUNED)
    n = free_instance()
    proc, ready = _fc(n, "--params", str(parm), "--params-save", str(store))
    try:
        assert f"smc (preset default with 2 gains from {parm})" in ready, ready
        assert _set(n, "SMC_Z_KD", 7) == 7
    finally:
        _stop(proc)
    assert parm.read_text() == TUNED
    saved = dict(line.split() for line in store.read_text().splitlines())
    assert len(saved) > 40 and saved["SMC_Z_LAMBDA"] == "2.5" and saved["SMC_Z_KD"] == "7"
    proc, ready = _fc(n, "--params-save", str(store))
    try:
        assert f"smc (preset default with 2 gains from {store})" in ready, ready
    finally:
        _stop(proc)


def test_the_ready_line_names_a_plug_in_and_the_untuned_preset(free_instance):
    n = free_instance()
    proc, ready = _fc(n, "--controller", "examples.my_controller:CascadedPD", "--gcs", "none")
    _stop(proc)
    assert "plug-in examples.my_controller:CascadedPD" in ready and "(default)" not in ready, ready
    proc, ready = _fc(n, "--preset", "paper", "--gcs", "none")
    _stop(proc)
    assert ", smc (preset paper), " in ready, ready


def test_the_launchers_ready_line_says_the_gains_the_fc_flies(tmp_path, start_pair):
    parm = tmp_path / "tuned.parm"
    parm.write_text(TUNED)
    pair = start_pair(params=str(parm), controller="smc")
    assert f"; smc (preset default with 2 gains from {parm}) at 400 Hz" in pair.ready_line()
    fc_ready = next(line for line in pair.children["fc"].lines if "fc ready" in line)
    assert f"smc (preset default with 2 gains from {parm})" in fc_ready
    assert parm.read_text() == TUNED
