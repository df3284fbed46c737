"""AUTO 3: fly the MISSION plan, as ArduCopter's ModeAuto (docs/autopilot.md, "Missions"). The sequencing (which
item, DO_JUMP, the do commands beside the navigation) is the host's ``mission`` (``firmware_model.mission_runner``);
this mode starts and checks each command and flies it with the host's shared steps, so a leg looks like a GUIDED
move: the position loop at WPNAV_SPEED (or DO_CHANGE_SPEED's), the z profile at WPNAV_SPEED_UP / _DN.

What each command does here (positions: the item's, or where the vehicle is when it has none; an altitude of 0:
the current one, as ArduPilot's ``loc_from_cmd``):
- NAV_TAKEOFF: climb where the vehicle is to the item's altitude (at least 1 m up from the ground); done there.
- NAV_WAYPOINT: fly there in a straight leg; then hold param1 whole seconds. ArduCopter ignores param2
  (acceptance radius), so does this. Reached within WPNAV_RADIUS with the altitude profile finished: at once when
  the vehicle flies on to another waypoint (no hold; ArduCopter's "fast waypoint"), else once it has also slowed
  below 0.5 m/s there (where ArduCopter's path ends, the vehicle stops).
- NAV_SPLINE_WAYPOINT: the same, but the leg is a curve in x/y (``auto_nav.SplinePath``, after AC_WPNav's spline):
  it leaves along the last leg when that was flown through and arrives heading for the next waypoint when it flies
  on; the altitude follows the z profile as on a straight leg.
- NAV_LOITER_UNLIM: fly there and hold, for ever. NAV_LOITER_TIME: fly there, hold param1 whole seconds.
- NAV_LOITER_TURNS: fly to the circle's edge (if more than 3 m from it), then go round param1 turns of radius
  |param3| (0: CIRCLE_RADIUS), counter-clockwise for a negative param3, facing the centre, at CIRCLE_RATE.
- NAV_LAND: with a position, fly there at the current altitude first; then descend at LAND_SPEED; touchdown
  disarms (the mission goes back to its start, as ArduCopter resets it on disarming).
- NAV_RETURN_TO_LAUNCH: RTL's behaviour (rally points included); reached on touchdown.
- DO_CHANGE_SPEED: param2 m/s (> 0) for the legs from now on: param1 0/1 horizontal, 2 climb, 3 descent.
- DO_SET_HOME: param1 1 (or no position) the vehicle's position, else the item's: RTL's destination.
- DO_SET_ROI, DO_SET_ROI_LOCATION: point the nose at the location (none: stop). CONDITION_YAW: turn (param1
  compass degrees, param2 deg/s, param3 direction, param4 relative). CONDITION_DELAY: hold the next do command
  param1 seconds. DO_JUMP: the sequencer's.
After the last item the vehicle holds where its last target was ("Mission complete").

The heading (``auto_nav.AutoYaw``) as ArduCopter's: a takeoff and a landing hold it; each waypoint-like leg starts
with WP_YAW_BEHAVIOR's (0 hold, 1 and 2 face the next waypoint, 3 along the ground course), but a DO_SET_ROI stays,
and so does a CONDITION_YAW heading with WP_YAW_BEHAVIOR 0; a CONDITION_YAW still turning takes the heading back
from a leg started meanwhile (ArduCopter's verify_yaw); LOITER_TURNS faces the centre. RTL items fly RTL's own.
"""

from __future__ import annotations

import math

from firmware_model.mission.items import (
    CONDITION_DELAY,
    CONDITION_YAW,
    DO_CHANGE_SPEED,
    DO_SET_HOME,
    DO_SET_ROI,
    DO_SET_ROI_LOCATION,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_TURNS,
    NAV_LOITER_UNLIM,
    NAV_RETURN_TO_LAUNCH,
    NAV_SPLINE_WAYPOINT,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    PlanItem,
)
from firmware_model.mission_runner import RUNNING
from firmware_model.modes.auto_nav import AutoYaw, CirclePath, SplinePath
from firmware_model.modes.base import FlightMode, ModeHost
from firmware_model.modes.rtl import Rtl
from firmware_model.pilot import Sticks
from hexlink.link.state import SensorFrame

ALLOW_ARMING = 1                  # AUTO_OPTIONS bit 0
TAKEOFF_MIN_CLIMB_M = 1.0         # a takeoff from the ground climbs at least this (ArduCopter)
CIRCLE_EDGE_M = 3.0               # farther than this from the circle: fly to its edge first
STOPPED_MPS = 0.5                 # a leg that ends in a stop is reached this slow
WAYPOINTS = (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME)
NAVIGATION = (*WAYPOINTS, NAV_TAKEOFF, NAV_LOITER_TURNS, NAV_LAND, NAV_RETURN_TO_LAUNCH)


class Auto(FlightMode):
    number = 3
    name = "AUTO"
    holds_xy = True
    takes_off_itself = True

    def __init__(self, host: ModeHost):
        super().__init__(host)
        self.submode = "loiter"       # takeoff, wp, circle_edge, circle, land_fly, land, rtl, loiter
        self.dest: tuple[float, float, float] | None = None     # the destination a wp-like leg flies to
        self.last_dest: tuple[float, float, float] | None = None  # the last one reached: where "no position" is
        self.takeoff_z = 0.0
        self.hold_s = 0
        self.fast = False                              # the leg flies on into the next: reached at the radius
        self.reached_at: float | None = None
        self.speed_xy: float | None = None            # DO_CHANGE_SPEED's, until AUTO is entered again
        self.speed_up: float | None = None
        self.speed_down: float | None = None
        self.yaw = AutoYaw()
        self.circle: CirclePath | None = None
        self.spline: SplinePath | None = None            # a NAV_SPLINE_WAYPOINT leg's curve
        self.exit_v: tuple[float, float] | None = None   # the last leg's end tangent, when flown through
        self.circle_turns = 0.0
        self.circle_said = -1
        self._circle_args = (0.0, 0.0, 0.0, False)      # centre x, y, radius, counter-clockwise
        self.delay_start = 0.0
        self.delay_s = 0.0
        self.rtl = Rtl(host)

    # --- what the autopilot asks ---------------------------------------------------------------------------
    @property
    def armable(self) -> bool:                        # type: ignore[override]
        return bool(int(self.host.params.get("AUTO_OPTIONS")) & ALLOW_ARMING)

    @property
    def lands_by_itself(self) -> bool:                # type: ignore[override]
        return self.submode == "rtl" or self.is_landing()

    def is_landing(self) -> bool:
        return self.submode == "land" or (self.submode == "rtl" and self.rtl.is_landing())

    def disarms_on_ground(self) -> bool:
        return self.is_landing()

    @property
    def restart(self) -> bool:
        return bool(self.host.params.get("MIS_RESTART"))

    def refuses_entry(self, armed_on_ground: bool) -> bool:
        """ArduCopter's ModeAuto::init: no mission, or armed on the ground with a mission that does not start (from
        where it resumes) with a takeoff."""
        mission = self.host.mission
        if not mission.present:
            return True
        if armed_on_ground and not mission.starts_with_takeoff(self.restart):
            self.host.notify(2, "Auto: Missing Takeoff Cmd")
            return True
        return False

    def enter(self, f: SensorFrame) -> None:
        self.host.start_from(f, max(f.z, 0.0))
        self.submode, self.dest, self.last_dest, self.circle = "loiter", None, None, None
        self.speed_xy = self.speed_up = self.speed_down = None
        self.yaw.hold()
        self.host.mission.start_or_resume(self.restart, self)

    def exit(self) -> None:
        self.host.mission.stop()

    def ground_takeoff(self, f: SensorFrame) -> bool:
        """Armed on the ground: the mission's takeoff lifts off now (ArduCopter's auto-takeoff)."""
        mission = self.host.mission
        if mission.state != RUNNING or self.submode != "takeoff" or not mission.nav_loaded:
            return False
        self.takeoff_z = max(self.takeoff_z, f.z + TAKEOFF_MIN_CLIMB_M)
        self.host.start_takeoff(f, self.takeoff_z)
        return True

    def disarmed(self) -> None:
        """The vehicle disarmed in AUTO: an RTL item that landed is reached; the mission goes back to its start
        (ArduCopter resets it on disarming) and, still running, picks up its first item again."""
        mission = self.host.mission
        if self.submode == "rtl" and self.rtl.is_landing() and mission.nav is not None:
            mission.reached.append(mission.nav.seq)
        mission.reset()
        self.submode = "loiter"
        mission.update(self)

    # --- each tick -----------------------------------------------------------------------------------------
    def setpoint(self, f: SensorFrame, sticks: Sticks | None):
        self.host.mission.update(self)
        return super().setpoint(f, None)

    def vertical(self, f: SensorFrame, sticks: Sticks | None) -> float:
        host = self.host
        if self.submode == "rtl":
            return self.rtl.vertical(f, None)          # RTL's heading, as the mode's
        if self.submode == "land":
            host.descend(f)
        else:
            host.z_to_target(f, self.speed_up, self.speed_down)
        host.yaw_target, rate = self.yaw.step(host.yaw_target, f.x, f.y, host.period_s, f.vx, f.vy)
        return rate

    def horizontal(self, f: SensorFrame, sticks: Sticks | None) -> tuple[float, float]:
        host = self.host
        if self.submode == "circle" and self.circle is not None:
            (x, y), velocity, accel = self.circle.step(host.period_s)
            host.target[0], host.target[1] = x, y
            return host.position_loop(f, velocity, None, accel)
        if self.submode == "rtl":
            return host.position_loop(f)
        if self.submode == "wp" and self.spline is not None:
            (x, y), velocity = self.spline.step(f.x, f.y, host.period_s)
            host.target[0], host.target[1] = x, y
            return host.position_loop(f, velocity, self.speed_xy)
        return host.position_loop(f, None, self.speed_xy)

    # --- the commands (firmware_model.mission_runner.CommandHandler) -------------------------------------------
    def start_command(self, item: PlanItem) -> bool:
        cmd, p = item.command, item.params
        f = self.host.frame
        if f is None:
            return False
        if cmd == NAV_TAKEOFF:
            self.submode = "takeoff"
            self.takeoff_z = item.z
            if self.yaw.mode != "roi":
                self.yaw.hold()                    # ArduCopter's takeoff holds the heading
            if self.host.flying():
                self.takeoff_z = max(item.z, f.z)
                self.host.target[2] = self.takeoff_z
            return True
        if cmd in WAYPOINTS:
            hold = int(p[0]) if cmd != NAV_LOITER_UNLIM else 0
            following = self.host.mission.next_nav(item.seq + 1)
            fast = cmd in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT) and hold == 0 and following is not None and \
                following.command in WAYPOINTS
            entry, origin = self.exit_v, (self.host.target[0], self.host.target[1])
            dest = self._resolve(item, f)
            self._fly_to(dest, hold, fast)
            if cmd == NAV_SPLINE_WAYPOINT:
                self._start_spline(origin, dest, entry, following if fast else None)
            return True
        if cmd == NAV_LOITER_TURNS:
            self._start_circle(item, f)
            return True
        if cmd == NAV_LAND:
            if item.has_position:
                self._fly_to((item.x, item.y, f.z), 0)
                self.submode = "land_fly"
            else:
                self._land_now()
            return True
        if cmd == NAV_RETURN_TO_LAUNCH:
            self.submode = "rtl"
            self.rtl.enter(f)
            return True
        return self._start_do(item, f)

    def _start_do(self, item: PlanItem, f: SensorFrame) -> bool:
        cmd, p = item.command, item.params
        if cmd == DO_CHANGE_SPEED:
            if p[1] > 0:
                kind = int(p[0])
                if kind == 2:
                    self.speed_up = p[1]
                elif kind == 3:
                    self.speed_down = p[1]
                else:
                    self.speed_xy = p[1]
        elif cmd == DO_SET_HOME:
            if p[0] == 1 or (not item.has_position and item.z == 0):
                self.host.set_home_here()
            else:
                self.host.set_home(item.x, item.y, item.z)
        elif cmd in (DO_SET_ROI, DO_SET_ROI_LOCATION):
            if item.has_position:
                self.yaw.roi(item.x, item.y)
            else:
                self.yaw.hold()
        elif cmd == CONDITION_DELAY:
            self.delay_start, self.delay_s = self.host.t, p[0]
        elif cmd == CONDITION_YAW:
            self.yaw.fixed(self.host.yaw_target, p[0], p[1], p[2], p[3] > 0)
        else:
            return False
        return True

    def verify_command(self, item: PlanItem) -> bool:
        cmd = item.command
        f = self.host.frame
        if cmd == CONDITION_DELAY:
            return self.host.t - self.delay_start > self.delay_s
        if cmd == CONDITION_YAW:
            self.yaw.mode = "fixed"    # ArduCopter's verify_yaw: a leg started since took the heading; take it back
            return f is not None and self.yaw.reached(f.yaw)
        if cmd not in NAVIGATION:
            return True               # the do commands act when started (ArduCopter: any other is skipped)
        if f is None or not self.host.flying():
            return False
        if cmd == NAV_TAKEOFF:
            host = self.host
            done = self.submode == "takeoff" and host.z_ref == host.target[2] and host.z_rate_ref == 0.0
            if done:
                self.last_dest = (host.target[0], host.target[1], host.target[2])
                self._say_reached(item)
            return done
        if cmd in WAYPOINTS:
            if not self._arrived(f):
                return False
            if cmd == NAV_LOITER_UNLIM or self.host.t - self.reached_at < self.hold_s:
                return False
            self._say_reached(item)
            return True
        if cmd == NAV_LOITER_TURNS:
            return self._verify_circle(item, f)
        if cmd == NAV_LAND and self.submode == "land_fly" and self._arrived(f):
            self._land_now()
        return False                  # LAND and RTL end in touchdown, which disarms

    def mission_complete(self) -> None:
        self.submode = "loiter"
        self.yaw.hold()
        self.host.notify(6, "Mission complete")

    # --- the legs ------------------------------------------------------------------------------------------
    def _resolve(self, item: PlanItem, f: SensorFrame) -> tuple[float, float, float]:
        """The item's position, or (no position, no altitude) the last destination reached, else the vehicle's."""
        base = self.last_dest or (f.x, f.y, f.z)
        x, y = (item.x, item.y) if item.has_position else base[:2]
        return x, y, item.z if item.z != 0 else base[2]

    def _fly_to(self, dest: tuple[float, float, float], hold_s: int, fast: bool = False) -> None:
        origin = self.host.target
        self.exit_v = (dest[0] - origin[0], dest[1] - origin[1]) if fast else None
        self.spline = None
        self.submode, self.dest, self.hold_s, self.fast, self.reached_at = "wp", dest, hold_s, fast, None
        behavior = int(self.host.params.get("WP_YAW_BEHAVIOR"))
        # ArduCopter's wp_start: WP_YAW_BEHAVIOR's heading, but a DO_SET_ROI stays, and so does a CONDITION_YAW
        # heading when WP_YAW_BEHAVIOR is 0
        if self.yaw.mode != "roi" and not (self.yaw.mode == "fixed" and behavior == 0):
            self.yaw.default(behavior, False, dest[:2])
        self.host.target[:] = list(dest)

    def _start_spline(self, origin: tuple[float, float], dest: tuple[float, float, float],
                      entry: tuple[float, float] | None, following: PlanItem | None) -> None:
        """The leg to ``dest`` as AC_WPNav's spline: it leaves along the last leg when that was flown through (else
        from a stop), and arrives heading for the next waypoint when it flies on (a spline's tangent there runs from
        this leg's origin to the next waypoint, a straight leg's from here to it), else to a stop."""
        exit_v = (0.0, 0.0)
        if following is not None and following.has_position:
            base = origin if following.command == NAV_SPLINE_WAYPOINT else dest[:2]
            exit_v = (following.x - base[0], following.y - base[1])
        self.spline = SplinePath(origin, dest[:2], entry or (0.0, 0.0), exit_v,
                                 self.speed_xy or self.host.settings.horizontal_speed_mps)
        self.host.target[0], self.host.target[1] = origin
        self.exit_v = self.spline.v1 if not self.spline.stops else None

    def _land_now(self) -> None:
        self.submode = "land"
        if self.yaw.mode != "roi":
            self.yaw.hold()                        # ArduCopter's land_start holds the heading

    def _arrived(self, f: SensorFrame) -> bool:
        """At the destination: within WPNAV_RADIUS (3D) with the altitude profile finished, and slow unless the leg
        flies on; remembered."""
        if self.reached_at is not None:
            return True
        host, dest = self.host, self.dest
        if self.spline is not None and not self.spline.done:
            return False
        if dest is None or host.z_ref != host.target[2] or \
                math.dist((f.x, f.y, f.z), dest) > host.settings.wp_radius_m:
            return False
        if not self.fast and math.hypot(f.vx, f.vy, f.vz) >= STOPPED_MPS:
            return False
        self.reached_at = host.t
        self.last_dest = dest
        return True

    def _start_circle(self, item: PlanItem, f: SensorFrame) -> None:
        cx, cy, cz = self._resolve(item, f)
        radius = abs(item.params[2]) or self.host.settings.circle_radius_m
        self.circle_turns = item.params[0]
        self.circle_said = -1
        self.circle = None
        self._circle_args = (cx, cy, radius, item.params[2] < 0)
        ex, ey = CirclePath.edge_point(cx, cy, radius, f.x, f.y, f.yaw)
        self._fly_to((ex, ey, cz), 0)
        if math.hypot(ex - f.x, ey - f.y) > CIRCLE_EDGE_M:
            self.submode = "circle_edge"
        else:
            self._circle_now(f)

    def _circle_now(self, f: SensorFrame) -> None:
        cx, cy, radius, ccw = self._circle_args
        s = self.host.settings
        self.circle = CirclePath(cx, cy, radius, ccw, s.circle_rate_dps, s.horizontal_speed_mps,
                                 math.atan2(f.y - cy, f.x - cx))
        self.yaw.roi(cx, cy, circle=True)
        self.submode = "circle"

    def _verify_circle(self, item: PlanItem, f: SensorFrame) -> bool:
        if self.submode == "circle_edge":
            if self._arrived(f):
                self._circle_now(f)
            return False
        if self.circle is None:
            return False
        done = self.circle.turns
        if done >= self.circle_turns:
            return True
        if int(done) != self.circle_said:
            self.circle_said = int(done)
            self.host.notify(6, f"Mission: starting circle {int(done) + 1}/{math.ceil(self.circle_turns)}")
        return False

    def _say_reached(self, item: PlanItem) -> None:
        self.host.notify(6, f"Reached command #{item.seq}")
