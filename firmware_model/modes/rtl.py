"""RTL 6: climb to at least RTL_ALT where the mode was entered, fly home (or to the nearest rally point, and at
least at its altitude; below the altitude fence) at that altitude, land there at LAND_SPEED and disarm. The sticks
are ignored. Its phase ("climb", "return", "land") and destination stay with the mode object."""

from __future__ import annotations

import math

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

    def enter(self, f: SensorFrame) -> None:
        self.phase = "climb"
        x, y, z = self.host.rtl_destination(f)
        self.dest = (x, y)
        self.host.start_from(f, z)

    def vertical(self, f: SensorFrame, sticks: Sticks | None) -> float:
        landing = self.is_landing()           # the phase as the tick began: a new phase flies from the next tick
        self._progress(f)
        if landing:
            self.host.descend(f)
        else:
            self.host.z_to_target(f)
        return 0.0

    def _progress(self, f: SensorFrame) -> None:
        host = self.host
        if self.phase == "climb" and f.z >= host.target[2] - AT_TARGET_M:
            self.phase = "return"
            host.target[0], host.target[1] = self.dest
            host.notify(6, "RTL: returning home")
        elif self.phase == "return":
            if math.hypot(f.x - self.dest[0], f.y - self.dest[1]) < AT_TARGET_M and \
                    math.hypot(f.vx, f.vy) < HOME_STILL_MPS:
                self.phase = "land"
                host.z_ref, host.z_rate_ref = f.z, f.vz
                host.notify(6, "RTL: landing")
        elif self.phase == "":
            self.phase = "climb"
            self.dest = host.home_offset[:2]
            host.target[2] = max(host.settings.rtl_alt_m, f.z)

    def is_landing(self) -> bool:
        return self.phase == "land"

    def disarms_on_ground(self) -> bool:
        return self.phase in ("", "land")
