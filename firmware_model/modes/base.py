"""What every flight mode is, after ArduCopter's ``Mode`` base class: a number and a name, a few yes/no answers the
autopilot asks of the mode in force, what entering it does, and its setpoint each tick.

A mode object belongs to one autopilot, its host (``ModeHost``), and lives as long as it does, so a mode's own state
(RTL's phase) stays across mode changes. It flies only through the host: the host owns the vehicle's state (the
targets, the z reference, the landed state) and the shared steps (the z profile, the position loop, the sticks'
vertical and yaw); the mode chooses among them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, ClassVar, Protocol

from firmware_model.control.plugin import Setpoint
from firmware_model.pilot import Sticks, lean_angles
from firmware_model.settings import FlightSettings
from hexlink.link.state import SensorFrame

if TYPE_CHECKING:
    from firmware_model.mission_runner import MissionRunner
    from firmware_model.params import ParamStore


class ModeHost(Protocol):
    """The autopilot as a mode sees it (``firmware_model.autopilot.Autopilot``)."""

    settings: FlightSettings
    period_s: float                       # the controller tick [s]
    target: list[float]                   # x, y, z NWU the vehicle flies to
    z_ref: float                          # the z reference and its rate, on the z profile
    z_rate_ref: float
    yaw_target: float                     # the yaw reference [rad]
    armed_yaw: float                      # the heading the vehicle was armed at [rad]
    t: float                              # simulation time of the last frame [s]
    frame: SensorFrame | None             # the last sensor frame
    params: ParamStore
    mission: MissionRunner                # the MISSION plan and where AUTO is in it
    home_offset: tuple[float, float, float]   # home (NWU from where the vehicle started): RTL's destination

    def start_from(self, f: SensorFrame, z_target: float) -> None:
        """Targets where the vehicle is (z: ``z_target``), the z reference at its altitude and climb rate."""
        ...

    def z_to_target(self, f: SensorFrame, up: float | None = None, down: float | None = None) -> None:
        """One tick of the z reference towards the target's z on the trapezoidal profile (``up``, ``down``: climb
        and descent rates instead of WPNAV_SPEED_UP / _DN)."""
        ...

    def descend(self, f: SensorFrame) -> None:
        """One tick of the z reference down at LAND_SPEED (landing: touchdown ends it)."""
        ...

    def pilot_vertical(self, sticks: Sticks, f: SensorFrame) -> float:
        """One tick of the sticks' yaw and vertical (collective or climb rate); returns the yaw rate [rad/s]."""
        ...

    def position_loop(self, f: SensorFrame, velocity: tuple[float, float] | None = None,
                      speed: float | None = None, accel: tuple[float, float] | None = None) -> tuple[float, float]:
        """Roll and pitch [rad] that fly to the target, ``velocity`` (NWU, m/s) and ``accel`` (m/s^2) fed forward,
        at up to ``speed`` (m/s; None: WPNAV_SPEED)."""
        ...

    def flying(self) -> bool:
        """Armed and off the ground."""
        ...

    def start_takeoff(self, f: SensorFrame, z_target: float) -> None:
        """Armed on the ground: climb from where the vehicle is to ``z_target`` (a takeoff)."""
        ...

    def rtl_destination(self, f: SensorFrame) -> tuple[float, float, float]:
        """Where RTL from here returns (home or a rally point) and the altitude it flies there at."""
        ...

    def set_home(self, x: float, y: float, z: float) -> object:
        """DO_SET_HOME: home at (x, y, z) now (refused too far from the origin); the autopilot's Result."""
        ...

    def set_home_here(self) -> object:
        """DO_SET_HOME p1 1: home where the vehicle is; the autopilot's Result."""
        ...

    def setpoint_for(self, roll: float, pitch: float, yaw_rate: float = 0.0) -> Setpoint:
        """This tick's setpoint: the z reference, the yaw target, these lean angles and yaw rate."""
        ...

    def notify(self, severity: int, text: str) -> None: ...


class FlightMode:
    """One flight mode. Subclasses set the class attributes and override what differs; the defaults are a mode the
    sticks do not fly that holds its altitude and stays level."""

    number: ClassVar[int]                 # ArduCopter's custom_mode number
    name: ClassVar[str]                   # ArduCopter's name for it
    armable: ClassVar[bool] = False       # it may be armed in (ArduCopter's allows_arming)
    pilot_flown: ClassVar[bool] = False   # the sticks fly it; elsewhere they are ignored
    manual_throttle: ClassVar[bool] = False  # the throttle stick is the collective thrust (has_manual_throttle)
    holds_xy: ClassVar[bool] = False      # the position loop holds x/y; else the lean angles are the sticks' or level
    guided: ClassVar[bool] = False        # a ground station flies it: NAV_TAKEOFF, position targets, GUIDED_ENABLED
    lands_by_itself: ClassVar[bool] = False  # it ends the flight by itself (home or down): the GCS failsafe leaves it
    takes_off_itself: ClassVar[bool] = False  # armed on the ground, it may lift off by itself (``ground_takeoff``)

    def __init__(self, host: ModeHost):
        self.host = host

    def enter(self, f: SensorFrame) -> None:
        """Entering the mode with a sensor frame (ArduCopter's init): by default the targets are where the vehicle is,
        on the ground or above."""
        self.host.start_from(f, max(f.z, 0.0))

    def setpoint(self, f: SensorFrame, sticks: Sticks | None) -> Setpoint:
        """This tick's setpoint (ArduCopter's run), in the air; ``sticks`` only in a mode the sticks fly, once pilot
        input arrived. The vertical first (z reference, yaw), then the horizontal (lean angles)."""
        yaw_rate = self.vertical(f, sticks)
        roll, pitch = self.horizontal(f, sticks)
        return self.host.setpoint_for(roll, pitch, yaw_rate)

    def vertical(self, f: SensorFrame, sticks: Sticks | None) -> float:
        """The z reference's tick and the yaw rate: the sticks', else to the target's altitude without turning."""
        if sticks is not None:
            return self.host.pilot_vertical(sticks, f)
        self.host.z_to_target(f)
        return 0.0

    def horizontal(self, f: SensorFrame, sticks: Sticks | None) -> tuple[float, float]:
        """Roll and pitch [rad]: the position loop if the mode holds x/y, else the sticks' lean angles or level."""
        if self.holds_xy:
            return self.host.position_loop(f)
        if sticks is not None:
            return lean_angles(sticks, math.radians(self.host.settings.angle_max_deg))
        return 0.0, 0.0

    def refuses_entry(self, armed_on_ground: bool) -> bool:
        """The mode cannot be entered now (ArduCopter's init failing); it says why itself, if more than that."""
        return False

    def exit(self) -> None:
        """Leaving the mode (ArduCopter's exit)."""

    def ground_takeoff(self, f: SensorFrame) -> bool:
        """Armed on the ground (a mode that ``takes_off_itself``): whether it lifts off now (it starts the takeoff)."""
        return False

    def is_landing(self) -> bool:
        """Descending to land now: a battery failsafe lets the landing go on."""
        return False

    def disarms_on_ground(self) -> bool:
        """Armed on the ground in this mode, the vehicle disarms at once (the landing is complete)."""
        return False
