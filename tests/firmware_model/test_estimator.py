"""The estimator (firmware_model.estimator) on synthetic sensor data made here from known trajectories: at rest, a
constant-rate turn and an accelerating climb, each after 15 s on the ground; seeded noise (numpy Generator), a
gyro bias, GPS at 5 Hz, magnetometer and barometer at 50 Hz, IMU at 400 Hz."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest

from firmware_model.estimator import health as hl
from firmware_model.estimator.config import EstimatorConfig, config_from_params
from firmware_model.estimator.estimator import Estimate, Estimator
from firmware_model.estimator.failsafe import EkfCheck, failsafe_mode, over_threshold
from firmware_model.estimator.params import ESTIMATOR_PARAMS
from firmware_model.estimator.readings import BaroReading, GpsReading, ImuReading, MagReading
from hexlink.link.airframe import Home
from hexlink.link.kinematics import euler_rates_to_body_rates, euler_to_quat, rotation_matrix, wrap_pi
from hexlink.link.state import SensorFrame

HOME = Home()
G = 9.80665
FIELD_NWU = np.array([0.25, 0.0, -0.40])       # gauss: north and down (z up: negative)
IMU_HZ, MAG_HZ, BARO_HZ, GPS_HZ = 400, 50, 50, 5
T_REST = 15.0                                  # the trajectories start moving after this long at rest
GYRO_BIAS = (0.01, -0.02, 0.015)               # rad/s (0.6, 1.1, 0.9 deg/s)
BARO_DATUM_M = 584.0

Truth = tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, float, float], tuple[float, float, float]]


# --- trajectories: t -> position, velocity, acceleration (NWU), Euler angles and their rates -------------------

def at_rest(t: float) -> Truth:
    return np.zeros(3), np.zeros(3), np.zeros(3), (0.03, -0.02, 0.7), (0.0, 0.0, 0.0)


def turn(t: float, speed: float = 5.0, rate: float = 0.3, t_ramp: float = 4.0) -> Truth:
    """At rest, then along a circle at ``rate`` rad/s, speeding up to ``speed`` over ``t_ramp``, banked as a
    coordinated turn, nose along the path."""
    r = speed / rate
    tau = t - T_REST
    if tau <= 0:
        return np.zeros(3), np.zeros(3), np.zeros(3), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    if tau < t_ramp:
        v, dv, a = speed * tau / t_ramp, speed / t_ramp, speed * tau * tau / (2 * t_ramp * r)
    else:
        v, dv, a = speed, 0.0, (speed * t_ramp / 2 + speed * (tau - t_ramp)) / r
    along = np.array([math.cos(a), math.sin(a), 0.0])
    inward = np.array([-math.sin(a), math.cos(a), 0.0])
    k = v * v / (r * G)
    return (np.array([r * math.sin(a), r * (1 - math.cos(a)), 0.0]), v * along, dv * along + v * v / r * inward,
            (-math.atan(k), 0.0, wrap_pi(a)), (-(2 * v * dv / (r * G)) / (1 + k * k), 0.0, v / r))


def climb(t: float, acc: tuple[float, float, float] = (0.4, -0.2, 0.6)) -> Truth:
    """At rest, then a constant acceleration up and sideways, rolling gently and turning at 0.1 rad/s."""
    tau = max(0.0, t - T_REST)
    a = np.array(acc) if tau > 0 else np.zeros(3)
    moving = tau > 0
    return (0.5 * a * tau * tau, a * tau, a, (0.05 * math.sin(0.5 * tau), 0.0, wrap_pi(0.2 + 0.1 * tau)),
            (0.025 * math.cos(0.5 * tau) if moving else 0.0, 0.0, 0.1 if moving else 0.0))


# --- the sensors --------------------------------------------------------------------------------------------------

class Row:
    def __init__(self, t: float, truth: Truth, est: Estimate | None, health: hl.Health):
        self.t, self.truth, self.est, self.health = t, truth, est, health

    def errors(self) -> tuple[float, float, float]:
        """Position [m], velocity [m/s] and attitude [rad] error (the angle of the rotation between them)."""
        p, v, _, eul, _ = self.truth
        e = self.est
        r_true = np.array(rotation_matrix(*euler_to_quat(*eul))).reshape(3, 3)
        r_est = np.array(rotation_matrix(*e.quat)).reshape(3, 3)
        angle = math.acos(max(-1.0, min(1.0, (np.trace(r_true.T @ r_est) - 1.0) / 2.0)))
        return (float(np.linalg.norm(np.array(e.position) - p)), float(np.linalg.norm(np.array(e.velocity) - v)),
                angle)


def fly(traj: Callable[[float], Truth], seconds: float, seed: int = 1, cfg: EstimatorConfig | None = None,
        gps_off: tuple[float, float] | None = None, gps_jump: tuple[float, float, tuple] | None = None,
        mag_jump: tuple[float, float, tuple] | None = None, every_s: float = 0.1) -> tuple[Estimator, list[Row]]:
    """Fly ``traj`` for ``seconds`` of sensor data into a new estimator; a row every ``every_s``. ``gps_off``: no
    GPS from..to; ``gps_jump`` / ``mag_jump``: (from, to, offset) added to the GPS position / the field."""
    rng = np.random.default_rng(seed)
    est = Estimator(cfg, HOME)
    rows = []
    every = round(every_s * IMU_HZ)
    for i in range(int(seconds * IMU_HZ) + 1):
        t = i / IMU_HZ
        t_us = round(t * 1e6)
        truth = traj(t)
        p, v, a, eul, deul = truth
        rot = np.array(rotation_matrix(*euler_to_quat(*eul))).reshape(3, 3)
        f = rot.T @ (a + np.array([0.0, 0.0, G])) + rng.normal(0.0, 0.1, 3)
        w = np.array(euler_rates_to_body_rates(eul[0], eul[1], *deul)) + GYRO_BIAS + rng.normal(0.0, 0.005, 3)
        est.imu(ImuReading(t_us, tuple(f), tuple(w)))
        if i % (IMU_HZ // MAG_HZ) == 0:
            m = rot.T @ FIELD_NWU + rng.normal(0.0, 0.005, 3)
            if mag_jump and mag_jump[0] <= t < mag_jump[1]:
                m = m + mag_jump[2]
            est.mag(MagReading(t_us, tuple(m)))
        if i % (IMU_HZ // BARO_HZ) == 0:
            est.baro(BaroReading(t_us, BARO_DATUM_M + p[2] + rng.normal(0.0, 0.3)))
        if i % (IMU_HZ // GPS_HZ) == 0 and not (gps_off and gps_off[0] <= t < gps_off[1]):
            pos = p + rng.normal(0.0, 0.3, 3)
            if gps_jump and gps_jump[0] <= t < gps_jump[1]:
                pos = pos + gps_jump[2]
            est.gps(GpsReading.from_local(t_us, HOME, tuple(pos), tuple(v + rng.normal(0.0, 0.1, 3)), eph_m=0.8,
                                          speed_acc_mps=0.3))
        if i % every == 0:
            rows.append(Row(t, truth, est.estimate(), est.health()))
    return est, rows


def worst(rows: list[Row], start: float, end: float = math.inf) -> np.ndarray:
    return np.array([r.errors() for r in rows if start <= r.t <= end]).max(axis=0)


@pytest.fixture(scope="module")
def rest() -> tuple[Estimator, list[Row]]:
    return fly(at_rest, 40.0)


# --- at rest --------------------------------------------------------------------------------------------------------

def test_at_rest_it_converges_attitude_first_then_with_gps(rest):
    _, rows = rest
    assert rows[0].est is None and rows[0].health.flags & hl.UNINITIALIZED
    assert rows[0].health.prearm == hl.NOT_STARTED
    # attitude within 1 deg after 5 s, and reported good (a mode without GPS may arm) ...
    assert worst(rows, 5.0)[2] < math.radians(1.0)
    at5 = next(r for r in rows if r.t >= 5.0).health
    assert at5.flags & hl.ATTITUDE and at5.prearm_attitude is None
    # ... but no position before the GPS has been good for 10 s
    assert at5.prearm == hl.WAITING_FOR_GPS and at5.flags & hl.CONST_POS_MODE and not at5.converged
    first = next(r for r in rows if r.health.converged)
    assert 10.0 <= first.t <= 13.0
    assert first.health.prearm is None
    assert first.health.flags & hl.NAVIGATING == hl.NAVIGATING
    assert not first.health.flags & (hl.CONST_POS_MODE | hl.UNINITIALIZED)
    assert all(r.health.converged for r in rows if r.t >= first.t)
    assert worst(rows, first.t)[:2].max() < 0.5          # position (baro height included) and velocity


def test_the_gyro_bias_is_learned_at_rest(rest):
    est, _ = rest
    assert np.abs(np.array(est.gyro_bias) - GYRO_BIAS).max() < 0.001       # rad/s, after 40 s
    est0, _ = fly(at_rest, 2.0)
    assert np.abs(np.array(est0.gyro_bias) - GYRO_BIAS).max() > 0.005      # not yet after 2 s: it was learned


def test_the_estimate_is_in_the_controllers_frames(rest):
    est, _ = rest
    e = est.estimate()
    f = e.frame()
    assert isinstance(f, SensorFrame)
    assert (f.roll, f.pitch, f.yaw) == (e.roll, e.pitch, e.yaw)
    assert f.roll == pytest.approx(0.03, abs=0.01) and f.pitch == pytest.approx(-0.02, abs=0.01)
    assert f.yaw == pytest.approx(0.7, abs=0.02)                  # NWU: counter-clockwise from north
    assert np.abs([f.p, f.q, f.r]).max() < 0.02                   # the bias is taken out of the rates


# --- tracking -------------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("traj", [turn, climb])
def test_it_tracks_a_turn_and_a_climb(traj):
    _, rows = fly(traj, 45.0)
    pos, vel, att = worst(rows, T_REST)
    assert pos < 0.6 and vel < 0.25 and att < math.radians(1.2), (pos, vel, att)
    assert all(r.health.converged for r in rows if r.t >= T_REST)
    h = rows[-1].health
    assert max(h.velocity_variance, h.pos_horiz_variance, h.pos_vert_variance, h.compass_variance) < 0.5


# --- GPS loss, the failsafe -------------------------------------------------------------------------------------

GPS_LOST = 20.0


@pytest.fixture(scope="module")
def gps_loss() -> tuple[Estimator, list[Row]]:
    return fly(turn, 32.0, gps_off=(GPS_LOST, 100.0))


def test_without_gps_it_dead_reckons_and_the_variances_grow(gps_loss):
    _, rows = gps_loss
    each_s = [r for r in rows if GPS_LOST + 1.0 <= r.t <= GPS_LOST + 6.0 and abs(r.t - round(r.t)) < 1e-6]
    for a, b in zip(each_s, each_s[1:]):
        assert b.health.pos_horiz_variance > a.health.pos_horiz_variance
        assert b.health.velocity_variance > a.health.velocity_variance
        assert b.health.sigma[0] > a.health.sigma[0] and b.health.sigma[3] > a.health.sigma[3]
    assert each_s[-1].health.pos_horiz_variance > 3 * each_s[0].health.pos_horiz_variance
    # still navigating meanwhile, the estimate drifting slowly
    assert each_s[-1].health.flags & hl.POS_HORIZ_ABS and each_s[-1].health.aiding == "gps"
    assert worst(rows, GPS_LOST, GPS_LOST + 6.0)[:2].max() < 2.0
    # after HX_EKF_RETRY_S (7 s) without GPS: no position, constant-position mode
    end = rows[-1].health
    assert end.aiding == "none" and end.flags & hl.CONST_POS_MODE
    assert not end.flags & (hl.POS_HORIZ_ABS | hl.POS_HORIZ_REL | hl.VELOCITY_HORIZ)
    assert end.prearm == hl.WAITING_FOR_GPS and not end.converged


def failsafe_times(rows: list[Row], thresh: float) -> list[float]:
    """When the EKF failsafe is in force, armed from T_REST on (converged)."""
    check = EkfCheck()
    return [r.t for r in rows if check.update(r.t, r.health, r.t >= T_REST, thresh)]


def test_the_ekf_failsafe_sets_in_past_fs_ekf_thresh(gps_loss):
    _, rows = gps_loss
    crossed = next(r.t for r in rows if r.t > GPS_LOST and over_threshold(r.health, 0.8))
    on = failsafe_times(rows, 0.8)
    assert on, "no failsafe"
    assert on[0] == pytest.approx(crossed + 0.9, abs=0.05)        # ten failing checks at 10 Hz
    assert on[0] < GPS_LOST + 7.0                                 # by the variances, before the position is lost
    assert all(r.health.flags & hl.POS_HORIZ_ABS for r in rows if T_REST <= r.t <= on[0])
    relaxed = failsafe_times(rows, 1.0)
    assert relaxed[0] > on[0]                                     # a relaxed threshold: later
    assert failsafe_times(rows, 0.0) == []                        # 0: off
    before = [r for r in rows if T_REST <= r.t < GPS_LOST]
    assert not any(over_threshold(r.health, 0.8) for r in before)


def test_ekf_check_counts_up_and_down_as_arducopter():
    ok = fly(at_rest, 13.0, every_s=0.1)[1][-1].health
    assert ok.converged
    bad = hl.Health(**{**{f: getattr(ok, f) for f in ok.__slots__}, "velocity_variance": 2.0})
    check = EkfCheck()
    t = [0.1 * i for i in range(40)]
    states = [check.update(ti, bad if ti < 1.45 else ok, True, 0.8) for ti in t]
    assert states.index(True) == 9                                # the tenth failing check
    assert states[10:15] == [True] * 5 and states[15:].index(False) + 15 == 24   # counted back down
    assert not EkfCheck().update(0.0, bad, False, 0.8)            # disarmed: never
    assert failsafe_mode(1, True) == "LAND" and failsafe_mode(2, True) == "ALT_HOLD"
    assert failsafe_mode(1, False) is None and failsafe_mode(3, False) == "LAND"


# --- rejections -----------------------------------------------------------------------------------------------------

def test_a_gps_glitch_is_rejected_by_the_innovation_gate():
    _, rows = fly(turn, 30.0, gps_jump=(20.0, 23.0, (30.0, 0.0, 0.0)))
    assert worst(rows, 20.0)[0] < 0.6                             # the 30 m jump never reached the estimate
    during = [r.health for r in rows if 20.3 <= r.t < 23.0]
    assert all(h.gps_glitching and h.flags & hl.GPS_GLITCHING for h in during)
    assert all(h.ratios.position > 1.0 for h in during)
    assert during[-1].rejected[1] >= 14                           # 15 fixes in the 3 s
    after = [r.health for r in rows if r.t >= 23.5]
    assert not any(h.gps_glitching for h in after) and all(h.converged for h in after)


def test_a_gps_offset_that_lasts_is_taken_after_hx_ekf_retry_s():
    """Rejected for HX_EKF_RETRY_S (7 s), a GPS that stays 30 m off (beyond EK3_GLITCH_RAD) is more likely right
    than the dead reckoning: the position resets to it."""
    jump = np.array([30.0, 0.0, 0.0])
    _, rows = fly(turn, 32.0, gps_jump=(20.0, 100.0, tuple(jump)))
    assert worst(rows, 20.0, 27.0)[0] < 0.6                       # rejected first
    after = [r for r in rows if r.t >= 28.0]
    assert all(np.linalg.norm(np.array(r.est.position) - (r.truth[0] + jump)) < 1.0 for r in after)
    assert all(not r.health.gps_glitching and r.health.converged for r in after)


def test_a_magnetometer_fault_is_rejected():
    _, rows = fly(turn, 30.0, mag_jump=(20.0, 25.0, (0.0, 0.3, 0.0)))
    assert worst(rows, 20.0)[2] < math.radians(1.2)               # the heading held within 1.2 deg
    during = [r.health for r in rows if 20.2 <= r.t < 25.0]
    assert during[-1].rejected[3] >= 150                          # of 250 readings
    assert max(h.compass_variance for h in during) > 1.0
    assert any(not h.mag_healthy for h in during)


# --- determinism, inputs, parameters ----------------------------------------------------------------------------------

def test_the_same_readings_give_the_same_estimates_bit_for_bit():
    a = fly(turn, 17.0, seed=3)[1]
    b = fly(turn, 17.0, seed=3)[1]
    assert [(r.est, r.health) for r in a] == [(r.est, r.health) for r in b]
    c = fly(turn, 17.0, seed=4)[1]
    assert [r.est for r in a] != [r.est for r in c]


def test_bad_readings_are_refused_and_old_ones_dropped():
    with pytest.raises(ValueError):
        ImuReading(0, (math.nan, 0.0, 9.8), (0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        MagReading(0, (0.1, 0.2))
    with pytest.raises(ValueError):
        GpsReading(0, 3, 91.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    est = Estimator(origin=HOME)
    est.imu(ImuReading(1000, (0.0, 0.0, G), (0.0, 0.0, 0.0)))
    est.imu(ImuReading(1000, (0.0, 0.0, G), (0.0, 0.0, 0.0)))
    est.imu(ImuReading(500, (0.0, 0.0, G), (0.0, 0.0, 0.0)))
    est.imu(ImuReading(1_000_000, (0.0, 0.0, G), (0.0, 0.0, 0.0)))
    est.baro(BaroReading(0, 1.0))           # 1 s older than the IMU
    assert est.dropped == 3


def test_gps_readings_convert_from_and_to_the_local_frame():
    r = GpsReading.from_local(0, HOME, (12.0, -7.0, 3.0), (1.0, 2.0, -0.5))
    assert (r.vel_north_mps, r.vel_east_mps, r.vel_down_mps) == (1.0, -2.0, 0.5)
    pos, vel = r.local(HOME)
    assert pos == pytest.approx((12.0, -7.0, 3.0), abs=1e-6) and vel == (1.0, 2.0, -0.5)


def test_the_parameters_are_arducopters_and_give_the_default_configuration():
    defaults = {p.name: p.default for p in ESTIMATOR_PARAMS}
    assert defaults["FS_EKF_ACTION"] == 1 and defaults["FS_EKF_THRESH"] == 0.8
    assert defaults["EK3_ACC_P_NSE"] == 0.35 and defaults["EK3_MAG_I_GATE"] == 300
    assert len(defaults) == len(ESTIMATOR_PARAMS)
    # the configuration's own defaults but the declination, which is home's (docs/autopilot.md)
    assert config_from_params(defaults.__getitem__) == replace(EstimatorConfig(), declination_rad=0.2211)
    for p in ESTIMATOR_PARAMS:
        assert p.lo <= p.default <= p.hi, p.name
