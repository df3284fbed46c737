"""Step-response figures of merit: IAE (eq 31), delta % (eq 32), settling time, overshoot,
steady-state error, peak thrust and a chattering index."""

from __future__ import annotations

import math

import numpy as np

from hexlink.link.kinematics import wrap_pi
from hexlink.link.state import EulerState

AXES = ("z", "roll", "pitch", "yaw")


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


def abs_errors(sp, state: EulerState) -> tuple[float, float, float, float]:
    """|r - y| for z and the three angles (yaw wrapped); ``state`` is a plant's euler_state."""
    return (abs(sp.z - state.z), abs(sp.roll - state.roll), abs(sp.pitch - state.pitch),
            abs(wrap_pi(sp.yaw - state.yaw)))


class IaeAccumulator:
    """Eq (31) by the trapezoid rule over physics steps; the in-process loop and the SITL state log both
    feed it, state by state in time order, so the two give the same floats for the same trajectory."""

    def __init__(self, ref_at, t0: float, state0: EulerState):
        self.ref_at = ref_at
        self.t_prev = t0
        self.err_prev = abs_errors(ref_at(t0), state0)
        self.iae = [0.0, 0.0, 0.0, 0.0]

    def add(self, t: float, state: EulerState) -> None:
        err = abs_errors(self.ref_at(t), state)
        h = t - self.t_prev
        iae, prev = self.iae, self.err_prev
        for i in range(4):
            iae[i] += 0.5 * h * (err[i] + prev[i])
        self.err_prev = err
        self.t_prev = t

    def result(self) -> dict[str, float]:
        return dict(zip(AXES, self.iae))


def iae_from_states(rows, ref_at) -> dict[str, float]:
    """IAE of a state log (rows of t + euler_state, as hexlink.link.logs.STATE_COLUMNS)."""
    rows = [tuple(float(v) for v in r) for r in rows]
    if not rows:
        return dict.fromkeys(AXES, math.nan)
    acc = IaeAccumulator(ref_at, rows[0][0], EulerState._make(rows[0][1:]))
    for r in rows[1:]:
        acc.add(r[0], EulerState._make(r[1:]))
    return acc.result()
