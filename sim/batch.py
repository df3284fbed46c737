"""The plants of ``sim.plants`` and the schedules of ``sim.disturbances`` compiled with numba, one vehicle per call.

For the vectorised flight kernel (``hexlink.campaign.kernel``), which loops over many vehicles. Each plant is a
row of float parameters (``rigid_params``, ``paper_params``, built from the plant classes so the derived constants
have one home) and a state row of 19 floats (the paper plant uses the first 12). The formulas and their operation
order are those of ``sim.plants``, so a compiled step and ``Simulator.advance`` give the same floats. A disturbance
schedule becomes padded tables (``DisturbanceTables``) read by ``disturbance_at``.

The SITL's simulator process never imports this module (it would load numba).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from hexlink.link.batch import euler_rates_to_body_rates, euler_to_quat, quat_to_euler, wrap_pi
from sim.disturbances import DisturbanceSchedule, DisturbanceSpec
from sim.params import VehicleParams
from sim.plants import PaperPlant, RigidBodyPlant

N_STATES = 19                     # a state row: the rigid body's 19; the paper plant uses the first 12
N_COMMAND = 6                     # a command row: rigid body rotor-speed targets, or the paper's U1..U4, omega

# --- parameter rows --------------------------------------------------------------------------------------------
# Rigid body: m g ix iy iz b jr | roll, pitch, yaw torque rows and spin (6 each) | w_min w_max tau | linear drag (3)
# angular drag (3) | friction k_level c_level k_pen c_pen | exact motor-lag factors over h/2 and h.
R_M, R_G, R_IX, R_IY, R_IZ, R_B, R_JR = range(7)
R_ROLL, R_PITCH, R_YAW, R_SPIN = 7, 13, 19, 25
R_WMIN, R_WMAX, R_TAU = 31, 32, 33
R_KD, R_KW = 34, 37
R_FRICTION, R_KLEVEL, R_CLEVEL, R_KPEN, R_CPEN = 40, 41, 42, 43, 44
R_AHALF, R_AFULL = 45, 46
RIGID_WIDTH = 47
# Paper plant: m g ix iy iz l jr | M (4 x 6, row-major) | spin (6) | omega_sq_max | ground penalty omega.
P_M, P_G, P_IX, P_IY, P_IZ, P_L, P_JR = range(7)
P_MATRIX, P_SPIN, P_WSQMAX, P_WG = 7, 31, 37, 38
PAPER_WIDTH = 39


def rigid_params(vehicle: VehicleParams, h: float) -> np.ndarray:
    """The parameter row of ``RigidBodyPlant(vehicle)`` stepped with ``h`` [s]."""
    p = RigidBodyPlant(vehicle)
    row = np.zeros(RIGID_WIDTH)
    row[:R_ROLL] = (p.m, p.g, p.ix, p.iy, p.iz, p.b, p.jr)
    row[R_ROLL:R_ROLL + 6] = p._row_roll
    row[R_PITCH:R_PITCH + 6] = p._row_pitch
    row[R_YAW:R_YAW + 6] = p._row_yaw
    row[R_SPIN:R_SPIN + 6] = p.spin
    row[R_WMIN:R_KD] = (p.w_min, p.w_max, p.tau)
    row[R_KD:R_KD + 3] = p.kd
    row[R_KW:R_KW + 3] = p.kw
    row[R_FRICTION:R_AHALF] = (p.friction, p.k_level, p.c_level, p.k_pen, p.c_pen)
    if p.tau > 0.0:
        a_half = math.exp(-0.5 * h / p.tau)            # as RigidBodyPlant.step computes it each step
        row[R_AHALF], row[R_AFULL] = a_half, a_half * a_half
    return row


def paper_params(vehicle: VehicleParams) -> np.ndarray:
    """The parameter row of ``PaperPlant(vehicle)``."""
    p = PaperPlant(vehicle)
    row = np.zeros(PAPER_WIDTH)
    row[:P_MATRIX] = (p.m, p.g, p.ix, p.iy, p.iz, p.l, p.jr)
    row[P_MATRIX:P_SPIN] = np.asarray(p.matrix, dtype=float).ravel()
    row[P_SPIN:P_WSQMAX] = p.spin
    row[P_WSQMAX], row[P_WG] = p.omega_sq_max, p.wg
    return row


# --- disturbances ----------------------------------------------------------------------------------------------
# wind row: constant? | steady (3) | gusts? | amplitudes (3) | angular frequency | phases (3 x 2)
W_CONSTANT, W_STEADY, W_GUST, W_AMP, W_OMEGA, W_PHASES = 0, 1, 4, 5, 8, 9
WIND_WIDTH = 15


@dataclass
class DisturbanceTables:
    """Disturbance schedules of N vehicles as padded arrays (vehicle i uses the first n_*[i] rows of its tables)."""

    forces: np.ndarray      # (N, F, 8): t_start, t_end, force (3), torque (3)
    n_forces: np.ndarray    # (N,)
    thrust: np.ndarray      # (N, T, 3): t_start, t_end, factor
    n_thrust: np.ndarray
    wind: np.ndarray        # (N, WIND_WIDTH)
    jumps: np.ndarray       # (N, J, 7): t, position (3), Euler angles (3), sorted by time
    n_jumps: np.ndarray

    @classmethod
    def from_specs(cls, specs: Sequence[DisturbanceSpec]) -> DisturbanceTables:
        n = len(specs)
        nf = np.array([len(s.forces) for s in specs], dtype=np.int64)
        nt = np.array([len(s.thrust) for s in specs], dtype=np.int64)
        nj = np.array([len(s.jumps) for s in specs], dtype=np.int64)
        forces = np.zeros((n, max(1, int(nf.max(initial=0))), 8))
        thrust = np.zeros((n, max(1, int(nt.max(initial=0))), 3))
        jumps = np.zeros((n, max(1, int(nj.max(initial=0))), 7))
        wind = np.zeros((n, WIND_WIDTH))
        for i, spec in enumerate(specs):
            sched = DisturbanceSchedule(spec)
            for k, ev in enumerate(spec.forces):
                forces[i, k] = (ev.t_start_s, ev.t_end_s, *ev.force_N, *ev.torque_Nm)
            for k, ev in enumerate(spec.thrust):
                thrust[i, k] = (ev.t_start_s, ev.t_end_s, ev.factor)
            for k, j in enumerate(sorted(spec.jumps, key=lambda j: j.t_s)):   # the schedule's order
                jumps[i, k] = (j.t_s, *j.position_m, *j.euler_rad)
            wind[i, W_CONSTANT] = 1.0 if sched.constant else 0.0
            wind[i, W_STEADY:W_STEADY + 3] = sched.wind_steady
            if sched.gust is not None:
                amp, omega, phases = sched.gust
                wind[i, W_GUST] = 1.0
                wind[i, W_AMP:W_AMP + 3] = amp
                wind[i, W_OMEGA] = omega
                wind[i, W_PHASES:W_PHASES + 6] = np.asarray(phases, dtype=float).ravel()
        return cls(forces, nf, thrust, nt, wind, jumps, nj)


@njit(cache=True, fastmath=False)
def disturbance_at(t, forces, n_forces, thrust, n_thrust, wind):
    """``DisturbanceSchedule.at(t)`` for one vehicle's tables (rows of ``DisturbanceTables``)."""
    if wind[W_CONSTANT] != 0.0:
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, wind[W_STEADY], wind[W_STEADY + 1], wind[W_STEADY + 2])
    fx = fy = fz = tx = ty = tz = 0.0
    for k in range(n_forces):
        ev = forces[k]
        if ev[0] <= t < ev[1]:
            fx += ev[2]
            fy += ev[3]
            fz += ev[4]
            tx += ev[5]
            ty += ev[6]
            tz += ev[7]
    scale = 1.0
    for k in range(n_thrust):
        ev = thrust[k]
        if ev[0] <= t < ev[1]:
            scale *= ev[2]
    wx, wy, wz = wind[W_STEADY], wind[W_STEADY + 1], wind[W_STEADY + 2]
    if wind[W_GUST] != 0.0:
        omega = wind[W_OMEGA]
        ph = W_PHASES
        wx += wind[W_AMP] * (0.6 * math.sin(omega * t + wind[ph]) + 0.4 * math.sin(2.7 * omega * t + wind[ph + 1]))
        wy += wind[W_AMP + 1] * (0.6 * math.sin(omega * t + wind[ph + 2])
                                 + 0.4 * math.sin(2.7 * omega * t + wind[ph + 3]))
        wz += wind[W_AMP + 2] * (0.6 * math.sin(omega * t + wind[ph + 4])
                                 + 0.4 * math.sin(2.7 * omega * t + wind[ph + 5]))
    return (fx, fy, fz, tx, ty, tz, scale, wx, wy, wz)


# --- the rigid body ----------------------------------------------------------------------------------------------

@njit(cache=True, fastmath=False)
def rigid_command(w2, P, out):
    """``RigidBodyPlant.command``: rotor speed targets limited to [omega_min, omega_max]."""
    lo, hi = P[R_WMIN], P[R_WMAX]
    for k in range(6):
        v = w2[k]
        w = math.sqrt(v) if v > 0.0 else 0.0
        out[k] = hi if w > hi else (lo if w < lo else w)


@njit(cache=True, fastmath=False)
def rigid_wrench(w1, w2, w3, w4, w5, w6, P):
    """``RigidBodyPlant.rotor_wrench``: (thrust, roll, pitch and yaw torques, h_z)."""
    f1, f2, f3, f4, f5, f6 = w1 * w1, w2 * w2, w3 * w3, w4 * w4, w5 * w5, w6 * w6
    cx, cy, cz, cs = R_ROLL, R_PITCH, R_YAW, R_SPIN
    return (
        P[R_B] * (f1 + f2 + f3 + f4 + f5 + f6),
        P[cx] * f1 + P[cx + 1] * f2 + P[cx + 2] * f3 + P[cx + 3] * f4 + P[cx + 4] * f5 + P[cx + 5] * f6,
        P[cy] * f1 + P[cy + 1] * f2 + P[cy + 2] * f3 + P[cy + 3] * f4 + P[cy + 4] * f5 + P[cy + 5] * f6,
        P[cz] * f1 + P[cz + 1] * f2 + P[cz + 2] * f3 + P[cz + 3] * f4 + P[cz + 4] * f5 + P[cz + 5] * f6,
        P[R_JR] * (P[cs] * w1 + P[cs + 1] * w2 + P[cs + 2] * w3 + P[cs + 3] * w4 + P[cs + 4] * w5
                   + P[cs + 5] * w6),
    )


@njit(cache=True, fastmath=False)
def rigid_accelerations(z, vx, vy, vz, qw, qx, qy, qz, p, q, r, wrench, dist, P):
    """``RigidBodyPlant._accelerations``."""
    thrust, tx, ty, tz, h_z = wrench
    thrust *= dist[6]
    r02 = 2.0 * (qx * qz + qw * qy)
    r12 = 2.0 * (qy * qz - qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    m = P[R_M]
    g = P[R_G]
    ax = (thrust * r02 + dist[0] - P[R_KD] * (vx - dist[7])) / m
    ay = (thrust * r12 + dist[1] - P[R_KD + 1] * (vy - dist[8])) / m
    az = (thrust * r22 + dist[2] - P[R_KD + 2] * (vz - dist[9])) / m - g
    ix, iy, iz = P[R_IX], P[R_IY], P[R_IZ]
    dp = (tx + dist[3] - q * h_z - P[R_KW] * p + q * r * (iy - iz)) / ix
    dq = (ty + dist[4] + p * h_z - P[R_KW + 1] * q + r * p * (iz - ix)) / iy
    dr = (tz + dist[5] - P[R_KW + 2] * r + p * q * (ix - iy)) / iz
    if z <= 0.0:
        support = -az if az < 0.0 else 0.0
        if z < 0.0:
            push = -P[R_KPEN] * z - P[R_CPEN] * vz
            if push > support:
                support = push
        if support > 0.0:
            az += support
            grip = P[R_FRICTION] * min(1.0, support / g)
            ax -= grip * vx
            ay -= grip * vy
            roll, pitch, _ = quat_to_euler(qw, qx, qy, qz)
            lvl = min(1.0, support / g)
            dp -= lvl * (P[R_KLEVEL] * roll + P[R_CLEVEL] * p)
            dq -= lvl * (P[R_KLEVEL] * pitch + P[R_CLEVEL] * q)
            dr -= grip * r
    return (ax, ay, az,
            0.5 * (-qx * p - qy * q - qz * r), 0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q - qx * r + qz * p), 0.5 * (qw * r + qx * q - qy * p),
            dp, dq, dr)


@njit(cache=True, fastmath=False)
def rigid_step(x, u, t, h, P, d0, dh, d1, f0):
    """``RigidBodyPlant.step`` in place on the state row ``x`` with the targets ``u`` and the disturbances at t,
    t + h/2 and t + h; ``f0`` is the wrench of the rotor speeds in ``x``. Returns the wrench at the end of the step
    (the next step's ``f0``, as the plant's cache)."""
    if P[R_TAU] > 0.0:
        a_half, a_full = P[R_AHALF], P[R_AFULL]
        c = u
        wh1, wh2, wh3 = c[0] + (x[13] - c[0]) * a_half, c[1] + (x[14] - c[1]) * a_half, c[2] + (x[15] - c[2]) * a_half
        wh4, wh5, wh6 = c[3] + (x[16] - c[3]) * a_half, c[4] + (x[17] - c[4]) * a_half, c[5] + (x[18] - c[5]) * a_half
        we1, we2, we3 = c[0] + (x[13] - c[0]) * a_full, c[1] + (x[14] - c[1]) * a_full, c[2] + (x[15] - c[2]) * a_full
        we4, we5, we6 = c[3] + (x[16] - c[3]) * a_full, c[4] + (x[17] - c[4]) * a_full, c[5] + (x[18] - c[5]) * a_full
    else:
        wh1, wh2, wh3, wh4, wh5, wh6 = u[0], u[1], u[2], u[3], u[4], u[5]
        we1, we2, we3, we4, we5, we6 = wh1, wh2, wh3, wh4, wh5, wh6
        f0 = rigid_wrench(wh1, wh2, wh3, wh4, wh5, wh6, P)      # w0 = the targets when there is no lag
    hh = 0.5 * h
    px, py, pz, vx, vy, vz = x[0], x[1], x[2], x[3], x[4], x[5]
    qw, qx, qy, qz, p, q, r = x[6], x[7], x[8], x[9], x[10], x[11], x[12]
    fh = rigid_wrench(wh1, wh2, wh3, wh4, wh5, wh6, P)
    f1 = rigid_wrench(we1, we2, we3, we4, we5, we6, P)
    a1x, a1y, a1z, a1w, a1i, a1j, a1k, a1p, a1q, a1r = rigid_accelerations(
        pz, vx, vy, vz, qw, qx, qy, qz, p, q, r, f0, d0, P)
    v2x, v2y, v2z = vx + hh * a1x, vy + hh * a1y, vz + hh * a1z
    a2x, a2y, a2z, a2w, a2i, a2j, a2k, a2p, a2q, a2r = rigid_accelerations(
        pz + hh * vz, v2x, v2y, v2z, qw + hh * a1w, qx + hh * a1i, qy + hh * a1j, qz + hh * a1k,
        p + hh * a1p, q + hh * a1q, r + hh * a1r, fh, dh, P)
    v3x, v3y, v3z = vx + hh * a2x, vy + hh * a2y, vz + hh * a2z
    a3x, a3y, a3z, a3w, a3i, a3j, a3k, a3p, a3q, a3r = rigid_accelerations(
        pz + hh * v2z, v3x, v3y, v3z, qw + hh * a2w, qx + hh * a2i, qy + hh * a2j, qz + hh * a2k,
        p + hh * a2p, q + hh * a2q, r + hh * a2r, fh, dh, P)
    v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
    a4x, a4y, a4z, a4w, a4i, a4j, a4k, a4p, a4q, a4r = rigid_accelerations(
        pz + h * v3z, v4x, v4y, v4z, qw + h * a3w, qx + h * a3i, qy + h * a3j, qz + h * a3k,
        p + h * a3p, q + h * a3q, r + h * a3r, f1, d1, P)
    h6 = h / 6.0
    x[0] = px + h6 * (vx + 2.0 * (v2x + v3x) + v4x)
    x[1] = py + h6 * (vy + 2.0 * (v2y + v3y) + v4y)
    x[2] = pz + h6 * (vz + 2.0 * (v2z + v3z) + v4z)
    x[3] = vx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
    x[4] = vy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
    x[5] = vz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
    x[6] = qw + h6 * (a1w + 2.0 * (a2w + a3w) + a4w)
    x[7] = qx + h6 * (a1i + 2.0 * (a2i + a3i) + a4i)
    x[8] = qy + h6 * (a1j + 2.0 * (a2j + a3j) + a4j)
    x[9] = qz + h6 * (a1k + 2.0 * (a2k + a3k) + a4k)
    x[10] = p + h6 * (a1p + 2.0 * (a2p + a3p) + a4p)
    x[11] = q + h6 * (a1q + 2.0 * (a2q + a3q) + a4q)
    x[12] = r + h6 * (a1r + 2.0 * (a2r + a3r) + a4r)
    x[13], x[14], x[15], x[16], x[17], x[18] = we1, we2, we3, we4, we5, we6
    # post_step: renormalise the quaternion; touchdown without sinking or bounce.
    n = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    x[6] /= n
    x[7] /= n
    x[8] /= n
    x[9] /= n
    if x[2] < 0.0:
        x[2] = 0.0
        if x[5] < 0.0:
            x[5] = 0.0
    return f1


@njit(cache=True, fastmath=False)
def rigid_start_wrench(x, P):
    return rigid_wrench(x[13], x[14], x[15], x[16], x[17], x[18], P)


@njit(cache=True, fastmath=False)
def rigid_sensor_frame(x):
    roll, pitch, yaw = quat_to_euler(x[6], x[7], x[8], x[9])
    return (x[0], x[1], x[2], x[3], x[4], x[5], roll, pitch, yaw, x[10], x[11], x[12])


@njit(cache=True, fastmath=False)
def rigid_truth(x):
    """(z, roll, pitch, yaw, x, y) of the Euler state (what the IAE and the traces use)."""
    roll, pitch, yaw = quat_to_euler(x[6], x[7], x[8], x[9])
    return (x[2], roll, pitch, yaw, x[0], x[1])


@njit(cache=True, fastmath=False)
def rigid_apply_jump(x, jump):
    """``RigidBodyPlant.apply_jump`` with a jump row (t, position (3), Euler angles (3))."""
    roll, pitch, yaw = quat_to_euler(x[6], x[7], x[8], x[9])
    for k in range(3):
        x[k] += jump[1 + k]
    x[6], x[7], x[8], x[9] = euler_to_quat(roll + jump[4], pitch + jump[5], yaw + jump[6])


# --- the paper's model -------------------------------------------------------------------------------------------

@njit(cache=True, fastmath=False)
def paper_command(w2, P, out):
    """``PaperPlant.command``: (U1, U2, U3, U4, omega) into ``out[:5]``."""
    hi = P[P_WSQMAX]
    omega = 0.0
    for k in range(6):
        v = min(w2[k], hi)
        if v > 0.0:
            omega += P[P_SPIN + k] * math.sqrt(v)
    for row in range(4):
        acc = 0.0
        for k in range(6):
            acc += P[P_MATRIX + 6 * row + k] * min(w2[k], hi)
        out[row] = acc
    out[4] = -omega


@njit(cache=True, fastmath=False)
def paper_derivative(x, u, dist, P, out):
    """``PaperPlant.derivative`` of the state row ``x`` into ``out``."""
    z, vx, vy, vz = x[2], x[3], x[4], x[5]
    phi, theta, psi, dphi, dtheta, dpsi = x[6], x[7], x[8], x[9], x[10], x[11]
    u1, u2, u3, u4, omega = u[0], u[1], u[2], u[3], u[4]
    u1 *= dist[6]
    m, ix, iy, iz = P[P_M], P[P_IX], P[P_IY], P[P_IZ]
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    ax = (cph * sth * cps + sph * sps) * u1 / m + dist[0] / m
    ay = (cph * sth * sps - sph * cps) * u1 / m + dist[1] / m
    az = -P[P_G] + cph * cth * u1 / m + dist[2] / m
    if z < 0.0:
        wg = P[P_WG]
        az += max(0.0, -(wg * wg * z + 2.0 * wg * vz))
    ddphi = (dtheta * dpsi * (iy - iz) / ix + (P[P_JR] / ix) * dtheta * omega
             + (P[P_L] / ix) * u2 + dist[3] / ix)
    ddtheta = (dphi * dpsi * (iz - ix) / iy - (P[P_JR] / iy) * dphi * omega
               + (P[P_L] / iy) * u3 + dist[4] / iy)
    ddpsi = dphi * dtheta * (ix - iy) / iz + u4 / iz + dist[5] / iz
    out[0], out[1], out[2], out[3], out[4], out[5] = vx, vy, vz, ax, ay, az
    out[6], out[7], out[8], out[9], out[10], out[11] = dphi, dtheta, dpsi, ddphi, ddtheta, ddpsi


@njit(cache=True, fastmath=False)
def paper_step(x, u, h, P, d0, dh, d1, work):
    """One RK4 step of ``PaperPlant`` (``sim.integrator.rk4_step``) in place on ``x``; ``work`` is (5, 12) scratch."""
    hh = 0.5 * h
    k1, k2, k3, k4, xs = work[0], work[1], work[2], work[3], work[4]
    paper_derivative(x, u, d0, P, k1)
    for k in range(12):
        xs[k] = x[k] + hh * k1[k]
    paper_derivative(xs, u, dh, P, k2)
    for k in range(12):
        xs[k] = x[k] + hh * k2[k]
    paper_derivative(xs, u, dh, P, k3)
    for k in range(12):
        xs[k] = x[k] + h * k3[k]
    paper_derivative(xs, u, d1, P, k4)
    h6 = h / 6.0
    for k in range(12):
        x[k] = x[k] + h6 * (k1[k] + 2.0 * (k2[k] + k3[k]) + k4[k])


@njit(cache=True, fastmath=False)
def paper_sensor_frame(x):
    p, q, r = euler_rates_to_body_rates(x[6], x[7], x[9], x[10], x[11])
    return (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], wrap_pi(x[8]), p, q, r)


@njit(cache=True, fastmath=False)
def paper_truth(x):
    return (x[2], x[6], x[7], x[8], x[0], x[1])


@njit(cache=True, fastmath=False)
def paper_apply_jump(x, jump):
    for k in range(3):
        x[k] += jump[1 + k]
        x[6 + k] += jump[4 + k]
