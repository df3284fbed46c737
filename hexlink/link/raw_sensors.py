"""The raw-sensor sim link's messages: what an autopilot's hardware hands it, as MAVLink's HIL messages carry it.

- HIL_SENSOR: the IMU (specific force [m/s^2], body rates [rad/s]), the magnetometer [gauss], the barometer
  (absolute pressure [hPa], pressure altitude [m], temperature [degC]); ``fields_updated`` says which of them are
  new in this message (HIL_SENSOR_UPDATED_FLAGS), ``id`` which sensor instance it is.
- HIL_GPS: a fix (WGS-84 latitude and longitude [degE7], altitude above mean sea level [mm], eph and epv [cm],
  velocity north, east, down [cm/s], ground speed and course over ground, fix type, satellites).
- HIL_STATE_QUATERNION: the ground truth, for logs and comparison only (a controller never flies on it).

Everything is in the body FRD and world NED frames of common.xml, as PX4 and ArduPilot read them. The sim side
converts from its own frames before it encodes; the flight controller's side gets these tuples back. ``decode_*``
returns None for a message whose values are not finite or not believable (a hostile or broken sender): the caller
counts it and drops it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link import fastcodec
from hexlink.link.wire import Codec, clamp_int

ACCEL = (mavlink.HIL_SENSOR_UPDATED_XACC | mavlink.HIL_SENSOR_UPDATED_YACC | mavlink.HIL_SENSOR_UPDATED_ZACC)
GYRO = (mavlink.HIL_SENSOR_UPDATED_XGYRO | mavlink.HIL_SENSOR_UPDATED_YGYRO | mavlink.HIL_SENSOR_UPDATED_ZGYRO)
MAG = (mavlink.HIL_SENSOR_UPDATED_XMAG | mavlink.HIL_SENSOR_UPDATED_YMAG | mavlink.HIL_SENSOR_UPDATED_ZMAG)
BARO = (mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE | mavlink.HIL_SENSOR_UPDATED_PRESSURE_ALT
        | mavlink.HIL_SENSOR_UPDATED_TEMPERATURE)
RESET = mavlink.HIL_SENSOR_UPDATED_RESET             # the simulation restarted: estimators start again

# What a believable sensor reads (beyond: the message is dropped). Wide: a crash or a saturated IMU stays in.
ACCEL_LIMIT = 2000.0          # m/s^2
GYRO_LIMIT = 100.0            # rad/s
MAG_LIMIT = 10.0              # gauss
PRESSURE_HPA = (0.0, 2000.0)
TEMPERATURE_C = (-100.0, 200.0)
ALT_LIMIT_M = 1.0e5
SPEED_LIMIT = 327.67          # m/s: HIL_GPS's velocities are int16 cm/s
UNKNOWN_U16 = 65535           # HIL_GPS: vel, cog, eph, epv not known
SATELLITES_UNKNOWN = 255


class ImuSample(NamedTuple):
    """One HIL_SENSOR: which parts are new (``updated``, HIL_SENSOR_UPDATED bits), and the last value of each."""

    t_us: int
    accel: tuple[float, float, float]      # specific force, body FRD [m/s^2]
    gyro: tuple[float, float, float]       # body rates, FRD [rad/s]
    mag: tuple[float, float, float]        # magnetic field, body FRD [gauss]
    pressure_hpa: float                    # absolute pressure
    pressure_alt_m: float                  # the barometer's altitude (standard atmosphere)
    temperature_c: float
    updated: int
    sensor_id: int = 0


class GpsSample(NamedTuple):
    """One HIL_GPS fix."""

    t_us: int
    lat_deg: float
    lon_deg: float
    alt_m: float                           # above mean sea level
    vel_ned: tuple[float, float, float]    # [m/s]
    eph_m: float
    epv_m: float
    fix_type: int                          # GPS_FIX_TYPE: 0-1 no fix, 2 2D, 3 3D, ...
    satellites: int
    gps_id: int = 0


class TruthSample(NamedTuple):
    """One HIL_STATE_QUATERNION: the true state."""

    t_us: int
    quat: tuple[float, float, float, float]    # (w, x, y, z), body FRD -> world NED
    rates: tuple[float, float, float]          # body FRD [rad/s]
    lat_deg: float
    lon_deg: float
    alt_m: float
    vel_ned: tuple[float, float, float]        # [m/s]
    accel: tuple[float, float, float]          # specific force, body FRD [m/s^2]


def _finite(values) -> bool:
    return all(v - v == 0.0 for v in values)


# --- HIL_SENSOR ----------------------------------------------------------------------------------------------

def encode_hil_sensor(codec: Codec, s: ImuSample) -> bytes:
    return codec.pack_fields(HIL_SENSOR, s.t_us, *s.accel, *s.gyro, *s.mag, s.pressure_hpa, 0.0, s.pressure_alt_m,
                             s.temperature_c, s.updated, s.sensor_id)


def decode_hil_sensor(msg) -> ImuSample | None:
    accel, gyro, mag = (msg.xacc, msg.yacc, msg.zacc), (msg.xgyro, msg.ygyro, msg.zgyro), (msg.xmag, msg.ymag, msg.zmag)
    values = (*accel, *gyro, *mag, msg.abs_pressure, msg.pressure_alt, msg.temperature)
    if not _finite(values):
        return None
    u = msg.fields_updated
    if u & ACCEL and max(map(abs, accel)) > ACCEL_LIMIT or u & GYRO and max(map(abs, gyro)) > GYRO_LIMIT:
        return None
    if u & MAG and max(map(abs, mag)) > MAG_LIMIT:
        return None
    if u & BARO and not (PRESSURE_HPA[0] < msg.abs_pressure <= PRESSURE_HPA[1]
                         and abs(msg.pressure_alt) <= ALT_LIMIT_M
                         and TEMPERATURE_C[0] <= msg.temperature <= TEMPERATURE_C[1]):
        return None
    return ImuSample(msg.time_usec, accel, gyro, mag, msg.abs_pressure, msg.pressure_alt, msg.temperature, u, msg.id)


# --- HIL_GPS -------------------------------------------------------------------------------------------------

def encode_hil_gps(codec: Codec, g: GpsSample) -> bytes:
    vn, ve, vd = g.vel_ned
    ground = math.hypot(vn, ve)
    cog = int(round(math.degrees(math.atan2(ve, vn)) * 100.0)) % 36000 if ground > 0.0 else UNKNOWN_U16
    return codec.pack_fields(
        HIL_GPS, g.t_us, g.fix_type, int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)),
        int(round(g.alt_m * 1000.0)), clamp_int(g.eph_m * 100.0, 0, UNKNOWN_U16 - 1),
        clamp_int(g.epv_m * 100.0, 0, UNKNOWN_U16 - 1), clamp_int(ground * 100.0, 0, UNKNOWN_U16 - 1),
        clamp_int(vn * 100.0, -32767, 32767), clamp_int(ve * 100.0, -32767, 32767),
        clamp_int(vd * 100.0, -32767, 32767), cog, clamp_int(g.satellites, 0, SATELLITES_UNKNOWN), g.gps_id, 0)


def decode_hil_gps(msg) -> GpsSample | None:
    lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or abs(msg.alt) > ALT_LIMIT_M * 1000 or msg.fix_type > 8:
        return None
    eph = math.inf if msg.eph == UNKNOWN_U16 else msg.eph / 100.0
    epv = math.inf if msg.epv == UNKNOWN_U16 else msg.epv / 100.0
    return GpsSample(msg.time_usec, lat, lon, msg.alt / 1000.0, (msg.vn / 100.0, msg.ve / 100.0, msg.vd / 100.0),
                     eph, epv, msg.fix_type, msg.satellites_visible, msg.id)


# --- HIL_STATE_QUATERNION ------------------------------------------------------------------------------------

G0 = 9.80665                    # m/s^2 per g: HIL_STATE_QUATERNION's accelerations are in mG


def encode_hil_state_quaternion(codec: Codec, s: TruthSample) -> bytes:
    vn, ve, vd = s.vel_ned
    speed = math.sqrt(vn * vn + ve * ve + vd * vd)
    mg = [clamp_int(a / G0 * 1000.0, -32767, 32767) for a in s.accel]
    return codec.pack_fields(
        HIL_STATE_QUATERNION, s.t_us, s.quat, *s.rates, int(round(s.lat_deg * 1e7)), int(round(s.lon_deg * 1e7)),
        int(round(s.alt_m * 1000.0)), clamp_int(vn * 100.0, -32767, 32767),
        clamp_int(ve * 100.0, -32767, 32767), clamp_int(vd * 100.0, -32767, 32767),
        clamp_int(speed * 100.0, 0, UNKNOWN_U16 - 1), clamp_int(speed * 100.0, 0, UNKNOWN_U16 - 1), *mg)


def decode_hil_state_quaternion(msg) -> TruthSample | None:
    q = tuple(msg.attitude_quaternion)
    rates = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
    if not _finite((*q, *rates)) or abs(math.sqrt(sum(c * c for c in q)) - 1.0) > 0.01:
        return None
    lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return None
    return TruthSample(msg.time_usec, q, rates, lat, lon, msg.alt / 1000.0,
                       (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0),
                       (msg.xacc * G0 / 1000.0, msg.yacc * G0 / 1000.0, msg.zacc * G0 / 1000.0))


HIL_SENSOR = fastcodec.LAYOUTS[mavlink.MAVLINK_MSG_ID_HIL_SENSOR]
HIL_GPS = fastcodec.LAYOUTS[mavlink.MAVLINK_MSG_ID_HIL_GPS]
HIL_STATE_QUATERNION = fastcodec.LAYOUTS[mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION]
