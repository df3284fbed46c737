"""The firmwares a pair can fly on hexlink's simulator, one line each: the name ``--firmware`` takes and the pair
of processes that runs it (a ``hexlink.sitl.processes.Processes``)."""

from __future__ import annotations

from hexlink.sitl.ardupilot import ArduPilotPair
from hexlink.sitl.pair import Pair
from hexlink.sitl.processes import Processes
from hexlink.sitl.px4 import Px4Pair

FIRMWARES: dict[str, type[Processes]] = {
    "hexlink": Pair,                # hexlink's own flight controller (firmware_model)
    "ardupilot": ArduPilotPair,     # a real ArduCopter SITL on ArduPilot's JSON physics link (docs/ardupilot.md)
    "px4": Px4Pair,                 # a real PX4 SITL on PX4's simulator link (docs/px4.md)
}
