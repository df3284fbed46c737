"""GUIDED 4: a ground station flies it: NAV_TAKEOFF, then position targets (SET_POSITION_TARGET_*), held on the
position loop; the sticks are ignored."""

from __future__ import annotations

from firmware_model.modes.base import FlightMode


class Guided(FlightMode):
    number = 4
    name = "GUIDED"
    armable = True
    holds_xy = True
    guided = True
