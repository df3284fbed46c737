"""RTL 6: climb to at least RTL_ALT where the mode was entered, fly home (or to the nearest rally point, and at
least at its altitude; below the altitude fence) at that altitude, land there at LAND_SPEED and disarm. The sticks
are ignored. Its phase ("climb", "return", "land") and destination stay with the mode object.

The heading, as ArduCopter's RTL: held in the climb; on the way back as WP_YAW_BEHAVIOR says for RTL (1 facing the
return point, 3 along the ground course, 0 and 2 held); landing, back to the heading the vehicle was armed at,
unless WP_YAW_BEHAVIOR holds it in RTL."""

from __future__ import annotations

import math

from firmware_model.modes.auto_nav import AutoYaw
from firmware_model.modes.base import FlightMode, ModeHost
from firmware_model.pilot import Sticks
from hexlink.link.state import SensorFrame

AT_TARGET_M = 0.5                 # the climb is done this close below RTL_ALT; home is this close
HOME_STILL_MPS = 0.5              # ... and this slow over it


class Rtl(FlightMode):
    number = 6
    name = "RTL"
    holds_xy = True
    lands_by_itself = True

    def __init__(self, host: ModeHost):
        super().__init__(host)
        self.phase = ""               # "" until the mode was first entered with a sensor frame
        self.dest = (0.0, 0.0)        # x, y it returns to
        self.yaw = AutoYaw()

    def enter(self, f: SensorFrame) -> None:
        self.phase = "climb"
        x, y, z = self.host.rtl_destination(f)
        self.dest = (x, y)
        self.host.start_from(f, z)
        self.yaw.hold()

    def vertical(self, f: SensorFrame, sticks: Sticks | None) -> float:
        landing = self.is_landing()           # the phase as the tick began: a new phase flies from the next tick
        self._progress(f)
        host = self.host
        if landing:
            host.descend(f)
        else:
            host.z_to_target(f)
        host.yaw_target, rate = self.yaw.step(host.yaw_target, f.x, f.y, host.period_s, f.vx, f.vy)
        return rate

    def _progress(self, f: SensorFrame) -> None:
        host = self.host
        if self.phase == "climb" and f.z >= host.target[2] - AT_TARGET_M:
            self.phase = "return"
            host.target[0], host.target[1] = self.dest
            self.yaw.default(host.params.get("WP_YAW_BEHAVIOR"), True, self.dest)
            host.notify(6, "RTL: returning home")
        elif self.phase == "return":
            if math.hypot(f.x - self.dest[0], f.y - self.dest[1]) < AT_TARGET_M and \
                    math.hypot(f.vx, f.vy) < HOME_STILL_MPS:
                self.phase = "land"
                host.z_ref, host.z_rate_ref = f.z, f.vz
                self.yaw.default(host.params.get("WP_YAW_BEHAVIOR"), True)
                if self.yaw.mode != "hold":
                    self.yaw.to_heading(host.armed_yaw)
                host.notify(6, "RTL: landing")
        elif self.phase == "":
            self.phase = "climb"
            self.dest = host.home_offset[:2]
            host.target[2] = max(host.settings.rtl_alt_m, f.z)

    def is_landing(self) -> bool:
        return self.phase == "land"

    def disarms_on_ground(self) -> bool:
        return self.phase in ("", "land")
