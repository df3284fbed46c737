"""LAND 9: descend at LAND_SPEED where the mode was entered, holding x/y; touchdown (HX_LAND_DET_S on the ground and
still) disarms. The sticks are ignored."""

from __future__ import annotations

from firmware_model.modes.base import FlightMode
from firmware_model.pilot import Sticks
from hexlink.link.state import SensorFrame


class Land(FlightMode):
    number = 9
    name = "LAND"
    holds_xy = True
    lands_by_itself = True

    def vertical(self, f: SensorFrame, sticks: Sticks | None) -> float:
        self.host.descend(f)
        return 0.0

    def is_landing(self) -> bool:
        return True

    def disarms_on_ground(self) -> bool:
        return True
