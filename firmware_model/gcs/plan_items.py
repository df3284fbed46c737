"""Mission items between MAVLink and the flight software: MISSION_ITEM_INT / MISSION_ITEM as ``RawItem``, back
again for a download, MISSION's item 0 as this vehicle's home, and a stored plan as the ``PlanItem``s the flight
software flies (metres from home, x north, y west, z up).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_model.geodesy import global_to_local
from firmware_model.mission.items import (
    ABSOLUTE_FRAMES,
    COMMANDS,
    GLOBAL,
    INVALID_PARAM,
    MISSION,
    NAV_WAYPOINT,
    PlanItem,
    RawItem,
)
from hexlink.link.airframe import Home

INT32 = (-(1 << 31), (1 << 31) - 1)


def carries_position(mission_type: int, command: int) -> bool:
    """Whether x and y are a latitude and longitude (MISSION_ITEM scales them by 1e7 then, as ArduPilot's
    ``stored_in_location``); an unknown command's are plain numbers."""
    spec = COMMANDS.get(mission_type, {}).get(command)
    return spec is not None and spec[1]


def _raw(msg, x: int, y: int, mission_type: int) -> RawItem:
    return RawItem(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue),
                   float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4), int(x), int(y),
                   float(msg.z), mission_type)


def raw_from_int(msg, mission_type: int) -> RawItem:
    """A MISSION_ITEM_INT as it came."""
    return _raw(msg, msg.x, msg.y, mission_type)


def raw_from_float(msg, mission_type: int) -> RawItem | tuple[int, str]:
    """A MISSION_ITEM (the old protocol, float x and y) as a RawItem, or why not (MAV_MISSION_RESULT, reason): a
    latitude or longitude beyond +-90 / +-180 degrees, or a plain x or y no int32 holds."""
    positional = carries_position(mission_type, msg.command)
    out = []
    for value, limit, index, name in ((msg.x, 90.0, 5, "latitude"), (msg.y, 180.0, 6, "longitude")):
        if positional:
            if not (math.isfinite(value) and abs(value) <= limit):
                return INVALID_PARAM[index], f"item {msg.seq}: {name} {value} out of range"
            out.append(round(value * 1e7))
        else:
            if not (math.isfinite(value) and INT32[0] <= round(value) <= INT32[1]):
                return INVALID_PARAM[index], f"item {msg.seq}: param{index} {value} out of range"
            out.append(round(value))
    return _raw(msg, out[0], out[1], mission_type)


def home_item(home: Home) -> RawItem:
    """MISSION's item 0 as ArduPilot sends it: the home position, frame GLOBAL (altitude above sea level), a
    NAV_WAYPOINT."""
    return RawItem(0, GLOBAL, NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0, round(home.latitude_deg * 1e7),
                   round(home.longitude_deg * 1e7), float(home.altitude_amsl_m), MISSION)


def item_message(item: RawItem, target: tuple[int, int], as_int: bool):
    """MISSION_ITEM_INT (or MISSION_ITEM for the old protocol, latitude and longitude in degrees) to ``target``
    (system, component)."""
    x, y = item.x, item.y
    if not as_int:
        scale = 1e-7 if carries_position(item.mission_type, item.command) else 1.0
        x, y = x * scale, y * scale
    cls = mavlink.MAVLink_mission_item_int_message if as_int else mavlink.MAVLink_mission_item_message
    return cls(target[0], target[1], item.seq, item.frame, item.command, item.current, item.autocontinue,
               item.param1, item.param2, item.param3, item.param4, x, y, item.z, item.mission_type)


def plan_items(home: Home, items: tuple[RawItem, ...]) -> tuple[PlanItem, ...]:
    """A checked plan as the flight software flies it. Positions from home (the flat earth of ``telemetry``);
    altitudes above home (an absolute frame's less home's altitude); latitude and longitude both 0, or a command
    without a position: ``has_position`` False. MISSION's item 0 is home, whatever was uploaded as item 0."""
    return tuple(PlanItem(0, NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, True)
                 if item.mission_type == MISSION and item.seq == 0 else plan_item(home, item) for item in items)


def plan_item(home: Home, item: RawItem) -> PlanItem:
    """One checked item as the flight software flies it (``plan_items``), whatever its seq."""
    params = (item.param1, item.param2, item.param3, item.param4)
    positional = carries_position(item.mission_type, item.command)
    x = y = 0.0
    has_position = positional and (item.x, item.y) != (0, 0)
    if has_position:
        x, y = global_to_local(home, item.x / 1e7, item.y / 1e7)
    z = 0.0
    if positional:                                   # check_item let only a global frame carry a position
        z = item.z - home.altitude_amsl_m if item.frame in ABSOLUTE_FRAMES else item.z
    return PlanItem(item.seq, item.command, params, x, y, z, has_position, bool(item.autocontinue))
