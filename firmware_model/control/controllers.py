"""The paper's altitude/attitude controllers as pure objects (no I/O).

Measurement: the paper's state s = (x, y, z, vx, vy, vz, phi, theta, psi, dphi, dtheta, dpsi) with Euler
angle rates, world z up (``hexlink.link.state.EulerState``). Output: U = (U1 [N], U2 [N], U3 [N], U4 [N m])
(docs/paper.md).

Every controller offers two ways to run:
- sampled: ``control(t, meas, sp, dt)``, the controller interface every law implements
  (``firmware_model.control.plugin``, docs/controllers.md), computes U from its internal state and then
  advances that state by one period dt (a flight controller at a fixed rate); ``update(meas, sp, dt,
  rotor_omega)`` is the same step with the rotor speed of eq (12) given as an argument;
- continuous: ``output(xc, meas, sp)`` and ``derivative(xc, meas, sp)`` with the controller state xc
  integrated by the caller together with the plant (the paper's Simulink model).
"""

from __future__ import annotations

from typing import Protocol

from firmware_model.control.gains import PidAxis, PidGains, SmcGains
from firmware_model.control.loader import is_plugin_spec, load_controller
from firmware_model.control.model import ModelConstants
from firmware_model.control.pid import PidLaw, pid_derivative, pid_errors, pid_output, pid_step
from firmware_model.control.plugin import WRENCH, AttitudeController, ContinuousTime, Setpoint, Wrench
from firmware_model.control.smc import SmcLaw, smc_wrench
from hexlink.link.airframe import Airframe
from hexlink.link.kinematics import wrap_pi
from hexlink.link.state import EulerState


class Controller(AttitudeController, ContinuousTime, Protocol):
    """The built-in laws: the controller interface (``firmware_model.control.plugin``), its continuous-time
    part, and ``update``, the sampled step with the rotor speed of eq (12) as an argument (tests, analysis)."""

    state: list[float]

    def update(self, meas: EulerState, sp: Setpoint, dt: float, rotor_omega: float = 0.0) -> Wrench: ...


class SlidingModeController:
    """Eqs (13)-(30) as corrected: s = e_dot + lambda e, U = u_eq + k_D s / (|s| + delta) (``smc_wrench``)."""

    name = "smc"
    commands = WRENCH
    rotor_feedback = True     # the control law keeps self.rotor_omega at eq (12) of the last command
    n_states = 0

    def __init__(self, gains: SmcGains, model: Airframe | ModelConstants):
        self.gains = gains
        self.model = model if isinstance(model, ModelConstants) else ModelConstants.from_airframe(model)
        self.law = SmcLaw.of(gains, self.model)
        self.state: list[float] = []
        self.rotor_omega = 0.0

    def reset(self) -> None:
        pass

    def output(self, xc: list[float], meas: EulerState, sp: Setpoint, rotor_omega: float = 0.0) -> Wrench:
        return smc_wrench(self.law, meas, sp, rotor_omega)

    def derivative(self, xc: list[float], meas: EulerState, sp: Setpoint) -> list[float]:
        return []

    def update(self, meas: EulerState, sp: Setpoint, dt: float, rotor_omega: float = 0.0) -> Wrench:
        return smc_wrench(self.law, meas, sp, rotor_omega)

    def control(self, t: float, state: EulerState, setpoint: Setpoint, dt: float) -> Wrench:
        return smc_wrench(self.law, state, setpoint, self.rotor_omega)

    def sliding_variables(self, meas: EulerState, sp: Setpoint) -> tuple[float, float, float, float]:
        """s per channel (z, roll, pitch, yaw), for analysis and tests."""
        g = self.gains
        return (
            sp.z_rate - meas.vz + g.z.lam * (sp.z - meas.z),
            sp.roll_rate - meas.droll + g.roll.lam * (sp.roll - meas.roll),
            sp.pitch_rate - meas.dpitch + g.pitch.lam * (sp.pitch - meas.pitch),
            sp.yaw_rate - meas.dyaw + g.yaw.lam * wrap_pi(sp.yaw - meas.yaw),
        )


class PidController:
    """Table 3 PIDs, parallel form with a filtered derivative (``firmware_model.control.pid``).

    State per axis (integral, x_f), both zero at start (Simulink's defaults): the derivative kick
    Kd N e(0) is part of the paper's result. Optional hover feed-forward m g / (cos phi cos theta) on
    U1 and conditional-integration anti-windup against each axis' output limits.
    """

    name = "pid"
    commands = WRENCH
    rotor_feedback = False
    n_states = 8

    def __init__(self, gains: PidGains, model: Airframe | ModelConstants):
        self.gains = gains
        self.model = model if isinstance(model, ModelConstants) else ModelConstants.from_airframe(model)
        self.axes: tuple[PidAxis, PidAxis, PidAxis, PidAxis] = (gains.z, gains.roll, gains.pitch, gains.yaw)
        self.law = PidLaw.of(gains, self.model, 0.0)
        self._dt = 0.0                      # the period self.law's filter decay was made for
        self.state = [0.0] * 8
        if gains.hover_feedforward:
            self.name = "pid_ff"

    def reset(self) -> None:
        self.state = [0.0] * 8

    @staticmethod
    def errors(meas: EulerState, sp: Setpoint) -> tuple[float, float, float, float]:
        return pid_errors(meas, sp)

    def output(self, xc: list[float], meas: EulerState, sp: Setpoint, rotor_omega: float = 0.0) -> Wrench:
        return pid_output(self.law, xc, meas, sp)

    def derivative(self, xc: list[float], meas: EulerState, sp: Setpoint) -> list[float]:
        return list(pid_derivative(self.law, xc, meas, sp))

    def update(self, meas: EulerState, sp: Setpoint, dt: float, rotor_omega: float = 0.0) -> Wrench:
        return self.control(0.0, meas, sp, dt)

    def control(self, t: float, state: EulerState, setpoint: Setpoint, dt: float) -> Wrench:
        if dt != self._dt:
            self.law, self._dt = PidLaw.of(self.gains, self.model, dt), dt
        u, xc = pid_step(self.law, state, setpoint, self.state, dt)
        self.state = list(xc)
        return u


def make_controller(kind: str, smc: SmcGains, pid: PidGains, model: Airframe) -> AttitudeController:
    """``smc``, ``pid``, or a plug-in ``package.module:Class`` built with the controller's airframe."""
    if kind == "smc":
        return SlidingModeController(smc, model)
    if kind == "pid":
        return PidController(pid, model)
    if is_plugin_spec(kind):
        return load_controller(kind, model)
    raise ValueError(f"unknown controller {kind!r}; expected 'smc', 'pid' or package.module:Class")
