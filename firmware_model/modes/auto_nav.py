"""AUTO's heading and its circle (ArduCopter's AutoYaw and AC_Circle), for ``firmware_model.modes.auto``.

Angles are the autopilot's: NWU yaw, counter-clockwise from north seen from above (a compass heading h is yaw -h).
"""

from __future__ import annotations

import math

SLEW_DPS = 60.0                  # ArduCopter's ATC_SLEW_YAW default (6000 cdeg/s): AUTO turns no faster
YAW_REACHED_RAD = math.radians(2.0)   # CONDITION_YAW is done within 2 degrees of its heading
CIRCLE_ACCEL_MPS2 = 2.5          # ArduCopter's WPNAV_ACCEL default: the circle speeds up within it
CIRCLE_ANGULAR_ACCEL_MIN = math.radians(2.0)   # ... and at least at this angular acceleration (AC_Circle)


class AutoYaw:
    """Where AUTO points the nose: "hold" (the heading it has), "fixed" (CONDITION_YAW: a turn of a given size at a
    given rate), "roi" (at a point: DO_SET_ROI), "circle" (at the circle's centre, until the next leg)."""

    def __init__(self) -> None:
        self.mode = "hold"
        self.turn_left = 0.0            # fixed: the part of the turn still to go [rad] (its sign the direction)
        self.rate = math.radians(SLEW_DPS)
        self.goal = 0.0                 # fixed: the heading the turn ends on
        self.point = (0.0, 0.0)         # roi

    def hold(self) -> None:
        self.mode = "hold"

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

    def step(self, yaw_now: float, x: float, y: float, dt: float) -> tuple[float, float]:
        """The yaw reference one tick on from ``yaw_now`` and its rate [rad, rad/s]."""
        if self.mode == "hold":
            return yaw_now, 0.0
        limit = self.rate * dt if self.mode == "fixed" else math.radians(SLEW_DPS) * dt
        if self.mode == "fixed":
            turn = min(max(self.turn_left, -limit), limit)
            self.turn_left -= turn
        else:
            px, py = self.point
            if math.hypot(px - x, py - y) < 0.5:        # over the point: its bearing means nothing
                return yaw_now, 0.0
            turn = min(max(math.remainder(math.atan2(py - y, px - x) - yaw_now, math.tau), -limit), limit)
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
