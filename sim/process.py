"""The simulator process: the vehicle on one end of a physics link (``python -m sim``, ``hexlink sim``).

Its options are ``sim.options.SimOptions``; ``sim.serve`` runs the one serve loop on the link ``--protocol``
names (``sim.links``: hexlink's MAVLink sim link by default, docs/sitl.md; ArduPilot's JSON link,
docs/ardupilot.md).
"""

from __future__ import annotations

import argparse
import logging

from hexlink.link.clock import StopFlag
from hexlink.link.console import process_logger
from hexlink.link.options import add_options, parse_options
from sim.links import LINKS
from sim.links.mavlink import BATTERY_REPORT_HZ, MavlinkLink
from sim.options import SimOptions
from sim.serve import Session, serve

log = logging.getLogger("hexlink.sim")

__all__ = ["BATTERY_REPORT_HZ", "SimProcess", "build_parser", "main", "run"]


def build_parser(prog: str = "python -m sim") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog,
                                description="hexlink simulator process (the vehicle side of the sim link)")
    add_options(p, SimOptions, choices=option_choices())
    return p


def option_choices() -> dict[str, tuple[str, ...]]:
    """What a parser of ``SimOptions`` offers: ``--protocol``, the links registered in ``sim.links``."""
    return {"protocol": tuple(LINKS)}


def run(opts: SimOptions) -> int:
    """The simulator process with these options, on the link ``--protocol`` names; its exit code."""
    process_logger("sim", opts.verbose, opts.quiet)
    link = LINKS.get(opts.protocol)
    if link is None:
        log.error("--protocol %r: expected one of %s", opts.protocol, ", ".join(LINKS))
        return 2
    return serve(opts, link)


def main(argv: list[str] | None = None, prog: str = "python -m sim") -> int:
    return run(parse_options(SimOptions, build_parser(prog), argv))


class SimProcess(MavlinkLink):
    """The MAVLink sim link as the process builds it, outside the serve loop: for tools that feed its receiving
    end directly (``tools/fuzz_link.py``)."""

    def __init__(self, opts: SimOptions, stop: StopFlag):
        session = Session(opts, stop)
        super().__init__(session)
        session.link = self
