"""A controller of your own for hexlink's hexacopter: cascaded PD loops on altitude and attitude.

Each axis is two proportional loops in a cascade: the position error asks for a rate, the rate error asks for
an acceleration, and the vehicle's nominal mass and inertia turn that into thrust and torques. A small
integrator on altitude takes out what the nominal model gets wrong (drag, a heavier vehicle).

Fly it from the repository root (docs/controllers.md):

    hexlink sitl --controller examples.my_controller:CascadedPD --reference z=5
"""

from __future__ import annotations

import math

from firmware_model.control.plugin import WRENCH, Airframe, EulerState, Setpoint, Wrench

MAX_CLIMB_MPS = 2.0          # the altitude loop asks for at most this vertical speed
MAX_VERTICAL_ACC = 0.5       # ... and at most this fraction of g up or down
Z_I_LIMIT = 0.2              # the integrator trims at most this fraction of hover thrust
Z_I_NEAR_M = 0.3             # ... and integrates only this close to the target altitude


def clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


class CascadedPD:
    name = "cascaded_pd"
    commands = WRENCH                       # control() returns U1..U4; the flight controller's mixer allocates it

    # gains [1/s]: outer loop (position -> rate), inner loop (rate -> acceleration)
    z_p, vz_p, z_i = 2.0, 6.0, 1.0
    angle_p, rate_p = 8.0, 30.0
    yaw_p, yaw_rate_p = 3.0, 10.0

    def __init__(self, airframe: Airframe):
        body = airframe.body
        self.mass, self.g = body.mass_kg, body.gravity_mps2
        self.ixx, self.iyy, self.izz = body.ixx_kgm2, body.iyy_kgm2, body.izz_kgm2
        self.arm = airframe.rotors.arm_length_m
        self.reset()

    def reset(self) -> None:
        self.z_integral = 0.0

    def control(self, t: float, state: EulerState, setpoint: Setpoint, dt: float) -> Wrench:
        # altitude: position error -> climb rate -> vertical acceleration -> thrust along the tilted body z
        z_err = setpoint.z - state.z
        vz_d = clamp(self.z_p * z_err, MAX_CLIMB_MPS) + setpoint.z_rate
        az = clamp(self.vz_p * (vz_d - state.vz), MAX_VERTICAL_ACC * self.g)
        if abs(z_err) < Z_I_NEAR_M:         # trim only near the target, so a climb does not wind it up
            self.z_integral = clamp(self.z_integral + self.z_i * z_err * dt, Z_I_LIMIT * self.g)
        tilt = max(0.5, math.cos(state.roll) * math.cos(state.pitch))
        u1 = self.mass * (self.g + az + self.z_integral) / tilt

        # attitude: angle error -> rate -> angular acceleration -> torque (U2, U3 act through the arm)
        roll_acc = self.rate_p * (self.angle_p * (setpoint.roll - state.roll) + setpoint.roll_rate - state.droll)
        pitch_acc = self.rate_p * (self.angle_p * (setpoint.pitch - state.pitch) + setpoint.pitch_rate - state.dpitch)
        yaw_err = math.remainder(setpoint.yaw - state.yaw, math.tau)
        yaw_acc = self.yaw_rate_p * (self.yaw_p * yaw_err + setpoint.yaw_rate - state.dyaw)
        return (u1, self.ixx * roll_acc / self.arm, self.iyy * pitch_acc / self.arm, self.izz * yaw_acc)
