"""`hexlink sitl`: a pair of processes for the firmware the options name, started and watched until it ends.

The pairs are registered in ``hexlink.sitl.firmwares`` (one line each). If a process exits before it is asked
to, the launcher stops the others and reports which one died, its exit code and its last error line. With a
``duration`` the simulator's normal end (exit 0 after the last tick) ends the flight.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

from hexlink.sitl.firmwares import FIRMWARES, firmware_pair
from hexlink.sitl.options import PairOptions
from hexlink.sitl.processes import Flight, LaunchError, Processes


def fly(opts: PairOptions, timeout_s: float = 600.0, echo: bool = False,
        instance_start: int | None = None) -> Flight:
    """A whole flight of ``opts.sim.duration`` simulated seconds: start, wait for the simulator's end, stop
    (``opts.instance`` None: on a free instance searched from ``instance_start``, as ``make_pair``)."""
    if opts.sim.duration is None:
        raise ValueError("fly() needs a duration")
    pair = make_pair(opts, echo, instance_start)
    pair.start()
    try:
        end = time.monotonic() + timeout_s
        sim, fc = pair.children["sim"], pair.children["fc"]
        while sim.proc.poll() is None:
            if fc.proc.poll() is not None:
                raise LaunchError(fc.describe_exit())
            if time.monotonic() > end:
                raise LaunchError(f"the flight did not finish within {timeout_s:g} s")
            try:
                sim.proc.wait(0.1)
            except subprocess.TimeoutExpired:
                pass
        if sim.proc.returncode != 0:
            raise LaunchError(sim.describe_exit())
    finally:
        pair.stop()
    return pair.flight()


def make_pair(opts: PairOptions, echo: bool = False, instance_start: int | None = None) -> Processes:
    """The pair of ``opts.firmware`` (``hexlink.sitl.firmwares``). ``opts.instance`` None: a free instance is
    claimed now, searched from ``instance_start`` (default ``$HEXLINK_INSTANCE_START`` or 0)."""
    pair = firmware_pair(opts.firmware)
    if pair is None:
        raise LaunchError(f"--firmware {opts.firmware!r}: expected one of {', '.join(FIRMWARES)}")
    return pair(opts, echo, instance_start)


def run_sitl(opts: PairOptions, echo: bool = True) -> int:
    """The `hexlink sitl` command: returns the exit code."""
    stopping = threading.Event()

    def on_signal(signum, frame):
        stopping.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    try:
        pair = make_pair(opts, echo)
        pair.start()
    except LaunchError as exc:
        print(f"hexlink sitl: {exc}", file=sys.stderr)
        return 1
    print(pair.ready_line(), flush=True)
    rc = 0
    try:
        while not stopping.is_set():
            dead = pair.poll_dead()
            if dead is not None:
                if dead.key == "sim" and dead.proc.returncode == 0 and opts.sim.duration is not None:
                    print("hexlink sitl: flight finished (duration reached)", flush=True)
                else:
                    print(f"hexlink sitl: {dead.describe_exit()}; stopping the other process", file=sys.stderr,
                          flush=True)
                    rc = 1
                break
            stopping.wait(0.1)
    finally:
        pair.stop()
    flight = pair.flight()
    if flight.log_dir:
        s = flight.summary
        line = (f"hexlink sitl: {s.get('ticks')} ticks, {s.get('duration_s') or 0:.2f} s simulated, "
                f"{s.get('frames_lost')} frames lost")
        if flight.states is not None and len(flight.states):
            line += f"; altitude {flight.states[-1, 3]:.3f} m"
        if flight.iae:
            line += "; IAE " + ", ".join(f"{k} {v:.4g}" for k, v in flight.iae.items())
        print(line + f"; summary {flight.log_dir / 'flight.json'}", flush=True)
    return rc
