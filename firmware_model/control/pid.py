"""The paper's PIDs (Table 3), written once: plain functions over floats and their typed parameter record
(``PidLaw``).

Parallel form with a filtered derivative (Simulink's PID block) per axis z, roll, pitch, yaw:

    U = Kp e + Ki int(e) + Kd N (e - x_f),   x_f' = N (e - x_f)      i.e. Kd N s / (s + N)

with the state (integral, x_f) per axis, eight floats; an optional hover feed-forward m g / (cos phi cos theta) on
U1 and conditional-integration anti-windup against each axis' output limits. Sampled (``pid_step``), the filter is
discretised exactly (zero-order hold: stable for any N dt); continuous (``pid_output``, ``pid_derivative``), the
caller integrates the state with the plant. ``firmware_model.control.controllers.PidController`` calls these; the
batch kernel compiles these very functions with numba.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from firmware_model.control.gains import PidGains
from firmware_model.control.model import ModelConstants, tilt_cosine
from hexlink.link.kinematics import wrap_pi

Four = tuple[float, float, float, float]


class PidLaw(NamedTuple):
    """Per axis the gains (``kdn`` is Kd N), the output limits, and ``decay`` = 1 - exp(-N dt) for a controller period
    dt; the hover feed-forward m g and the two switches."""

    kp: Four
    ki: Four
    kdn: Four
    n: Four
    output_min: Four
    output_max: Four
    decay: Four
    mg: float
    feedforward: bool
    anti_windup: bool

    @classmethod
    def of(cls, gains: PidGains, model: ModelConstants, dt: float) -> PidLaw:
        axes = (gains.z, gains.roll, gains.pitch, gains.yaw)
        return cls(tuple(a.kp for a in axes), tuple(a.ki for a in axes), tuple(a.kd * a.n for a in axes),
                   tuple(a.n for a in axes), tuple(a.output_min for a in axes), tuple(a.output_max for a in axes),
                   tuple(1.0 - math.exp(-a.n * dt) for a in axes), model.m * model.g, gains.hover_feedforward,
                   gains.anti_windup)


def pid_errors(meas, sp) -> Four:
    """r - y for z and the three angles (yaw wrapped)."""
    return (sp[0] - meas[2], sp[1] - meas[6], sp[2] - meas[7], wrap_pi(sp[3] - meas[8]))


def pid_raw(L: PidLaw, xc, e: Four, roll: float, pitch: float) -> Four:
    """The unlimited outputs for errors e and the state xc."""
    kp, ki, kdn = L.kp, L.ki, L.kdn
    r0 = kp[0] * e[0] + ki[0] * xc[0] + kdn[0] * (e[0] - xc[1])
    r1 = kp[1] * e[1] + ki[1] * xc[2] + kdn[1] * (e[1] - xc[3])
    r2 = kp[2] * e[2] + ki[2] * xc[4] + kdn[2] * (e[2] - xc[5])
    r3 = kp[3] * e[3] + ki[3] * xc[6] + kdn[3] * (e[3] - xc[7])
    if L.feedforward:
        r0 += L.mg / tilt_cosine(roll, pitch)
    return (r0, r1, r2, r3)


def pid_limited(L: PidLaw, raw: Four) -> Four:
    """The outputs: within each axis' limits with anti-windup, else as they are."""
    if not L.anti_windup:
        return raw
    lo, hi = L.output_min, L.output_max
    return (min(max(raw[0], lo[0]), hi[0]), min(max(raw[1], lo[1]), hi[1]), min(max(raw[2], lo[2]), hi[2]),
            min(max(raw[3], lo[3]), hi[3]))


def _integrates(L: PidLaw, k: int, raw: Four, e: Four) -> bool:
    """Conditional integration: not while the axis is at a limit and the error pushes further into it."""
    if not L.anti_windup:
        return True
    return not ((raw[k] >= L.output_max[k] and e[k] > 0) or (raw[k] <= L.output_min[k] and e[k] < 0))


def pid_step(L: PidLaw, meas, sp, xc, dt: float) -> tuple[Four, tuple[float, ...]]:
    """One sampled controller period of dt (the period ``L.decay`` was made for): the wrench, and the state after
    it (the integrals advanced by e dt, the filters by their exact discretisation)."""
    e = pid_errors(meas, sp)
    raw = pid_raw(L, xc, e, meas[6], meas[7])
    d = L.decay
    i0 = xc[0] + e[0] * dt if _integrates(L, 0, raw, e) else xc[0]
    i1 = xc[2] + e[1] * dt if _integrates(L, 1, raw, e) else xc[2]
    i2 = xc[4] + e[2] * dt if _integrates(L, 2, raw, e) else xc[4]
    i3 = xc[6] + e[3] * dt if _integrates(L, 3, raw, e) else xc[6]
    return pid_limited(L, raw), (i0, xc[1] + d[0] * (e[0] - xc[1]), i1, xc[3] + d[1] * (e[1] - xc[3]),
                                 i2, xc[5] + d[2] * (e[2] - xc[5]), i3, xc[7] + d[3] * (e[3] - xc[7]))


def pid_output(L: PidLaw, xc, meas, sp) -> Four:
    """The wrench of the state xc (continuous time)."""
    return pid_limited(L, pid_raw(L, xc, pid_errors(meas, sp), meas[6], meas[7]))


def pid_derivative(L: PidLaw, xc, meas, sp) -> tuple[float, ...]:
    """dxc/dt (continuous time): the error into each integral (unless it is held), N (e - x_f) into each filter."""
    e = pid_errors(meas, sp)
    raw = pid_raw(L, xc, e, meas[6], meas[7])
    n = L.n
    return (e[0] if _integrates(L, 0, raw, e) else 0.0, n[0] * (e[0] - xc[1]),
            e[1] if _integrates(L, 1, raw, e) else 0.0, n[1] * (e[1] - xc[3]),
            e[2] if _integrates(L, 2, raw, e) else 0.0, n[2] * (e[2] - xc[5]),
            e[3] if _integrates(L, 3, raw, e) else 0.0, n[3] * (e[3] - xc[7]))
