"""Where RTL goes: home or the nearest rally point, as ArduCopter's AP_Rally chooses (RALLY_LIMIT_KM,
RALLY_INCL_HOME). Transport-free; positions are the autopilot's NWU metres, distances horizontal."""

from __future__ import annotations

import math
from collections.abc import Sequence

from firmware_model.mission.items import RALLY_POINT, PlanItem

Place = tuple[float, float, float]        # x, y, z (NWU) [m]


def rally_points(items: Sequence[PlanItem]) -> tuple[Place, ...]:
    """The RALLY plan's points."""
    return tuple((i.x, i.y, i.z) for i in items if i.command == RALLY_POINT)


def rtl_destination(points: Sequence[Place], x: float, y: float, home: Place, limit_km: float,
                    include_home: bool) -> tuple[Place, bool]:
    """Where RTL from (x, y) returns to, and whether that is a rally point. The nearest rally point, unless it is
    farther than RALLY_LIMIT_KM (when that is not 0: a point left over from another field), or home is nearer and
    RALLY_INCL_HOME counts home as a place to land."""
    if not points:
        return home, False
    nearest = min(points, key=lambda p: math.hypot(p[0] - x, p[1] - y))
    to_rally = math.hypot(nearest[0] - x, nearest[1] - y)
    if limit_km > 0 and to_rally > limit_km * 1000.0:
        return home, False
    if include_home and not to_rally < math.hypot(home[0] - x, home[1] - y):
        return home, False
    return nearest, True
