"""`hexlink experiment link-sweep`: SMC vs PID over a grid of link loss and delay."""

from __future__ import annotations

import subprocess
import sys

from hexlink.experiments.link_sweep import format_link_sweep, run_link_sweep
from hexlink.flight.mission import fly_cell


def test_link_sweep_flies_each_cell_and_draws_the_heat_map(tmp_path):
    out = run_link_sweep(losses=(0.0, 0.3), delays_ms=(0.0, 25.0), controllers=("smc", "pid"), workers=2,
                         progress=False, plots_dir=str(tmp_path))
    assert len(out["cells"]) == 8
    clean = [c for c in out["cells"] if c["loss"] == 0 and c["delay_ms"] == 0]
    assert all(c["success"] and c["landed"] and c["hold_max_error_m"] < 0.1 for c in clean)
    smc = {(c["loss"], c["delay_ms"]): c for c in out["cells"] if c["controller"] == "smc"}
    assert smc[(0.3, 25.0)]["hold_iae"] > smc[(0.0, 0.0)]["hold_iae"]        # a bad link costs something
    assert (tmp_path / "link_sweep.png").stat().st_size > 20_000
    text = format_link_sweep(out)
    assert "SMC" in text and "PID" in text and "25 ms" in text


def test_a_plug_in_controller_flies_the_sweep_through_the_same_autopilot():
    spec = "examples.my_controller:CascadedPD"
    cell = fly_cell(spec, 0.1, 0.0, seed=1)
    assert cell["controller"] == spec and cell["success"] and cell["hold_max_error_m"] < 0.05
    out = {"losses": [0.1], "delays_ms": [0.0], "controllers": [spec], "cells": [cell]}
    assert spec.upper() in format_link_sweep(out)


def test_link_sweep_refuses_a_controller_it_cannot_import(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hexlink", "experiment", "link-sweep", "--controllers", "nowhere.mod:X"],
                       capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2 and "cannot import 'nowhere.mod'" in r.stderr
