"""The estimator's settings in SI units, and how they come from the flight controller's parameters."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace


@dataclass(frozen=True)
class EstimatorConfig:
    """Noises, gates and times. Defaults are ArduCopter's EKF3 defaults where EKF3 has the setting."""

    rate_hz: float = 100.0               # covariance prediction and fusion rate (the IMU may run faster)
    gyro_noise: float = 0.015            # rad/s, EK3_GYRO_P_NSE
    accel_noise: float = 0.35            # m/s^2, EK3_ACC_P_NSE
    gyro_bias_noise: float = 1e-3        # rad/s^2, EK3_GBIAS_P_NSE
    accel_bias_noise: float = 2e-2       # m/s^3, EK3_ABIAS_P_NSE
    vel_ne_noise: float = 0.3            # m/s, EK3_VELNE_M_NSE (the floor under the receiver's speed accuracy)
    vel_d_noise: float = 0.5             # m/s, EK3_VELD_M_NSE
    pos_ne_noise: float = 0.5            # m, EK3_POSNE_M_NSE (the floor under the receiver's eph)
    alt_noise: float = 2.0               # m, EK3_ALT_M_NSE (barometer)
    mag_noise: float = 0.05              # gauss, EK3_MAG_M_NSE
    vel_gate: float = 5.0                # sigma, EK3_VEL_I_GATE / 100
    pos_gate: float = 5.0                # sigma, EK3_POS_I_GATE / 100
    hgt_gate: float = 5.0                # sigma, EK3_HGT_I_GATE / 100
    mag_gate: float = 3.0                # sigma, EK3_MAG_I_GATE / 100
    glitch_radius_m: float = 25.0        # EK3_GLITCH_RAD
    check_scale: float = 1.0             # EK3_CHECK_SCALE / 100: scales the GPS pre-arm accuracy limits
    declination_rad: float = 0.0         # COMPASS_DEC (east positive)
    gps_retry_s: float = 7.0             # HX_EKF_RETRY_S: no GPS fused this long ends dead reckoning / resets
    gps_align_s: float = 10.0            # GPS good this long before it is first used (EKF3 waits 10 s)
    init_s: float = 0.5                  # IMU averaged this long for the first tilt
    const_pos_noise: float = 0.5         # m, the constant-position fusion without GPS
    gps_eph_max_m: float = 5.0           # pre-arm and alignment: eph at most this (x check_scale)
    gps_sacc_max_mps: float = 1.0        # and the speed accuracy at most this (x check_scale)
    tilt_ok_rad: float = 0.035           # attitude good: tilt 1-sigma below this (2 deg)
    yaw_ok_rad: float = 0.175            # and heading 1-sigma below this (10 deg)
    gravity_mps2: float = 9.80665

    def __post_init__(self) -> None:
        for name in ("rate_hz", "gyro_noise", "accel_noise", "vel_ne_noise", "vel_d_noise", "pos_ne_noise",
                     "alt_noise", "mag_noise", "vel_gate", "pos_gate", "hgt_gate", "mag_gate", "gps_retry_s",
                     "init_s", "const_pos_noise", "gravity_mps2"):
            if not getattr(self, name) > 0:
                raise ValueError(f"estimator: {name} must be positive")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


# parameter name -> (config field, scale from the parameter's unit to the field's)
PARAM_FIELDS = {
    "HX_EKF_RATE": ("rate_hz", 1.0),
    "EK3_GYRO_P_NSE": ("gyro_noise", 1.0),
    "EK3_ACC_P_NSE": ("accel_noise", 1.0),
    "EK3_GBIAS_P_NSE": ("gyro_bias_noise", 1.0),
    "EK3_ABIAS_P_NSE": ("accel_bias_noise", 1.0),
    "EK3_VELNE_M_NSE": ("vel_ne_noise", 1.0),
    "EK3_VELD_M_NSE": ("vel_d_noise", 1.0),
    "EK3_POSNE_M_NSE": ("pos_ne_noise", 1.0),
    "EK3_ALT_M_NSE": ("alt_noise", 1.0),
    "EK3_MAG_M_NSE": ("mag_noise", 1.0),
    "EK3_VEL_I_GATE": ("vel_gate", 0.01),
    "EK3_POS_I_GATE": ("pos_gate", 0.01),
    "EK3_HGT_I_GATE": ("hgt_gate", 0.01),
    "EK3_MAG_I_GATE": ("mag_gate", 0.01),
    "EK3_GLITCH_RAD": ("glitch_radius_m", 1.0),
    "EK3_CHECK_SCALE": ("check_scale", 0.01),
    "COMPASS_DEC": ("declination_rad", 1.0),
    "HX_EKF_RETRY_S": ("gps_retry_s", 1.0),
}


def config_from_params(get: Callable[[str], float], base: EstimatorConfig | None = None) -> EstimatorConfig:
    """The configuration from parameter values (``get``: e.g. ``ParamStore.get``); other fields from ``base``."""
    base = base or EstimatorConfig()
    values = {f: get(name) * scale for name, (f, scale) in PARAM_FIELDS.items()}
    return replace(base, **values)
