"""The flight controller's map: local metres around home and latitude, longitude, altitude, as ArduPilot converts
them (a flat earth of the equatorial radius, scaled by the cosine of home's latitude). The simulator's GPS places
the vehicle on the WGS-84 ellipsoid (``sim.sensors.gps``); between the two the scale differs by 0.1-0.3 % near
home, as it does for a real ArduCopter."""

from __future__ import annotations

import math

from hexlink.link.airframe import Home

EARTH_RADIUS_M = 6378137.0


def local_to_global(home: Home, x_north: float, y_west: float, z_up: float) -> tuple[float, float, float]:
    lat = home.latitude_deg + math.degrees(x_north / EARTH_RADIUS_M)
    lon = home.longitude_deg + math.degrees(-y_west / (EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg))))
    return lat, lon, home.altitude_amsl_m + z_up


def global_to_local(home: Home, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """(x north, y west) metres from home."""
    north = math.radians(lat_deg - home.latitude_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - home.longitude_deg) * EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg))
    return north, -east
