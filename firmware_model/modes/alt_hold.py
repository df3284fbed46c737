"""ALT_HOLD 2: STABILIZE with the throttle stick a climb rate (zero within THR_DZ of mid stick): the altitude is
held. Without pilot input: level, the altitude held; x/y drift."""

from __future__ import annotations

from firmware_model.modes.base import FlightMode


class AltHold(FlightMode):
    number = 2
    name = "ALT_HOLD"
    armable = True
    pilot_flown = True
