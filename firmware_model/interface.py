"""What the rest of the flight controller sees of its flight software: the modes (``Mode``, built from the mode
registry in ``firmware_model.modes``), the landed states, the result of a command, the status record, and
``FlightSoftware``, the interface the controller process and the ground-station server drive.

Two classes implement it: ``firmware_model.autopilot.Autopilot`` (the ArduCopter-compatible autopilot) and
``firmware_model.flight.ScriptedFlight`` (a reference flown from start-up, refusing commands).
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple, Protocol

from firmware_model.estimator.readings import GpsReading
from firmware_model.mission.items import PlanItem
from firmware_model.modes import Mode
from hexlink.link.state import BatteryReport, SensorFrame


class Landed(IntEnum):           # MAV_LANDED_STATE
    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Result(NamedTuple):
    result: str                # accepted | failed | denied | unsupported | temporarily_rejected
    text: str = ""


ACCEPTED = Result("accepted")
RC_NONE, RC_OK, RC_LOST = 0, 1, 2        # pilot input: never seen, arriving, lost (Status.rc)


class BatteryState(NamedTuple):
    """The flight pack as the controller's monitor knows it (``firmware_model.battery``)."""
    voltage_v: float
    current_a: float | None             # None: not measured
    consumed_mah: float | None
    remaining_pct: int | None
    failsafe: int                       # 0 none, 1 low, 2 critical
    healthy: bool                       # reports arriving and no failsafe


class FenceState(NamedTuple):
    """The geofence as FENCE_STATUS reports it."""
    breached: bool
    breach_count: int
    breach_type: int                    # FENCE_BREACH: 0 none, 1 minimum altitude, 2 maximum altitude, 3 boundary
    breach_time_s: float                # simulation time of the last breach (0: never)


class Status(NamedTuple):
    armed: bool
    mode: Mode
    landed: Landed
    frame: SensorFrame | None           # NWU / FLU sensor frame last used
    t_s: float                          # its simulation time
    pwm: tuple[int, ...]
    sim_link_ok: bool
    prearm_ok: bool
    controller: str
    target: tuple[float, float, float]  # x, y, z (NWU) the vehicle is flying to
    failsafe: str = ""                  # the failsafe in force ("" none): ground stations see MAV_STATE_CRITICAL
    rc: int = RC_NONE                   # pilot input (SYS_STATUS's RC receiver bit)
    rc_pwm: tuple[int, ...] = ()        # the sticks in use: roll, pitch, throttle, yaw [us] (RC_CHANNELS)
    battery: BatteryState | None = None  # None: the pack is unknown (no monitor, or no reports from the simulator)
    mission_seq: int = 0                # the mission item AUTO flies or will fly first (MISSION_CURRENT.seq)
    fence: FenceState | None = None     # None: no fence enabled
    home: tuple[float, float, float] = (0.0, 0.0, 0.0)   # home, NWU metres from the origin (DO_SET_HOME moves it)
    ekf: tuple[int, float, float, float, float, float] | None = None   # --sensors raw: EKF_STATUS_REPORT's fields
    gps: GpsReading | None = None       # --sensors raw: the last GPS solution (GPS_RAW_INT)


class FlightSoftware(Protocol):
    """The flight software as the controller process and the GCS server use it. Commands return a Result and
    never raise on a bad value; messages for ground stations (MAV_SEVERITY, text) queue until drained."""

    # --- the sim link (the controller process) -------------------------------------------------------
    crashes: int                  # how often the crash check disarmed the vehicle

    def step(self, t_us: int, frame: SensorFrame, received_wall: float | None = None) -> list[int]:
        """One controller tick with the sensor frame of simulation time ``t_us``: six PWMs [us]."""
        ...

    def sensor_gap(self, age_s: float) -> list[int] | None:
        """Realtime, no new frame for ``age_s``: PWMs to send instead of a tick, or None to tick as usual."""
        ...

    def simulator_reset(self) -> None:
        """Simulation time went backwards: start afresh (controller state cleared, disarmed)."""
        ...

    def hardware_fault(self, severity: int, text: str) -> None:
        """The simulated hardware reported a fault (or its end): passed on to ground stations."""
        ...

    def battery_report(self, t_us: int, report: BatteryReport) -> None:
        """The pack's monitor reported (a BATTERY_STATUS in the datagram of the frame of time ``t_us``)."""
        ...

    # --- ground stations (the GCS server) ------------------------------------------------------------
    def status(self) -> Status: ...
    def arm(self, force: bool = False) -> Result: ...

    def run_prearm_checks(self) -> Result:
        """MAV_CMD_RUN_PREARM_CHECKS: the pre-arm checks' warnings and failure as messages, without arming."""
        ...

    def disarm(self, force: bool = False) -> Result: ...
    def set_mode(self, number: int) -> Result: ...
    def takeoff(self, alt_m: float) -> Result: ...
    def land(self) -> Result: ...
    def rtl(self) -> Result: ...
    def set_position_target(self, x: float | None, y: float | None, z: float | None) -> Result: ...
    def gcs_lost(self) -> None: ...
    def gcs_back(self) -> None: ...

    # --- plans (firmware_model.mission) ---------------------------------------------------------------
    def set_plan(self, mission_type: int, items: tuple[PlanItem, ...]) -> None:
        """A whole, checked plan of ``mission_type`` (MISSION, FENCE, RALLY) is now the one in use: an upload
        completed, a clear (no items), or the stored plan at start. MISSION's item 0 is home."""
        ...

    def set_mission_current(self, seq: int) -> Result:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: the item AUTO flies next (now, if in AUTO)."""
        ...

    def start_mission(self, first: int = 0, last: int = 0) -> Result:
        """MAV_CMD_MISSION_START: AUTO from item ``first`` (0: the current one), as ArduCopter starts it."""
        ...

    def drain_reached(self) -> list[int]:
        """The mission items reached since the last call (MISSION_ITEM_REACHED), in order."""
        ...

    def set_home(self, x: float, y: float, z: float) -> Result:
        """MAV_CMD_DO_SET_HOME with a location: home there (NWU metres from the origin)."""
        ...

    def set_home_here(self) -> Result:
        """MAV_CMD_DO_SET_HOME p1 1: home where the vehicle is."""
        ...

    def guided_item(self, item: PlanItem) -> Result:
        """MISSION_ITEM(_INT) with current 2: a GUIDED destination (NAV_WAYPOINT), as ArduCopter's do_guided."""
        ...

    def change_alt(self, z: float) -> Result:
        """MISSION_ITEM(_INT) with current 3: only the altitude of the GUIDED target changes."""
        ...

    def fence_enable(self, on: bool | int) -> Result:
        """MAV_CMD_DO_FENCE_ENABLE: the geofence on (1) or off (0) until FENCE_ENABLE is set again; 2: the floor off."""
        ...

    def rc_input(self, pwm: tuple[int, int, int, int]) -> None:
        """Checked pilot input: roll, pitch, throttle, yaw [us] (``firmware_model.pilot``)."""
        ...

    def rc_check(self) -> None:
        """Called often on the wall clock: the pilot input's timeouts (the RC failsafe)."""
        ...

    def notify(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT for ground stations (e.g. a refused parameter write)."""
        ...

    def drain_messages(self) -> list[tuple[int, str]]: ...

    @property
    def changed(self) -> bool:
        """Armed, mode or landed state changed since the last ``take_changed``: ground stations are told now."""
        ...

    def take_changed(self) -> bool: ...
