"""The flight controller's per-frame core, transport-free: sensor frame in, six PWMs out.

The controller process, the in-process experiments (``hexlink.experiments.closed_loop`` in wire mode)
and the tests run this same object, so a SITL flight and an in-process flight compute identical numbers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

from firmware_model.autopilot import Landed, Mode, Result, Status
from firmware_model.control_law import ControlLaw
from firmware_model.controllers import Controller, make_controller
from firmware_model.gains import load_preset
from firmware_model.reference import Reference
from sim.params import VehicleParams


@dataclass(frozen=True)
class ControllerChoice:
    kind: str = "smc"                    # smc | pid
    preset: str = "default"              # firmware_model/data/controllers.toml
    feedforward: bool | None = None      # PID hover feed-forward: None keeps the preset's
    ideal_actuator: bool = False         # mix without clipping omega^2 at 0 (a diagnostic, not flyable)

    def __post_init__(self) -> None:
        if self.kind not in ("smc", "pid"):
            raise ValueError(f"unknown controller {self.kind!r}; expected 'smc' or 'pid'")


def build_controller(choice: ControllerChoice, model: VehicleParams) -> Controller:
    preset = load_preset(choice.preset)
    pid = preset.pid
    if choice.feedforward is not None and choice.feedforward != pid.hover_feedforward:
        pid = replace(pid, hover_feedforward=choice.feedforward)
    return make_controller(choice.kind, preset.smc, pid, model)


def build_law(choice: ControllerChoice, model: VehicleParams) -> ControlLaw:
    return ControlLaw(build_controller(choice, model), model, ideal_actuator=choice.ideal_actuator)


def frame_time_s(t_us: int) -> float:
    return t_us / 1e6


class FlightCore:
    """Flies a scripted reference from start-up; with none, the motors stay stopped (disarmed)."""

    def __init__(self, law: ControlLaw, rate_hz: float, reference: Reference | None = None):
        self.law = law
        self.period_s = 1.0 / rate_hz
        self.reference = reference
        self.ticks = 0
        self._off = law.motors_off(int(law.model.esc.pwm_min_us))

    @property
    def armed(self) -> bool:
        return self.reference is not None

    def step(self, t_us: int, frame: tuple[float, ...]) -> list[int]:
        """One controller period with the sensor frame of simulation time ``t_us``."""
        self.ticks += 1
        if self.reference is None:
            return self._off
        sp = self.reference.at(frame_time_s(t_us))
        return self.law.pwm(self.law.tick(frame, sp, self.period_s))


class ScriptedFlight:
    """A FlightCore seen by ground stations: telemetry and parameters work, commands are refused (the
    scripted reference is flying, armed, in GUIDED, from start-up)."""

    REFUSAL = "Scripted reference flight: commands are off"

    def __init__(self, core: FlightCore, wall_clock=time.monotonic):
        self.core = core
        self.wall = wall_clock
        self.frame: tuple[float, ...] | None = None
        self.t = 0.0
        self.pwm: tuple[int, ...] = tuple(core.law.motors_off(int(core.law.model.esc.pwm_min_us)))
        self.last_frame_wall: float | None = None
        self.messages: list[tuple[int, str]] = []
        self.changed = False
        self.sim_timeout_s = 0.5

    def step(self, t_us: int, frame: tuple[float, ...], received_wall: float | None = None) -> list[int]:
        self.frame, self.t = frame, t_us / 1e6
        self.last_frame_wall = self.wall() if received_wall is None else received_wall
        pwm = self.core.step(t_us, frame)
        self.pwm = tuple(pwm)
        return pwm

    def status(self):
        ok = self.last_frame_wall is not None and self.wall() - self.last_frame_wall <= self.sim_timeout_s
        sp = self.core.reference.at(self.t) if self.core.reference else None
        flying = self.frame is not None and self.frame[2] > 0.2
        return Status(self.core.armed, Mode.GUIDED, Landed.IN_AIR if flying else Landed.ON_GROUND, self.frame,
                      self.t, self.pwm, ok, False, self.core.law.controller.name,
                      (0.0, 0.0, sp.z if sp else 0.0))

    def _refuse(self):
        self.messages.append((4, self.REFUSAL))
        return Result("denied", self.REFUSAL)

    def arm(self, force: bool = False):
        return self._refuse()

    def disarm(self, force: bool = False):
        return self._refuse()

    def set_mode(self, number: int):
        return self._refuse()

    def takeoff(self, alt_m: float):
        return self._refuse()

    def land(self):
        return self._refuse()

    def rtl(self):
        return self._refuse()

    def set_position_target(self, x, y, z):
        return self._refuse()

    def drain_messages(self) -> list[tuple[int, str]]:
        out, self.messages = self.messages, []
        return out
