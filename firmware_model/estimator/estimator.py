"""The estimator: readings in, an estimate and its health out.

IMU samples drive it. Each one moves the nominal state on (strapdown integration); every 1 / rate_hz of IMU time
the covariance is predicted over the interval and the readings that arrived since are fused: barometer height,
magnetometer heading, GPS velocity and position, or, without GPS, a constant position. Times are the readings'
own (``t_us``), so a run is repeatable bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_model.estimator import health as hl
from firmware_model.estimator.config import EstimatorConfig
from firmware_model.estimator.ekf import P_, TH, V_, ErrorStateEkf
from firmware_model.estimator.readings import GPS_FIX_3D, BaroReading, GpsReading, ImuReading, MagReading
from firmware_model.estimator.rotation import quat_matrix
from hexlink.link.airframe import Home
from hexlink.link.kinematics import euler_to_quat, quat_to_euler, wrap_pi
from hexlink.link.state import SensorFrame

MAX_IMU_DT_S = 0.05          # a longer gap between IMU samples is integrated as this long
STALE_S = 0.5                # a reading this much older than the IMU's time is dropped
RATIO_HOLD_S = 1.0           # a test ratio is reported this long after its measurement
MIN_HORIZ_FIELD_G = 0.05     # weaker horizontal field: no heading from the magnetometer
INIT_SIGMA_NO_MAG = math.pi  # heading 1-sigma when no magnetometer reading arrived before alignment
MAG_WAIT_S = 1.0             # how long after init_s alignment waits for a magnetometer reading
NOMINAL_HORIZ_FIELD_G = 0.25


@dataclass(frozen=True, slots=True)
class Estimate:
    """The state in the flight controller's frames: world NWU, body FLU, ZYX Euler angles."""

    t_us: int
    quat: tuple[float, float, float, float]   # (w, x, y, z), body -> world
    roll: float
    pitch: float
    yaw: float
    rates: tuple[float, float, float]         # body rates p, q, r [rad/s], gyro bias removed
    position: tuple[float, float, float]      # [m] from the origin (x north, y west, z up above the start)
    velocity: tuple[float, float, float]      # [m/s]

    def frame(self) -> SensorFrame:
        """The estimate as the sensor frame the controllers consume."""
        return SensorFrame(*self.position, *self.velocity, self.roll, self.pitch, self.yaw, *self.rates)


class Estimator:
    """An error-state EKF with its aiding logic. ``origin``: the local frame's origin (the vehicle's home); None
    takes the first usable GPS fix."""

    def __init__(self, config: EstimatorConfig | None = None, origin: Home | None = None):
        self.cfg = config or EstimatorConfig()
        self.origin = origin
        self.ekf: ErrorStateEkf | None = None
        self.t_us: int | None = None
        self.dropped = 0                     # readings out of order or stale
        self._t0_us: int | None = None
        self._f_sum = np.zeros(3)
        self._n_sum = 0
        self._acc_f = np.zeros(3)
        self._acc_w = np.zeros(3)
        self._acc_dt = 0.0
        self._gyro = np.zeros(3)
        self._noise = np.array([self.cfg.accel_noise, self.cfg.gyro_noise, self.cfg.gyro_bias_noise,
                                self.cfg.accel_bias_noise])
        self._mag: MagReading | None = None
        self._baro: BaroReading | None = None
        self._gps: GpsReading | None = None             # waiting to be fused
        self._gps_last: GpsReading | None = None
        self._baro_zero: float | None = None
        self._baro_sum = 0.0
        self._baro_n = 0
        self._last_gps_rx = 0
        self._last_baro_rx: int | None = None
        self._mag_seen = False
        self.aiding = "none"
        self._hold = np.zeros(2)
        self._gps_good_since: int | None = None
        self._gps_good = False
        self._last_gps_fused = 0
        self._last_pos_pass = 0
        self._last_vel_pass = 0
        self._last_hgt_pass = 0
        self._mag_ok_until = 0
        self.glitching = False
        self._ratio = {"velocity": 0.0, "position": 0.0, "height": 0.0, "heading": 0.0}
        self._ratio_t = dict.fromkeys(self._ratio, -10**12)
        self._heading_var = (self.cfg.mag_noise / NOMINAL_HORIZ_FIELD_G) ** 2
        self.rejected = dict.fromkeys(self._ratio, 0)
        self._health: hl.Health | None = None    # health() of the state now; each reading clears it

    # --- readings ---------------------------------------------------------------------------------------
    def imu(self, r: ImuReading) -> None:
        self._health = None
        if self.t_us is not None and r.t_us <= self.t_us:
            self.dropped += 1
            return
        dt = 0.0 if self.t_us is None else min((r.t_us - self.t_us) * 1e-6, MAX_IMU_DT_S)
        self.t_us = r.t_us
        f = np.array(r.accel_flu_mps2, float)
        w = np.array(r.gyro_flu_rads, float)
        self._gyro = w
        if self.ekf is None:
            self._align(r.t_us, f)
            return
        self.ekf.integrate(f, w, dt)
        self._acc_f += f * dt
        self._acc_w += w * dt
        self._acc_dt += dt
        if self._acc_dt >= self.cfg.period_s - 1e-9:
            self._step()

    def mag(self, r: MagReading) -> None:
        self._health = None
        if self._fresh(r.t_us):
            self._mag = r
            self._mag_seen = True

    def baro(self, r: BaroReading) -> None:
        self._health = None
        if self._fresh(r.t_us):
            self._baro = r
            self._last_baro_rx = r.t_us
            if self.ekf is None:                       # averaged until alignment: the height's zero
                self._baro_sum += r.alt_m
                self._baro_n += 1

    def gps(self, r: GpsReading) -> None:
        self._health = None
        if self._fresh(r.t_us):
            self._gps = self._gps_last = r
            self._last_gps_rx = r.t_us

    def _fresh(self, t_us: int) -> bool:
        if self.t_us is not None and t_us < self.t_us - STALE_S * 1e6:
            self.dropped += 1
            return False
        return True

    # --- alignment ----------------------------------------------------------------------------------------
    def _align(self, t_us: int, f: np.ndarray) -> None:
        """Average the accelerometer for init_s (at rest), then start with that tilt and the magnetometer's
        heading (waiting up to MAG_WAIT_S more for one)."""
        if self._t0_us is None:
            self._t0_us = t_us
        self._f_sum += f
        self._n_sum += 1
        age = (t_us - self._t0_us) * 1e-6
        if age < self.cfg.init_s or (self._mag is None and age < self.cfg.init_s + MAG_WAIT_S):
            return
        fx, fy, fz = self._f_sum / self._n_sum
        roll = math.atan2(fy, fz)
        pitch = math.atan2(-fx, math.hypot(fy, fz))
        yaw, yaw_sigma = 0.0, INIT_SIGMA_NO_MAG
        if self._mag is not None:
            q0 = np.array(euler_to_quat(roll, pitch, 0.0))
            heading = self._mag_heading(q0, np.array(self._mag.field_flu_gauss, float))
            if heading is not None:
                yaw, yaw_sigma = heading[0], 0.2
        q = np.array(euler_to_quat(roll, pitch, yaw))
        tilt = 0.05
        sigma0 = np.array([self.cfg.const_pos_noise] * 2 + [self.cfg.alt_noise] + [0.5] * 3 + [tilt, tilt, yaw_sigma]
                          + [math.radians(2.5)] * 3 + [0.2] * 3)
        self.ekf = ErrorStateEkf(np.zeros(3), np.zeros(3), q, sigma0, self.cfg.gravity_mps2)
        self._baro_zero = self._baro_sum / self._baro_n if self._baro_n else None
        self._mag = self._baro = None

    def _mag_heading(self, q: np.ndarray, field: np.ndarray) -> tuple[float, float] | None:
        """The heading the field gives with the tilt of ``q`` and its horizontal strength [gauss]; None for a field
        too vertical to tell."""
        m = quat_matrix(q) @ field
        horiz = math.hypot(m[0], m[1])
        if horiz < MIN_HORIZ_FIELD_G:
            return None
        _, _, yaw = quat_to_euler(*q)
        # The field's horizontal direction in the world is -declination (NWU: east is -y); any heading error of
        # the estimate turns the measured field by as much.
        return wrap_pi(yaw - (math.atan2(m[1], m[0]) + self.cfg.declination_rad)), horiz

    # --- the filter step ------------------------------------------------------------------------------------
    def _step(self) -> None:
        ekf, cfg, t = self.ekf, self.cfg, self.t_us
        dt = self._acc_dt
        ekf.predict_covariance(self._acc_f / dt, self._acc_w / dt, dt, self._noise)
        self._acc_f[:] = 0.0
        self._acc_w[:] = 0.0
        self._acc_dt = 0.0
        if self._baro is not None:
            self._fuse_baro(self._baro)
            self._baro = None
        if self._mag is not None:
            self._fuse_mag(self._mag)
            self._mag = None
        if self._gps is not None:
            self._fuse_gps(self._gps)
            self._gps = None
        if self.aiding == "gps" and t - self._last_gps_fused > cfg.gps_retry_s * 1e6:
            self.aiding = "none"                       # dead reckoning is over: hold the position
            self._hold = ekf.p[:2].copy()
            self._gps_good_since = None
        if self.aiding == "none":
            H = np.zeros((2, 15))
            H[0, 0] = H[1, 1] = 1.0
            ekf.fuse(self._hold - ekf.p[:2], H, np.eye(2) * cfg.const_pos_noise ** 2, 1.0, force=True)

    def _record(self, source: str, ratio: float, fused: bool) -> None:
        self._ratio[source] = ratio
        self._ratio_t[source] = self.t_us
        if not fused:
            self.rejected[source] += 1

    def _fuse_baro(self, r: BaroReading) -> None:
        ekf, cfg = self.ekf, self.cfg
        if self._baro_zero is None:
            self._baro_zero = r.alt_m - ekf.p[2]
        H = np.zeros((1, 15))
        H[0, 2] = 1.0
        z = r.alt_m - self._baro_zero
        res = ekf.fuse(np.array([z - ekf.p[2]]), H, np.array([[cfg.alt_noise ** 2]]), cfg.hgt_gate)
        self._record("height", res.test_ratio, res.fused)
        if res.fused:
            self._last_hgt_pass = self.t_us
        elif self.t_us - self._last_hgt_pass > cfg.gps_retry_s * 1e6:
            ekf.reset_block(P_, np.array([z]), [cfg.alt_noise], first=2)
            self._last_hgt_pass = self.t_us

    def _fuse_mag(self, r: MagReading) -> None:
        ekf, cfg = self.ekf, self.cfg
        heading = self._mag_heading(ekf.q, np.array(r.field_flu_gauss, float))
        if heading is None:
            self.rejected["heading"] += 1
            return
        psi_meas, horiz = heading
        roll, pitch, yaw = quat_to_euler(*ekf.q)
        cp = max(math.cos(pitch), 1e-3)
        H = np.zeros((1, 15))
        H[0, 7] = math.sin(roll) / cp          # d(yaw) per body-frame rotation about y and z
        H[0, 8] = math.cos(roll) / cp
        self._heading_var = (cfg.mag_noise / horiz) ** 2
        res = ekf.fuse(np.array([wrap_pi(psi_meas - yaw)]), H, np.array([[self._heading_var]]), cfg.mag_gate)
        self._record("heading", res.test_ratio, res.fused)
        if res.fused:
            self._mag_ok_until = self.t_us + int(RATIO_HOLD_S * 1e6)

    def _gps_usable(self, r: GpsReading) -> bool:
        s = self.cfg.check_scale
        return r.fix_type >= GPS_FIX_3D and r.eph_m <= self.cfg.gps_eph_max_m * s and \
            r.speed_acc_mps <= self.cfg.gps_sacc_max_mps * s

    def _fuse_gps(self, r: GpsReading) -> None:
        ekf, cfg, t = self.ekf, self.cfg, self.t_us
        self._gps_good = self._gps_usable(r)
        if not self._gps_good:
            self._gps_good_since = None
            return
        if self._gps_good_since is None:
            self._gps_good_since = t
        if self.origin is None:
            if t - self._gps_good_since < cfg.gps_align_s * 1e6:
                return
            self.origin = Home(r.lat_deg, r.lon_deg, r.alt_amsl_m - float(ekf.p[2]))
        pos, vel = r.local(self.origin)
        pos_sigma = max(cfg.pos_ne_noise, r.eph_m)
        vel_sigma = np.array([max(cfg.vel_ne_noise, r.speed_acc_mps)] * 2 + [max(cfg.vel_d_noise, r.speed_acc_mps)])
        if self.aiding == "none":
            if t - self._gps_good_since >= cfg.gps_align_s * 1e6:
                ekf.reset_block(P_, np.array(pos[:2]), [pos_sigma] * 2)
                ekf.reset_block(V_, np.array(vel), vel_sigma)
                self.aiding = "gps"
                self._last_gps_fused = self._last_pos_pass = self._last_vel_pass = t
            return
        # velocity, 3 axes at once
        H = np.zeros((3, 15))
        H[:, 3:6] = np.eye(3)
        res = ekf.fuse(np.array(vel) - ekf.v, H, np.diag(vel_sigma ** 2), cfg.vel_gate)
        self._record("velocity", res.test_ratio, res.fused)
        if res.fused:
            self._last_vel_pass = self._last_gps_fused = t
        elif t - self._last_vel_pass > cfg.gps_retry_s * 1e6:
            ekf.reset_block(V_, np.array(vel), vel_sigma)
            self._last_vel_pass = self._last_gps_fused = t
        # horizontal position
        H = np.zeros((2, 15))
        H[0, 0] = H[1, 1] = 1.0
        y = np.array(pos[:2]) - ekf.p[:2]
        res = ekf.fuse(y, H, np.eye(2) * pos_sigma ** 2, cfg.pos_gate)
        self._record("position", res.test_ratio, res.fused)
        if res.fused:
            self._last_pos_pass = self._last_gps_fused = t
            self.glitching = False
            return
        self.glitching = True
        if t - self._last_pos_pass > cfg.gps_retry_s * 1e6:
            # Rejected too long: the GPS is more likely right than the dead reckoning. Beyond the glitch radius
            # jump to it; within it, widen the position's variance so that the next fixes pull it over.
            if float(np.hypot(*y)) > cfg.glitch_radius_m:
                ekf.reset_block(P_, np.array(pos[:2]), [pos_sigma] * 2)
            else:
                ekf.P[0, 0] += y[0] ** 2
                ekf.P[1, 1] += y[1] ** 2
            self._last_pos_pass = self._last_gps_fused = t
            self.glitching = False

    # --- outputs ----------------------------------------------------------------------------------------------
    @property
    def gps_reading(self) -> GpsReading | None:
        """The last GPS solution received."""
        return self._gps_last

    @property
    def initialised(self) -> bool:
        return self.ekf is not None

    def estimate(self) -> Estimate | None:
        """The state now (None before alignment)."""
        ekf = self.ekf
        if ekf is None:
            return None
        q = tuple(float(c) for c in ekf.q)
        roll, pitch, yaw = quat_to_euler(*q)
        rates = self._gyro - ekf.bg
        return Estimate(self.t_us, q, roll, pitch, yaw, (float(rates[0]), float(rates[1]), float(rates[2])),
                        (float(ekf.p[0]), float(ekf.p[1]), float(ekf.p[2])),
                        (float(ekf.v[0]), float(ekf.v[1]), float(ekf.v[2])))

    @property
    def gyro_bias(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0) if self.ekf is None else tuple(float(b) for b in self.ekf.bg)

    @property
    def accel_bias(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0) if self.ekf is None else tuple(float(b) for b in self.ekf.ba)

    def _held(self, source: str) -> float:
        return self._ratio[source] if self.t_us - self._ratio_t[source] <= RATIO_HOLD_S * 1e6 else 0.0

    def health(self) -> hl.Health:
        """The health now (computed once per state: the autopilot's checks and telemetry all ask)."""
        if self._health is None:
            self._health = self._compute_health()
        return self._health

    def _compute_health(self) -> hl.Health:
        ekf, cfg = self.ekf, self.cfg
        if ekf is None:
            return hl.Health(hl.UNINITIALIZED | hl.CONST_POS_MODE, 0.0, 0.0, 0.0, 0.0, 0.0, hl.Ratios(),
                             (0.0,) * 15, "none", False, False, False, hl.NOT_STARTED, hl.NOT_STARTED,
                             (0, 0, 0, 0))
        P = ekf.P
        sigma = tuple(float(s) for s in np.sqrt(np.maximum(np.diag(P), 0.0)))
        roll, pitch, _ = quat_to_euler(*ekf.q)
        cp = max(math.cos(pitch), 1e-3)
        h_yaw = np.array([0.0, math.sin(roll) / cp, math.cos(roll) / cp])
        yaw_var = float(h_yaw @ P[TH, TH] @ h_yaw)
        # the spread the filter expects of each source, against its gate and nominal noise
        spread_vel = max(P[3, 3] / cfg.vel_ne_noise ** 2, P[4, 4] / cfg.vel_ne_noise ** 2,
                         P[5, 5] / cfg.vel_d_noise ** 2) / cfg.vel_gate ** 2
        spread_pos = max(P[0, 0], P[1, 1]) / (cfg.pos_ne_noise * cfg.pos_gate) ** 2
        spread_hgt = P[2, 2] / (cfg.alt_noise * cfg.hgt_gate) ** 2
        spread_mag = yaw_var / (self._heading_var * cfg.mag_gate ** 2)
        gps = self.aiding == "gps"
        vel_var = math.sqrt(max(self._held("velocity") if gps else 0.0, spread_vel))
        pos_var = math.sqrt(max(self._held("position") if gps else 0.0, spread_pos))
        hgt_var = math.sqrt(max(self._held("height"), spread_hgt))
        mag_var = math.sqrt(max(self._held("heading"), spread_mag))
        tilt_ok = max(sigma[6], sigma[7]) < cfg.tilt_ok_rad
        heading_ok = math.sqrt(yaw_var) < cfg.yaw_ok_rad
        flags = 0
        if tilt_ok and heading_ok:
            flags |= hl.ATTITUDE
        if gps:
            flags |= hl.VELOCITY_HORIZ | hl.VELOCITY_VERT | hl.POS_HORIZ_REL | hl.POS_HORIZ_ABS
        else:
            flags |= hl.CONST_POS_MODE
        if self._last_baro_rx is not None and self.t_us - self._last_baro_rx <= RATIO_HOLD_S * 1e6:
            flags |= hl.POS_VERT_ABS                   # barometer readings arriving
        if gps or (self._gps_good and self.t_us - self._last_gps_rx <= RATIO_HOLD_S * 1e6):
            flags |= hl.PRED_POS_HORIZ_REL | hl.PRED_POS_HORIZ_ABS
        if self.glitching:
            flags |= hl.GPS_GLITCHING
        mag_healthy = self.t_us < self._mag_ok_until
        over = max(vel_var, pos_var, mag_var) >= 1.0
        converged = flags & hl.NAVIGATING == hl.NAVIGATING and not over
        prearm_att = None if tilt_ok and heading_ok else hl.ATTITUDE_BAD
        if not gps:
            prearm = hl.WAITING_FOR_GPS
        elif not converged:
            prearm = hl.VARIANCE if over else hl.NOT_READY
        else:
            prearm = prearm_att
        r = hl.Ratios(self._ratio["velocity"], self._ratio["position"], self._ratio["height"], self._ratio["heading"])
        rejected = (self.rejected["velocity"], self.rejected["position"], self.rejected["height"],
                    self.rejected["heading"])
        return hl.Health(flags, vel_var, pos_var, hgt_var, mag_var, 0.0, r, sigma, self.aiding, self.glitching,
                         mag_healthy, bool(converged), prearm, prearm_att, rejected)

    def prearm_failure(self, need_position: bool = True) -> str | None:
        h = self.health()
        return h.prearm if need_position else h.prearm_attitude

