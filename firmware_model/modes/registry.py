"""The flight modes this vehicle flies, in ArduCopter's number order: the one table of them (``firmware_model.modes``
derives everything else from it). Adding a mode is its module and its line here (docs/autopilot.md, "Adding a flight
mode")."""

from __future__ import annotations

from firmware_model.modes.alt_hold import AltHold
from firmware_model.modes.auto import Auto
from firmware_model.modes.base import FlightMode
from firmware_model.modes.guided import Guided
from firmware_model.modes.land import Land
from firmware_model.modes.loiter import Loiter
from firmware_model.modes.rtl import Rtl
from firmware_model.modes.stabilize import Stabilize

REGISTRY: tuple[type[FlightMode], ...] = (
    Stabilize,
    AltHold,
    Auto,
    Guided,
    Loiter,
    Rtl,
    Land,
)
