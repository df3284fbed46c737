"""Step-response figures of merit: IAE (eq 31), delta % (eq 32), settling time, overshoot,
steady-state error, peak thrust and a chattering index."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from firmware_model.control.gains import ControllerPreset
from firmware_model.reference import PAPER_STEP
from hexlink.link.kinematics import wrap_pi
from hexlink.link.logs import STATE_COLUMNS

AXES = ("z", "roll", "pitch", "yaw")
REF_VALUES = {"z": PAPER_STEP.z, "roll": PAPER_STEP.roll, "pitch": PAPER_STEP.pitch, "yaw": PAPER_STEP.yaw}


def delta_percent(iae1: float, iae2: float) -> float:
    """Eq (32): |IAE1 - IAE2| / ((IAE1 + IAE2) / 2) * 100."""
    mean = 0.5 * (iae1 + iae2)
    return math.nan if mean == 0 else abs(iae1 - iae2) / mean * 100.0


def step_metrics(t: np.ndarray, y: np.ndarray, ref: float, start: float = 0.0, band: float = 0.02,
                 t_end: float | None = None) -> dict[str, float]:
    """Settling time (last exit from a +-band * |step| tube), overshoot [% of the step] and the
    steady-state error (mean error over the last second before t_end)."""
    if t_end is None:
        t_end = t[-1]
        sel = t <= t_end
    else:  # strictly before a disturbance applied at t_end
        sel = t < t_end - 1e-9
    t, y = t[sel], y[sel]
    step = ref - start
    tol = band * abs(step) if step != 0 else band
    outside = np.nonzero(np.abs(y - ref) > tol)[0]
    if len(outside) == 0:
        settling = 0.0
    elif outside[-1] == len(t) - 1:
        settling = math.inf
    else:
        settling = float(t[outside[-1] + 1])
    if step != 0:
        overshoot = max(0.0, float(np.max((y - ref) * np.sign(step))) / abs(step) * 100.0)
    else:
        overshoot = float(np.max(np.abs(y)))
    last = t >= t[-1] - 1.0   # the last second of the window
    sse = float(np.mean(ref - y[last]))
    return {"settling_time_s": settling, "overshoot_pct": overshoot, "steady_state_error": sse}


def touchdown_speed(t: np.ndarray, z: np.ndarray, vz: np.ndarray, airborne_m: float = 0.02) -> float | None:
    """The descent speed at the flight's last touchdown [m/s, positive down]: the fastest sink over the 0.5 s
    before the vehicle was last above ``airborne_m`` (the ground contact itself stops it); None if it never
    flew or has not come down."""
    airborne = np.nonzero(z > airborne_m)[0]
    if not len(airborne) or airborne[-1] == len(z) - 1:
        return None
    touch = airborne[-1]
    last = (t > t[touch] - 0.5) & (t <= t[touch] + 0.05)
    return float(np.max(-vz[last]))


def chattering_index(t: np.ndarray, u: np.ndarray) -> float:
    """Total variation of a control signal per second: sum |u[k+1] - u[k]| / T (the units of u per s).

    Computed on the signal as recorded (every physics step), so a controller that switches between
    +-k_D every tick scores about 2 k_D f."""
    if len(u) < 2:
        return 0.0
    span = float(t[-1] - t[0])
    return float(np.sum(np.abs(np.diff(u)))) / span if span > 0 else 0.0


def run_metrics(result, ref_values: dict[str, float], disturbance_time: float | None = None) -> dict:
    """Per-axis metrics for a closed_loop.RunResult; the step metrics use the part before any
    disturbance so they describe the step response."""
    t = result.t
    t_end = disturbance_time if disturbance_time is not None else None
    out: dict[str, dict[str, float]] = {}
    for i, axis in enumerate(AXES):
        m = step_metrics(t, result.y[:, i], ref_values[axis], t_end=t_end)
        m["iae"] = float(result.iae[axis])
        m["chattering_per_s"] = chattering_index(t, result.u[:, i])
        out[axis] = m
    out["z"]["peak_thrust_N"] = float(np.max(result.u[:, 0]))
    out["z"]["final_error_m"] = float(ref_values["z"] - result.y[-1, 0])
    return out


def axis_errors(sp, z: float, roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """|r - y| for z and the three angles (yaw wrapped) of a setpoint (``Setpoint``'s order) and a true state."""
    return (abs(sp[0] - z), abs(sp[1] - roll), abs(sp[2] - pitch), abs(wrap_pi(sp[3] - yaw)))


def trapezoid(acc, prev, err, h: float) -> tuple[float, float, float, float]:
    """Eq (31)'s integrals advanced by one step of h with the trapezoid rule: ``acc`` + h (prev + err) / 2."""
    return (acc[0] + 0.5 * h * (err[0] + prev[0]), acc[1] + 0.5 * h * (err[1] + prev[1]),
            acc[2] + 0.5 * h * (err[2] + prev[2]), acc[3] + 0.5 * h * (err[3] + prev[3]))


class IaeAccumulator:
    """Eq (31) by the trapezoid rule over physics steps; the in-process loop, the batch kernel (through the same two
    functions) and the SITL state log all feed it, state by state in time order, so they give the same floats for
    the same trajectory."""

    def __init__(self, ref_at, t0: float, z: float, roll: float, pitch: float, yaw: float):
        self.ref_at = ref_at
        self.t_prev = t0
        self.err_prev = axis_errors(ref_at(t0), z, roll, pitch, yaw)
        self.iae = (0.0, 0.0, 0.0, 0.0)

    def add(self, t: float, z: float, roll: float, pitch: float, yaw: float) -> None:
        err = axis_errors(self.ref_at(t), z, roll, pitch, yaw)
        self.iae = trapezoid(self.iae, self.err_prev, err, t - self.t_prev)
        self.err_prev = err
        self.t_prev = t

    def result(self) -> dict[str, float]:
        return dict(zip(AXES, self.iae))


def iae_from_states(rows, ref_at) -> dict[str, float]:
    """IAE of a state log (rows of t + euler_state, as hexlink.link.logs.STATE_COLUMNS)."""
    rows = [tuple(float(v) for v in r) for r in rows]
    if not rows:
        return dict.fromkeys(AXES, math.nan)
    z, roll, pitch, yaw = (STATE_COLUMNS.index(c) for c in ("z", "roll", "pitch", "yaw"))
    first = rows[0]
    acc = IaeAccumulator(ref_at, first[0], first[z], first[roll], first[pitch], first[yaw])
    for r in rows[1:]:
        acc.add(r[0], r[z], r[roll], r[pitch], r[yaw])
    return acc.result()


def steady_chatter(t: np.ndarray, u: np.ndarray, k_d: float, window_s: float = 2.0) -> float:
    """Full +-k_D swings per second of u over the last window (total variation / (2 k_D) per second).

    A settled, smooth controller scores about 0; one that chatters every tick at f scores about f;
    a delay-driven limit cycle scores its frequency."""
    sel = t >= t[-1] - window_s
    tv = float(np.sum(np.abs(np.diff(u[sel]))))
    span = float(t[sel][-1] - t[sel][0]) or 1.0
    return tv / span / (2.0 * k_d) if k_d > 0 else 0.0


def chatter_scale(preset: ControllerPreset, controller: str, axis: str) -> float:
    """What one full swing of the command is for ``steady_chatter``: the SMC's k_D; the PID's proportional action
    on the paper's step."""
    if controller == "smc":
        return preset.smc.axis(axis).k_d
    return max(preset.pid.axis(axis).kp * abs(REF_VALUES[axis]), 1e-9)


def cross_track(points: np.ndarray, a: Sequence[float], b: Sequence[float], trim_m: float = 0.0) -> np.ndarray:
    """The distance of each point (rows of ``points``) from the straight line through ``a`` and ``b``, the leg between
    two waypoints, in as many dimensions as given (x, y: the horizontal cross-track error). ``trim_m``: only the
    points more than that far along the leg from either end (the corners, where a vehicle turns onto the next leg
    inside its acceptance radius, left out). A leg of no length measures from ``a``."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    a_, b_ = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    rel, leg = p - a_, b_ - a_
    length_sq = float(leg @ leg)
    if length_sq == 0.0:
        return np.linalg.norm(rel, axis=1)
    along = rel @ leg / length_sq
    off = np.linalg.norm(rel - np.outer(along, leg), axis=1)
    if trim_m > 0.0:
        s = along * math.sqrt(length_sq)
        off = off[(s > trim_m) & (s < math.sqrt(length_sq) - trim_m)]
    return off


def cross_track_stats(legs: Sequence[tuple[np.ndarray, Sequence[float], Sequence[float]]],
                      trim_m: float = 0.0) -> tuple[float, float]:
    """RMS and maximum cross-track error over a path flown in legs: ``(points, a, b)`` per leg, the points sampled
    evenly in time (so the RMS is over time), ``trim_m`` as ``cross_track``; (nan, nan) with no points."""
    errors = [cross_track(points, a, b, trim_m) for points, a, b in legs if len(points)]
    errors = [e for e in errors if len(e)]
    if not errors:
        return math.nan, math.nan
    e = np.concatenate(errors)
    return float(np.sqrt(np.mean(e * e))), float(np.max(e))
