"""One controller tick, transport-free: sensor frame -> controller -> mixer -> rotor speeds -> PWM.

The flight-controller process, the in-process experiments and the tests all run this same code.
A sensor frame (``hexlink.link.state.SensorFrame``) is NWU position and velocity, ZYX Euler angles and FLU
body rates, as the link delivers it; the mixer and the PWM output use the controller's own airframe.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from firmware_model.control.controllers import Controller, Setpoint
from firmware_model.control.mixer import Mixer
from hexlink.link.airframe import Airframe, EscCurve
from hexlink.link.kinematics import body_rates_to_euler_rates
from hexlink.link.state import EulerState, SensorFrame, new_record


def measurement_from_frame(frame: SensorFrame | Sequence[float]) -> EulerState:
    """The paper's controller state: body rates become Euler-angle rates."""
    x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r = frame
    droll, dpitch, dyaw = body_rates_to_euler_rates(roll, pitch, p, q, r)
    return new_record(EulerState, (x, y, z, vx, vy, vz, roll, pitch, yaw, droll, dpitch, dyaw))


class ControlLaw:
    """A controller with the mixer and the ESC curve of the flight controller's vehicle model."""

    def __init__(self, controller: Controller, model: Airframe, ideal_actuator: bool = False,
                 limit_rotor_speed: bool = False):
        self.controller = controller
        self.model = model
        omax = model.rotors.omega_max_radps if limit_rotor_speed else None
        self.mixer = Mixer(model.rotors, clip_low=not ideal_actuator, omega_max_radps=omax)
        self.esc = EscCurve.from_params(model.esc, model.rotors)
        self.reset()

    def reset(self) -> None:
        """As new: the controller's state cleared and no command given yet."""
        self.controller.reset()
        self.rotor_omega = 0.0            # eq (12) of the last command, fed back to the SMC's u_eq
        self.last_wrench = (0.0, 0.0, 0.0, 0.0)
        self.last_omega_sq: list[float] = [0.0] * 6

    def tick(self, frame: SensorFrame, sp: Setpoint, dt: float) -> list[float]:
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
