"""LOITER 5: hold the position and altitude where the mode was entered; the sticks move the target (roll and pitch a
velocity up to LOIT_SPEED in the heading frame, fed forward to the position loop), the throttle is a climb rate and
the yaw stick turns it."""

from __future__ import annotations

from firmware_model.modes.base import FlightMode
from firmware_model.pilot import Sticks, loiter_velocity
from hexlink.link.state import SensorFrame


class Loiter(FlightMode):
    number = 5
    name = "LOITER"
    armable = True
    pilot_flown = True
    holds_xy = True

    def horizontal(self, f: SensorFrame, sticks: Sticks | None) -> tuple[float, float]:
        host = self.host
        if sticks is None:
            return host.position_loop(f)
        velocity = loiter_velocity(sticks, host.settings.loiter_speed_mps, f.yaw)
        dt = host.period_s
        host.target[0] += velocity[0] * dt
        host.target[1] += velocity[1] * dt
        return host.position_loop(f, velocity)
