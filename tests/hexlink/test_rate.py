"""The sampled-controller study: analytic limits, the chattering it predicts, and the sampled loop."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.gains import load_preset
from firmware_model.control.sampling_limits import min_stable_rate
from hexlink.bench.headless import flight
from hexlink.experiments.rate import analytic_limits, run_rate_study
from hexlink.flight.closed_loop import RunSpec, run
from hexlink.flight.metrics import steady_chatter
from hexlink.link.rates import Rates, load_rates


def test_paper_roll_needs_about_1khz():
    limits = analytic_limits(load_preset("paper"), load_fc_airframe(), [0.0, 0.0025])
    roll = limits["roll"]
    assert roll["a_over_delta_per_s"] == pytest.approx(0.3 * 30 / 0.0216 / 0.2)
    assert roll["min_rate_hz"]["0"] == pytest.approx(2083.333 / 2, rel=1e-4)
    # 2.5 ms of delay: a/delta * D = 5.2 > pi/2, unstable at any rate
    assert math.isinf(roll["min_rate_hz"]["2.5"])
    assert min_stable_rate(100.0, 0.0) == pytest.approx(50.0, rel=1e-4)


def test_default_gains_tolerate_the_default_rate_with_delay():
    rates = load_rates()
    limits = analytic_limits(load_preset("default"), load_fc_airframe(), [0.0, 0.01])
    for axis, lim in limits.items():
        for delay, f_min in lim["min_rate_hz"].items():
            assert f_min < rates.controller_hz / 4, (axis, delay, f_min)


def test_steady_chatter_counts_swings():
    t = np.arange(0, 3.0, 0.001)
    square = np.where(np.arange(len(t)) % 2 == 0, 30.0, -30.0)   # switching every 1 ms tick
    assert steady_chatter(t, square, 30.0) == pytest.approx(1000.0, rel=0.01)
    assert steady_chatter(t, np.full_like(t, 5.0), 30.0) == 0.0


def test_study_shows_the_paper_roll_chatter_below_1khz_and_not_at_2khz():
    out = run_rate_study([400.0, 2000.0], [0.0], presets=("paper",), duration_s=3.0, workers=2,
                         progress=False)
    smc = out["results"]["paper"]["smc"]
    assert smc["400"]["0"]["chatter"]["roll"] > 50.0
    assert smc["2000"]["0"]["chatter"]["roll"] < 1.0
    assert out["measured_onset_hz"]["paper"]["roll"]["0"] == 2000.0
    assert set(out["results"]["paper"]) == {"smc", "pid"}


def test_sampled_loop_converges_to_the_continuous_one():
    cont = run(RunSpec(controller="smc", duration_s=5.0))
    fast = run(RunSpec(controller="smc", duration_s=5.0, rate_hz=2000.0))
    assert fast.mode.startswith("sampled at 2000 Hz")
    assert fast.iae["z"] == pytest.approx(cont.iae["z"], rel=0.01)
    slow_delay = run(RunSpec(controller="smc", preset="default", duration_s=5.0, rate_hz=400.0, delay_s=0.005))
    assert "5 ms added delay" in slow_delay.mode


def test_rates_file_and_validation():
    r = load_rates()
    assert r.physics_hz == r.controller_hz * r.physics_substeps
    with pytest.raises(ValueError):
        Rates(controller_hz=0.0)
    with pytest.raises(ValueError):
        Rates(physics_substeps=0)


def test_bench_flight_reaches_the_hold_altitude():
    _, z = flight(4.0, load_rates())           # the wall time it returns is the bench's measurement, not checked
    assert z == pytest.approx(5.0, abs=0.05)


def test_bench_sim_flies_a_plug_in_controller_and_refuses_a_bad_one():
    """The bench takes any controller the flight controller takes (figures printed, never asserted)."""
    root = Path(__file__).resolve().parents[2]
    r = subprocess.run([sys.executable, "-m", "hexlink", "bench", "sim", "--seconds", "0.5", "--repeat", "1",
                        "--controller", "examples.my_controller:CascadedPD"], capture_output=True, text=True,
                       timeout=120, cwd=root)
    assert r.returncode == 0, r.stderr
    assert "examples.my_controller:CascadedPD default gains" in r.stdout and "x the floor" in r.stdout
    bad = subprocess.run([sys.executable, "-m", "hexlink", "bench", "sim", "--controller", "lqr"], capture_output=True,
                         text=True, timeout=60, cwd=root)
    assert bad.returncode == 2 and "--controller must be one of" in bad.stderr
