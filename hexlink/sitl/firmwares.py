"""The firmwares a pair can fly on hexlink's simulator, one line each: the name ``--firmware`` takes and the pair
of processes that runs it (a ``hexlink.sitl.processes.Processes``), imported only when that firmware flies."""

from __future__ import annotations

import importlib

from hexlink.sitl.processes import Processes

FIRMWARES: dict[str, str] = {
    "hexlink": "hexlink.sitl.pair:Pair",                # hexlink's own flight controller (firmware_model)
    "ardupilot": "hexlink.sitl.ardupilot:ArduPilotPair",   # a real ArduCopter SITL on ArduPilot's JSON link
    "px4": "hexlink.sitl.px4:Px4Pair",                  # a real PX4 SITL on PX4's simulator link (docs/px4.md)
}


def firmware_pair(name: str) -> type[Processes] | None:
    """The ``Processes`` class that flies firmware ``name``, or None if there is no such firmware."""
    where = FIRMWARES.get(name)
    if where is None:
        return None
    module, cls = where.split(":")
    return getattr(importlib.import_module(module), cls)
