"""A whole plan's checks, beyond each item's (``items.check_item``): what ArduPilot refuses when an upload is
complete. A fence must be a set of whole shapes (ArduPilot's ``AC_PolyFence_loader::validate_fence``): each polygon
a run of at least three vertices of one kind, every vertex carrying the run's length in param1; circles with a
positive radius (param1) and at most one return point, neither inside a polygon's run. Missions and rally points
have no whole-plan rule. Transport-free.
"""

from __future__ import annotations

from collections.abc import Sequence

from firmware_model.mission.items import (
    ERROR,
    FENCE,
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    RawItem,
)

POLYGONS = frozenset({FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION})
CIRCLES = frozenset({FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION})


def check_plan(mission_type: int, items: Sequence[RawItem]) -> tuple[int, str] | None:
    """Why a whole plan of ``mission_type`` is refused, as (MAV_MISSION_RESULT, a reason for the STATUSTEXT), or
    None. Each item has passed ``check_item`` already."""
    if mission_type == FENCE:
        why = _fence_problem(items)
        if why is not None:
            return ERROR, why
    return None


def _fence_problem(items: Sequence[RawItem]) -> str | None:
    left = 0                       # vertices still due in the polygon being read
    kind = size = 0
    returns = 0
    for item in items:
        if item.command in POLYGONS:
            count = item.param1
            if count < 3 or count != int(count):
                return f"item {item.seq}: a polygon needs 3 or more vertices, got {count:g}"
            if left == 0:
                kind, size, left = item.command, int(count), int(count)
            elif item.command != kind:
                return f"item {item.seq}: vertex of another polygon kind inside a polygon"
            elif int(count) != size:
                return f"item {item.seq}: vertex count {count:g}, the polygon has {size}"
            left -= 1
            continue
        if left:
            return f"item {item.seq}: polygon of {size} vertices cut short"
        if item.command in CIRCLES and not item.param1 > 0:
            return f"item {item.seq}: circle radius {item.param1:g} not positive"
        if item.command == FENCE_RETURN_POINT:
            returns += 1
            if returns > 1:
                return f"item {item.seq}: a second return point"
    if left:
        return f"the last polygon is {left} vertices short"
    return None
