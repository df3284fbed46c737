#!/usr/bin/env python3
"""Where a tick's time goes: the per-tick path under cProfile, in-process, no sockets.

Flies the default vehicle and controller (rigid body, SMC, 400 Hz control, 800 Hz physics) to 5 m for --seconds
of simulated time, through the sim link's MAVLink messages and whole-microsecond PWMs as the SITL pair does
(--no-wire: the bare control law, as `hexlink bench sim`), and prints the functions that take the most own
time, in microseconds per tick, next to the tick's total without the profiler. Profiling slows every call by
about the same factor, so read the split, not the sum.

    python tools/profile_tick.py --seconds 10 --top 15
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time

from firmware_model.airframe import load_fc_airframe
from firmware_model.reference import parse_reference
from hexlink.bench.profiling import report
from hexlink.flight.closed_loop import RunSpec, run
from sim.params import load_vehicle


def spec(seconds: float, wire: bool, vehicle=None, model=None) -> RunSpec:
    return RunSpec(controller="smc", preset="default", fidelity="rigid_body", rate_hz=400.0, substeps=2,
                   duration_s=seconds, wire=wire, reference=parse_reference("z=5"), record_every=1000,
                   vehicle=vehicle, model=model)


def profile(seconds: float, wire: bool, top: int) -> str:
    ticks = int(round(seconds * 400.0))
    run(spec(0.05, wire))                   # start-up (the compiled physics loaded) kept out of the tick
    # The configurations read once, outside the profile: in a short run their parsing outweighed whole parts
    # of the tick.
    flight = spec(seconds, wire, load_vehicle(), load_fc_airframe())
    t0 = time.perf_counter()
    run(flight)
    plain_us = (time.perf_counter() - t0) / ticks * 1e6
    prof = cProfile.Profile()
    prof.enable()
    run(flight)
    prof.disable()
    stats = pstats.Stats(prof)
    total = sum(tottime for (_cc, _nc, tottime, _ct, _callers) in stats.stats.values())
    lines = [f"{ticks} ticks ({seconds:g} simulated s, {'through the sim link codec' if wire else 'bare control law'}):"
             f" {plain_us:.1f} us per tick without the profiler, {total / ticks * 1e6:.1f} us with it"]
    return "\n".join(lines + report(stats, ticks, top=top, indent=""))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds to fly")
    p.add_argument("--no-wire", action="store_true", help="the bare control law, without the sim link's codec")
    p.add_argument("--top", type=int, default=20, help="how many functions to list")
    args = p.parse_args(argv)
    if not args.seconds > 0:
        p.error("--seconds must be positive")
    print(profile(args.seconds, not args.no_wire, args.top))
    return 0


if __name__ == "__main__":
    sys.exit(main())
