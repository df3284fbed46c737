"""The built-in sampled controllers, the mixer and the reference schedules compiled with numba, one vehicle per call.

For the vectorised flight kernel (``hexlink.campaign.kernel``). A controller is a row of floats built from the very
objects the per-vehicle path flies (``controller_row`` reads a ``ControlLaw`` made by ``firmware_model.flight
.build_law``, so presets and overrides have one home); the formulas and their operation order are those of
``firmware_model.control.controllers`` and ``mixer``, so a compiled tick gives the floats ``ControlLaw.tick`` gives.
Plug-in controllers have no compiled form (``controller_row`` says so).

The flight-controller process never imports this module (it would load numba).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from firmware_model.control.control_law import ControlLaw
from firmware_model.control.controllers import MIN_TILT_COSINE, PidController, SlidingModeController
from firmware_model.control.mixer import Mixer
from firmware_model.reference import Reference
from hexlink.link.batch import body_rates_to_euler_rates, wrap_pi

SMC, PID = 0, 1
# SMC row: lambda (4), k_D (4), delta (4), the model's m g ix iy iz l jr.
S_LAM, S_KD, S_DELTA, S_MODEL = 0, 4, 8, 12
# PID row: kp (4), ki (4), kd N (4), 1 - exp(-N dt) (4), output_min (4), output_max (4), m g, feed-forward?,
# anti-windup?
Q_KP, Q_KI, Q_KDN, Q_DECAY, Q_MIN, Q_MAX, Q_MG, Q_FF, Q_AW = 0, 4, 8, 12, 16, 20, 24, 25, 26
CONTROLLER_WIDTH = 27
PID_STATES = 8
# Mixer row: pseudoinverse (6 x 4, row-major), clip?, omega_sq_max, spin (6).
M_PINV, M_CLIP, M_HI, M_SPIN = 0, 24, 25, 26
MIXER_WIDTH = 32
SETPOINT_WIDTH = 13           # a reference table row: start time, then the 12 Setpoint fields


def controller_row(law: ControlLaw, dt: float) -> tuple[int, np.ndarray]:
    """(SMC or PID, the parameter row) of the law's controller ticking every ``dt`` seconds."""
    ctrl = law.controller
    row = np.zeros(CONTROLLER_WIDTH)
    if type(ctrl) is SlidingModeController:
        for k, axis in enumerate((ctrl.gains.z, ctrl.gains.roll, ctrl.gains.pitch, ctrl.gains.yaw)):
            row[S_LAM + k], row[S_KD + k], row[S_DELTA + k] = axis.lam, axis.k_d, axis.delta
        row[S_MODEL:S_MODEL + 7] = tuple(ctrl.model)
        return SMC, row
    if type(ctrl) is PidController:
        for k, g in enumerate(ctrl.axes):
            row[Q_KP + k], row[Q_KI + k], row[Q_KDN + k] = g.kp, g.ki, g.kd * g.n
            row[Q_DECAY + k] = 1.0 - math.exp(-g.n * dt)          # as PidController.control computes it
            row[Q_MIN + k], row[Q_MAX + k] = g.output_min, g.output_max
        row[Q_MG] = ctrl.model.m * ctrl.model.g
        row[Q_FF] = 1.0 if ctrl.gains.hover_feedforward else 0.0
        row[Q_AW] = 1.0 if ctrl.gains.anti_windup else 0.0
        return PID, row
    raise ValueError(f"controller {getattr(ctrl, 'name', ctrl)!r} has no compiled form (only the built-in smc, pid)")


def mixer_row(mixer: Mixer) -> np.ndarray:
    row = np.zeros(MIXER_WIDTH)
    row[M_PINV:M_CLIP] = np.asarray(mixer.pinv, dtype=float).ravel()
    row[M_CLIP] = 1.0 if mixer.clip_low else 0.0
    row[M_HI] = mixer.omega_sq_max
    row[M_SPIN:M_SPIN + 6] = mixer.spin
    return row


def reference_tables(references: Sequence[Reference]) -> tuple[np.ndarray, np.ndarray]:
    """(N, S, 13) padded tables of (start, setpoint) rows and the number of segments of each."""
    n_seg = np.array([len(r.segments) for r in references], dtype=np.int64)
    table = np.zeros((len(references), max(1, int(n_seg.max(initial=0))), SETPOINT_WIDTH))
    for i, ref in enumerate(references):
        for k, (start, sp) in enumerate(ref.segments):
            table[i, k, 0] = start
            table[i, k, 1:] = tuple(sp)
    return table, n_seg


@njit(cache=True, fastmath=False)
def reference_at(t, table, n_seg):
    """``Reference.at(t)``: the row (start, 12 setpoint fields) of the segment in force."""
    idx = 0
    for k in range(n_seg):
        if t >= table[k, 0]:
            idx = k
        else:
            break
    return table[idx]


@njit(cache=True, fastmath=False)
def measurement_from_frame(frame):
    x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r = frame
    droll, dpitch, dyaw = body_rates_to_euler_rates(roll, pitch, p, q, r)
    return (x, y, z, vx, vy, vz, roll, pitch, yaw, droll, dpitch, dyaw)


@njit(cache=True, fastmath=False)
def tilt_cosine(phi, theta):
    c = math.cos(phi) * math.cos(theta)
    return c if c > MIN_TILT_COSINE else MIN_TILT_COSINE


@njit(cache=True, fastmath=False)
def smc_output(meas, sp, C, w):
    """``SlidingModeController.output`` with the setpoint row ``sp`` (start time first) and rotor omega ``w``."""
    m, g, ix, iy, iz, l, jr = (C[S_MODEL], C[S_MODEL + 1], C[S_MODEL + 2], C[S_MODEL + 3], C[S_MODEL + 4],
                               C[S_MODEL + 5], C[S_MODEL + 6])
    z, vz, phi, theta, psi = meas[2], meas[5], meas[6], meas[7], meas[8]
    dphi, dtheta, dpsi = meas[9], meas[10], meas[11]
    sp_z, sp_roll, sp_pitch, sp_yaw = sp[1], sp[2], sp[3], sp[4]
    sp_zr, sp_rr, sp_pr, sp_yr = sp[5], sp[6], sp[7], sp[8]
    sp_za, sp_ra, sp_pa, sp_ya = sp[9], sp[10], sp[11], sp[12]

    lam, kd, dl = C[S_LAM], C[S_KD], C[S_DELTA]
    de = sp_zr - vz
    s = de + lam * (sp_z - z)
    u1 = (sp_za + g + lam * de) * m / tilt_cosine(phi, theta) + kd * s / (abs(s) + dl)

    lam, kd, dl = C[S_LAM + 1], C[S_KD + 1], C[S_DELTA + 1]
    de = sp_rr - dphi
    s = de + lam * (sp_roll - phi)
    u2 = ((sp_ra - (jr / ix) * dtheta * w - dtheta * dpsi * (iy - iz) / ix + lam * de) * ix / l
          + kd * s / (abs(s) + dl))

    lam, kd, dl = C[S_LAM + 2], C[S_KD + 2], C[S_DELTA + 2]
    de = sp_pr - dtheta
    s = de + lam * (sp_pitch - theta)
    u3 = ((sp_pa + (jr / iy) * dphi * w - dphi * dpsi * (iz - ix) / iy + lam * de) * iy / l
          + kd * s / (abs(s) + dl))

    lam, kd, dl = C[S_LAM + 3], C[S_KD + 3], C[S_DELTA + 3]
    de = sp_yr - dpsi
    s = de + lam * wrap_pi(sp_yaw - psi)
    u4 = ((sp_ya - dphi * dtheta * (ix - iy) / iz + lam * de) * iz
          + kd * s / (abs(s) + dl))
    return (u1, u2, u3, u4)


@njit(cache=True, fastmath=False)
def pid_control(meas, sp, C, xc, dt):
    """``PidController.control``: the wrench, and the state row ``xc`` advanced by one period ``dt``."""
    e0 = sp[1] - meas[2]
    e1 = sp[2] - meas[6]
    e2 = sp[3] - meas[7]
    e3 = wrap_pi(sp[4] - meas[8])
    r0 = C[Q_KP] * e0 + C[Q_KI] * xc[0] + C[Q_KDN] * (e0 - xc[1])
    r1 = C[Q_KP + 1] * e1 + C[Q_KI + 1] * xc[2] + C[Q_KDN + 1] * (e1 - xc[3])
    r2 = C[Q_KP + 2] * e2 + C[Q_KI + 2] * xc[4] + C[Q_KDN + 2] * (e2 - xc[5])
    r3 = C[Q_KP + 3] * e3 + C[Q_KI + 3] * xc[6] + C[Q_KDN + 3] * (e3 - xc[7])
    if C[Q_FF] != 0.0:
        r0 += C[Q_MG] / tilt_cosine(meas[6], meas[7])
    raw = (r0, r1, r2, r3)
    err = (e0, e1, e2, e3)
    anti_windup = C[Q_AW] != 0.0
    if anti_windup:
        u = (min(max(r0, C[Q_MIN]), C[Q_MAX]), min(max(r1, C[Q_MIN + 1]), C[Q_MAX + 1]),
             min(max(r2, C[Q_MIN + 2]), C[Q_MAX + 2]), min(max(r3, C[Q_MIN + 3]), C[Q_MAX + 3]))
    else:
        u = raw
    for k in range(4):
        ek = err[k]
        integrate = True
        if anti_windup:
            rk = raw[k]
            integrate = not ((rk >= C[Q_MAX + k] and ek > 0) or (rk <= C[Q_MIN + k] and ek < 0))
        if integrate:
            xc[2 * k] += ek * dt
        xc[2 * k + 1] += C[Q_DECAY + k] * (ek - xc[2 * k + 1])
    return u


@njit(cache=True, fastmath=False)
def mix(u, M, out):
    """``Mixer.rotor_speed_sq`` into ``out``; returns eq (12)'s omega of the result (``Mixer.gyro_omega``)."""
    u1, u2, u3, u4 = u
    clip = M[M_CLIP] != 0.0
    hi = M[M_HI]
    for k in range(6):
        r = M_PINV + 4 * k
        w2 = M[r] * u1 + M[r + 1] * u2 + M[r + 2] * u3 + M[r + 3] * u4
        if clip:
            if w2 < 0.0:
                w2 = 0.0
            elif w2 > hi:
                w2 = hi
        out[k] = w2
    omega = 0.0
    for k in range(6):
        if out[k] > 0.0:
            omega += M[M_SPIN + k] * math.sqrt(out[k])
    return -omega
