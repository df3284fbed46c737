"""`run_paper` JSON layout and the figures of merit of hexlink.flight.metrics."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hexlink.experiments.paper import run_paper
from hexlink.flight.metrics import chattering_index, delta_percent, step_metrics

DISTURBANCES = {"none", "jump", "load", "loss", "noise"}
TABLE_CONTROLLERS = {"smc", "pid", "pid_ff", "pid_unclipped", "pid_ff_unclipped"}
AXES = {"z", "roll", "pitch", "yaw"}
MASSES = [1.83, 2.5, 4.0, 6.0, 8.0, 10.0]
MASS_CONTROLLERS = {"smc", "smc_true_mass", "pid", "pid_ff"}
INERTIA_CONTROLLERS = {"smc", "pid", "pid_ff"}


def _reject_constant(name):
    raise ValueError(f"non-standard JSON constant {name}")


def _is_number(v) -> bool:
    return isinstance(v, float | int) and not isinstance(v, bool) and math.isfinite(v)


@pytest.fixture(scope="module")
def paper_json(tmp_path_factory):
    path = tmp_path_factory.mktemp("paper") / "p.json"
    out = run_paper(duration_s=1.0, json_path=str(path), progress=False, workers=2)
    text = path.read_text()
    return out, json.loads(text, parse_constant=_reject_constant)


def test_json_is_strict(paper_json):
    _, data = paper_json  # parsing with parse_constant raising is the check
    assert isinstance(data, dict)


def test_json_top_level(paper_json):
    _, data = paper_json
    assert {"tables", "mass_sweep", "inertia"} <= set(data)
    assert data["plant"] == "paper" and data["preset"] == "paper" and data["rate_hz"] is None
    assert data["control"] == "continuous"


def test_json_tables(paper_json):
    _, data = paper_json
    tables = data["tables"]
    assert set(tables) == DISTURBANCES
    for dist, row in tables.items():
        assert set(row) == TABLE_CONTROLLERS, dist
        for ctrl, iae in row.items():
            assert set(iae) == AXES, (dist, ctrl)
            for axis, value in iae.items():
                assert isinstance(value, float) and math.isfinite(value) and value > 0, (dist, ctrl, axis)
    # 1 s runs: nothing happens at t_d = 10 s, so jump/load/loss equal "none" exactly
    for dist in ("jump", "load", "loss"):
        for ctrl in TABLE_CONTROLLERS:
            assert tables[dist][ctrl] == tables["none"][ctrl]
    # noise changes the measured state, hence the IAE
    assert tables["noise"]["smc"]["z"] != tables["none"]["smc"]["z"]
    # SMC z: the error falls monotonically from 5 m to e(1 s), so e(1 s) * 1 s < IAE < 5 m * 1 s
    smc_final = data["mass_sweep"][0]["smc"]["final_error_z_m"]
    assert 0.5 < smc_final < 5.0
    assert smc_final < tables["none"]["smc"]["z"] < 5.0
    # the nominal-mass row of the sweep is the same run as the table's "none" run
    assert data["mass_sweep"][0]["smc"]["iae_z"] == pytest.approx(tables["none"]["smc"]["z"], rel=1e-12)
    assert data["mass_sweep"][0]["pid_ff"]["iae_z"] == pytest.approx(tables["none"]["pid_ff"]["z"], rel=1e-12)


def test_json_mass_sweep(paper_json):
    _, data = paper_json
    rows = data["mass_sweep"]
    assert isinstance(rows, list)
    assert [r["mass_kg"] for r in rows] == pytest.approx(MASSES)
    for row in rows:
        assert set(row) == {"mass_kg"} | MASS_CONTROLLERS
        for ctrl in MASS_CONTROLLERS:
            cell = row[ctrl]
            assert {"iae_z", "final_error_z_m", "lifted_off"} <= set(cell)
            assert _is_number(cell["iae_z"]) and cell["iae_z"] > 0
            assert _is_number(cell["final_error_z_m"])
            assert isinstance(cell["lifted_off"], bool)
    nominal = rows[0]
    assert nominal["smc"]["lifted_off"] and nominal["smc_true_mass"]["lifted_off"]
    # at the nominal mass, model mass "true" and "nominal" are the same controller
    assert nominal["smc"]["iae_z"] == pytest.approx(nominal["smc_true_mass"]["iae_z"], rel=1e-12)
    # 10 kg needs 98 N: the paper's SMC with the nominal model (17.9 + 60 N) cannot lift it
    assert not rows[-1]["smc"]["lifted_off"]
    assert rows[-1]["smc"]["final_error_z_m"] == pytest.approx(5.0, abs=0.01)


def test_json_inertia(paper_json):
    _, data = paper_json
    rows = data["inertia"]
    assert [r["scale"] for r in rows] == pytest.approx([0.5, 1.5])
    for row in rows:
        assert set(row) == {"scale"} | INERTIA_CONTROLLERS
        for ctrl in INERTIA_CONTROLLERS:
            assert set(row[ctrl]) == AXES
            assert all(_is_number(v) and v > 0 for v in row[ctrl].values())
    # inertia changes the attitude response
    assert rows[0]["smc"]["roll"] != rows[1]["smc"]["roll"]


def test_returned_dict_matches_file(paper_json):
    out, data = paper_json
    assert out["tables"]["none"]["smc"]["z"] == data["tables"]["none"]["smc"]["z"]
    assert len(out["mass_sweep"]) == len(data["mass_sweep"]) == 6


# --- metrics -----------------------------------------------------------------------------------------

def test_delta_percent_eq_32():
    assert delta_percent(3.95, 4.26) == pytest.approx(0.31 / 4.105 * 100.0, rel=1e-12)
    assert delta_percent(3.95, 4.26) == pytest.approx(7.5518, abs=1e-4)
    assert delta_percent(1.0, 3.0) == pytest.approx(100.0)
    assert delta_percent(3.0, 1.0) == pytest.approx(100.0)
    assert delta_percent(2.0, 2.0) == 0.0
    assert delta_percent(1.0, 0.0) == pytest.approx(200.0)
    assert math.isnan(delta_percent(0.0, 0.0))


def test_chattering_index_square_wave():
    dt = 1e-3
    t = np.arange(1001) * dt
    u = np.where(np.arange(1001) % 2 == 0, 30.0, -30.0)  # +-k_D every tick
    assert chattering_index(t, u) == pytest.approx(2 * 30.0 / dt, rel=1e-9)
    # a slower square wave: period 0.1 s -> 20 edges of height 2 per second
    u2 = np.where((t % 0.1) < 0.05, 1.0, -1.0)
    assert chattering_index(t, u2) == pytest.approx(2.0 * 20, rel=0.06)
    assert chattering_index(t, np.full_like(t, 7.0)) == 0.0
    assert chattering_index(t[:1], u[:1]) == 0.0


def test_step_metrics_first_order():
    tau = 0.5
    t = np.arange(0.0, 10.0 + 1e-9, 1e-3)
    y = 5.0 * (1.0 - np.exp(-t / tau))
    m = step_metrics(t, y, 5.0)
    # the error 5 exp(-t / tau) enters the 2 % band (0.1) at tau ln 50 = 1.956 s, for good
    assert m["settling_time_s"] == pytest.approx(tau * math.log(50.0), abs=1.5e-3)
    first_inside = float(t[np.argmax(np.abs(y - 5.0) <= 0.1)])  # the first sample inside the band
    assert m["settling_time_s"] == first_inside
    assert m["overshoot_pct"] == 0.0
    expected_sse = float(np.mean(5.0 * np.exp(-t[t >= 9.0] / tau)))
    assert m["steady_state_error"] == pytest.approx(expected_sse, rel=1e-9)
    assert 0 < m["steady_state_error"] < 1e-6


def test_step_metrics_overshoot_and_never_settling():
    t = np.arange(0.0, 5.0 + 1e-9, 1e-3)
    y = 1.0 - np.exp(-t) * np.cos(4 * t)   # damped oscillation around 1
    m = step_metrics(t, y, 1.0)
    peak = float(np.max(y) - 1.0)
    assert m["overshoot_pct"] == pytest.approx(peak * 100.0, rel=1e-9)
    assert m["overshoot_pct"] > 40.0
    ramp = t / 10.0                        # still rising at the end
    assert math.isinf(step_metrics(t, ramp, 1.0)["settling_time_s"])


def test_step_metrics_before_disturbance():
    t = np.arange(0.0, 20.0 + 1e-9, 1e-3)
    y = np.where(t < 10.0, 1.0, 0.0)        # settled, then knocked away at t_d = 10
    m = step_metrics(t, y, 1.0, t_end=10.0)
    assert m["settling_time_s"] == 0.0
    assert m["steady_state_error"] == 0.0
