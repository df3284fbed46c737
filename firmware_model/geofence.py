"""The geofence, after ArduCopter's AC_Fence: which fences are in force, breach detection, the breach record
(FENCE_STATUS) and the checks against a destination and before arming. Transport-free; positions are the
autopilot's NWU metres (x north, y west, z up) and home is where ``home`` says.

Fences (FENCE_TYPE bits): 1 the maximum altitude above home (FENCE_ALT_MAX), 2 a circle of FENCE_RADIUS around home,
4 the FENCE plan's shapes: inclusion polygons and circles the vehicle must stay inside (all of them), exclusion
polygons and circles it must stay out of, 8 the minimum altitude above home (FENCE_ALT_MIN, the floor). A fence is
breached on its line (ArduPilot's comparisons: at or above the ceiling, at or below the floor, at or beyond the
radius); a breach is new when the fence was not breached yet, or when the vehicle got another 20 m beyond the
altitude or the circle (ArduPilot's backup fences), and it clears once the vehicle is back inside. FENCE_MARGIN is
where RTL keeps below the ceiling. ``check`` costs nothing while no fence is in force.

The floor is never in force from the start (AC_Fence): enabling the fence enables the others; the floor enables
itself once the vehicle is FENCE_MARGIN above FENCE_ALT_MIN ("Min Alt fence enabled (auto enable)"), and it is out
of force again while landing, landed or disarmed ("Min Alt fence auto-disabled"), so a vehicle on the ground is
never below its floor. DO_FENCE_ENABLE 2 turns the floor off until the fence is enabled again. The FENCE plan's
return point is kept but not flown: ArduCopter flies none (it is Plane's, with FENCE_RET_RALLY and FENCE_RET_ALT);
a Copter's breach returns home or to a rally point.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from firmware_model.mission.items import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    PlanItem,
)

ALT_MAX, CIRCLE, POLYGON, ALT_MIN = 1, 2, 4, 8   # FENCE_TYPE bits (AC_FENCE_TYPE_*)
ALL_FENCES = ALT_MAX | CIRCLE | POLYGON | ALT_MIN
NAMES = ((ALT_MAX, "Max Alt"), (CIRCLE, "Circle"), (POLYGON, "Polygon"), (ALT_MIN, "Min Alt"))
BREACH_NONE, BREACH_MINALT, BREACH_MAXALT, BREACH_BOUNDARY = 0, 1, 2, 3    # MAVLink FENCE_BREACH
BACKUP_M = 20.0                                  # a breach this much further on is a new breach
GIVE_UP_M = 100.0                                # ArduCopter: a breach more than this far out always lands
ALT_MIN_LOWEST_M = -100.0                        # ArduCopter's pre-arm: FENCE_ALT_MIN below this is invalid
Point = tuple[float, float]


def fence_names(mask: int) -> str:
    """ArduPilot's wording of a set of fences: "Circle fence", "Max Alt and Circle fences"."""
    names = [name for bit, name in NAMES if mask & bit]
    if not names:
        return ""
    text = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return text + (" fences" if len(names) > 1 else " fence")


def inside_polygon(x: float, y: float, vertices: Sequence[Point]) -> bool:
    inside = False
    n = len(vertices)
    for i in range(n):
        (x1, y1), (x2, y2) = vertices[i], vertices[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def distance_to_edges(x: float, y: float, vertices: Sequence[Point]) -> float:
    best = math.inf
    n = len(vertices)
    for i in range(n):
        (x1, y1), (x2, y2) = vertices[i], vertices[(i + 1) % n]
        dx, dy = x2 - x1, y2 - y1
        length2 = dx * dx + dy * dy
        u = 0.0 if length2 == 0 else min(max(((x - x1) * dx + (y - y1) * dy) / length2, 0.0), 1.0)
        best = min(best, math.hypot(x - x1 - u * dx, y - y1 - u * dy))
    return best


class Geofence:
    def __init__(self) -> None:
        self.param_enabled = False                # FENCE_ENABLE
        self.enabled = False                      # in force now (DO_FENCE_ENABLE changes it, not the parameter)
        self.types = ALT_MAX | CIRCLE | POLYGON
        self.action = 1
        self.alt_max = 100.0
        self.alt_min = -10.0                      # FENCE_ALT_MIN, ArduCopter's default
        self.floor_on = False                     # the floor in force (it enables itself: the module's docstring)
        self.floor_blocked = False                # DO_FENCE_ENABLE 2: the floor off until the fence is enabled again
        self.floor_changed = ""                   # "enabled" or "auto-disabled" since the autopilot last looked
        self.radius = 300.0
        self.margin = 2.0
        self.inclusion_polygons: list[tuple[Point, ...]] = []
        self.exclusion_polygons: list[tuple[Point, ...]] = []
        self.inclusion_circles: list[tuple[float, float, float]] = []
        self.exclusion_circles: list[tuple[float, float, float]] = []
        self.return_point: tuple[float, float, float] | None = None   # kept; ArduCopter flies none (Plane's)
        self.valid = True
        self.breaches = 0                         # the fences breached now (bits)
        self.count = 0
        self.breach_time_s = 0.0
        self._alt_backup = 0.0
        self._floor_backup = 0.0
        self._circle_backup = 0.0
        self._depth = {ALT_MAX: 0.0, CIRCLE: 0.0, POLYGON: 0.0, ALT_MIN: 0.0}     # how far beyond each fence [m]
        self.active = False                       # any fence in force: the tick checks only then

    # --- configuration -------------------------------------------------------------------------------------
    def configure(self, get: Callable[[str], float]) -> None:
        """The FENCE_* parameters (again after any of them changed)."""
        enabled = bool(get("FENCE_ENABLE"))
        if enabled != self.param_enabled:
            self.param_enabled = enabled
            self.enable(enabled)
        self.types = int(get("FENCE_TYPE"))
        self.action = int(get("FENCE_ACTION"))
        self.alt_max = get("FENCE_ALT_MAX")
        self.alt_min = get("FENCE_ALT_MIN")
        self.radius = get("FENCE_RADIUS")
        self.margin = get("FENCE_MARGIN")
        self._update()

    def enable(self, on: bool) -> None:
        """The fence on or off (FENCE_ENABLE, DO_FENCE_ENABLE); the floor waits for the vehicle to climb above it."""
        self.enabled = on
        self.floor_on = self.floor_blocked = False
        if not on:
            self.breaches = 0
        self._update()

    def disable_floor(self, manual: bool = False) -> None:
        """Landing, landed or disarmed: the floor out of force (and its breach cleared) until the next climb;
        ``manual`` (DO_FENCE_ENABLE 2): until the fence is enabled again."""
        if manual and not self.floor_blocked:
            self.floor_blocked = True
            self._update()
        if self.floor_on:
            self.floor_on = False
            self.breaches &= ~ALT_MIN
            self._floor_backup = 0.0
            self.floor_changed = "auto-disabled" if not manual else ""
            self._update()

    def load(self, items: Sequence[PlanItem]) -> None:
        """The FENCE plan: polygons as runs of vertices (param1 the run's length), circles (param1 the radius)."""
        inc_p, exc_p, inc_c, exc_c = [], [], [], []
        self.return_point, self.valid = None, True
        run: list[Point] = []
        for item in items:
            if item.command in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
                run.append((item.x, item.y))
                if len(run) == int(item.params[0]):
                    (inc_p if item.command == FENCE_POLYGON_INCLUSION else exc_p).append(tuple(run))
                    run = []
            elif item.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
                circle = (item.x, item.y, item.params[0])
                (inc_c if item.command == FENCE_CIRCLE_INCLUSION else exc_c).append(circle)
            elif item.command == FENCE_RETURN_POINT:
                self.return_point = (item.x, item.y, item.z)
        if run or any(len(p) < 3 for p in inc_p + exc_p):
            self.valid = False                    # the protocol's checks refuse such a plan; never flown half
            inc_p, exc_p = [], []
        self.inclusion_polygons, self.exclusion_polygons = inc_p, exc_p
        self.inclusion_circles, self.exclusion_circles = inc_c, exc_c
        self._update()

    @property
    def has_shapes(self) -> bool:
        return bool(self.inclusion_polygons or self.exclusion_polygons or self.inclusion_circles
                    or self.exclusion_circles)

    @property
    def present(self) -> int:
        """The configured fences that can be flown (the polygon fence only with shapes)."""
        return self.types & (ALT_MAX | CIRCLE | ALT_MIN | (POLYGON if self.has_shapes else 0))

    @property
    def in_force(self) -> int:
        if not self.enabled:
            return 0
        return self.present & (ALL_FENCES if self.floor_on else ~ALT_MIN)

    def _update(self) -> None:
        self.breaches &= self.in_force
        # checked each tick while any fence is in force, or the floor may enable itself
        self.active = bool(self.in_force) or bool(self.enabled and self.present & ALT_MIN and not self.floor_blocked)

    # --- each tick -----------------------------------------------------------------------------------------
    def check(self, x: float, y: float, z: float, home: Sequence[float], t: float, landing: bool = False) -> int:
        """The fences newly breached at this position (bits; 0 with none), the breach record updated. ``landing``
        (landing, landed or disarmed): the floor is out of force and does not enable itself."""
        if landing:
            self.disable_floor()
        fences = self.in_force
        new = 0
        if fences & ALT_MIN:
            alt = z - home[2]
            self._depth[ALT_MIN] = self.alt_min - alt
            if alt <= self.alt_min:
                if not self.breaches & ALT_MIN or (self._floor_backup and alt <= self._floor_backup):
                    self._record(ALT_MIN, t)
                    self._floor_backup = alt - BACKUP_M
                    new |= ALT_MIN
            else:
                self.breaches &= ~ALT_MIN
                self._floor_backup = 0.0
        elif not landing and self.enabled and not self.floor_blocked and self.present & ALT_MIN and \
                z - home[2] >= self.alt_min + self.margin:
            self.floor_on = True                  # AC_Fence's auto_enable_fence_floor
            self.floor_changed = "enabled"        # the autopilot says so, and clears this
            self._update()
        if fences & ALT_MAX:
            alt = z - home[2]
            self._depth[ALT_MAX] = alt - self.alt_max
            if alt >= self.alt_max:
                if not self.breaches & ALT_MAX or (self._alt_backup and alt >= self._alt_backup):
                    self._record(ALT_MAX, t)
                    self._alt_backup = alt + BACKUP_M
                    new |= ALT_MAX
            else:
                self.breaches &= ~ALT_MAX
                self._alt_backup = 0.0
        if fences & CIRCLE:
            far = math.hypot(x - home[0], y - home[1])
            self._depth[CIRCLE] = far - self.radius
            if far >= self.radius:
                if not self.breaches & CIRCLE or (self._circle_backup and far >= self._circle_backup):
                    self._record(CIRCLE, t)
                    self._circle_backup = far + BACKUP_M
                    new |= CIRCLE
            else:
                self.breaches &= ~CIRCLE
                self._circle_backup = 0.0
        if fences & POLYGON:
            depth = self.shapes_breach(x, y)
            self._depth[POLYGON] = -1.0 if depth is None else depth
            if depth is not None:
                if not self.breaches & POLYGON:
                    self._record(POLYGON, t)
                    new |= POLYGON
            else:
                self.breaches &= ~POLYGON
        return new

    def _record(self, fence: int, t: float) -> None:
        if not self.breaches:
            self.breach_time_s = t
        self.count += 1
        self.breaches |= fence

    def shapes_breach(self, x: float, y: float) -> float | None:
        """How far into trouble the FENCE plan's shapes put (x, y) [m], the deepest of them: outside an inclusion
        polygon or circle, inside an exclusion one. None when clear of them all."""
        depth = None
        for p in self.inclusion_polygons:
            if not inside_polygon(x, y, p):
                depth = max(depth or 0.0, distance_to_edges(x, y, p))
        for p in self.exclusion_polygons:
            if inside_polygon(x, y, p):
                depth = max(depth or 0.0, distance_to_edges(x, y, p))
        for cx, cy, r in self.inclusion_circles:
            far = math.hypot(x - cx, y - cy)
            if far > r:
                depth = max(depth or 0.0, far - r)
        for cx, cy, r in self.exclusion_circles:
            far = math.hypot(x - cx, y - cy)
            if far < r:
                depth = max(depth or 0.0, r - far)
        return depth

    def breach_depth(self, fences: int) -> float:
        """How far beyond the given fences the last check found the vehicle [m] (the largest)."""
        return max((self._depth[bit] for bit, _ in NAMES if fences & bit), default=0.0)

    # --- checks -------------------------------------------------------------------------------------------
    def destination_ok(self, x: float, y: float, z: float, home: Sequence[float]) -> bool:
        """A GUIDED destination inside every fence in force (ArduCopter's check_destination_within_fence)."""
        fences = self.in_force
        if fences & ALT_MAX and z - home[2] > self.alt_max:
            return False
        if fences & ALT_MIN and z - home[2] < self.alt_min:
            return False
        if fences & CIRCLE and math.hypot(x - home[0], y - home[1]) > self.radius:
            return False
        return not (fences & POLYGON and self.shapes_breach(x, y) is not None)

    def safe_ceiling(self, home_z: float) -> float | None:
        """The highest z RTL may fly at (FENCE_ALT_MAX less FENCE_MARGIN above home), None without that fence."""
        return home_z + self.alt_max - self.margin if self.in_force & ALT_MAX else None

    def prearm_failure(self) -> str | None:
        """Why the fence stops arming (ArduCopter's AC_Fence::pre_arm_check wording), None if it does not."""
        if not self.enabled:
            return None
        if self.types and not self.present:
            return "PreArm: Fences enabled, but none selected"
        if self.types & POLYGON and not self.valid:
            return "PreArm: Polygon fence(s) invalid"
        if self.types & POLYGON and any(r <= self.margin for *_, r in self.inclusion_circles):
            return "PreArm: Polygon fence margin is greater than inclusion circle radius"
        if self.alt_min < ALT_MIN_LOWEST_M:
            return "PreArm: Invalid FENCE_ALT_MIN value"
        if self.breaches:
            return f"PreArm: Vehicle breaching {fence_names(self.breaches)}"
        if self.alt_max < self.alt_min:
            return "PreArm: FENCE_ALT_MAX < FENCE_ALT_MIN"
        if self.alt_max - self.alt_min <= 2.0 * self.margin:
            return "PreArm: FENCE_MARGIN too big"
        return None

    @property
    def breach_type(self) -> int:
        """FENCE_STATUS's breach_type: the boundary before the ceiling before the floor, as ArduPilot reports them."""
        if self.breaches & (CIRCLE | POLYGON):
            return BREACH_BOUNDARY
        if self.breaches & ALT_MAX:
            return BREACH_MAXALT
        return BREACH_MINALT if self.breaches & ALT_MIN else BREACH_NONE
