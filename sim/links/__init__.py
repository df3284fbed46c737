"""The simulator's physics links: the wire between the vehicle and the program that flies it (``--protocol``).

Each link is one module here that defines ``LINK``, a class fitting ``sim.serve.PhysicsLink``; ``LINKS`` names
them, one line each. The table holds module names rather than classes so that ``sim.options`` (read by the CLI
at every start) stays light: a link's module is imported only by the process that serves it.
"""

from __future__ import annotations

import importlib
from typing import NamedTuple


class LinkEntry(NamedTuple):
    module: str          # the module that defines LINK
    help: str            # what is on the other end, for --protocol's help


LINKS: dict[str, LinkEntry] = {
    "mavlink": LinkEntry("sim.links.mavlink", "hexlink's flight controller, docs/sitl.md"),
    "ardupilot-json": LinkEntry("sim.links.ardupilot_json", "a real ArduPilot SITL, docs/ardupilot.md"),
}


def link_class(protocol: str) -> type:
    """The link class registered as ``protocol`` (KeyError if none is)."""
    return importlib.import_module(LINKS[protocol].module).LINK


def protocols_help() -> str:
    """``--protocol``'s help: each link and what it talks to."""
    names = [f"{name} ({entry.help})" for name, entry in LINKS.items()]
    return "the sim link: " + (", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else names[0])
