"""AUTO's heading and its circle (ArduCopter's AutoYaw and AC_Circle), for ``firmware_model.modes.auto``.

Angles are the autopilot's: NWU yaw, counter-clockwise from north seen from above (a compass heading h is yaw -h).
"""

from __future__ import annotations

import math

SLEW_DPS = 60.0                  # ArduCopter's ATC_SLEW_YAW default (6000 cdeg/s): AUTO turns no faster
YAW_REACHED_RAD = math.radians(2.0)   # CONDITION_YAW is done within 2 degrees of its heading
CIRCLE_ACCEL_MPS2 = 2.5          # ArduCopter's WPNAV_ACCEL default: the circle speeds up within it
CIRCLE_ANGULAR_ACCEL_MIN = math.radians(2.0)   # ... and at least at this angular acceleration (AC_Circle)
YAW_DIST_MIN_M = 2.0             # facing the next waypoint: the heading is held this close to it (AC_WPNav)
LOOK_AHEAD_MIN_MPS = 1.0         # along the ground course only above this speed (ArduCopter's look-ahead)
ROI_OVER_M = 0.5                 # over the point of interest: its bearing means nothing
# WP_YAW_BEHAVIOR -> AutoYaw's mode on a leg, and in RTL (ArduCopter's AutoYaw::default_mode)
WP_YAW_MODES = {0: ("hold", "hold"), 1: ("next_wp", "next_wp"), 2: ("next_wp", "hold"), 3: ("look_ahead", "look_ahead")}


class AutoYaw:
    """Where AUTO (and RTL) points the nose: "hold" (the heading it has), "fixed" (CONDITION_YAW: a turn of a given
    size at a given rate), "roi" (at a point: DO_SET_ROI), "circle" (at the circle's centre, until the next leg),
    "next_wp" (at the leg's destination, held within 2 m of it), "look_ahead" (along the ground course above
    1 m/s), "armed" (back to the heading the vehicle was armed at: RTL's landing). WP_YAW_BEHAVIOR chooses the
    mode a leg starts with (``default``)."""

    def __init__(self) -> None:
        self.mode = "hold"
        self.turn_left = 0.0            # fixed: the part of the turn still to go [rad] (its sign the direction)
        self.rate = math.radians(SLEW_DPS)
        self.goal = 0.0                 # fixed: the heading the turn ends on
        self.point = (0.0, 0.0)         # roi

    def hold(self) -> None:
        self.mode = "hold"

    def default(self, behavior: int, rtl: bool, dest: tuple[float, float] | None = None) -> None:
        """The mode WP_YAW_BEHAVIOR gives a leg to ``dest`` (``rtl``: RTL's return); an unknown value faces the
        next waypoint, as ArduCopter's default case."""
        on_leg, in_rtl = WP_YAW_MODES.get(int(behavior), WP_YAW_MODES[1])
        self.mode = in_rtl if rtl else on_leg
        if dest is not None:
            self.point = dest

    def to_heading(self, yaw: float) -> None:
        """Turn back to ``yaw`` (the armed heading) at the slew rate."""
        self.goal = yaw
        self.mode = "armed"

    def fixed(self, yaw_now: float, angle_deg: float, rate_dps: float, direction: float, relative: bool) -> None:
        """CONDITION_YAW: param1 angle (compass degrees, or a turn if relative), param2 rate (0: the slew rate),
        param3 direction (-1 counter-clockwise, 1 clockwise, 0 the shorter way), param4 relative."""
        sense = -1.0 if direction < 0 else 1.0 if direction > 0 else 0.0
        if relative:
            clockwise = angle_deg * (sense or 1.0)
        else:
            clockwise = math.degrees(math.remainder(math.radians(angle_deg) + yaw_now, math.tau))
            if sense < 0 and clockwise > 0:
                clockwise -= 360.0
            elif sense > 0 and clockwise < 0:
                clockwise += 360.0
        self.turn_left = -math.radians(clockwise)
        self.goal = yaw_now + self.turn_left
        self.rate = math.radians(min(SLEW_DPS, rate_dps) if rate_dps > 0 else SLEW_DPS)
        self.mode = "fixed"

    def roi(self, x: float, y: float, circle: bool = False) -> None:
        self.point = (x, y)
        self.mode = "circle" if circle else "roi"

    def step(self, yaw_now: float, x: float, y: float, dt: float, vx: float = 0.0, vy: float = 0.0
             ) -> tuple[float, float]:
        """The yaw reference one tick on from ``yaw_now`` and its rate [rad, rad/s], at (x, y) moving at (vx, vy)."""
        if self.mode == "hold":
            return yaw_now, 0.0
        limit = self.rate * dt if self.mode == "fixed" else math.radians(SLEW_DPS) * dt
        if self.mode == "fixed":
            turn = min(max(self.turn_left, -limit), limit)
            self.turn_left -= turn
            return math.remainder(yaw_now + turn, math.tau), turn / dt
        if self.mode == "look_ahead":
            if math.hypot(vx, vy) <= LOOK_AHEAD_MIN_MPS:
                return yaw_now, 0.0
            want = math.atan2(vy, vx)
        elif self.mode == "armed":
            want = self.goal
        else:
            px, py = self.point
            near = YAW_DIST_MIN_M if self.mode == "next_wp" else ROI_OVER_M
            if math.hypot(px - x, py - y) < near:
                return yaw_now, 0.0
            want = math.atan2(py - y, px - x)
        turn = min(max(math.remainder(want - yaw_now, math.tau), -limit), limit)
        return math.remainder(yaw_now + turn, math.tau), turn / dt

    def reached(self, yaw: float) -> bool:
        """CONDITION_YAW is done: the whole turn given out and the vehicle within 2 degrees of its heading."""
        return self.mode != "fixed" or (self.turn_left == 0.0 and
                                        abs(math.remainder(yaw - self.goal, math.tau)) <= YAW_REACHED_RAD)


class CirclePath:
    """LOITER_TURNS' circle: a point going round ``centre`` at ``radius``, counter-clockwise (seen from above) or
    clockwise, speeding up to CIRCLE_RATE (at most ``speed_max`` along the circle, and half the acceleration for
    the turn, as AC_Circle); ``turns`` counts the angle gone round."""

    def __init__(self, cx: float, cy: float, radius: float, ccw: bool, rate_dps: float, speed_max: float,
                 start_angle: float):
        self.cx, self.cy, self.radius = cx, cy, radius
        self.sense = 1.0 if ccw else -1.0
        omega = math.radians(abs(rate_dps))
        if radius > 0:
            omega = min(omega, min(speed_max, math.sqrt(0.5 * CIRCLE_ACCEL_MPS2 * radius)) / radius)
            self.accel = max(CIRCLE_ACCEL_MPS2 / radius, CIRCLE_ANGULAR_ACCEL_MIN)
        else:
            self.accel = max(omega, CIRCLE_ANGULAR_ACCEL_MIN)
        self.omega_max = omega
        self.omega = 0.0
        self.angle = start_angle
        self.total = 0.0

    @staticmethod
    def edge_point(cx: float, cy: float, radius: float, x: float, y: float, yaw: float) -> tuple[float, float]:
        """The point of the circle nearest (x, y); from the centre, the one behind the vehicle."""
        far = math.hypot(x - cx, y - cy)
        if far < 1e-6:
            return cx - radius * math.cos(yaw), cy - radius * math.sin(yaw)
        return cx + radius * (x - cx) / far, cy + radius * (y - cy) / far

    @property
    def turns(self) -> float:
        return self.total / math.tau

    def step(self, dt: float) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """One tick round: the point on the circle, its velocity (NWU, m/s) and its acceleration towards the
        centre (m/s^2), both fed forward."""
        self.omega = min(self.omega + self.accel * dt, self.omega_max)
        self.angle = math.remainder(self.angle + self.sense * self.omega * dt, math.tau)
        self.total += self.omega * dt
        c, s = math.cos(self.angle), math.sin(self.angle)
        v = self.sense * self.omega * self.radius
        a = self.omega * self.omega * self.radius
        return (self.cx + self.radius * c, self.cy + self.radius * s), (-v * s, v * c), (-a * c, -a * s)


class SplinePath:
    """NAV_SPLINE_WAYPOINT's curve in x/y, as AC_WPNav's spline segment: a cubic Hermite curve from ``origin`` to
    ``dest`` leaving along ``v0`` and arriving along ``v1`` (each the segment's tangent, in metres per unit of the
    curve's parameter; zero where the vehicle stops), the two shortened together when they would overshoot (more
    than four times the chord). A target point runs along it at up to ``speed``, speeding up and, when the curve ends
    in a stop, slowing down within WPNAV's acceleration, and waits while the vehicle is more than ``LEASH_M`` behind
    it; the position loop follows the point with its velocity fed forward."""

    LEASH_M = 3.0

    def __init__(self, origin: tuple[float, float], dest: tuple[float, float], v0: tuple[float, float],
                 v1: tuple[float, float], speed: float):
        chord = math.dist(origin, dest)
        total = math.hypot(*v0) + math.hypot(*v1)
        if total > 4.0 * chord > 0.0:
            k = 4.0 * chord / total
            v0, v1 = (v0[0] * k, v0[1] * k), (v1[0] * k, v1[1] * k)
        self.p0, self.p1, self.v0, self.v1 = origin, dest, v0, v1
        self.stops = v1 == (0.0, 0.0)
        self.speed_max = speed
        self.speed = 0.0 if v0 == (0.0, 0.0) else speed
        self.u = 0.0                     # the curve's parameter, 0 at the origin, 1 at the destination
        self._floor = max(chord, 1e-3) * 0.05

    def point(self, u: float) -> tuple[float, float]:
        h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
        h01, h11 = -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
        return tuple(h00 * a + h10 * b + h01 * c + h11 * d for a, b, c, d in zip(self.p0, self.v0, self.p1, self.v1))

    def tangent(self, u: float) -> tuple[float, float]:
        d00, d10 = 6 * u ** 2 - 6 * u, 3 * u ** 2 - 4 * u + 1
        d01, d11 = -6 * u ** 2 + 6 * u, 3 * u ** 2 - 2 * u
        return tuple(d00 * a + d10 * b + d01 * c + d11 * d for a, b, c, d in zip(self.p0, self.v0, self.p1, self.v1))

    @property
    def done(self) -> bool:
        return self.u >= 1.0

    def step(self, x: float, y: float, dt: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """One tick along: the target point and its velocity (NWU, m/s)."""
        here = self.point(self.u)
        if self.done:
            return here, (0.0, 0.0)
        if math.hypot(here[0] - x, here[1] - y) > self.LEASH_M:
            self.speed = max(0.0, self.speed - CIRCLE_ACCEL_MPS2 * dt)       # the vehicle fell behind: wait for it
        else:
            top = self.speed_max
            if self.stops:
                top = min(top, math.sqrt(2.0 * CIRCLE_ACCEL_MPS2 * math.dist(here, self.p1)) + 0.1)
            self.speed = min(self.speed + CIRCLE_ACCEL_MPS2 * dt, top)
        tx, ty = self.tangent(self.u)
        rate = max(math.hypot(tx, ty), self._floor)
        self.u = min(1.0, self.u + self.speed * dt / rate)
        tx, ty = self.tangent(self.u)
        norm = math.hypot(tx, ty)
        if self.done or norm < 1e-9:
            return self.point(self.u), (0.0, 0.0)
        return self.point(self.u), (self.speed * tx / norm, self.speed * ty / norm)
