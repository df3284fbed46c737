"""Judging a scenario's expectations: on the true state the simulator logged (altitude, position, touchdown,
landed), on what the ground station heard (modes, arming, failsafe messages) and on the motor commands of the
sim link's log (chattering). Each gives the figure it measured, pass or fail."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hexlink.flight.metrics import chattering_index, touchdown_speed
from hexlink.scenario.spec import Expect
from hexlink.sitl.report import read_tlog

FAILSAFE_WORDS = ("failsafe", "fail-safe")
ON_GROUND_M = 0.05
ATTITUDE_COLUMNS = {"roll": 7, "pitch": 8, "yaw": 9}     # hexlink.link.logs.STATE_COLUMNS (ZYX Euler, NWU / FLU)


@dataclass(frozen=True)
class Check:
    expect: Expect
    passed: bool
    measured: str

    @property
    def description(self) -> str:
        return self.expect.describe()


def window(e: Expect, step_times: dict[str, float]) -> tuple[float, float]:
    """The expectation's window in simulated seconds (counted from its step when it has ``after``)."""
    base = step_times.get(e.after, math.nan) if e.after else 0.0
    return base + e.from_s, base + e.to_s


def judge(e: Expect, states: np.ndarray, flown, log_dir: Path) -> Check:
    """One expectation against one flight (``flown``: a ``hexlink.scenario.runner.Flown``)."""
    lo, hi = window(e, flown.step_times)
    if math.isnan(lo):
        return Check(e, False, f"step {e.after!r} never ran")
    t = states[:, 0]
    w = (t >= lo) & (t <= hi)
    if e.what in ("altitude", "attitude", "position", "landed", "chattering", "waypoint") and not w.any() \
            and (e.what != "waypoint" or e.max is not None):
        return Check(e, False, f"no state in {lo:.1f}-{hi:.1f} s (the flight lasted {t[-1] if len(t) else 0:.1f} s)")
    if e.what == "altitude":
        z = states[w, 3]
        zmin, zmax = float(z.min()), float(z.max())
        return Check(e, e.min <= zmin and zmax <= e.max, f"z {zmin:.3f}..{zmax:.3f} m")
    if e.what == "attitude":
        a = np.degrees(states[w, ATTITUDE_COLUMNS[e.axis]])
        amin, amax = float(a.min()), float(a.max())
        return Check(e, e.min <= amin and amax <= e.max, f"{e.axis} {amin:.3f}..{amax:.3f} deg")
    if e.what == "position":
        n, east, up = e.target
        # the state log is NWU: north = x, east = -y, up = z
        err = np.sqrt((states[w, 1] - n) ** 2 + (-states[w, 2] - east) ** 2 + (states[w, 3] - up) ** 2)
        worst = float(err.max())
        return Check(e, worst <= e.max, f"max error {worst:.3f} m")
    if e.what == "touchdown":
        v = touchdown_speed(t, states[:, 3], states[:, 6])
        if v is None:
            return Check(e, False, "no touchdown")
        return Check(e, v <= e.max, f"{v:.3f} m/s")
    if e.what == "landed":
        last = states[w][-1]
        ok = last[3] < ON_GROUND_M and abs(last[6]) < 0.05
        text = f"z {last[3]:.3f} m, vz {last[6]:.3f} m/s at {last[0]:.1f} s"
        if e.near is None:
            return Check(e, bool(ok), text)
        places = [(0.0, 0.0)] if e.near == "home" else [p[:2] for p in flown.plans.get("rally", []) if p]
        if not places:
            return Check(e, False, text + "; no rally point was uploaded")
        off = min(math.hypot(last[1] - n, -last[2] - east) for n, east in places)
        return Check(e, bool(ok and off <= e.max), text + f", {off:.2f} m from {e.near}")
    if e.what == "waypoint":
        return _waypoint(e, states, flown, lo, hi)
    if e.what == "breach":
        hits = [(s, which) for s, which in flown.breaches if lo <= s <= hi and (e.fence is None or e.fence in which)]
        if not e.triggered:
            return Check(e, not hits, "no breach" if not hits else f"breach at {hits[0][0]:.1f} s")
        if not hits:
            return Check(e, False, "no breach seen")
        t_breach = hits[0][0]
        text = f"breach at {t_breach:.1f} s"
        if e.mode is None:
            return Check(e, True, text)
        want = e.mode.upper()
        when = _held_in_window(flown.modes, t_breach, hi, lambda m: m == want)
        return Check(e, when is not None, text + (f", {want} at {when:.1f} s" if when is not None
                                                  else f", never {want} by {hi:.1f} s"))
    if e.what == "disarmed":
        first_armed = next((i for i, (_, armed) in enumerate(flown.armed) if armed), None)
        when = None if first_armed is None else _event_in_window(flown.armed[first_armed + 1:], lo, hi,
                                                                 lambda armed: not armed)
        if e.triggered:
            return Check(e, when is not None, f"disarmed at {when:.1f} s" if when is not None else "never disarmed")
        return Check(e, when is None, "stayed armed" if when is None else f"disarmed at {when:.1f} s")
    if e.what == "mode":
        want = e.mode.upper()
        seen = _held_in_window(flown.modes, lo, hi, lambda m: m == want)
        return _seen(e, seen, f"{want} at")
    if e.what == "failsafe":
        seen = _event_in_window(flown.texts, lo, hi, lambda s: any(w in s.lower() for w in FAILSAFE_WORDS))
        return _seen(e, seen, "failsafe at")
    if e.what == "chattering":
        index = motor_chattering(log_dir, lo, hi)
        if index is None:
            return Check(e, False, "no motor commands in the window (logs needed)")
        return Check(e, index <= e.max, f"{index:.0f} us/s")
    raise ValueError(f"unknown expectation {e.what!r}")


def _waypoint(e: Expect, states: np.ndarray, flown, lo: float, hi: float) -> Check:
    """Item ``seq`` reached in [lo, hi]: how many times, and how far the true position was from the item each
    time (its altitude only when it has no position of its own)."""
    times = [s for s, seq in flown.reached if seq == e.seq and lo <= s <= hi]
    if not e.triggered:
        return Check(e, not times, "never reached" if not times else f"reached at {times[0]:.1f} s")
    text = f"reached {len(times)} time(s)" + (" at " + ", ".join(f"{s:.1f}" for s in times) + " s" if times else "")
    ok = len(times) == e.count if e.count is not None else bool(times)
    if e.max is not None and times:
        plan = flown.plans.get("mission", [])
        where = plan[e.seq] if e.seq < len(plan) else None
        if where is None:
            return Check(e, False, text + ", the item has no position to be near")
        n, ea, u = where
        worst = 0.0
        for s in times:
            row = states[min(np.searchsorted(states[:, 0], s), len(states) - 1)]
            north, east, up = row[1], -row[2], row[3]           # the state log is NWU
            # an item without latitude and longitude (a takeoff where the vehicle is): its altitude only
            d = abs(up - u) if math.isnan(n) else math.sqrt((north - n) ** 2 + (east - ea) ** 2 + (up - u) ** 2)
            worst = max(worst, d)
        text += f", {worst:.2f} m off at worst"
        ok = bool(ok and worst <= e.max)
    return Check(e, ok, text)


def _held_in_window(changes: list, lo: float, hi: float, match) -> float | None:
    """When a state (recorded as its changes) first matched in [lo, hi]: at lo if it already held then."""
    before = [x for s, x in changes if s < lo]
    if before and match(before[-1]):
        return lo
    return _event_in_window(changes, lo, hi, match)


def _event_in_window(events: list, lo: float, hi: float, match) -> float | None:
    return next((s for s, x in events if lo <= s <= hi and match(x)), None)


def _seen(e: Expect, when: float | None, what: str) -> Check:
    if e.triggered:
        return Check(e, when is not None, f"{what} {when:.1f} s" if when is not None else "not seen")
    return Check(e, when is None, "not seen" if when is None else f"{what} {when:.1f} s")


def motor_chattering(log_dir: Path, lo: float, hi: float) -> float | None:
    """The mean over the six motors of the chattering index of their commanded PWM in [lo, hi] (us/s), from
    the SERVO_OUTPUT_RAW answers of the sim link's .tlog (their time is the frame's simulated time)."""
    path = Path(log_dir) / "sim_link.tlog"
    if not path.exists():
        return None
    rows = [(m.time_usec / 1e6, m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw, m.servo5_raw, m.servo6_raw)
            for m in read_tlog(path) if m.get_type() == "SERVO_OUTPUT_RAW"]
    if not rows:
        return None
    a = np.array(sorted(set(rows)), dtype=float)            # resends and both directions' copies once
    a = a[(a[:, 0] >= lo) & (a[:, 0] <= hi)]
    if len(a) < 2:
        return None
    return float(np.mean([chattering_index(a[:, 0], a[:, k]) for k in range(1, 7)]))
