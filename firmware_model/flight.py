"""The flight controller's per-frame core, transport-free: sensor frame in, six PWMs out.

The controller process, the in-process experiments (``hexlink.flight.closed_loop`` in wire mode)
and the tests run this same object, so a SITL flight and an in-process flight compute identical numbers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

from firmware_model.battery import BatteryMonitor
from firmware_model.control.control_law import ControlLaw
from firmware_model.control.controllers import make_controller
from firmware_model.control.gains import ControllerPreset, PidGains, SmcGains, load_preset
from firmware_model.control.loader import is_plugin_spec, parse_spec
from firmware_model.control.plugin import AttitudeController
from firmware_model.interface import Landed, Mode, Result, Status
from firmware_model.mission.items import PlanItem
from firmware_model.reference import Reference
from hexlink.link.airframe import Airframe
from hexlink.link.state import BatteryReport, SensorFrame


@dataclass(frozen=True)
class ControllerChoice:
    kind: str = "smc"                    # smc | pid | a plug-in package.module:Class (docs/controllers.md)
    preset: str = "default"              # firmware_model/data/controllers.toml
    feedforward: bool | None = None      # PID hover feed-forward: None keeps the preset's
    ideal_actuator: bool = False         # mix without clipping omega^2 at 0 (a diagnostic, not flyable)
    gains: SmcGains | PidGains | None = None   # the built-in law's own gains instead of the preset's

    def __post_init__(self) -> None:
        if self.gains is not None:
            wanted = {"smc": SmcGains, "pid": PidGains}.get(self.kind)
            if wanted is None or not isinstance(self.gains, wanted):
                raise ValueError(f"gains {type(self.gains).__name__} do not fit controller {self.kind!r} (smc takes "
                                 "SmcGains, pid PidGains, a plug-in its own)")
        if self.kind in ("smc", "pid"):
            return
        if not is_plugin_spec(self.kind):
            raise ValueError(f"unknown controller {self.kind!r}; expected 'smc', 'pid' or package.module:Class")
        parse_spec(self.kind)               # the syntax now; the import when the controller is built

    @property
    def plugin(self) -> bool:
        return self.kind not in ("smc", "pid")


def build_controller(choice: ControllerChoice, model: Airframe,
                     preset: ControllerPreset | None = None) -> AttitudeController:
    """The choice's controller; ``preset`` is ``choice.preset`` already loaded (a caller building many)."""
    preset = preset or load_preset(choice.preset)
    smc = choice.gains if isinstance(choice.gains, SmcGains) else preset.smc
    pid = choice.gains if isinstance(choice.gains, PidGains) else preset.pid
    if choice.feedforward is not None and choice.feedforward != pid.hover_feedforward:
        pid = replace(pid, hover_feedforward=choice.feedforward)
    return make_controller(choice.kind, smc, pid, model)


def build_law(choice: ControllerChoice, model: Airframe, preset: ControllerPreset | None = None) -> ControlLaw:
    return ControlLaw(build_controller(choice, model, preset), model, ideal_actuator=choice.ideal_actuator)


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

    def step(self, t_us: int, frame: SensorFrame) -> list[int]:
        """One controller period with the sensor frame of simulation time ``t_us``."""
        self.ticks += 1
        if self.reference is None:
            return self._off
        t = frame_time_s(t_us)
        return self.law.pwm(self.law.tick(frame, self.reference.at(t), self.period_s, t))


class ScriptedFlight:
    """A FlightCore seen by ground stations (``firmware_model.interface.FlightSoftware``): telemetry and
    parameters work, commands are refused (the scripted reference is flying, armed, in GUIDED, from
    start-up)."""

    crashes = 0                   # a scripted flight has no crash check (it flies the reference whatever happens)

    REFUSAL = "Scripted reference flight: commands are off"

    def __init__(self, core: FlightCore, wall_clock=time.monotonic, battery: BatteryMonitor | None = None):
        """``battery``: the pack's monitor, for telemetry only (a scripted flight has no failsafes)."""
        self.core = core
        self.battery = battery
        self.wall = wall_clock
        self.frame: SensorFrame | None = None
        self.t = 0.0
        self.pwm: tuple[int, ...] = tuple(core.law.motors_off(int(core.law.model.esc.pwm_min_us)))
        self.last_frame_wall: float | None = None
        self._messages: list[tuple[int, str]] = []
        self._changed = False
        self.hardware_failsafe = ""
        self.sim_timeout_s = 0.5

    def step(self, t_us: int, frame: SensorFrame, received_wall: float | None = None) -> list[int]:
        self.frame, self.t = frame, t_us / 1e6
        self.last_frame_wall = self.wall() if received_wall is None else received_wall
        pwm = self.core.step(t_us, frame)
        self.pwm = tuple(pwm)
        return pwm

    def sensor_gap(self, age_s: float) -> list[int] | None:
        return None                       # a scripted flight flies on whatever frame it has

    def simulator_reset(self) -> None:
        self.core.law.reset()
        self.core.ticks = 0

    def hardware_fault(self, severity: int, text: str) -> None:
        self.notify(severity, text)
        self.hardware_failsafe = text if severity <= 2 else ""
        self._changed = True

    def battery_report(self, t_us: int, report: BatteryReport) -> None:
        if self.battery is not None:
            self.battery.update(t_us / 1e6, report)

    def status(self) -> Status:
        ok = self.last_frame_wall is not None and self.wall() - self.last_frame_wall <= self.sim_timeout_s
        sp = self.core.reference.at(self.t) if self.core.reference else None
        flying = self.frame is not None and self.frame.z > 0.2
        return Status(self.core.armed, Mode.GUIDED, Landed.IN_AIR if flying else Landed.ON_GROUND, self.frame,
                      self.t, self.pwm, ok, False, self.core.law.controller.name,
                      (0.0, 0.0, sp.z if sp else 0.0), "motors" if self.hardware_failsafe else "",
                      self.battery.state(self.t) if self.battery is not None else None)

    def _refuse(self) -> Result:
        self.notify(4, self.REFUSAL)
        return Result("denied", self.REFUSAL)

    def arm(self, force: bool = False) -> Result:
        return self._refuse()

    def run_prearm_checks(self) -> Result:
        return self._refuse()

    def disarm(self, force: bool = False) -> Result:
        return self._refuse()

    def set_mode(self, number: int) -> Result:
        return self._refuse()

    def takeoff(self, alt_m: float) -> Result:
        return self._refuse()

    def land(self) -> Result:
        return self._refuse()

    def rtl(self) -> Result:
        return self._refuse()

    def set_position_target(self, x: float | None, y: float | None, z: float | None) -> Result:
        return self._refuse()

    def set_plan(self, mission_type: int, items: tuple[PlanItem, ...]) -> None:
        pass                              # kept by the mission protocol for downloads; nothing here flies a plan

    def set_mission_current(self, seq: int) -> Result:
        return self._refuse()

    def start_mission(self, first: int = 0, last: int = 0) -> Result:
        return self._refuse()             # no AUTO: the script flies

    def drain_reached(self) -> list[int]:
        return []

    def set_home(self, x: float, y: float, z: float) -> Result:
        return self._refuse()

    def set_home_here(self) -> Result:
        return self._refuse()

    def guided_item(self, item: PlanItem) -> Result:
        return self._refuse()

    def change_alt(self, z: float) -> Result:
        return self._refuse()

    def fence_enable(self, on: bool | int) -> Result:
        return self._refuse()

    def gcs_lost(self) -> None:
        pass                              # nothing to fail safe to: the script flies on

    def gcs_back(self) -> None:
        pass

    def rc_input(self, pwm: tuple[int, int, int, int]) -> None:
        pass                              # the script flies, not the sticks

    def rc_check(self) -> None:
        pass

    def notify(self, severity: int, text: str) -> None:
        self._messages.append((severity, text))

    def drain_messages(self) -> list[tuple[int, str]]:
        out, self._messages = self._messages, []
        return out

    @property
    def changed(self) -> bool:
        return self._changed

    def take_changed(self) -> bool:
        changed, self._changed = self._changed, False
        return changed
