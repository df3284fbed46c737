"""One controller tick, transport-free: sensor frame -> controller -> mixer -> rotor speeds / PWM.

The flight-controller process, the in-process experiments and the tests all run this same code.
A sensor frame is (x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r): NWU position and velocity, ZYX
Euler angles and FLU body rates, as the simulator reports them (sim.plants).
"""

from __future__ import annotations

import math

from firmware_model.controllers import Controller, Setpoint
from firmware_model.mixer import Mixer
from sim.esc import EscCurve
from sim.kinematics import body_rates_to_euler_rates
from sim.params import VehicleParams


def measurement_from_frame(frame: tuple[float, ...] | list[float]) -> tuple[float, ...]:
    """The paper's controller state: body rates become Euler-angle rates."""
    droll, dpitch, dyaw = body_rates_to_euler_rates(frame[6], frame[7], frame[9], frame[10], frame[11])
    return (frame[0], frame[1], frame[2], frame[3], frame[4], frame[5], frame[6], frame[7], frame[8],
            droll, dpitch, dyaw)


class ControlLaw:
    """A controller with the mixer and the ESC curve of the flight controller's vehicle model."""

    def __init__(self, controller: Controller, model: VehicleParams, ideal_actuator: bool = False,
                 limit_rotor_speed: bool = False):
        self.controller = controller
        self.model = model
        omax = model.rotors.omega_max_radps if limit_rotor_speed else None
        self.mixer = Mixer(model.rotors, clip_low=not ideal_actuator, omega_max_radps=omax)
        self.esc = EscCurve.from_params(model.esc, model.rotors)
        self.rotor_omega = 0.0            # eq (12) of the last command, fed back to the SMC's u_eq
        self.last_wrench = (0.0, 0.0, 0.0, 0.0)
        self.last_omega_sq: list[float] = [0.0] * 6

    def tick(self, frame: tuple[float, ...], sp: Setpoint, dt: float) -> list[float]:
        """Squared rotor speed commands for one sampled controller period."""
        meas = measurement_from_frame(frame)
        u = self.controller.update(meas, sp, dt, self.rotor_omega)
        w2 = self.mixer.rotor_speed_sq(*u)
        self.last_wrench = u
        self.last_omega_sq = w2
        self.rotor_omega = self.mixer.gyro_omega(w2)
        return w2

    def pwm(self, omega_sq: list[float]) -> list[int]:
        """ESC pulse widths [us], rounded to whole microseconds as SERVO_OUTPUT_RAW carries them."""
        inv = self.esc.pwm_from_omega_sq
        return [int(math.floor(inv(w2) + 0.5)) for w2 in omega_sq]

    @staticmethod
    def motors_off(pwm_min_us: int = 1000) -> list[int]:
        return [pwm_min_us] * 6
