"""The simulator process: the vehicle on one end of a physics link (``python -m sim``, ``hexlink sim``).

Its options are ``sim.options.SimOptions``; ``sim.serve`` runs the one serve loop on the link ``--protocol``
names (``sim.links``: hexlink's MAVLink sim link by default, docs/sitl.md; ArduPilot's JSON link,
docs/ardupilot.md).
"""

from __future__ import annotations

import argparse

from hexlink.link.clock import StopFlag
from hexlink.link.options import add_options, parse_options
from sim.links.mavlink import BATTERY_REPORT_HZ, MavlinkLink
from sim.options import SimOptions
from sim.serve import Session, run

__all__ = ["BATTERY_REPORT_HZ", "SimProcess", "build_parser", "main", "run"]


def build_parser(prog: str = "python -m sim") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog,
                                description="hexlink simulator process (the vehicle side of the sim link)")
    add_options(p, SimOptions)
    return p


def main(argv: list[str] | None = None, prog: str = "python -m sim") -> int:
    return run(parse_options(SimOptions, build_parser(prog), argv))


class SimProcess(MavlinkLink):
    """The MAVLink sim link as the process builds it, outside the serve loop: for tools that feed its receiving
    end directly (``tools/fuzz_link.py``)."""

    def __init__(self, opts: SimOptions, stop: StopFlag):
        session = Session(opts, stop)
        super().__init__(session)
        session.link = self
