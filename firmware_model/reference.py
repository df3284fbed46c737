"""Scripted references: what the controller flies from start-up, without a ground station.

Syntax (``--reference``): segments ``T:ASSIGNMENTS`` separated by ``;``, each holding from T seconds of
simulation time until the next; ASSIGNMENTS is ``axis=value`` pairs separated by ``,`` for the axes
z [m, up], roll, pitch, yaw [rad, or degrees with a ``deg`` suffix]; an axis not named keeps its
previous value (0 at first). A segment without ``T:`` starts at 0. ``paper`` is the paper's step:
5 m and 5 degrees on every angle at t = 0.

    --reference paper
    --reference "z=5"
    --reference "0:z=2; 10:z=5,yaw=90deg"
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from firmware_model.control.controllers import Setpoint

AXES = ("z", "roll", "pitch", "yaw")
PAPER_STEP = Setpoint(z=5.0, roll=math.radians(5.0), pitch=math.radians(5.0), yaw=math.radians(5.0))
Z_RANGE_M = (-1000.0, 10000.0)
ANGLE_LIMIT_RAD = math.pi


class ReferenceError(ValueError):
    pass


def segment_index(starts, n: int, t_s: float) -> int:
    """The segment in force at ``t_s``: the last of the first ``n`` start times at or before it (the first if none
    is)."""
    idx = 0
    for k in range(n):
        if t_s >= starts[k]:
            idx = k
        else:
            break
    return idx


class ReferenceTable(NamedTuple):
    """A schedule as numbers: the segments' start times and setpoints (``Setpoint``'s fields in order), and how many
    there are (the batch kernel pads the tables of many vehicles to one length)."""

    starts: tuple[float, ...]
    setpoints: tuple[tuple[float, ...], ...]
    n: int


@dataclass(frozen=True)
class Reference:
    segments: tuple[tuple[float, Setpoint], ...]    # (start time [s], setpoint), sorted by time

    @classmethod
    def constant(cls, sp: Setpoint) -> Reference:
        return cls(((0.0, sp),))

    def __post_init__(self) -> None:
        object.__setattr__(self, "starts", tuple(start for start, _ in self.segments))

    def at(self, t_s: float) -> Setpoint:
        return self.segments[segment_index(self.starts, len(self.starts), t_s)][1]

    def table(self) -> ReferenceTable:
        return ReferenceTable(self.starts, tuple(tuple(sp) for _, sp in self.segments), len(self.segments))

    def describe(self) -> str:
        parts = []
        for start, sp in self.segments:
            parts.append(f"{start:g}:z={sp.z:g},roll={math.degrees(sp.roll):g}deg,"
                         f"pitch={math.degrees(sp.pitch):g}deg,yaw={math.degrees(sp.yaw):g}deg")
        return "; ".join(parts)


def _value(axis: str, text: str) -> float:
    t = text.strip().lower()
    deg = t.endswith("deg")
    try:
        v = float(t[:-3] if deg else t)
    except ValueError:
        raise ReferenceError(f"reference: {axis}={text!r} is not a number") from None
    if not math.isfinite(v):
        raise ReferenceError(f"reference: {axis}={text!r} must be finite")
    if deg:
        if axis == "z":
            raise ReferenceError("reference: z is in metres, not degrees")
        v = math.radians(v)
    if axis == "z" and not Z_RANGE_M[0] <= v <= Z_RANGE_M[1]:
        raise ReferenceError(f"reference: z={v} m out of range {Z_RANGE_M}")
    if axis != "z" and abs(v) > ANGLE_LIMIT_RAD:
        raise ReferenceError(f"reference: {axis} must be within +-180 deg")
    return v


def parse_reference(text: str) -> Reference:
    text = text.strip()
    if text.lower() == "paper":
        return Reference.constant(PAPER_STEP)
    if not text:
        raise ReferenceError("reference: empty")
    current = dict.fromkeys(AXES, 0.0)
    segments: list[tuple[float, Setpoint]] = []
    for raw in text.split(";"):
        seg = raw.strip()
        if not seg:
            continue
        start = 0.0
        if ":" in seg:
            head, seg = seg.split(":", 1)
            try:
                start = float(head)
            except ValueError:
                raise ReferenceError(f"reference: segment start {head!r} is not a time in seconds") from None
            if not (math.isfinite(start) and start >= 0):
                raise ReferenceError(f"reference: segment start {head!r} must be >= 0")
        for pair in seg.split(","):
            if not pair.strip():
                continue
            axis, eq, value = pair.partition("=")
            axis = axis.strip().lower()
            if not eq or axis not in AXES:
                raise ReferenceError(f"reference: expected axis=value with axis one of {AXES}, got {pair!r}")
            current[axis] = _value(axis, value)
        if segments and start <= segments[-1][0]:
            raise ReferenceError("reference: segment times must increase")
        segments.append((start, Setpoint(**current)))
    if not segments:
        raise ReferenceError("reference: no segment")
    if segments[0][0] > 0:
        segments.insert(0, (0.0, Setpoint(0.0, 0.0, 0.0, 0.0)))
    return Reference(tuple(segments))
