"""The 6-DOF rigid body with its motors and ground contact, written once: plain functions over floats and a typed
parameter record (``RigidBody``).

The simulator's plant (``sim.plants.RigidBodyPlant``) calls these functions; the batch kernel compiles these very
functions with numba (``hexlink.flight.kernel``), so the per-vehicle path and the kernel give the same floats.

State, 19 floats: position x, y, z [m, world NWU], velocity vx, vy, vz [m/s], the attitude quaternion qw, qx, qy,
qz (body FLU -> world NWU), body rates p, q, r [rad/s], the rotor speeds w1..w6 [rad/s]. The input is the six rotor
speed targets (``command``); a disturbance is the flat tuple of ``sim.disturbances``.

Rotor speed limits, first-order motor lag solved exactly over a step, linear drag on the air-relative velocity,
gyroscopic rotor torque, and ground contact that holds the vehicle on z = 0 (no sinking, no bounce) with friction
and levelling legs.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from hexlink.link.airframe import allocation_matrix
from hexlink.link.kinematics import body_rates_to_euler_rates, euler_to_quat, quat_to_euler
from sim.params import VehicleParams

INITIAL_STATE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
PENETRATION_OMEGA = 200.0      # rad/s: the critically damped correction while below z = 0 inside a step


class RigidBody(NamedTuple):
    """The rigid body's parameters (derived once from a vehicle file: ``RigidBody.of``)."""

    m: float                                   # mass [kg]
    g: float                                   # gravity [m/s^2]
    ix: float                                  # inertia [kg m^2]
    iy: float
    iz: float
    b: float                                   # thrust per squared rotor speed [N s^2]
    jr: float                                  # rotor inertia [kg m^2]
    roll_row: tuple[float, ...]                # torque per squared rotor speed: l * rows 2, 3 of M, and row 4
    pitch_row: tuple[float, ...]
    yaw_row: tuple[float, ...]
    spin: tuple[float, ...]                    # +1 counter-clockwise seen from above, -1 clockwise
    w_min: float                               # what the ESCs can do [rad/s]
    w_max: float
    tau: float                                 # motor time constant [s] (0: no lag)
    kd: tuple[float, float, float]             # linear drag [N per m/s]
    kw: tuple[float, float, float]             # angular drag [N m per rad/s]
    friction: float                            # ground contact [1/s]
    k_level: float                             # levelling legs [1/s^2, 1/s]
    c_level: float
    k_pen: float                               # penetration correction
    c_pen: float

    @classmethod
    def of(cls, vehicle: VehicleParams) -> RigidBody:
        b, r, d, gr = vehicle.body, vehicle.rotors, vehicle.drag, vehicle.ground
        _, row_u2, row_u3, row_u4 = allocation_matrix(r)
        l = r.arm_length_m
        return cls(b.mass_kg, b.gravity_mps2, b.ixx_kgm2, b.iyy_kgm2, b.izz_kgm2, r.thrust_coeff,
                   r.rotor_inertia_kgm2, tuple(l * c for c in row_u2), tuple(l * c for c in row_u3), tuple(row_u4),
                   tuple(float(s) for s in r.spin), r.omega_min_radps, r.omega_max_radps, r.motor_time_constant_s,
                   tuple(d.linear_N_per_mps), tuple(d.angular_Nm_per_radps), gr.friction_per_s,
                   gr.level_stiffness_per_s2, gr.level_damping_per_s, PENETRATION_OMEGA ** 2,
                   2.0 * PENETRATION_OMEGA)


def command(P: RigidBody, omega_sq) -> tuple[float, float, float, float, float, float]:
    """Rotor speed targets for six squared rotor speed commands, limited to [w_min, w_max]. (Written out motor by
    motor: it runs every controller tick.)"""
    lo, hi = P.w_min, P.w_max
    v1, v2, v3, v4, v5, v6 = omega_sq[0], omega_sq[1], omega_sq[2], omega_sq[3], omega_sq[4], omega_sq[5]
    w1 = math.sqrt(v1) if v1 > 0.0 else 0.0
    w2 = math.sqrt(v2) if v2 > 0.0 else 0.0
    w3 = math.sqrt(v3) if v3 > 0.0 else 0.0
    w4 = math.sqrt(v4) if v4 > 0.0 else 0.0
    w5 = math.sqrt(v5) if v5 > 0.0 else 0.0
    w6 = math.sqrt(v6) if v6 > 0.0 else 0.0
    return (hi if w1 > hi else (lo if w1 < lo else w1), hi if w2 > hi else (lo if w2 < lo else w2),
            hi if w3 > hi else (lo if w3 < lo else w3), hi if w4 > hi else (lo if w4 < lo else w4),
            hi if w5 > hi else (lo if w5 < lo else w5), hi if w6 > hi else (lo if w6 < lo else w6))


def motor_lag(P: RigidBody, h: float) -> tuple[float, float]:
    """The exact first-order lag factors over h/2 and h (both 0 without lag)."""
    if P.tau > 0.0:
        a_half = math.exp(-0.5 * h / P.tau)
        return a_half, a_half * a_half
    return 0.0, 0.0


def wrench(P: RigidBody, w) -> tuple[float, float, float, float, float]:
    """(thrust [N], roll torque l U2, pitch torque l U3, yaw torque U4 [N m], h_z) for rotor speeds w; h_z is the
    net rotor angular momentum along z_b (= -Jr * omega of eq 12)."""
    w1, w2, w3, w4, w5, w6 = w[0], w[1], w[2], w[3], w[4], w[5]
    f1, f2, f3, f4, f5, f6 = w1 * w1, w2 * w2, w3 * w3, w4 * w4, w5 * w5, w6 * w6
    cx, cy, cz, cs = P.roll_row, P.pitch_row, P.yaw_row, P.spin
    return (
        P.b * (f1 + f2 + f3 + f4 + f5 + f6),
        cx[0] * f1 + cx[1] * f2 + cx[2] * f3 + cx[3] * f4 + cx[4] * f5 + cx[5] * f6,
        cy[0] * f1 + cy[1] * f2 + cy[2] * f3 + cy[3] * f4 + cy[4] * f5 + cy[5] * f6,
        cz[0] * f1 + cz[1] * f2 + cz[2] * f3 + cz[3] * f4 + cz[4] * f5 + cz[5] * f6,
        P.jr * (cs[0] * w1 + cs[1] * w2 + cs[2] * w3 + cs[3] * w4 + cs[4] * w5 + cs[5] * w6),
    )


def start_wrench(P: RigidBody, x) -> tuple[float, float, float, float, float]:
    """The wrench of the rotor speeds in state x."""
    return wrench(P, (x[13], x[14], x[15], x[16], x[17], x[18]))


def accelerations(P: RigidBody, z: float, vx: float, vy: float, vz: float, qw: float, qx: float, qy: float,
                  qz: float, p: float, q: float, r: float, wr, dist) -> tuple[float, ...]:
    """(ax, ay, az, dqw, dqx, dqy, dqz, dp, dq, dr): Newton-Euler with the rotor wrench ``wr``."""
    thrust, tx, ty, tz, h_z = wr
    thrust *= dist[6]
    # Third column of R(q): the body z axis in the world frame.
    r02 = 2.0 * (qx * qz + qw * qy)
    r12 = 2.0 * (qy * qz - qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    m, g = P.m, P.g
    kd0, kd1, kd2 = P.kd
    ax = (thrust * r02 + dist[0] - kd0 * (vx - dist[7])) / m
    ay = (thrust * r12 + dist[1] - kd1 * (vy - dist[8])) / m
    az = (thrust * r22 + dist[2] - kd2 * (vz - dist[9])) / m - g
    kw0, kw1, kw2 = P.kw
    ix, iy, iz = P.ix, P.iy, P.iz
    # Euler's equations with the gyroscopic rotor torque -w x (0, 0, h_z) = (-q h_z, p h_z, 0).
    dp = (tx + dist[3] - q * h_z - kw0 * p + q * r * (iy - iz)) / ix
    dq = (ty + dist[4] + p * h_z - kw1 * q + r * p * (iz - ix)) / iy
    dr = (tz + dist[5] - kw2 * r + p * q * (ix - iy)) / iz
    if z <= 0.0:
        support = -az if az < 0.0 else 0.0
        if z < 0.0:
            push = -P.k_pen * z - P.c_pen * vz
            if push > support:
                support = push
        if support > 0.0:
            az += support
            grip = P.friction * min(1.0, support / g)
            ax -= grip * vx
            ay -= grip * vy
            roll, pitch, _ = quat_to_euler(qw, qx, qy, qz)
            lvl = min(1.0, support / g)
            dp -= lvl * (P.k_level * roll + P.c_level * p)
            dq -= lvl * (P.k_level * pitch + P.c_level * q)
            dr -= grip * r
    return (ax, ay, az,
            0.5 * (-qx * p - qy * q - qz * r), 0.5 * (qw * p + qy * r - qz * q),
            0.5 * (qw * q - qx * r + qz * p), 0.5 * (qw * r + qx * q - qy * p),
            dp, dq, dr)


def derivative(P: RigidBody, x, u, dist) -> list[float]:
    """The full 19-state derivative, motors included (continuous-time loops and the solve_ivp oracle)."""
    w = (x[13], x[14], x[15], x[16], x[17], x[18])
    acc = accelerations(P, x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12], wrench(P, w), dist)
    if P.tau > 0.0:
        k = 1.0 / P.tau
        dw = [(c - wi) * k for c, wi in zip(u, w)]
    else:
        dw = [0.0] * 6
    return [x[3], x[4], x[5], *acc, *dw]


def post_step(x) -> tuple[float, ...]:
    """After a step: the quaternion renormalised; on touchdown no sinking and no bounce."""
    n = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    z, vz = x[2], x[5]
    if z < 0.0:
        z = 0.0
        if vz < 0.0:
            vz = 0.0
    return (x[0], x[1], z, x[3], x[4], vz, x[6] / n, x[7] / n, x[8] / n, x[9] / n, x[10], x[11], x[12],
            x[13], x[14], x[15], x[16], x[17], x[18])


def step(P: RigidBody, x, u, h: float, lag: tuple[float, float], d0, dh, d1, f0) -> tuple[tuple[float, ...], tuple]:
    """One RK4 step of the body with the first-order motor lag solved exactly: (the state after h, the wrench of its
    rotor speeds, which is the next step's ``f0``).

    ``u``: the rotor speed targets; ``lag``: ``motor_lag(P, h)``; ``d0``, ``dh``, ``d1``: the disturbances at t,
    t + h/2 and t + h; ``f0``: the wrench of the rotor speeds in ``x`` (``start_wrench``). The rotor speeds at the RK4
    stage times are w(t) = c + (w0 - c) exp(-t / tau), so only the 13 body states go through the stages: this is RK4
    with an exact input, not the 19-state RK4.
    """
    c1, c2, c3, c4, c5, c6 = u[0], u[1], u[2], u[3], u[4], u[5]
    if P.tau > 0.0:
        a_half, a_full = lag
        w_half = (c1 + (x[13] - c1) * a_half, c2 + (x[14] - c2) * a_half, c3 + (x[15] - c3) * a_half,
                  c4 + (x[16] - c4) * a_half, c5 + (x[17] - c5) * a_half, c6 + (x[18] - c6) * a_half)
        w_end = (c1 + (x[13] - c1) * a_full, c2 + (x[14] - c2) * a_full, c3 + (x[15] - c3) * a_full,
                 c4 + (x[16] - c4) * a_full, c5 + (x[17] - c5) * a_full, c6 + (x[18] - c6) * a_full)
    else:
        w_half = w_end = (c1, c2, c3, c4, c5, c6)
        f0 = wrench(P, w_end)                  # without lag the rotors are at their targets from the start
    fh, f1 = wrench(P, w_half), wrench(P, w_end)
    hh = 0.5 * h
    px, py, pz, vx, vy, vz = x[0], x[1], x[2], x[3], x[4], x[5]
    qw, qx, qy, qz, p, q, r = x[6], x[7], x[8], x[9], x[10], x[11], x[12]
    a1x, a1y, a1z, a1w, a1i, a1j, a1k, a1p, a1q, a1r = accelerations(P, pz, vx, vy, vz, qw, qx, qy, qz, p, q, r,
                                                                     f0, d0)
    v2x, v2y, v2z = vx + hh * a1x, vy + hh * a1y, vz + hh * a1z
    a2x, a2y, a2z, a2w, a2i, a2j, a2k, a2p, a2q, a2r = accelerations(
        P, pz + hh * vz, v2x, v2y, v2z, qw + hh * a1w, qx + hh * a1i, qy + hh * a1j, qz + hh * a1k,
        p + hh * a1p, q + hh * a1q, r + hh * a1r, fh, dh)
    v3x, v3y, v3z = vx + hh * a2x, vy + hh * a2y, vz + hh * a2z
    a3x, a3y, a3z, a3w, a3i, a3j, a3k, a3p, a3q, a3r = accelerations(
        P, pz + hh * v2z, v3x, v3y, v3z, qw + hh * a2w, qx + hh * a2i, qy + hh * a2j, qz + hh * a2k,
        p + hh * a2p, q + hh * a2q, r + hh * a2r, fh, dh)
    v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
    a4x, a4y, a4z, a4w, a4i, a4j, a4k, a4p, a4q, a4r = accelerations(
        P, pz + h * v3z, v4x, v4y, v4z, qw + h * a3w, qx + h * a3i, qy + h * a3j, qz + h * a3k,
        p + h * a3p, q + h * a3q, r + h * a3r, f1, d1)
    h6 = h / 6.0
    out = post_step((
        px + h6 * (vx + 2.0 * (v2x + v3x) + v4x),
        py + h6 * (vy + 2.0 * (v2y + v3y) + v4y),
        pz + h6 * (vz + 2.0 * (v2z + v3z) + v4z),
        vx + h6 * (a1x + 2.0 * (a2x + a3x) + a4x),
        vy + h6 * (a1y + 2.0 * (a2y + a3y) + a4y),
        vz + h6 * (a1z + 2.0 * (a2z + a3z) + a4z),
        qw + h6 * (a1w + 2.0 * (a2w + a3w) + a4w),
        qx + h6 * (a1i + 2.0 * (a2i + a3i) + a4i),
        qy + h6 * (a1j + 2.0 * (a2j + a3j) + a4j),
        qz + h6 * (a1k + 2.0 * (a2k + a3k) + a4k),
        p + h6 * (a1p + 2.0 * (a2p + a3p) + a4p),
        q + h6 * (a1q + 2.0 * (a2q + a3q) + a4q),
        r + h6 * (a1r + 2.0 * (a2r + a3r) + a4r),
        w_end[0], w_end[1], w_end[2], w_end[3], w_end[4], w_end[5],
    ))
    return out, f1


def sensor_frame(x) -> tuple[float, ...]:
    """(x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r): the state as the sensors report it (ZYX Euler angles)."""
    roll, pitch, yaw = quat_to_euler(x[6], x[7], x[8], x[9])
    return (x[0], x[1], x[2], x[3], x[4], x[5], roll, pitch, yaw, x[10], x[11], x[12])


def euler_state(x) -> tuple[float, ...]:
    """The paper's state s: the sensor frame with Euler-angle rates in place of the body rates."""
    roll, pitch, yaw = quat_to_euler(x[6], x[7], x[8], x[9])
    droll, dpitch, dyaw = body_rates_to_euler_rates(roll, pitch, x[10], x[11], x[12])
    return (x[0], x[1], x[2], x[3], x[4], x[5], roll, pitch, yaw, droll, dpitch, dyaw)


def truth(x) -> tuple[float, float, float, float, float, float]:
    """(z, roll, pitch, yaw, x, y): what the traces and the IAE of a flight use."""
    roll, pitch, yaw = quat_to_euler(x[6], x[7], x[8], x[9])
    return (x[2], roll, pitch, yaw, x[0], x[1])


def apply_jump(x, position, euler) -> tuple[float, ...]:
    """The state with its position and Euler angles moved by the given amounts (velocities unchanged)."""
    roll, pitch, yaw = quat_to_euler(x[6], x[7], x[8], x[9])
    qw, qx, qy, qz = euler_to_quat(roll + euler[0], pitch + euler[1], yaw + euler[2])
    return (x[0] + position[0], x[1] + position[1], x[2] + position[2], x[3], x[4], x[5], qw, qx, qy, qz,
            x[10], x[11], x[12], x[13], x[14], x[15], x[16], x[17], x[18])
