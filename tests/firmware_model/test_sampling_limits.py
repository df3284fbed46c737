"""The sampled-control limits (firmware_model.control.sampling_limits): the SMC boundary layer's (a/delta)h, the
PID's discretised loop built exactly as PidController runs it, and the warnings the autopilot gives with them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot
from firmware_model.control.controllers import PidController, Setpoint
from firmware_model.control.gains import AXES, PidAxis, PidGains, load_preset
from firmware_model.control.sampling_limits import (
    STATUSTEXT_CHARS,
    ChannelLimit,
    broken_limits,
    channel_authority,
    max_stable_gain,
    min_stable_rate,
    pid_continuous_matrix,
    pid_discrete_matrix,
    pid_limit,
    pid_min_stable_rate,
    pid_spectral_radius,
    pid_stable_in_continuous_time,
    smc_limit,
    spectral_radius,
)
from firmware_model.params import ParamStore, gain_channel, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.link.state import EulerState, SensorFrame

AIRFRAME = load_fc_airframe()
PAPER, DEFAULT = load_preset("paper"), load_preset("default")
RATE = 400.0


# --- the math ------------------------------------------------------------------------------------------------

def test_channel_authority_is_the_airframes_gain():
    b = AIRFRAME.body
    l = AIRFRAME.rotors.arm_length_m
    assert channel_authority("z", AIRFRAME) == 1.0 / b.mass_kg
    assert channel_authority("roll", AIRFRAME) == l / b.ixx_kgm2
    assert channel_authority("pitch", AIRFRAME) == l / b.iyy_kgm2
    assert channel_authority("yaw", AIRFRAME) == 1.0 / b.izz_kgm2


@pytest.mark.parametrize("m", [0, 1, 2, 3])
def test_whole_period_delay_limit_is_closed_form(m):
    assert max_stable_gain(m) == pytest.approx(2.0 * math.sin(math.pi / (2 * (2 * m + 1))), rel=1e-12)


@pytest.mark.parametrize("d", [0.25, 0.5, 1.5, 2.75])
def test_fractional_delay_limit_is_the_stability_boundary(d):
    g = max_stable_gain(d)
    assert spectral_radius(0.99 * g, d) < 1.0 < spectral_radius(1.01 * g, d)
    # one more whole period of delay always lowers the limit
    assert max_stable_gain(d + 1.0) < g


def test_smc_limit_is_two_without_delay_and_names_the_rate_that_fixes_it():
    lim = smc_limit("roll", PAPER.smc.roll, AIRFRAME, RATE)
    a_over_delta = 0.3 * 30.0 / 0.0216 / 0.2
    assert lim.value == pytest.approx(a_over_delta / RATE) and lim.limit == 2.0
    assert not lim.stable
    assert lim.min_rate_hz == pytest.approx(a_over_delta / 2.0, rel=1e-6)
    assert lim.message() == "SMC roll (a/delta)h=5.21>=2 @400Hz, needs 1042Hz"
    assert lim.prearm_message() == "PreArm warn: SMC roll (a/delta)h=5.21>=2 @400Hz"
    assert smc_limit("roll", PAPER.smc.roll, AIRFRAME, 1.01 * a_over_delta / 2.0).stable
    assert not smc_limit("roll", PAPER.smc.roll, AIRFRAME, 0.99 * a_over_delta / 2.0).stable
    # a loop delay tightens it: one whole period halves the largest stable g
    assert smc_limit("roll", PAPER.smc.roll, AIRFRAME, 2000.0, delay_s=1 / 2000).limit == pytest.approx(1.0)
    assert min_stable_rate(a_over_delta, 0.0) == lim.min_rate_hz


def _double_integrator_step(y: float, v: float, b: float, u: float, h: float) -> tuple[float, float]:
    return y + h * v + b * h * h / 2.0 * u, v + b * h * u


@pytest.mark.parametrize("axis", AXES)
@pytest.mark.parametrize("rate", [50.0, 400.0])
def test_pid_matrix_is_the_firmwares_own_pid_on_a_double_integrator(axis, rate):
    """The matrix propagates (y, v, I, x_f) exactly as PidController.control and a held command do."""
    g = PidAxis(kp=3.0, ki=0.7, kd=0.5, n=40.0)
    gains = PidGains(z=g, roll=g, pitch=g, yaw=g)
    ctrl = PidController(gains, AIRFRAME)
    b, h, i = channel_authority(axis, AIRFRAME), 1.0 / rate, AXES.index(axis)
    a = pid_discrete_matrix(g, b, rate)
    x = np.array([0.1, -0.2, 0.0, 0.0])
    y, v = x[0], x[1]
    for _ in range(200):
        meas = [0.0] * 12
        meas[[2, 6, 7, 8][i]], meas[[5, 9, 10, 11][i]] = y, v
        u = ctrl.control(0.0, EulerState(*meas), Setpoint(), h)[i]
        y, v = _double_integrator_step(y, v, b, u, h)
        x = a @ x
        assert x[0] == pytest.approx(y, rel=1e-9, abs=1e-12) and x[1] == pytest.approx(v, rel=1e-9, abs=1e-12)
        assert x[2] == pytest.approx(ctrl.state[2 * i], abs=1e-12)
        assert x[3] == pytest.approx(ctrl.state[2 * i + 1], abs=1e-12)


def test_pid_fast_sampling_approaches_continuous_time():
    g = DEFAULT.pid.roll
    b = channel_authority("roll", AIRFRAME)
    ct = np.linalg.eigvals(pid_continuous_matrix(g, b))
    h = 1e-4
    assert pid_spectral_radius(g, b, 1.0 / h) == pytest.approx(float(np.max(np.abs(np.exp(ct * h)))), abs=1e-6)


def test_pid_integrator_without_gain_is_left_out():
    g = PidAxis(kp=2.0, ki=0.0, kd=0.4, n=30.0)
    assert pid_discrete_matrix(g, 13.9, RATE).shape == (3, 3)
    assert pid_spectral_radius(g, 13.9, RATE) < 1.0          # not the integrator's eigenvalue 1


def test_pid_min_stable_rate_is_the_boundary():
    g, b = PAPER.pid.yaw, channel_authority("yaw", AIRFRAME)
    f = pid_min_stable_rate(g, b)
    assert 100.0 < f < 110.0
    assert pid_spectral_radius(g, b, 1.01 * f) < 1.0 <= pid_spectral_radius(g, b, 0.99 * f)
    lim = pid_limit("yaw", g, AIRFRAME, 100.0)
    assert not lim.stable and lim.min_rate_hz == pytest.approx(f)
    assert lim.message() == f"PID yaw rho={lim.value:.4f}>=1 @100Hz, needs {math.ceil(f)}Hz"


def test_pid_unstable_in_continuous_time_has_no_stable_rate():
    g = PidAxis(kp=0.0, ki=1.0, kd=0.5, n=30.0)    # PI-less-P on a double integrator: no rate helps
    b = channel_authority("roll", AIRFRAME)
    assert not pid_stable_in_continuous_time(g, b)
    assert math.isinf(pid_min_stable_rate(g, b))
    lim = pid_limit("roll", g, AIRFRAME, RATE)
    assert not lim.stable and lim.message().endswith(", no rate helps")
    # no gain at all is no control: the position drifts (an eigenvalue 1), which counts as not stable
    assert not pid_limit("roll", PidAxis(kp=0.0, ki=0.0, kd=0.0, n=30.0), AIRFRAME, RATE).stable


def test_paper_gains_break_the_limit_at_400hz_and_the_default_gains_do_not():
    broken = broken_limits("smc", PAPER.smc, PAPER.pid, AIRFRAME, RATE)
    assert [lim.axis for lim in broken] == ["roll", "pitch"]           # yaw: 1.45 < 2, z: 0.33
    assert broken_limits("pid", PAPER.smc, PAPER.pid, AIRFRAME, RATE) == []
    for kind in ("smc", "pid"):
        assert broken_limits(kind, DEFAULT.smc, DEFAULT.pid, AIRFRAME, RATE) == []
        # docs/rates.md: g < 0.21 at 400 Hz, a margin of almost 10x: every channel is still stable at 50 Hz
        assert broken_limits(kind, DEFAULT.smc, DEFAULT.pid, AIRFRAME, RATE / 8) == []


@pytest.mark.parametrize("rate", [1.0, 7.0, 100.0, 400.0, 1000.0, 9999.0])
def test_every_message_fits_one_statustext(rate):
    wild = PidAxis(kp=1e4, ki=1e4, kd=1e4, n=1e4)
    for axis in AXES:
        for lim in (smc_limit(axis, PAPER.smc.axis(axis), AIRFRAME, rate), pid_limit(axis, wild, AIRFRAME, rate),
                    ChannelLimit("smc", axis, rate, 12345.6, 2.0, math.inf)):
            assert len(lim.message()) <= STATUSTEXT_CHARS and len(lim.prearm_message()) <= STATUSTEXT_CHARS
            assert lim.summary() in lim.prearm_message()


def test_gain_channel_names_the_controller_and_axis():
    assert gain_channel("SMC_RLL_DELTA") == ("smc", "roll")
    assert gain_channel("PID_YAW_N") == ("pid", "yaw")
    assert gain_channel("SMC_Z_KD") == ("smc", "z")
    assert gain_channel("HX_PID_FF") is None and gain_channel("SMC_XX_KD") is None and gain_channel("RTL_ALT") is None


# --- the autopilot's warnings, in-process ---------------------------------------------------------------------

def _autopilot(preset=DEFAULT, controller: str = "smc") -> tuple[Autopilot, ParamStore]:
    store = ParamStore(parameter_table(preset.smc, preset.pid, load_flight_settings(), controller, RATE, 1))
    ap = Autopilot(AIRFRAME, preset.smc, preset.pid, store, RATE, wall_clock=lambda: 0.0)
    ap.step(0, SensorFrame(*([0.0] * 12)), received_wall=0.0)          # a live, level sensor frame
    ap.drain_messages()
    return ap, store


def _warnings(ap: Autopilot) -> list[str]:
    return [text for severity, text in ap.drain_messages() if severity == 4]


def test_a_write_that_breaks_the_smc_limit_is_accepted_with_a_warning():
    ap, store = _autopilot()
    assert store.set("SMC_RLL_DELTA", 0.01) == 0.01                    # accepted, never refused
    assert ap.smc.roll.delta == 0.01
    a_over_delta = channel_authority("roll", AIRFRAME) * DEFAULT.smc.roll.k_d / 0.01
    assert _warnings(ap) == [f"SMC roll (a/delta)h={a_over_delta / RATE:.3g}>=2 @400Hz, needs "
                             f"{math.ceil(a_over_delta / 2)}Hz"]
    store.set("SMC_RLL_LAMBDA", 9.0)                                    # roll still breaks it: said again
    assert len(_warnings(ap)) == 1
    store.set("SMC_Z_KD", 25.0)                                         # another channel, within its limit
    assert _warnings(ap) == []
    store.set("SMC_RLL_DELTA", 1.0)
    assert _warnings(ap) == []


def test_pid_gains_are_checked_while_the_smc_flies_and_again_when_switched_to():
    ap, store = _autopilot()
    store.set("PID_PIT_N", 10000.0)
    store.set("PID_PIT_KD", 5.0)                                        # Kd N = 5e4: far beyond 400 Hz
    said = _warnings(ap)
    assert said and all(t.startswith("PID pitch rho=") and "@400Hz" in t for t in said)
    store.set("HX_CTRL", 1)
    assert any(t.startswith("PID pitch rho=") for t in _warnings(ap))
    ap2, store2 = _autopilot(PAPER)
    store2.set("HX_CTRL", 1)                                            # the paper's PID is within its limits
    assert _warnings(ap2) == []
    store2.set("HX_CTRL", 0)                                            # and its SMC is not
    assert [t.split(" (")[0] for t in _warnings(ap2)] == ["SMC roll", "SMC pitch"]


def test_arming_with_the_paper_gains_warns_and_still_arms():
    ap, store = _autopilot(PAPER)
    assert ap.arm().result == "accepted" and ap.armed
    msgs = ap.drain_messages()
    assert msgs[:2] == [(4, "PreArm warn: SMC roll (a/delta)h=5.21>=2 @400Hz"),
                        (4, "PreArm warn: SMC pitch (a/delta)h=5.21>=2 @400Hz")]
    assert msgs[-1] == (6, "Arming motors")
    assert ap.status().prearm_ok                                         # a warning is no pre-arm failure


def test_run_prearm_checks_reports_the_warnings_without_arming():
    ap, store = _autopilot(PAPER)
    assert ap.run_prearm_checks().result == "accepted" and not ap.armed
    assert _warnings(ap) == ["PreArm warn: SMC roll (a/delta)h=5.21>=2 @400Hz",
                             "PreArm warn: SMC pitch (a/delta)h=5.21>=2 @400Hz"]
    store.set("ARMING_CHECK", 0)                                        # checks off: warnings off too
    ap.drain_messages()
    assert ap.run_prearm_checks().result == "accepted" and _warnings(ap) == []
    ap.arm()
    assert ap.run_prearm_checks().result == "temporarily_rejected"


def test_default_gains_arm_without_warnings():
    ap, _ = _autopilot(DEFAULT)
    assert ap.arm().result == "accepted"
    assert _warnings(ap) == []
    ap2, _ = _autopilot(DEFAULT, controller="pid")
    assert ap2.run_prearm_checks().result == "accepted" and _warnings(ap2) == []


def test_a_prearm_failure_follows_the_warnings():
    """The refusal's reason stays the last message, the one a command-line client shows."""
    ap, _ = _autopilot(PAPER)
    ap.step(1, SensorFrame(*([0.0] * 6), math.radians(30.0), *([0.0] * 5)), received_wall=0.0)
    ap.drain_messages()
    assert ap.arm().result == "failed"
    said = _warnings(ap)
    assert said[-1].startswith("PreArm: leaning") and said[0].startswith("PreArm warn: SMC roll")
