"""The flight controller's per-frame core, transport-free: sensor frame in, six PWMs out.

The controller process, the in-process experiments (``hexlink.experiments.closed_loop`` in wire mode)
and the tests run this same object, so a SITL flight and an in-process flight compute identical numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
