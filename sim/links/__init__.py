"""The simulator's physics links: the wire between the vehicle and the program that flies it (``--protocol``).

Each link is one module here with one class fitting ``sim.serve.PhysicsLink``; ``LINKS`` names them, one line
each. ``sim.process`` serves the one ``--protocol`` names, and the parsers take ``--protocol``'s choices from here
(``sim.options`` does not import the links, so that the options stay light and the links may read them).
"""

from __future__ import annotations

from sim.links.ardupilot_json import JsonLink
from sim.links.mavlink import MavlinkLink
from sim.links.px4 import Px4Link

LINKS: dict[str, type] = {
    "mavlink": MavlinkLink,              # hexlink's flight controller (docs/sitl.md)
    "ardupilot-json": JsonLink,          # a real ArduPilot SITL (docs/ardupilot.md)
    "px4": Px4Link,                      # a real PX4 SITL (docs/px4.md)
}
