"""The ground-station side of the MAVLink boundary: the autopilot's status as MAVLink messages, in
MAVLink's units (degE7, mm, cm/s, centidegrees) and frames (NED), and positions between home-relative
NWU metres and latitude/longitude (a flat earth around home: exact enough for a few kilometres).
"""

from __future__ import annotations

import math
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_model.geodesy import local_to_global
from firmware_model.interface import RC_NONE, RC_OK, Landed, Status
from firmware_model.modes import GUIDED_MODES
from hexlink.link.airframe import Home
from hexlink.link.frames import frame_to_ned
from hexlink.link.state import ZERO_FRAME

CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT)
FLIGHT_SW_VERSION = 0x040507FF            # presents as ArduCopter 4.5.7 (official): QGC's APM metadata
SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS)
BATTERY_SENSOR = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY   # present while the pack is known; healthy without failsafe
GEOFENCE = mavlink.MAV_SYS_STATUS_GEOFENCE      # healthy unless breached (no fence: never breached)
UINT16_MAX = 65535
CHARGE_STATES = (mavlink.MAV_BATTERY_CHARGE_STATE_OK, mavlink.MAV_BATTERY_CHARGE_STATE_LOW,
                 mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL)   # by failsafe level
RC_RECEIVER = mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER     # present once pilot input was seen, healthy while it lasts


# --- messages ------------------------------------------------------------------------------------------

def heartbeat(st: Status):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if st.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if st.mode in GUIDED_MODES:
        base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if st.armed and (not st.sim_link_ok or st.failsafe):
        status = mavlink.MAV_STATE_CRITICAL
    else:
        status = mavlink.MAV_STATE_ACTIVE if st.armed else mavlink.MAV_STATE_STANDBY
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                             int(st.mode), status, 3)


def _ms(st: Status) -> int:
    """The whole milliseconds elapsed, as a boot clock counts them: never ahead of the simulator's time (rounded,
    8.9775 s would be 8978 ms). Through whole microseconds, so 2.03 s (2029.999... ms as a float) is 2030."""
    return (_u64(st.t_s * 1e6) // 1000) & 0xFFFFFFFF         # clamped first: a NaN or infinite time still packs


def sys_status(st: Status, drop_rate: float, errors: int):
    """SYS_STATUS: sensor health, the battery (voltage UINT16_MAX, current and remaining -1 while it is unknown:
    no monitor, as ArduPilot reports it) and the sim link's loss and errors."""
    health = 0 if st.fence is not None and st.fence.breached else GEOFENCE
    if st.sim_link_ok:
        health |= SENSORS
    present = SENSORS | mavlink.MAV_SYS_STATUS_GEOFENCE | mavlink.MAV_SYS_STATUS_PREARM_CHECK
    if st.rc != RC_NONE:
        present |= RC_RECEIVER
        if st.rc == RC_OK:
            health |= RC_RECEIVER
    if st.prearm_ok or st.armed:
        health |= mavlink.MAV_SYS_STATUS_PREARM_CHECK
    b = st.battery
    mv, ca, pct = UINT16_MAX, -1, -1
    if b is not None:
        present |= BATTERY_SENSOR
        if b.healthy:
            health |= BATTERY_SENSOR
        mv, ca, pct = _battery_fields(b)
    return mavlink.MAVLink_sys_status_message(present, present, health, 0, mv, ca, pct,
                                              min(10000, int(round(drop_rate * 10000))), min(65535, errors),
                                              0, 0, 0, 0)


def _battery_fields(b) -> tuple[int, int, int]:
    """(voltage [mV], current [cA] or -1, remaining [%] or -1), clamped to SYS_STATUS's fields."""
    return (_clamped(b.voltage_v * 1000, 0, UINT16_MAX - 1),
            -1 if b.current_a is None else _clamped(b.current_a * 100, -1, 32767),
            -1 if b.remaining_pct is None else _clamped(b.remaining_pct, 0, 100))


def attitude(st: Status):
    f = frame_to_ned(st.frame or ZERO_FRAME)
    return mavlink.MAVLink_attitude_message(_ms(st), f.roll, f.pitch, f.yaw, f.p, f.q, f.r)


def local_position_ned(st: Status):
    f = frame_to_ned(st.frame or ZERO_FRAME)
    return mavlink.MAVLink_local_position_ned_message(_ms(st), f.x, f.y, f.z, f.vx, f.vy, f.vz)


def _hdg_cdeg(yaw_ned: float) -> int:
    return int(round(math.degrees(yaw_ned) * 100)) % 36000


def global_position_int(st: Status, home: Home):
    f = st.frame or ZERO_FRAME
    lat, lon, alt = local_to_global(home, f.x, f.y, f.z)
    ned = frame_to_ned(f)
    return mavlink.MAVLink_global_position_int_message(
        _ms(st), _i32(lat * 1e7), _i32(lon * 1e7), _i32(alt * 1000), _i32((f.z - st.home[2]) * 1000),
        _clip16(ned.vx * 100), _clip16(ned.vy * 100), _clip16(ned.vz * 100), _hdg_cdeg(ned.yaw))


def gps_raw_int(st: Status, home: Home):
    """The GPS: with raw sensors, the receiver's last solution as it reported it; else the sensor frame's position
    as a perfect 3D fix while the sim link is up."""
    g = st.gps
    if g is not None:
        vel = math.hypot(g.vel_north_mps, g.vel_east_mps)
        cog = _hdg_cdeg(math.atan2(g.vel_east_mps, g.vel_north_mps)) if vel > 0.2 else 65535
        return mavlink.MAVLink_gps_raw_int_message(
            _u64(g.t_us), _clamped(g.fix_type, 0, 8), _i32(g.lat_deg * 1e7), _i32(g.lon_deg * 1e7),
            _i32(g.alt_amsl_m * 1000), _u16(g.eph_m * 100), _u16(g.epv_m * 100), _u16(vel * 100), cog,
            _clamped(g.satellites, 0, 255))
    f = st.frame or ZERO_FRAME
    lat, lon, alt = local_to_global(home, f.x, f.y, f.z)
    ned = frame_to_ned(f)
    vel = math.hypot(ned.vx, ned.vy)
    cog = _hdg_cdeg(math.atan2(ned.vy, ned.vx)) if vel > 0.2 else 65535
    fix = 3 if st.sim_link_ok else 0
    return mavlink.MAVLink_gps_raw_int_message(_u64(st.t_s * 1e6), fix, _i32(lat * 1e7), _i32(lon * 1e7),
                                               _i32(alt * 1000), 80, 120, _u16(vel * 100), cog, 14)


def vfr_hud(st: Status, home: Home, pwm_min: int, pwm_max: int):
    f = st.frame or ZERO_FRAME
    ned = frame_to_ned(f)
    speed = math.hypot(f.vx, f.vy)
    throttle = 0
    if st.pwm:
        throttle = int(round(100 * (sum(st.pwm) / len(st.pwm) - pwm_min) / (pwm_max - pwm_min)))
    return mavlink.MAVLink_vfr_hud_message(speed, speed, _hdg_cdeg(ned.yaw) // 100, max(0, min(100, throttle)),
                                           home.altitude_amsl_m + f.z, f.vz)


def extended_sys_state(st: Status):
    landed = int(st.landed) if st.armed or st.landed != Landed.UNDEFINED else int(Landed.ON_GROUND)
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)


def moved_home(origin: Home, offset: tuple[float, float, float]) -> Home:
    """Home where the flight software has it now (``Status.home``: NWU metres from the origin, e.g. after
    DO_SET_HOME), on the earth."""
    if offset == (0.0, 0.0, 0.0):
        return origin
    lat, lon, alt = local_to_global(origin, *offset)
    return Home(lat, lon, alt)


def home_position(origin: Home, offset: tuple[float, float, float] = (0.0, 0.0, 0.0)):
    """HOME_POSITION: home on the earth and its local position from the origin (NED, as ArduPilot's EKF origin)."""
    home = moved_home(origin, offset)
    return mavlink.MAVLink_home_position_message(_i32(home.latitude_deg * 1e7), _i32(home.longitude_deg * 1e7),
                                                 _i32(home.altitude_amsl_m * 1000), offset[0], -offset[1], -offset[2],
                                                 [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0)


def battery_status(st: Status):
    """BATTERY_STATUS of battery 1 as ArduPilot sends it for a monitor without cell voltages (the pack's voltage in
    voltages[0], the others UINT16_MAX); None while the pack is unknown (ArduPilot sends none without a monitor)."""
    b = st.battery
    if b is None:
        return None
    mv, ca, pct = _battery_fields(b)
    used = -1 if b.consumed_mah is None else _i32(b.consumed_mah)
    return mavlink.MAVLink_battery_status_message(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
                                                  32767, [mv] + [UINT16_MAX] * 9, ca, used, -1, pct, 0,
                                                  CHARGE_STATES[min(b.failsafe, 2)])


def system_time(st: Status):
    return mavlink.MAVLink_system_time_message(time.time_ns() // 1000, _ms(st))


def servo_output_raw(st: Status):
    p = list(st.pwm) + [0] * (8 - len(st.pwm))
    return mavlink.MAVLink_servo_output_raw_message(_u64(st.t_s * 1e6) & 0xFFFFFFFF, 0, *(_u16(v) for v in p[:8]))


def rc_channels(st: Status):
    """The sticks in use (roll, pitch, throttle, yaw), so MAVProxy and QGroundControl show them; UINT16_MAX marks
    a channel that is not there, as RC_CHANNELS defines it; rssi 255 is unknown."""
    chans = [_u16(v) for v in st.rc_pwm] + [65535] * (18 - len(st.rc_pwm))
    return mavlink.MAVLink_rc_channels_message(_ms(st), len(st.rc_pwm), *chans, 255)


def autopilot_version(system_id: int):
    return mavlink.MAVLink_autopilot_version_message(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, list(b"hexlink\0"),
                                                     [0] * 8, [0] * 8, 0, 0, 0x4858_0000 + system_id)


def mission_current(st: Status, total: int):
    """MISSION_CURRENT: the item AUTO flies (or will fly first), the mission's items without home (``total``, as
    ArduPilot counts them), NO_MISSION without items, ACTIVE armed in AUTO, else NOT_STARTED; mission_mode 1 in
    AUTO (the mode that flies a mission), 2 otherwise."""
    in_auto = st.mode.name == "AUTO"
    if total == 0:
        state = mavlink.MISSION_STATE_NO_MISSION
    elif in_auto and st.armed:
        state = mavlink.MISSION_STATE_ACTIVE
    else:
        state = mavlink.MISSION_STATE_NOT_STARTED
    return mavlink.MAVLink_mission_current_message(_u16(st.mission_seq), _u16(total), state, 1 if in_auto else 2)


def fence_status(st: Status):
    """FENCE_STATUS while a fence is enabled (None otherwise: ArduPilot sends none without one)."""
    f = st.fence
    if f is None:
        return None
    return mavlink.MAVLink_fence_status_message(int(f.breached), _u16(f.breach_count), _clamped(f.breach_type, 0, 255),
                                                _u64(f.breach_time_s * 1000) & 0xFFFFFFFF,
                                                mavlink.FENCE_MITIGATE_NONE)


def ekf_status_report(st: Status):
    """EKF_STATUS_REPORT with an estimator (None otherwise: ArduPilot sends it from its EKF)."""
    if st.ekf is None:
        return None
    flags, vel, pos_h, pos_v, compass, terrain = st.ekf
    return mavlink.MAVLink_ekf_status_report_message(_clamped(flags, 0, 65535), vel, pos_h, pos_v, compass, terrain,
                                                     0.0)


def param_value(name: str, value: float, integer: bool, count: int, index: int):
    ptype = mavlink.MAV_PARAM_TYPE_INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32
    return mavlink.MAVLink_param_value_message(name.encode("ascii"), float(value), ptype, count, index)


def _clip16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


# Integer fields clamped to their MAVLink width: no value, however far out, can make a message fail to pack.
def _clamped(v: float, lo: int, hi: int) -> int:
    if not v == v:
        return 0
    return lo if v <= lo else hi if v >= hi else int(round(v))


def _i32(v: float) -> int:
    return _clamped(v, -(1 << 31), (1 << 31) - 1)


def _u16(v: float) -> int:
    return _clamped(v, 0, 65535)


def _u64(v: float) -> int:
    return _clamped(v, 0, (1 << 64) - 1)
