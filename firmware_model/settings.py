"""The autopilot's flight settings as data (``firmware_model/data/flight.toml``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path

from hexlink.link.config import ConfigError, from_dict, load_toml


@dataclass(frozen=True)
class FlightSettings:
    takeoff_speed_mps: float = 1.5
    descent_speed_mps: float = 1.0
    land_speed_mps: float = 0.5
    vertical_accel_mps2: float = 2.5
    horizontal_speed_mps: float = 3.0
    rtl_alt_m: float = 15.0
    takeoff_alt_m: float = 0.0
    disarm_delay_s: float = 10.0
    land_detect_s: float = 1.0
    angle_max_deg: float = 20.0
    pos_p: float = 0.8
    vel_p: float = 1.5
    vel_i: float = 0.5
    arm_max_tilt_deg: float = 10.0
    spin_armed: float = 0.10
    sim_timeout_s: float = 0.5
    blend_s: float = 0.5
    sensor_fs_s: float = 0.5
    sensor_fs_throttle: float = 0.9
    gcs_fs_enable: float = 0.0
    gcs_fs_timeout_s: float = 5.0
    crash_check: float = 1.0
    thr_fs_enable: float = 1.0
    rc_override_time_s: float = 3.0
    rc_fs_timeout_s: float = 1.0
    pilot_speed_up_mps: float = 2.5
    pilot_speed_dn_mps: float = 0.0
    thr_dz_us: float = 100.0
    loiter_speed_mps: float = 12.5
    pilot_yaw_rate_dps: float = 202.5
    wp_radius_m: float = 2.0
    circle_radius_m: float = 10.0
    circle_rate_dps: float = 20.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"flight setting {f.name} must be finite and >= 0, got {v!r}")


def flight_settings_path() -> Path:
    return Path(__file__).resolve().parent / "data" / "flight.toml"


def load_flight_settings(path: str | Path | None = None) -> FlightSettings:
    source = flight_settings_path() if path is None else Path(path)
    return from_dict(FlightSettings, load_toml(source), where=str(source))
