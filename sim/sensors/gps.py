"""The GPS receiver: WGS-84 latitude, longitude and altitude of the true position plus a time-correlated error,
the NED velocity with white noise, the accuracy it reports, the fix type and the satellites.

Position error, per world axis: a first-order Gauss-Markov process e <- phi e + sigma sqrt(1 - phi^2) n with
phi = exp(-dt / tau) (tau ``correlation_time_s``), started from its stationary spread, so its standard deviation
is sigma at every sample and its autocorrelation at lag L is exp(-L / tau). sigma is eph / sqrt(2) north and
west (the horizontal error's RMS is eph) and epv up.

Local -> WGS-84: the simulator's ground is level everywhere, so x and y are distances along the ellipsoid (north,
west) and z is the height above home. They become latitude and longitude through the WGS-84 meridian and
prime-vertical radii of curvature at home, to first order in the distance: a move along the meridian or the
parallel of home keeps its length to 1 mm at 1 km, a diagonal one to about 2 cm (no flat map of the ellipsoid
keeps every length), far below the receiver's own error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hexlink.link.airframe import Home
from hexlink.link.frames import nwu_to_ned
from sim.params import GpsParams
from sim.sensors.base import Truth, Vec3, streams
from sim.sensors.faults import SensorFaultSpec, active

WGS84_A_M = 6378137.0                       # semi-major axis
WGS84_F = 1.0 / 298.257223563               # flattening
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)        # first eccentricity squared
FIX_NONE, FIX_3D = 1, 3                     # MAVLink's GPS_FIX_TYPE: 1 no fix, 3 a 3D fix
NAN = math.nan


def radii_of_curvature(latitude_deg: float) -> tuple[float, float]:
    """(meridian M, prime vertical N) [m] of the WGS-84 ellipsoid at a latitude."""
    s = math.sin(math.radians(latitude_deg))
    w = 1.0 - WGS84_E2 * s * s
    return WGS84_A_M * (1.0 - WGS84_E2) / (w * math.sqrt(w)), WGS84_A_M / math.sqrt(w)


def local_to_wgs84(home: Home, x_north: float, y_west: float, z_up: float) -> tuple[float, float, float]:
    """(latitude, longitude [deg], altitude [m AMSL]) of a point of the local NWU frame around ``home``."""
    m, n = radii_of_curvature(home.latitude_deg)
    h = home.altitude_amsl_m
    lat = home.latitude_deg + math.degrees(x_north / (m + h))
    lon = home.longitude_deg + math.degrees(-y_west / ((n + h) * math.cos(math.radians(home.latitude_deg))))
    return lat, (lon + 180.0) % 360.0 - 180.0, h + z_up


@dataclass(frozen=True)
class GpsReading:
    t_s: float                # sample time [s] (the receiver's time of the fix, before its latency)
    latitude_deg: float       # NaN without a fix
    longitude_deg: float
    altitude_amsl_m: float
    velocity_ned_mps: Vec3
    eph_m: float              # the horizontal accuracy it reports (NaN without a fix)
    epv_m: float
    fix_type: int             # MAVLink GPS_FIX_TYPE: 1 no fix, 3 3D
    satellites: int

    @property
    def has_fix(self) -> bool:
        return self.fix_type >= FIX_3D


class GpsModel:
    def __init__(self, params: GpsParams, home: Home, seed: int = 0, faults: SensorFaultSpec | None = None):
        self.p = params
        self.home = home
        self.faults = faults or SensorFaultSpec()
        self.noise, _ = streams(seed, "gps", 6)
        self.sigma = (params.eph_m / math.sqrt(2.0),) * 2 + (params.epv_m,)
        self.error: list[float] | None = None       # the position error now [m, world NWU]
        self._t = 0.0

    def sample(self, truth: Truth) -> GpsReading:
        p, t = self.p, truth.t_s
        n = self.noise.draw()
        sig = self.sigma
        if self.error is None:
            self.error = [sig[0] * n[0], sig[1] * n[1], sig[2] * n[2]]
        else:
            phi = math.exp(-(t - self._t) / p.correlation_time_s)
            c = math.sqrt(1.0 - phi * phi)
            e = self.error
            self.error = [phi * e[0] + c * sig[0] * n[0], phi * e[1] + c * sig[1] * n[1],
                          phi * e[2] + c * sig[2] * n[2]]
        self._t = t
        if active(self.faults.gps_lost, t):
            return GpsReading(t, NAN, NAN, NAN, (NAN, NAN, NAN), NAN, NAN, FIX_NONE, 0)
        e = list(self.error)
        for ev in active(self.faults.gps_glitch, t):
            e = [a + b for a, b in zip(e, ev.offset_m)]
        x, y, z = truth.position_m
        lat, lon, alt = local_to_wgs84(self.home, x + e[0], y + e[1], z + e[2])
        v, s = truth.velocity_mps, p.velocity_noise_mps
        vel = nwu_to_ned((v[0] + s * n[3], v[1] + s * n[4], v[2] + s * n[5]))
        return GpsReading(t, lat, lon, alt, vel, p.eph_m, p.epv_m, FIX_3D, p.satellites)
