"""The estimator's inputs: plain sensor readings, one frozen dataclass per sensor.

Frames and units are in the field names: body FLU (x forward, y left, z up), world NWU (x north, y west, z up),
SI units. Times are the simulation's microseconds (``t_us``), as the sim link stamps its frames. A reading that is
not finite, or has a vector of the wrong length, raises ValueError when built: the link counts and drops it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_model.geodesy import global_to_local, local_to_global
from hexlink.link.airframe import Home

Vec3 = tuple[float, float, float]

GPS_FIX_NONE, GPS_FIX_2D, GPS_FIX_3D = 1, 2, 3      # MAVLink GPS_FIX_TYPE (0 no GPS, 4-8 better than 3D)


def _check(name: str, *values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{name}: not finite")


def _vec(name: str, v: Vec3) -> None:
    if len(v) != 3:
        raise ValueError(f"{name}: expected 3 components")
    _check(name, *v)


@dataclass(frozen=True, slots=True)
class ImuReading:
    """One IMU sample: the accelerometer's specific force (a - g, rotated into the body; at rest level it reads
    (0, 0, +g) in FLU) and the gyro's body rates."""

    t_us: int
    accel_flu_mps2: Vec3
    gyro_flu_rads: Vec3

    def __post_init__(self) -> None:
        _vec("accel", self.accel_flu_mps2)
        _vec("gyro", self.gyro_flu_rads)


@dataclass(frozen=True, slots=True)
class MagReading:
    """The magnetometer's field in the body frame [gauss] (calibrated: offsets and scale already applied)."""

    t_us: int
    field_flu_gauss: Vec3

    def __post_init__(self) -> None:
        _vec("mag", self.field_flu_gauss)


@dataclass(frozen=True, slots=True)
class BaroReading:
    """The barometer's pressure altitude [m] (any datum: the estimator keeps the first reading as its zero)."""

    t_us: int
    alt_m: float

    def __post_init__(self) -> None:
        _check("baro", self.alt_m)


@dataclass(frozen=True, slots=True)
class GpsReading:
    """A GPS solution: position (WGS84 degrees, metres above mean sea level), velocity north/east/down as
    receivers report it, its 1-sigma accuracies, and MAVLink's GPS_FIX_TYPE (3 = 3D fix)."""

    t_us: int
    fix_type: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    vel_north_mps: float
    vel_east_mps: float
    vel_down_mps: float
    eph_m: float = 1.0               # horizontal position accuracy, 1 sigma [m]
    epv_m: float = 1.5               # vertical position accuracy [m]
    speed_acc_mps: float = 0.3       # velocity accuracy [m/s]
    satellites: int = 10

    def __post_init__(self) -> None:
        _check("gps", self.lat_deg, self.lon_deg, self.alt_amsl_m, self.vel_north_mps, self.vel_east_mps,
               self.vel_down_mps, self.eph_m, self.epv_m, self.speed_acc_mps)
        if not (-90.0 <= self.lat_deg <= 90.0 and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError("gps: latitude or longitude out of range")
        if min(self.eph_m, self.epv_m, self.speed_acc_mps) < 0:
            raise ValueError("gps: negative accuracy")

    @classmethod
    def from_local(cls, t_us: int, home: Home, position_nwu_m: Vec3, velocity_nwu_mps: Vec3,
                   fix_type: int = GPS_FIX_3D, eph_m: float = 1.0, epv_m: float = 1.5, speed_acc_mps: float = 0.3,
                   satellites: int = 10) -> GpsReading:
        """A reading from a position and velocity in the local NWU frame around ``home``."""
        lat, lon, alt = local_to_global(home, *position_nwu_m)
        vx, vy, vz = velocity_nwu_mps
        return cls(t_us, fix_type, lat, lon, alt, vx, -vy, -vz, eph_m, epv_m, speed_acc_mps, satellites)

    def local(self, home: Home) -> tuple[Vec3, Vec3]:
        """(position, velocity) in the local NWU frame around ``home``."""
        x, y = global_to_local(home, self.lat_deg, self.lon_deg)
        return (x, y, self.alt_amsl_m - home.altitude_amsl_m), \
            (self.vel_north_mps, -self.vel_east_mps, -self.vel_down_mps)
