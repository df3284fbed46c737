"""Bumpless changes of the built-in controller in flight (docs/autopilot.md, "Switching controller in flight"): a
cross-fade from the old law's wrench to the new one's (``BlendedController``), and a PID that takes over where the
thrust in force was (``preload_pid``)."""

from __future__ import annotations

import math

from firmware_model.control.controllers import Controller, PidController
from firmware_model.control.plugin import WRENCH, Setpoint, Wrench
from hexlink.link.state import EulerState


class BlendedController:
    """Cross-fade from one built-in controller to another over ``steps`` ticks: bumpless by construction (the
    first tick's output is the old controller's, the wrench then moves linearly to the new one's)."""

    commands = WRENCH
    rotor_feedback = True             # passed on to both laws' ``update``

    def __init__(self, old: Controller, new: Controller, steps: int):
        self.old, self.new = old, new
        self.steps = max(1, steps)
        self.k = 0
        self.name = new.name
        self.n_states = new.n_states
        self.rotor_omega = 0.0

    @property
    def done(self) -> bool:
        return self.k >= self.steps

    def control(self, t: float, state: EulerState, setpoint: Setpoint, dt: float) -> Wrench:
        a = self.old.update(state, setpoint, dt, self.rotor_omega)
        b = self.new.update(state, setpoint, dt, self.rotor_omega)
        w = min(1.0, self.k / self.steps)
        self.k += 1
        return tuple((1.0 - w) * x + w * y for x, y in zip(a, b))

    def reset(self) -> None:
        self.old.reset()
        self.new.reset()


def preload_pid(pid: PidController, wrench: tuple[float, ...], meas: EulerState, sp: Setpoint) -> None:
    """Set the PID's integrators so its output now equals ``wrench`` (and its derivative filters so the
    derivative term starts at 0): the PID takes over where the other controller was."""
    e = pid.errors(meas, sp)
    ff = pid.model.m * pid.model.g / max(1e-3, math.cos(meas.roll) * math.cos(meas.pitch)) \
        if pid.gains.hover_feedforward else 0.0
    for i, (g, err) in enumerate(zip(pid.axes, e)):
        pid.state[2 * i + 1] = err
        if g.ki > 0:
            pid.state[2 * i] = (wrench[i] - g.kp * err - (ff if i == 0 else 0.0)) / g.ki
