"""The flight modes, after ArduCopter's mode classes (``ArduCopter/mode.h``): one module per mode, one class each
(``base.FlightMode``: its number and name, what entering it does, whether it may be armed in, whether the sticks fly
it, whether it holds x/y, its setpoint each tick), and ``registry.REGISTRY``, the one table of them.

What lists modes derives from that table: ``Mode`` here (the IntEnum of their numbers, also
``firmware_model.interface.Mode``), the autopilot's mode objects (``firmware_model.autopilot``), the accepted
DO_SET_MODE and SET_MODE values and the docs' table (``firmware_model.gcs.commands``), the heartbeat's guided flag
(``firmware_model.gcs.telemetry``). A mode module imports neither ``firmware_model.interface`` nor
``firmware_model.autopilot`` (both import this package): it flies through its host (``base.ModeHost``).
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import IntEnum

from firmware_model.modes.base import FlightMode, ModeHost
from firmware_model.modes.registry import REGISTRY

__all__ = ["FlightMode", "ModeHost", "REGISTRY", "Mode", "MODE_NAMES", "GUIDED_MODES", "STICK_MODES", "mode_enum"]


def mode_enum(modes: Iterable[type[FlightMode]]) -> type[IntEnum]:
    """The IntEnum of these modes' numbers, by name; a number or a name used twice is an error (an IntEnum would
    quietly make the second an alias of the first)."""
    modes = tuple(modes)
    for what in ("number", "name"):
        seen = [getattr(m, what) for m in modes]
        twice = sorted({str(v) for v in seen if seen.count(v) > 1})
        if twice:
            raise ValueError(f"flight modes: {what} {', '.join(twice)} registered twice")
    enum = IntEnum("Mode", [(m.name, m.number) for m in modes], module=__name__)
    enum.__doc__ = "ArduCopter's custom_mode numbers of the registered flight modes."
    return enum


Mode = mode_enum(REGISTRY)
MODE_NAMES: dict[int, str] = {m.number: m.name for m in REGISTRY}
GUIDED_MODES = frozenset(m.number for m in REGISTRY if m.guided)       # the heartbeat's MAV_MODE_FLAG_GUIDED_ENABLED
STICK_MODES: tuple[str, ...] = tuple(m.name for m in REGISTRY if m.pilot_flown)     # the modes the sticks fly
