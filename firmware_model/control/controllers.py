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

import math
from typing import NamedTuple, Protocol

from firmware_model.control.gains import PidAxis, PidGains, SmcGains
from firmware_model.control.loader import is_plugin_spec, load_controller
from firmware_model.control.plugin import WRENCH, AttitudeController, ContinuousTime, Setpoint, Wrench
from hexlink.link.airframe import Airframe
from hexlink.link.kinematics import wrap_pi
from hexlink.link.state import EulerState

MIN_TILT_COSINE = 0.2  # cos(phi) cos(theta) floor in the thrust compensation (78 deg of tilt)


class Controller(AttitudeController, ContinuousTime, Protocol):
    """The built-in laws: the controller interface (``firmware_model.control.plugin``), its continuous-time
    part, and ``update``, the sampled step with the rotor speed of eq (12) as an argument (tests, analysis)."""

    state: list[float]

    def update(self, meas: EulerState, sp: Setpoint, dt: float, rotor_omega: float = 0.0) -> Wrench: ...


class ModelConstants(NamedTuple):
    """The controller's *model* of the vehicle (nominal, or the true mass in "SMC model m")."""

    m: float
    g: float
    ix: float
    iy: float
    iz: float
    l: float
    jr: float

    @classmethod
    def from_airframe(cls, v: Airframe) -> ModelConstants:
        return cls(v.body.mass_kg, v.body.gravity_mps2, v.body.ixx_kgm2, v.body.iyy_kgm2, v.body.izz_kgm2,
                   v.rotors.arm_length_m, v.rotors.rotor_inertia_kgm2)


def tilt_cosine(phi: float, theta: float) -> float:
    c = math.cos(phi) * math.cos(theta)
    return c if c > MIN_TILT_COSINE else MIN_TILT_COSINE


class SlidingModeController:
    """Eqs (13)-(30) as corrected: s = e_dot + lambda e, U = u_eq + k_D s / (|s| + delta)."""

    name = "smc"
    commands = WRENCH
    rotor_feedback = True     # the control law keeps self.rotor_omega at eq (12) of the last command
    n_states = 0

    def __init__(self, gains: SmcGains, model: Airframe | ModelConstants):
        self.gains = gains
        self.model = model if isinstance(model, ModelConstants) else ModelConstants.from_airframe(model)
        self.state: list[float] = []
        self.rotor_omega = 0.0

    def reset(self) -> None:
        pass

    def output(self, xc: list[float], meas: EulerState, sp: Setpoint, rotor_omega: float = 0.0) -> Wrench:
        m, g, ix, iy, iz, l, jr = self.model
        gz, gr, gp, gy = self.gains.z, self.gains.roll, self.gains.pitch, self.gains.yaw
        _, _, z, _, _, vz, phi, theta, psi, dphi, dtheta, dpsi = meas
        w = rotor_omega

        de = sp.z_rate - vz
        s = de + gz.lam * (sp.z - z)                                                      # eq (15)
        u1 = (sp.z_acc + g + gz.lam * de) * m / tilt_cosine(phi, theta) + gz.k_d * s / (abs(s) + gz.delta)  # (27)

        de = sp.roll_rate - dphi
        s = de + gr.lam * (sp.roll - phi)
        u2 = ((sp.roll_acc - (jr / ix) * dtheta * w - dtheta * dpsi * (iy - iz) / ix + gr.lam * de) * ix / l
              + gr.k_d * s / (abs(s) + gr.delta))                                          # eq (28), corr. 3

        de = sp.pitch_rate - dtheta
        s = de + gp.lam * (sp.pitch - theta)
        u3 = ((sp.pitch_acc + (jr / iy) * dphi * w - dphi * dpsi * (iz - ix) / iy + gp.lam * de) * iy / l
              + gp.k_d * s / (abs(s) + gp.delta))                                          # eq (29)

        de = sp.yaw_rate - dpsi
        s = de + gy.lam * wrap_pi(sp.yaw - psi)
        u4 = ((sp.yaw_acc - dphi * dtheta * (ix - iy) / iz + gy.lam * de) * iz
              + gy.k_d * s / (abs(s) + gy.delta))                                          # eq (30), corr. 6
        return (u1, u2, u3, u4)

    def derivative(self, xc: list[float], meas: EulerState, sp: Setpoint) -> list[float]:
        return []

    def update(self, meas: EulerState, sp: Setpoint, dt: float, rotor_omega: float = 0.0) -> Wrench:
        return self.output(self.state, meas, sp, rotor_omega)

    def control(self, t: float, state: EulerState, setpoint: Setpoint, dt: float) -> Wrench:
        return self.output(self.state, state, setpoint, self.rotor_omega)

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
    """Table 3 PIDs, parallel form with a filtered derivative (Simulink's PID block):

        U = Kp e + Ki int(e) + Kd N (e - x_f),   x_f' = N (e - x_f)      i.e. Kd N s / (s + N)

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
        self.state = [0.0] * 8
        if gains.hover_feedforward:
            self.name = "pid_ff"

    def reset(self) -> None:
        self.state = [0.0] * 8

    @staticmethod
    def errors(meas: EulerState, sp: Setpoint) -> tuple[float, float, float, float]:
        return (sp.z - meas.z, sp.roll - meas.roll, sp.pitch - meas.pitch, wrap_pi(sp.yaw - meas.yaw))

    def _raw(self, xc: list[float], e: tuple[float, ...], meas: EulerState) -> list[float]:
        out = []
        for i, (g, err) in enumerate(zip(self.axes, e)):
            out.append(g.kp * err + g.ki * xc[2 * i] + g.kd * g.n * (err - xc[2 * i + 1]))
        if self.gains.hover_feedforward:
            out[0] += self.model.m * self.model.g / tilt_cosine(meas.roll, meas.pitch)
        return out

    def output(self, xc: list[float], meas: EulerState, sp: Setpoint, rotor_omega: float = 0.0) -> Wrench:
        out = self._raw(xc, self.errors(meas, sp), meas)
        if self.gains.anti_windup:
            for i, g in enumerate(self.axes):
                out[i] = min(max(out[i], g.output_min), g.output_max)
        return (out[0], out[1], out[2], out[3])

    def _integrating(self, raw: list[float], e: tuple[float, ...]) -> list[bool]:
        if not self.gains.anti_windup:
            return [True] * 4
        flags = []
        for g, u, err in zip(self.axes, raw, e):
            flags.append(not ((u >= g.output_max and err > 0) or (u <= g.output_min and err < 0)))
        return flags

    def derivative(self, xc: list[float], meas: EulerState, sp: Setpoint) -> list[float]:
        e = self.errors(meas, sp)
        integrate = self._integrating(self._raw(xc, e, meas), e)
        d = []
        for i, (g, err) in enumerate(zip(self.axes, e)):
            d.append(err if integrate[i] else 0.0)
            d.append(g.n * (err - xc[2 * i + 1]))
        return d

    def update(self, meas: EulerState, sp: Setpoint, dt: float, rotor_omega: float = 0.0) -> Wrench:
        return self.control(0.0, meas, sp, dt)

    def control(self, t: float, state: EulerState, setpoint: Setpoint, dt: float) -> Wrench:
        xc = self.state
        e = self.errors(state, setpoint)
        raw = self._raw(xc, e, state)
        u = self.output(xc, state, setpoint)
        integrate = self._integrating(raw, e)
        for i, (g, err) in enumerate(zip(self.axes, e)):
            if integrate[i]:
                xc[2 * i] += err * dt
            # Exact (zero-order-hold) discretisation of x_f' = N (e - x_f): stable for any N dt.
            xc[2 * i + 1] += (1.0 - math.exp(-g.n * dt)) * (err - xc[2 * i + 1])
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
