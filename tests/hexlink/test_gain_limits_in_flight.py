"""The flight controller's sampled-control limits (firmware_model.control.sampling_limits) against the in-process
closed loop (hexlink.flight.closed_loop, sampled at the rate in question, paper plant): a gain set the check
calls unstable at a rate misbehaves there, one it calls stable does not. A few simulated seconds each."""

from __future__ import annotations

import numpy as np

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.gains import load_preset
from firmware_model.control.sampling_limits import broken_limits, smc_a_over_delta, smc_limit
from firmware_model.reference import PAPER_STEP
from hexlink.experiments.rate import CHATTER_THRESHOLD
from hexlink.flight.closed_loop import RunSpec, run
from hexlink.flight.metrics import steady_chatter

AIRFRAME = load_fc_airframe()
PAPER, DEFAULT = load_preset("paper"), load_preset("default")


def test_smc_just_below_the_limit_settles_and_just_above_it_chatters():
    a_over_delta = smc_a_over_delta("roll", PAPER.smc.roll, AIRFRAME)
    below, above = a_over_delta / 1.9, a_over_delta / 2.1          # (a/delta) h = 1.9 and 2.1
    assert smc_limit("roll", PAPER.smc.roll, AIRFRAME, below).stable
    assert not smc_limit("roll", PAPER.smc.roll, AIRFRAME, above).stable
    chatter = {}
    for rate in (below, above):
        r = run(RunSpec(controller="smc", preset="paper", rate_hz=rate, duration_s=3.0))
        chatter[rate] = steady_chatter(r.t, r.u[:, 1], PAPER.smc.roll.k_d, window_s=1.0)
    assert chatter[below] < CHATTER_THRESHOLD, chatter            # measured: about 1e-13 swings/s
    assert chatter[above] > 10.0, chatter                          # measured: 62 swings/s at 2.1


def test_pid_the_check_calls_unstable_tumbles_and_the_one_it_calls_stable_holds():
    """The default PID: unstable in roll and pitch below about 10.2 Hz by the check."""
    unstable_hz, stable_hz = 9.0, 12.0
    assert {lim.axis for lim in broken_limits("pid", DEFAULT.smc, DEFAULT.pid, AIRFRAME, unstable_hz)} >= {
        "roll", "pitch"}
    assert broken_limits("pid", DEFAULT.smc, DEFAULT.pid, AIRFRAME, stable_hz) == []
    held = {}
    for rate in (unstable_hz, stable_hz):
        r = run(RunSpec(controller="pid", preset="default", rate_hz=rate, duration_s=10.0))
        last = r.t >= r.t[-1] - 3.0
        held[rate] = float(np.max(np.abs(r.y[last, 1] - PAPER_STEP.roll)))      # the paper step: 5 degrees
    assert held[unstable_hz] > 1.0, held                           # measured: radians off, tumbling
    assert held[stable_hz] < 1e-2, held                            # measured: 5e-4 rad
