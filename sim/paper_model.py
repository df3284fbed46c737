"""The paper's hexacopter model, eqs (2)-(7) as corrected (docs/paper.md), written once: plain functions over floats
and a typed parameter record (``PaperModel``).

The simulator's plant (``sim.plants.PaperPlant``) calls these functions; the batch kernel compiles these very
functions with numba (``hexlink.flight.kernel``), so the per-vehicle path and the kernel give the same floats.

State, 12 floats: the paper's s = (x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi), world z up, with
Euler-angle rates. The input is U = M omega^2 with the omega of eq (12) (``command``); thrust >= 0 per rotor, no
rotor-speed limit unless asked, no motor lag, and the penalty ground.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from hexlink.link.airframe import allocation_matrix
from hexlink.link.kinematics import euler_rates_to_body_rates, euler_to_quat, wrap_pi
from sim.params import VehicleParams

INITIAL_STATE = (0.0,) * 12


class PaperModel(NamedTuple):
    """The paper model's parameters (derived once from a vehicle file: ``PaperModel.of``)."""

    m: float                                   # mass [kg]
    g: float                                   # gravity [m/s^2]
    ix: float                                  # inertia [kg m^2]
    iy: float
    iz: float
    l: float                                   # arm length [m]
    jr: float                                  # rotor inertia [kg m^2]
    matrix: tuple[tuple[float, ...], ...]      # the allocation matrix M (4 x 6): U = M omega^2
    spin: tuple[float, ...]                    # +1 counter-clockwise seen from above, -1 clockwise
    omega_sq_max: float                        # the squared rotor-speed limit (inf: none)
    wg: float                                  # the penalty ground's natural frequency [rad/s]

    @classmethod
    def of(cls, vehicle: VehicleParams) -> PaperModel:
        b, r = vehicle.body, vehicle.rotors
        return cls(b.mass_kg, b.gravity_mps2, b.ixx_kgm2, b.iyy_kgm2, b.izz_kgm2, r.arm_length_m,
                   r.rotor_inertia_kgm2, tuple(tuple(row) for row in allocation_matrix(r)),
                   tuple(float(s) for s in r.spin), r.omega_max_radps ** 2 if r.limit_rotor_speed else math.inf,
                   vehicle.ground.penalty_omega_radps)


def command(P: PaperModel, omega_sq) -> tuple[float, float, float, float, float]:
    """(U1, U2, U3, U4, omega) for six squared rotor speed commands: negative omega^2 (an ideal, unclipped actuator)
    passes through into U; omega of eq (12) counts only the rotors that turn."""
    hi = P.omega_sq_max
    w = (min(omega_sq[0], hi), min(omega_sq[1], hi), min(omega_sq[2], hi), min(omega_sq[3], hi),
         min(omega_sq[4], hi), min(omega_sq[5], hi))
    omega = 0.0
    for k in range(6):
        if w[k] > 0.0:
            omega += P.spin[k] * math.sqrt(w[k])
    w1, w2, w3, w4, w5, w6 = w
    m1, m2, m3, m4 = P.matrix[0], P.matrix[1], P.matrix[2], P.matrix[3]
    return (m1[0] * w1 + m1[1] * w2 + m1[2] * w3 + m1[3] * w4 + m1[4] * w5 + m1[5] * w6,
            m2[0] * w1 + m2[1] * w2 + m2[2] * w3 + m2[3] * w4 + m2[4] * w5 + m2[5] * w6,
            m3[0] * w1 + m3[1] * w2 + m3[2] * w3 + m3[3] * w4 + m3[4] * w5 + m3[5] * w6,
            m4[0] * w1 + m4[1] * w2 + m4[2] * w3 + m4[3] * w4 + m4[4] * w5 + m4[5] * w6,
            -omega)


def derivative(P: PaperModel, x, u, dist) -> tuple[float, ...]:
    """ds/dt for the input U = (U1, U2, U3, U4, omega) and a disturbance tuple (``sim.disturbances``)."""
    z, vx, vy, vz = x[2], x[3], x[4], x[5]
    phi, theta, psi, dphi, dtheta, dpsi = x[6], x[7], x[8], x[9], x[10], x[11]
    u1, u2, u3, u4, omega = u[0], u[1], u[2], u[3], u[4]
    fx, fy, fz, tx, ty, tz = dist[0], dist[1], dist[2], dist[3], dist[4], dist[5]
    u1 *= dist[6]
    m, ix, iy, iz = P.m, P.ix, P.iy, P.iz
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    ax = (cph * sth * cps + sph * sps) * u1 / m + fx / m                  # eq (2)
    ay = (cph * sth * sps - sph * cps) * u1 / m + fy / m                  # eq (3)
    az = -P.g + cph * cth * u1 / m + fz / m                               # eq (4)
    if z < 0.0:  # penalty ground (docs/paper.md)
        wg = P.wg
        az += max(0.0, -(wg * wg * z + 2.0 * wg * vz))
    ddphi = (dtheta * dpsi * (iy - iz) / ix + (P.jr / ix) * dtheta * omega
             + (P.l / ix) * u2 + tx / ix)                                 # eq (5), corrections 1-2
    ddtheta = (dphi * dpsi * (iz - ix) / iy - (P.jr / iy) * dphi * omega
               + (P.l / iy) * u3 + ty / iy)                               # eq (6), correction 1
    ddpsi = dphi * dtheta * (ix - iy) / iz + u4 / iz + tz / iz            # eq (7), correction 6
    return (vx, vy, vz, ax, ay, az, dphi, dtheta, dpsi, ddphi, ddtheta, ddpsi)


def _stage(x, a: float, k) -> tuple[float, ...]:
    """x + a k, state by state."""
    return (x[0] + a * k[0], x[1] + a * k[1], x[2] + a * k[2], x[3] + a * k[3], x[4] + a * k[4], x[5] + a * k[5],
            x[6] + a * k[6], x[7] + a * k[7], x[8] + a * k[8], x[9] + a * k[9], x[10] + a * k[10],
            x[11] + a * k[11])


def step(P: PaperModel, x, u, h: float, d0, dh, d1) -> tuple[float, ...]:
    """One classical RK4 step of h with the input held, the disturbances at t, t + h/2 and t + h."""
    hh = 0.5 * h
    k1 = derivative(P, x, u, d0)
    k2 = derivative(P, _stage(x, hh, k1), u, dh)
    k3 = derivative(P, _stage(x, hh, k2), u, dh)
    k4 = derivative(P, _stage(x, h, k3), u, d1)
    h6 = h / 6.0
    return (x[0] + h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]), x[1] + h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]),
            x[2] + h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2]), x[3] + h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3]),
            x[4] + h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4]), x[5] + h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5]),
            x[6] + h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6]), x[7] + h6 * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7]),
            x[8] + h6 * (k1[8] + 2.0 * (k2[8] + k3[8]) + k4[8]), x[9] + h6 * (k1[9] + 2.0 * (k2[9] + k3[9]) + k4[9]),
            x[10] + h6 * (k1[10] + 2.0 * (k2[10] + k3[10]) + k4[10]),
            x[11] + h6 * (k1[11] + 2.0 * (k2[11] + k3[11]) + k4[11]))


def sensor_frame(x) -> tuple[float, ...]:
    """(x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r): the state as the sensors report it (yaw wrapped)."""
    p, q, r = euler_rates_to_body_rates(x[6], x[7], x[9], x[10], x[11])
    return (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], wrap_pi(x[8]), p, q, r)


def truth(x) -> tuple[float, float, float, float, float, float]:
    """(z, roll, pitch, yaw, x, y): what the traces and the IAE of a flight use."""
    return (x[2], x[6], x[7], x[8], x[0], x[1])


def apply_jump(x, position, euler) -> tuple[float, ...]:
    """The state with its position and Euler angles moved by the given amounts (rates unchanged)."""
    return (x[0] + position[0], x[1] + position[1], x[2] + position[2], x[3], x[4], x[5],
            x[6] + euler[0], x[7] + euler[1], x[8] + euler[2], x[9], x[10], x[11])


def quaternion(x) -> tuple[float, float, float, float]:
    """The attitude as a quaternion (w, x, y, z), body FLU -> world NWU."""
    return euler_to_quat(x[6], x[7], x[8])
