"""STABILIZE 0: the sticks' lean angles and yaw rate, the throttle stick the collective thrust (it replaces the
controller's U1; mid stick = hover). Without pilot input: level, the altitude held where the mode was entered; x/y
drift."""

from __future__ import annotations

from firmware_model.modes.base import FlightMode


class Stabilize(FlightMode):
    number = 0
    name = "STABILIZE"
    armable = True
    pilot_flown = True
    manual_throttle = True
