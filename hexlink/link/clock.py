"""Time for the processes: stop signals, lockstep pacing (speed-up) and absolute-deadline loops."""

from __future__ import annotations

import contextlib
import cProfile
import gc
import os
import signal
import time
from collections.abc import Iterator

from hexlink.link.stats import Histogram

RESYNC_BEHIND_S = 0.5     # pacing: further behind than this (a stall), restart the schedule from now


class Stopped(Exception):
    """Raised out of a blocking wait by SIGTERM / SIGINT."""


class StopFlag:
    """Set by SIGTERM / SIGINT. Loops check ``stop`` between ticks; while ``blocking`` is set (the process
    sits in a receive that may never return) the signal raises ``Stopped`` instead, so the process leaves
    the wait at once and closes its logs on the way out."""

    PARENT_ENV = "HEXLINK_PARENT_PID"    # set by the launcher: stop when it is gone (even after SIGKILL)

    def __init__(self) -> None:
        self.stop = False
        self.blocking = False
        self.signal: int | str | None = None
        parent = os.environ.get(self.PARENT_ENV, "")
        self.parent = int(parent) if parent.isdigit() else None
        self._next_parent_check = 0.0
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._handle)

    def check_parent(self) -> None:
        """At most once a second: stop if the launcher that started this process has gone."""
        if self.parent is None:
            return
        now = time.monotonic()
        if now < self._next_parent_check:
            return
        self._next_parent_check = now + 1.0
        if os.getppid() != self.parent:
            self.stop = True
            self.signal = "launcher gone"

    def _handle(self, signum, frame) -> None:
        self.stop = True
        self.signal = signum
        if self.blocking:
            self.blocking = False
            raise Stopped(signal.Signals(signum).name)


class Pacer:
    """Lockstep pacing: simulated time t runs at ``speedup`` x the wall clock (0: as fast as possible)."""

    def __init__(self, speedup: float):
        if not (speedup >= 0 and speedup < float("inf")):
            raise ValueError(f"speed-up must be >= 0, got {speedup}")
        self.speedup = speedup
        self._wall0: float | None = None
        self._sim0 = 0.0
        self.resyncs = 0

    def start(self, sim_t: float) -> None:
        self._wall0 = time.monotonic()
        self._sim0 = sim_t

    def wait(self, sim_t: float) -> None:
        if self.speedup == 0:
            return
        if self._wall0 is None:
            self.start(sim_t)
            return
        target = self._wall0 + (sim_t - self._sim0) / self.speedup
        now = time.monotonic()
        if now < target:
            time.sleep(target - now)
        elif now - target > RESYNC_BEHIND_S:
            self.resyncs += 1
            self.start(sim_t)


PROFILE_DIR_ENV = "HEXLINK_PROFILE_DIR"


@contextlib.contextmanager
def loop_profile(name: str) -> Iterator[None]:
    """The process's loop under cProfile when ``$HEXLINK_PROFILE_DIR`` is set (the benches' ``--profile``): the
    figures land in ``<dir>/<name>.prof`` when the loop ends, start-up left out, so they split a tick alone."""
    out = os.environ.get(PROFILE_DIR_ENV)
    if not out:
        yield
        return
    prof = cProfile.Profile()
    prof.enable()
    try:
        yield
    finally:
        prof.disable()
        prof.dump_stats(os.path.join(out, f"{name}.prof"))


def freeze_startup_objects() -> None:
    """Before a process enters its loop: everything built at start-up (modules, configuration, tables) is moved
    out of the cyclic garbage collector's sight (``gc.freeze``), so a collection during the loop walks only
    what the loop itself allocates, in microseconds instead of milliseconds."""
    gc.collect()
    gc.freeze()


class DeadlineLoop:
    """Ticks k at t0 + k * period on the monotonic clock: absolute deadlines, no cumulative drift.

    A tick later than a whole period is an overrun; the ticks it missed are skipped (counted), so the loop
    never bursts to catch up. ``lateness_s`` counts how late each tick started (a histogram: its size does not
    grow with the length of a run).
    """

    def __init__(self, period_s: float):
        self.period = period_s
        self.t0 = time.monotonic()
        self.k = 0
        self.overruns = 0
        self.skipped = 0
        self.lateness_s = Histogram()

    def wait(self) -> int:
        """Sleep to the next deadline; returns the tick number."""
        deadline = self.t0 + self.k * self.period
        now = time.monotonic()
        if now < deadline:
            time.sleep(deadline - now)
            now = time.monotonic()
        late = now - deadline
        if late > self.period:
            self.overruns += 1
            missed = int(late / self.period)
            self.skipped += missed
            self.k += missed
            late -= missed * self.period
        self.lateness_s.add(late)
        k = self.k
        self.k += 1
        return k

    def next_deadline(self) -> float:
        """When the next tick is due (``time.monotonic()`` time)."""
        return self.t0 + self.k * self.period

    def now_tick_time(self, k: int) -> float:
        return self.t0 + k * self.period

    def align(self, event_time: float, offset_s: float) -> None:
        """Move the schedule (once) so ticks fall ``offset_s`` after events that recur every period, e.g.
        a sensor frame: a flight controller running just after its sample arrives. Still absolute deadlines
        from the new origin, so no drift."""
        now = time.monotonic()
        first = event_time + offset_s
        while first < now:
            first += self.period
        self.t0 = first - self.k * self.period
