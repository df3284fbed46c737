"""Plans as the flight software flies them: the three mission types (MAVLink's MISSION, FENCE and RALLY), the
commands each accepts, the frames, one item's checks, and ``PlanItem``, an item in the vehicle's local frame.

The mission protocol (``firmware_model.gcs.mission``) keeps each uploaded item as it arrived (a download gives it
back unchanged), checks it here, and hands the flight software a whole plan of ``PlanItem``: positions in metres
from home (x north, y west, z up, as the autopilot's NWU frame), so the flight side needs no geodesy. Everything
in this module is transport-free.
"""

from __future__ import annotations

import math
from typing import NamedTuple

MISSION, FENCE, RALLY = 0, 1, 2                  # MAV_MISSION_TYPE
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}

# MAV_MISSION_RESULT values this vehicle answers with
ACCEPTED, ERROR, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE, INVALID = 0, 1, 2, 3, 4, 5
INVALID_PARAM = {1: 6, 2: 7, 3: 8, 4: 9, 5: 10, 6: 11, 7: 12}    # INVALID_PARAM1..4, PARAM5_X, PARAM6_Y, PARAM7
INVALID_SEQUENCE, DENIED, OPERATION_CANCELLED = 13, 14, 15

# MAV_FRAME
GLOBAL, LOCAL_NED, FRAME_MISSION, GLOBAL_RELATIVE_ALT = 0, 1, 2, 3
GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT, LOCAL_OFFSET_NED = 5, 6, 7
ABSOLUTE_FRAMES = frozenset({GLOBAL, GLOBAL_INT})                    # altitude above mean sea level
RELATIVE_FRAMES = frozenset({GLOBAL_RELATIVE_ALT, GLOBAL_RELATIVE_ALT_INT})   # altitude above home
POSITION_FRAMES = ABSOLUTE_FRAMES | RELATIVE_FRAMES
ANY_FRAME = POSITION_FRAMES | {FRAME_MISSION}     # a command without a position takes any of these (ArduPilot)

# MAV_CMD: what AUTO flies (navigation commands move the vehicle; the others act at once or wait)
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME = 16, 17, 18, 19
NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF, NAV_SPLINE_WAYPOINT = 20, 21, 22, 82
CONDITION_DELAY, CONDITION_YAW = 112, 115
DO_JUMP, DO_CHANGE_SPEED, DO_SET_HOME, DO_SET_ROI_LOCATION, DO_SET_ROI = 177, 178, 179, 195, 201
FENCE_RETURN_POINT, FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION = 5000, 5001, 5002
FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION, RALLY_POINT = 5003, 5004, 5100

NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH,
                          NAV_LAND, NAV_TAKEOFF, NAV_SPLINE_WAYPOINT})
# command -> (the frames it may come in, whether it carries a position, the params (1..4) that may be NaN:
# "unset", as MAVSDK and QGroundControl send a yaw they leave to the vehicle)
COMMANDS: dict[int, dict[int, tuple[frozenset[int], bool, frozenset[int]]]] = {
    MISSION: {
        NAV_WAYPOINT: (POSITION_FRAMES, True, frozenset({4})),
        NAV_SPLINE_WAYPOINT: (POSITION_FRAMES, True, frozenset({4})),
        NAV_LOITER_UNLIM: (POSITION_FRAMES, True, frozenset({4})),
        NAV_LOITER_TURNS: (POSITION_FRAMES, True, frozenset({4})),
        NAV_LOITER_TIME: (POSITION_FRAMES, True, frozenset({4})),
        NAV_RETURN_TO_LAUNCH: (ANY_FRAME, False, frozenset()),
        NAV_LAND: (POSITION_FRAMES, True, frozenset({4})),
        NAV_TAKEOFF: (POSITION_FRAMES, True, frozenset({4})),
        CONDITION_DELAY: (ANY_FRAME, False, frozenset()),
        CONDITION_YAW: (ANY_FRAME, False, frozenset()),
        DO_JUMP: (ANY_FRAME, False, frozenset()),
        DO_CHANGE_SPEED: (ANY_FRAME, False, frozenset()),
        DO_SET_HOME: (POSITION_FRAMES, True, frozenset()),
        DO_SET_ROI_LOCATION: (POSITION_FRAMES, True, frozenset()),
        DO_SET_ROI: (POSITION_FRAMES, True, frozenset()),
    },
    FENCE: {
        FENCE_RETURN_POINT: (POSITION_FRAMES, True, frozenset()),
        FENCE_POLYGON_INCLUSION: (POSITION_FRAMES, True, frozenset()),
        FENCE_POLYGON_EXCLUSION: (POSITION_FRAMES, True, frozenset()),
        FENCE_CIRCLE_INCLUSION: (POSITION_FRAMES, True, frozenset()),
        FENCE_CIRCLE_EXCLUSION: (POSITION_FRAMES, True, frozenset()),
    },
    RALLY: {
        RALLY_POINT: (POSITION_FRAMES, True, frozenset()),
    },
}
MAX_ITEMS = {MISSION: 700, FENCE: 100, RALLY: 10}      # per type (ArduCopter SITL: 724 mission items, 10 rally)
MAX_ALTITUDE_M = 10_000.0                             # above home (or below it: -MAX); beyond is refused


class RawItem(NamedTuple):
    """An item as MISSION_ITEM_INT carries it (MISSION_ITEM's float lat/lon scaled to 1e7 on arrival)."""
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int                     # latitude [deg 1e7]
    y: int                     # longitude [deg 1e7]
    z: float                   # altitude [m] in the frame's sense
    mission_type: int


class PlanItem(NamedTuple):
    """An item as the flight software flies it: positions from home (x north, y west, z up) [m]."""
    seq: int
    command: int
    params: tuple[float, float, float, float]
    x: float
    y: float
    z: float
    has_position: bool          # latitude and longitude given (0, 0 means "where the vehicle is", as ArduPilot)
    autocontinue: bool = True


def check_item(item: RawItem, home_seq0: bool = True) -> tuple[int, str] | None:
    """Why an item is refused, as (MAV_MISSION_RESULT, a reason for the STATUSTEXT), or None if it is good.
    ``home_seq0``: item 0 of a MISSION is home, which ArduPilot takes as it comes (its values are replaced)."""
    if item.mission_type not in COMMANDS:
        return UNSUPPORTED, f"mission type {item.mission_type} unknown"
    if item.mission_type == MISSION and item.seq == 0 and home_seq0:
        return None
    spec = COMMANDS[item.mission_type].get(item.command)
    if spec is None:
        return UNSUPPORTED, f"item {item.seq}: command {item.command} unsupported in a {TYPE_NAMES[item.mission_type]}"
    frames, positional, nan_ok = spec
    if item.frame not in frames:
        return UNSUPPORTED_FRAME, f"item {item.seq}: frame {item.frame} unsupported for command {item.command}"
    for i, value in enumerate((item.param1, item.param2, item.param3, item.param4), start=1):
        if math.isinf(value) or (math.isnan(value) and i not in nan_ok):
            return INVALID_PARAM[i], f"item {item.seq}: param{i} {value} is not a finite number"
    if not positional:
        return None                    # x, y and z unused (MAVSDK sends z NaN with them, as ArduPilot accepts)
    if not math.isfinite(item.z) or abs(item.z) > MAX_ALTITUDE_M + (0.0 if item.frame in RELATIVE_FRAMES else 9_000.0):
        return INVALID_PARAM[7], f"item {item.seq}: altitude {item.z} out of range"
    if positional:
        if not -900_000_000 <= item.x <= 900_000_000:
            return INVALID_PARAM[5], f"item {item.seq}: latitude {item.x / 1e7} out of range"
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return INVALID_PARAM[6], f"item {item.seq}: longitude {item.y / 1e7} out of range"
    return None
