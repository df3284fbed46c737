"""One controller tick, transport-free: sensor frame -> controller -> mixer -> rotor speeds -> PWM.

The flight-controller process, the in-process experiments and the tests all run this same code.
A sensor frame (``hexlink.link.state.SensorFrame``) is NWU position and velocity, ZYX Euler angles and FLU
body rates, as the link delivers it; the mixer and the PWM output use the controller's own airframe.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from firmware_model.control.mixer import Mixer
from firmware_model.control.model import euler_measurement
from firmware_model.control.plugin import COMMANDS, MOTORS, AttitudeController, Setpoint
from hexlink.link.airframe import Airframe, EscCurve
from hexlink.link.state import EulerState, SensorFrame, new_record


def measurement_from_frame(frame: SensorFrame | Sequence[float]) -> EulerState:
    """The paper's controller state as a record: body rates become Euler-angle rates (``euler_measurement``)."""
    return new_record(EulerState, euler_measurement(frame))


class ControlLaw:
    """A controller with the mixer and the ESC curve of the flight controller's vehicle model.

    ``controller`` may be replaced at any time (the autopilot's controller switch): the law reads, once per
    assignment, whether it commands a wrench or the motors and whether it wants the rotor-speed feedback.
    """

    def __init__(self, controller: AttitudeController, model: Airframe, ideal_actuator: bool = False,
                 limit_rotor_speed: bool = False):
        self.model = model
        omax = model.rotors.omega_max_radps if limit_rotor_speed else None
        self.mixer = Mixer(model.rotors, clip_low=not ideal_actuator, omega_max_radps=omax)
        self.esc = EscCurve.from_params(model.esc, model.rotors)
        self.rotor_omega = 0.0            # eq (12) of the last command, fed back to the SMC's u_eq
        self.controller = controller
        self.reset()

    @property
    def controller(self) -> AttitudeController:
        return self._controller

    @controller.setter
    def controller(self, ctrl: AttitudeController) -> None:
        commands = getattr(ctrl, "commands", None)
        if commands not in COMMANDS:
            raise ValueError(f"controller {getattr(ctrl, 'name', ctrl)!r}: commands must be one of {COMMANDS}, "
                             f"got {commands!r}")
        self._controller = ctrl
        self._control = ctrl.control      # bound once: the tick pays one call, no lookups through the object
        self._motors = commands == MOTORS
        self._feedback = bool(getattr(ctrl, "rotor_feedback", False))
        if self._feedback:
            ctrl.rotor_omega = self.rotor_omega

    def lose_motor(self, motor: int) -> None:
        """Motor ``motor`` (1..6) has failed: mix without it from the next tick (a real autopilot's motor-loss
        handling, once its detector has named the motor)."""
        self.mixer = self.mixer.without(motor)

    def reset(self) -> None:
        """As new: the controller's state cleared and no command given yet."""
        self._controller.reset()
        self.rotor_omega = 0.0
        if self._feedback:
            self._controller.rotor_omega = 0.0
        self.last_wrench = (0.0, 0.0, 0.0, 0.0)
        self.last_omega_sq: list[float] = [0.0] * 6

    @property
    def takes_thrust(self) -> bool:
        """Whether ``tick``'s ``thrust`` applies: the controller commands a wrench (not the motors)."""
        return not self._motors

    def tick(self, frame: SensorFrame, sp: Setpoint, dt: float, t: float = 0.0,
             thrust: float | None = None) -> list[float]:
        """Squared rotor speed commands for one sampled controller period; ``t`` is the frame's time [s].
        ``thrust`` [N], when given, replaces the controller's U1 (the pilot's collective in STABILIZE; the
        controller still runs, so its attitude outputs and its state carry on); a motors controller ignores it."""
        meas = measurement_from_frame(frame)
        out = self._control(t, meas, sp, dt)
        if self._motors:
            w2 = self._motor_commands(out)
            self.last_wrench = self.mixer.wrench(w2)
        else:
            if thrust is not None:
                out = (thrust, out[1], out[2], out[3])
            w2 = self.mixer.rotor_speed_sq(*out)
            self.last_wrench = out
        self.last_omega_sq = w2
        omega = self.rotor_omega = self.mixer.gyro_omega(w2)
        if self._feedback:
            self._controller.rotor_omega = omega
        return w2

    def _motor_commands(self, out: Sequence[float]) -> list[float]:
        w2 = list(out)
        if len(w2) != 6:
            raise ValueError(f"controller {self._controller.name!r} returned {len(w2)} motor commands, expected 6")
        return w2

    def pwm(self, omega_sq: list[float]) -> list[int]:
        """ESC pulse widths [us], rounded to whole microseconds as SERVO_OUTPUT_RAW carries them."""
        inv = self.esc.pwm_from_omega_sq
        return [int(math.floor(inv(w2) + 0.5)) for w2 in omega_sq]

    @staticmethod
    def motors_off(pwm_min_us: int = 1000) -> list[int]:
        return [pwm_min_us] * 6
