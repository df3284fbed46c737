"""Two plant fidelities behind one interface.

- ``paper``: the paper's eqs (2)-(7) as corrected (docs/paper.md): Euler-rate model, thrust
  >= 0 per rotor, no rotor-speed limit unless asked, no motor lag, the penalty ground.
- ``rigid_body``: a 6-DOF rigid body with quaternion attitude and body rates, rotor speed limits,
  first-order motor lag, linear drag on the air-relative velocity, gyroscopic rotor torque, and ground
  contact that holds the vehicle on z = 0 (no sinking, no bounce) with friction and levelling legs.

Both take squared rotor speed commands (``command``), integrate with the same RK4, and report the same
sensor frame (x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r): NWU position and velocity, ZYX Euler
angles, FLU body rates. ``euler_state`` gives the paper's state s with Euler-angle rates.
World z is up (as the paper); the MAVLink boundary converts to NED (hexlink.link.frames).
"""

from __future__ import annotations

import math
from typing import Protocol

from hexlink.link.airframe import allocation_matrix
from hexlink.link.kinematics import (
    body_rates_to_euler_rates,
    euler_rates_to_body_rates,
    euler_to_quat,
    quat_to_euler,
    wrap_pi,
)
from hexlink.link.state import EulerState, SensorFrame, new_record
from sim.integrator import rk4_step
from sim.params import VehicleParams

State = list[float]


class Plant(Protocol):
    name: str
    n_states: int

    def initial_state(self) -> State: ...
    def command(self, omega_sq: list[float] | tuple[float, ...]) -> tuple: ...
    def derivative(self, x: State, u: tuple, dist: tuple) -> list[float]: ...
    def post_step(self, x: State) -> State: ...
    def step(self, x: State, u: tuple, t: float, h: float, dist_at) -> State: ...
    def sensor_frame(self, x: State) -> SensorFrame: ...
    def euler_state(self, x: State) -> EulerState: ...
    def apply_jump(self, x: State, position_m: tuple, euler_rad: tuple) -> State: ...
    def quaternion(self, x: State) -> tuple[float, float, float, float]: ...
    def rotor_speeds_sq(self, x: State, omega_sq_cmd: list[float]) -> list[float]: ...


class PaperPlant:
    """Eqs (2)-(7), corrected; the input is U = M omega^2 (and omega of eq 12) for the commanded speeds."""

    name = "paper"
    n_states = 12

    def __init__(self, vehicle: VehicleParams):
        self.vehicle = vehicle
        b = vehicle.body
        r = vehicle.rotors
        self.m, self.g = b.mass_kg, b.gravity_mps2
        self.ix, self.iy, self.iz = b.ixx_kgm2, b.iyy_kgm2, b.izz_kgm2
        self.l, self.jr = r.arm_length_m, r.rotor_inertia_kgm2
        self.matrix = allocation_matrix(r)
        self.spin = r.spin
        self.omega_sq_max = r.omega_max_radps ** 2 if r.limit_rotor_speed else math.inf
        self.wg = vehicle.ground.penalty_omega_radps

    def initial_state(self) -> State:
        return [0.0] * 12

    def command(self, omega_sq: list[float] | tuple[float, ...]) -> tuple[float, float, float, float, float]:
        """(U1, U2, U3, U4, omega): negative omega^2 (ideal, unclipped actuator) passes through into U."""
        w2 = [min(v, self.omega_sq_max) for v in omega_sq]
        m1, m2, m3, m4 = self.matrix
        omega = -sum(s * math.sqrt(v) for s, v in zip(self.spin, w2) if v > 0.0)
        return (sum(a * v for a, v in zip(m1, w2)), sum(a * v for a, v in zip(m2, w2)),
                sum(a * v for a, v in zip(m3, w2)), sum(a * v for a, v in zip(m4, w2)), omega)

    def derivative(self, x: State, u: tuple, dist: tuple) -> list[float]:
        _, _, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi = x
        u1, u2, u3, u4, omega = u
        fx, fy, fz, tx, ty, tz, scale = dist[0], dist[1], dist[2], dist[3], dist[4], dist[5], dist[6]
        u1 *= scale
        m, ix, iy, iz = self.m, self.ix, self.iy, self.iz
        cph, sph = math.cos(phi), math.sin(phi)
        cth, sth = math.cos(theta), math.sin(theta)
        cps, sps = math.cos(psi), math.sin(psi)
        ax = (cph * sth * cps + sph * sps) * u1 / m + fx / m                  # eq (2)
        ay = (cph * sth * sps - sph * cps) * u1 / m + fy / m                  # eq (3)
        az = -self.g + cph * cth * u1 / m + fz / m                            # eq (4)
        if z < 0.0:  # penalty ground (docs/paper.md)
            az += max(0.0, -(self.wg * self.wg * z + 2.0 * self.wg * vz))
        ddphi = (dtheta * dpsi * (iy - iz) / ix + (self.jr / ix) * dtheta * omega
                 + (self.l / ix) * u2 + tx / ix)                              # eq (5), corrections 1-2
        ddtheta = (dphi * dpsi * (iz - ix) / iy - (self.jr / iy) * dphi * omega
                   + (self.l / iy) * u3 + ty / iy)                            # eq (6), correction 1
        ddpsi = dphi * dtheta * (ix - iy) / iz + u4 / iz + tz / iz            # eq (7), correction 6
        return [vx, vy, vz, ax, ay, az, dphi, dtheta, dpsi, ddphi, ddtheta, ddpsi]

    def post_step(self, x: State) -> State:
        return x

    def step(self, x: State, u: tuple, t: float, h: float, dist_at) -> State:
        deriv = self.derivative
        return rk4_step(lambda tt, xx: deriv(xx, u, dist_at(tt)), t, x, h)

    def sensor_frame(self, x: State) -> SensorFrame:
        p, q, r = euler_rates_to_body_rates(x[6], x[7], x[9], x[10], x[11])
        return new_record(SensorFrame, (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], wrap_pi(x[8]), p, q, r))

    def euler_state(self, x: State) -> EulerState:
        return EulerState._make(x)

    def apply_jump(self, x: State, position_m: tuple, euler_rad: tuple) -> State:
        y = list(x)
        for i in range(3):
            y[i] += position_m[i]
            y[6 + i] += euler_rad[i]
        return y

    def quaternion(self, x: State) -> tuple[float, float, float, float]:
        """The attitude as a quaternion (w, x, y, z), body FLU -> world NWU (for an IMU, sim.imu)."""
        return euler_to_quat(x[6], x[7], x[8])

    def rotor_speeds_sq(self, x: State, omega_sq_cmd: list[float]) -> list[float]:
        """The squared rotor speeds flown: the command at once (no motor lag), within the limit if set."""
        hi = self.omega_sq_max
        return [0.0 if v <= 0.0 else (hi if v > hi else v) for v in omega_sq_cmd]


class RigidBodyPlant:
    """6-DOF rigid body: state (x, y, z, vx, vy, vz, qw, qx, qy, qz, p, q, r, w1..w6)."""

    name = "rigid_body"
    n_states = 19

    def __init__(self, vehicle: VehicleParams):
        self.vehicle = vehicle
        b, r, d, gr = vehicle.body, vehicle.rotors, vehicle.drag, vehicle.ground
        self.m, self.g = b.mass_kg, b.gravity_mps2
        self.ix, self.iy, self.iz = b.ixx_kgm2, b.iyy_kgm2, b.izz_kgm2
        self.b, self.l, self.jr = r.thrust_coeff, r.arm_length_m, r.rotor_inertia_kgm2
        # Torques per squared rotor speed: l * (rows 2 and 3 of M) and row 4 of M (hexlink.link.airframe).
        _, row_u2, row_u3, row_u4 = allocation_matrix(r)
        self._row_roll = tuple(self.l * c for c in row_u2)
        self._row_pitch = tuple(self.l * c for c in row_u3)
        self._row_yaw = row_u4
        self.spin = tuple(float(s) for s in r.spin)
        self.w_min, self.w_max = r.omega_min_radps, r.omega_max_radps
        self.tau = r.motor_time_constant_s
        self.kd = d.linear_N_per_mps
        self.kw = d.angular_Nm_per_radps
        self.friction = gr.friction_per_s
        self.k_level, self.c_level = gr.level_stiffness_per_s2, gr.level_damping_per_s
        # Penetration correction (only while below z = 0 inside a step); critically damped, 200 rad/s.
        self.k_pen, self.c_pen = 200.0 ** 2, 2.0 * 200.0
        self._end_wrench: tuple[list[float] | None, tuple] = (None, ())

    def initial_state(self) -> State:
        return [0.0] * 6 + [1.0, 0.0, 0.0, 0.0] + [0.0] * 9

    def command(self, omega_sq: list[float] | tuple[float, ...]) -> tuple[float, ...]:
        """Rotor speed targets, limited to [omega_min, omega_max] (what the ESCs can do)."""
        lo, hi = self.w_min, self.w_max
        out = []
        for v in omega_sq:
            w = math.sqrt(v) if v > 0.0 else 0.0
            out.append(hi if w > hi else (lo if w < lo else w))
        return tuple(out)

    def rotor_wrench(self, w: tuple | list) -> tuple[float, float, float, float, float]:
        """(thrust [N], roll torque l U2, pitch torque l U3, yaw torque U4 [N m], h_z) for rotor speeds w.

        h_z is the net rotor angular momentum along z_b (= -Jr * omega of eq 12).
        """
        w1, w2, w3, w4, w5, w6 = w
        f1, f2, f3, f4, f5, f6 = w1 * w1, w2 * w2, w3 * w3, w4 * w4, w5 * w5, w6 * w6
        cx, cy, cz, cs = self._row_roll, self._row_pitch, self._row_yaw, self.spin
        return (
            self.b * (f1 + f2 + f3 + f4 + f5 + f6),
            cx[0] * f1 + cx[1] * f2 + cx[2] * f3 + cx[3] * f4 + cx[4] * f5 + cx[5] * f6,
            cy[0] * f1 + cy[1] * f2 + cy[2] * f3 + cy[3] * f4 + cy[4] * f5 + cy[5] * f6,
            cz[0] * f1 + cz[1] * f2 + cz[2] * f3 + cz[3] * f4 + cz[4] * f5 + cz[5] * f6,
            self.jr * (cs[0] * w1 + cs[1] * w2 + cs[2] * w3 + cs[3] * w4 + cs[4] * w5 + cs[5] * w6),
        )

    def _accelerations(self, z: float, vx: float, vy: float, vz: float, qw: float, qx: float, qy: float,
                       qz: float, p: float, q: float, r: float, wrench: tuple,
                       dist: tuple) -> tuple[float, ...]:
        """(ax, ay, az, dqw, dqx, dqy, dqz, dp, dq, dr): Newton-Euler with the rotor wrench."""
        thrust, tx, ty, tz, h_z = wrench
        thrust *= dist[6]
        # Third column of R(q): the body z axis in the world frame.
        r02 = 2.0 * (qx * qz + qw * qy)
        r12 = 2.0 * (qy * qz - qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        m = self.m
        kd0, kd1, kd2 = self.kd
        ax = (thrust * r02 + dist[0] - kd0 * (vx - dist[7])) / m
        ay = (thrust * r12 + dist[1] - kd1 * (vy - dist[8])) / m
        az = (thrust * r22 + dist[2] - kd2 * (vz - dist[9])) / m - self.g
        kw0, kw1, kw2 = self.kw
        ix, iy, iz = self.ix, self.iy, self.iz
        # Euler's equations with the gyroscopic rotor torque -w x (0, 0, h_z) = (-q h_z, p h_z, 0).
        dp = (tx + dist[3] - q * h_z - kw0 * p + q * r * (iy - iz)) / ix
        dq = (ty + dist[4] + p * h_z - kw1 * q + r * p * (iz - ix)) / iy
        dr = (tz + dist[5] - kw2 * r + p * q * (ix - iy)) / iz
        if z <= 0.0:
            support = -az if az < 0.0 else 0.0
            if z < 0.0:
                push = -self.k_pen * z - self.c_pen * vz
                if push > support:
                    support = push
            if support > 0.0:
                az += support
                grip = self.friction * min(1.0, support / self.g)
                ax -= grip * vx
                ay -= grip * vy
                roll, pitch, _ = quat_to_euler(qw, qx, qy, qz)
                lvl = min(1.0, support / self.g)
                dp -= lvl * (self.k_level * roll + self.c_level * p)
                dq -= lvl * (self.k_level * pitch + self.c_level * q)
                dr -= grip * r
        return (ax, ay, az,
                0.5 * (-qx * p - qy * q - qz * r), 0.5 * (qw * p + qy * r - qz * q),
                0.5 * (qw * q - qx * r + qz * p), 0.5 * (qw * r + qx * q - qy * p),
                dp, dq, dr)

    def derivative(self, x: State, u: tuple, dist: tuple) -> list[float]:
        """Full 19-state derivative, motors included (continuous-time loops and the solve_ivp oracle)."""
        w = x[13:19]
        acc = self._accelerations(x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12],
                                  self.rotor_wrench(w), dist)
        if self.tau > 0.0:
            k = 1.0 / self.tau
            dw = [(c - wi) * k for c, wi in zip(u, w)]
        else:
            dw = [0.0] * 6
        return [x[3], x[4], x[5], *acc, *dw]

    def step(self, x: State, u: tuple, t: float, h: float, dist_at) -> State:
        """One RK4 step of the body with the first-order motor lag solved exactly (the hot path).

        The rotor speeds at the RK4 stage times are w(t) = c + (w0 - c) exp(-t / tau), so only the 13
        body states go through the stages; this is RK4 with an exact input, not the 19-state RK4.
        """
        w0 = x[13:19]
        if self.tau > 0.0:
            a_half = math.exp(-0.5 * h / self.tau)
            a_full = a_half * a_half
            w_half = [c + (wi - c) * a_half for c, wi in zip(u, w0)]
            w_end = [c + (wi - c) * a_full for c, wi in zip(u, w0)]
        else:
            w0 = w_half = w_end = list(u)
        d0, dh, d1 = dist_at(t), dist_at(t + 0.5 * h), dist_at(t + h)
        hh = 0.5 * h
        px, py, pz, vx, vy, vz, qw, qx, qy, qz, p, q, r = x[:13]
        acc, wrench = self._accelerations, self.rotor_wrench
        # The rotor speeds at the end of one step start the next: reuse that wrench.
        cached = self._end_wrench
        f0 = cached[1] if cached[0] == w0 else wrench(w0)
        fh, f1 = wrench(w_half), wrench(w_end)
        self._end_wrench = (w_end, f1)
        a1x, a1y, a1z, a1w, a1i, a1j, a1k, a1p, a1q, a1r = acc(pz, vx, vy, vz, qw, qx, qy, qz, p, q, r, f0, d0)
        v2x, v2y, v2z = vx + hh * a1x, vy + hh * a1y, vz + hh * a1z
        a2x, a2y, a2z, a2w, a2i, a2j, a2k, a2p, a2q, a2r = acc(
            pz + hh * vz, v2x, v2y, v2z, qw + hh * a1w, qx + hh * a1i, qy + hh * a1j, qz + hh * a1k,
            p + hh * a1p, q + hh * a1q, r + hh * a1r, fh, dh)
        v3x, v3y, v3z = vx + hh * a2x, vy + hh * a2y, vz + hh * a2z
        a3x, a3y, a3z, a3w, a3i, a3j, a3k, a3p, a3q, a3r = acc(
            pz + hh * v2z, v3x, v3y, v3z, qw + hh * a2w, qx + hh * a2i, qy + hh * a2j, qz + hh * a2k,
            p + hh * a2p, q + hh * a2q, r + hh * a2r, fh, dh)
        v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
        a4x, a4y, a4z, a4w, a4i, a4j, a4k, a4p, a4q, a4r = acc(
            pz + h * v3z, v4x, v4y, v4z, qw + h * a3w, qx + h * a3i, qy + h * a3j, qz + h * a3k,
            p + h * a3p, q + h * a3q, r + h * a3r, f1, d1)
        h6 = h / 6.0
        out = [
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
            *w_end,
        ]
        return self.post_step(out)

    def post_step(self, x: State) -> State:
        n = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
        x[6] /= n
        x[7] /= n
        x[8] /= n
        x[9] /= n
        if x[2] < 0.0:  # touchdown: no sinking, no bounce
            x[2] = 0.0
            if x[5] < 0.0:
                x[5] = 0.0
        return x

    def sensor_frame(self, x: State) -> SensorFrame:
        roll, pitch, yaw = quat_to_euler(x[6], x[7], x[8], x[9])
        return new_record(SensorFrame, (x[0], x[1], x[2], x[3], x[4], x[5], roll, pitch, yaw, x[10], x[11], x[12]))

    def euler_state(self, x: State) -> EulerState:
        roll, pitch, yaw = quat_to_euler(x[6], x[7], x[8], x[9])
        droll, dpitch, dyaw = body_rates_to_euler_rates(roll, pitch, x[10], x[11], x[12])
        return new_record(EulerState, (x[0], x[1], x[2], x[3], x[4], x[5], roll, pitch, yaw, droll, dpitch, dyaw))

    def apply_jump(self, x: State, position_m: tuple, euler_rad: tuple) -> State:
        y = list(x)
        roll, pitch, yaw = quat_to_euler(x[6], x[7], x[8], x[9])
        for i in range(3):
            y[i] += position_m[i]
        y[6:10] = list(euler_to_quat(roll + euler_rad[0], pitch + euler_rad[1], yaw + euler_rad[2]))
        return y

    def rotor_speeds(self, x: State) -> list[float]:
        return list(x[13:19])

    def rotor_speeds_sq(self, x: State, omega_sq_cmd: list[float]) -> list[float]:
        """The squared rotor speeds of the state (the motors' lag included; the command is not used)."""
        return [w * w for w in x[13:19]]

    def quaternion(self, x: State) -> tuple[float, float, float, float]:
        """The attitude as a quaternion (w, x, y, z), body FLU -> world NWU (for an IMU, sim.imu)."""
        return x[6], x[7], x[8], x[9]


FIDELITIES = ("paper", "rigid_body")


def make_plant(fidelity: str, vehicle: VehicleParams) -> PaperPlant | RigidBodyPlant:
    if fidelity == "paper":
        return PaperPlant(vehicle)
    if fidelity == "rigid_body":
        return RigidBodyPlant(vehicle)
    raise ValueError(f"unknown plant fidelity {fidelity!r}; expected one of {FIDELITIES}")
