"""The autopilot: arming, takeoff, the tick, the position loop, failsafes and bumpless controller switching; the
flight modes are in ``firmware_model.modes``.

Transport-free: the flight-controller process feeds it sensor frames (``step``) and ground-station
commands (``arm``, ``set_mode``, ``takeoff``, ...), and the GCS side (``firmware_model.gcs``) turns its
answers and ``status()`` into MAVLink. It implements ``firmware_model.interface.FlightSoftware``. Time is
simulation time (the frames' time), so in lockstep a flight is repeatable; only the simulator-link health uses
the wall clock.

Modes (ArduCopter numbers; one class each in ``firmware_model.modes``, which says what each does): STABILIZE 0,
ALT_HOLD 2, AUTO 3, GUIDED 4, LOITER 5, RTL 6, LAND 9. The autopilot asks the mode in force what differs between
them (may it be armed in, do the sticks fly it, is the throttle the collective, does a ground station fly it, is it
landing) and for its setpoint each tick, built from the shared steps here: the z profile (``z_to_target``,
``descend``), the sticks' vertical and yaw (``pilot_vertical``), the position loop (``position_loop``). Pilot
input (``rc_input``: RC_CHANNELS_OVERRIDE, MANUAL_CONTROL; firmware_model.pilot) flies only the modes the sticks
fly. Once pilot input was seen, its loss (RC_FS_TIMEOUT, wall clock) is the RC failsafe: in a mode the sticks
fly, LAND or RTL as FS_THR_ENABLE says (``rc_check``).

Plans (``set_plan``): the MISSION AUTO flies (its sequencing in ``firmware_model.mission_runner``), the geofence
(``firmware_model.geofence``: checked each tick only while enabled, acted on as FENCE_ACTION says), the rally points
RTL may go to instead of home (``firmware_model.rally``).

The paper's laws control z and the three angles. The outer position loop here turns the horizontal
position error into the roll and pitch the paper's attitude laws track (docs/autopilot.md):
    v_d = clip(HX_POS_P * (p_target - p), WPNAV_SPEED),  a_d = HX_VEL_P * (v_d - v) + HX_VEL_I * int(v_d - v),
    |a_d| <= g tan(ANGLE_MAX)
    pitch_d = atan(a_forward / g),  roll_d = -atan(a_left / g)     (NWU world, FLU body, z up)
Altitude changes move the z reference on a trapezoidal profile: at most PILOT_ACCEL_Z of acceleration, a
cruise at WPNAV_SPEED_UP / WPNAV_SPEED_DN / LAND_SPEED, braking to arrive with zero rate. Position and rate
are continuous and the rate goes to the z law as z_rate; the acceleration is not fed forward (it steps at
the ends of the profile, and the SMC's u_eq would pass that step straight to the thrust).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from firmware_model.battery import BatteryMonitor
from firmware_model.blending import BlendedController, preload_pid
from firmware_model.control.control_law import ControlLaw, measurement_from_frame
from firmware_model.control.controllers import Controller, PidController, SlidingModeController
from firmware_model.control.gains import AXES, PidGains, SmcGains
from firmware_model.control.plugin import AttitudeController, Setpoint
from firmware_model.control.sampling_limits import ChannelLimit, broken_limits
from firmware_model.estimator.estimator import Estimator
from firmware_model.estimator.failsafe import CHECK_PERIOD_S as EKF_CHECK_S
from firmware_model.estimator.failsafe import EkfCheck, failsafe_mode, has_position
from firmware_model.geofence import ALT_MAX, GIVE_UP_M, Geofence, fence_names
from firmware_model.interface import ACCEPTED, RC_LOST, RC_NONE, RC_OK, FenceState, Landed, Mode, Result, Status
from firmware_model.mission.items import FENCE, MISSION, NAV_WAYPOINT, RALLY, PlanItem
from firmware_model.mission_runner import RUNNING, MissionRunner
from firmware_model.modes import REGISTRY, STICK_MODES, FlightMode
from firmware_model.params import (
    FLIGHT_PARAMS,
    ParamError,
    ParamStore,
    controller_kind,
    gain_channel,
    gains_from,
    settings_from,
)
from firmware_model.pilot import (
    CENTRED,
    IGNORED,
    RELEASED,
    THROTTLE_ZERO,
    Sticks,
    climb_rate,
    collective_fraction,
    sticks_from_pwm,
    yaw_rate,
)
from firmware_model.rally import Place, rally_points, rtl_destination
from firmware_model.settings import FlightSettings
from hexlink.link.airframe import Airframe
from hexlink.link.state import BatteryReport, EulerState, SensorFrame

FLIGHT_PARAM_NAMES = frozenset(p[0] for p in FLIGHT_PARAMS)
GCS_FS_LAND = (4, 5, 7)         # FS_GCS_ENABLE values whose action is LAND here (ArduCopter's 4 and 7 fall back to it)
RC_FS_LAND = (3, 5, 7)          # FS_THR_ENABLE values whose action is LAND here (ArduCopter's 5 and 7 fall back to it)
MAX_TAKEOFF_ALT_M = 1000.0
MAX_TARGET_DISTANCE_M = 100_000.0   # a GUIDED target within 100 km of home (NaN fails the comparison too)
MAX_HOME_DISTANCE_M = 50_000.0      # DO_SET_HOME within 50 km of the origin (ArduCopter: of the EKF origin)
GROUND_Z_M = 0.2               # below this (and still) is on the ground
STILL_MPS = 0.15
INTEGRATE_WITHIN_M = 1.0       # the position loop's integrator runs only this close to the target
INTEGRATE_BELOW_MPS = 0.3      # and this slow: holding station, not arriving
CRASH_ANGLE_RAD = math.radians(30.0)   # ArduCopter's crash check: this far off the attitude demand ...
CRASH_CLIMB_MPS = 0.5                  # ... not climbing faster than this ...
CRASH_TRIGGER_S = 2.0                  # ... for this long (simulated time): "Crash: disarming"
ANGLE_BOOST_MIN_COS = 0.5              # STABILIZE's angle boost: thrust / cos(tilt), at most doubled
FENCE_RTL_ACTIONS = (1, 3)     # FENCE_ACTION values that RTL here (3: SmartRTL's fallback); 2, 4, 5 land
RESTART_ON_CHANGE = ("wp", "land_fly")   # AUTO legs a new mission restarts (ArduCopter: its WP submode)


class Autopilot:
    def __init__(self, model: Airframe, smc: SmcGains, pid: PidGains, params: ParamStore, rate_hz: float,
                 wall_clock: Callable[[], float] = time.monotonic, plugin: AttitudeController | None = None):
        """``plugin``: a user's controller (``--controller package.module:Class``) flies instead of the SMC/PID
        that HX_CTRL selects; HX_CTRL then refuses every change (docs/controllers.md)."""
        self.model = model
        self.params = params
        self.period_s = 1.0 / rate_hz
        self.wall = wall_clock
        self._smc0, self._pid0 = smc, pid
        self.smc, self.pid = gains_from(params, smc, pid)
        self.settings: FlightSettings = settings_from(params)
        self.plugin = plugin
        self.kind = plugin.name if plugin is not None else controller_kind(params)
        self.law = ControlLaw(plugin if plugin is not None else self._make(self.kind), model)
        self.esc_min = int(model.esc.pwm_min_us)
        self.esc_span = int(model.esc.pwm_max_us) - self.esc_min
        self.armed = False
        self.mode = Mode.STABILIZE
        self.landed = Landed.ON_GROUND
        self.frame: SensorFrame | None = None
        self.t = 0.0
        self.last_frame_wall: float | None = None
        self.target = [0.0, 0.0, 0.0]           # x, y, z NWU
        self.takeoff_alt = 0.0
        self.z_ref = 0.0
        self.z_rate_ref = 0.0
        self.yaw_target = 0.0
        self.armed_yaw = 0.0                      # the heading at arming: RTL turns back to it to land
        self.vel_int = [0.0, 0.0]
        self.armed_at = 0.0
        self.flown = False                        # left the ground since arming (the auto-disarm's message says)
        self.still_since: float | None = None
        self.crash_s = 0.0                        # the crash check's leaky sum of seconds off and not climbing
        self.crashes = 0
        self.pwm: tuple[int, ...] = (self.esc_min,) * 6
        self._messages: list[tuple[int, str]] = []   # (MAV_SEVERITY, text) for STATUSTEXT
        self._changed = False                        # armed or mode changed: the GCS sends a heartbeat now
        self.sensor_failsafe = False
        self.gcs_failsafe = False
        self.hardware_failsafe = ""
        self.battery = BatteryMonitor(params)
        self._last_meas: EulerState | None = None
        self._last_sp = Setpoint()
        self.ground_since = 0.0                   # simulated time the vehicle last came to rest armed on the ground
        # pilot input (docs/autopilot.md, "Flying by hand"): None until it arrives and again once it ran out
        self.sticks: Sticks | None = None
        self.rc_seen = False
        self.rc_last_wall: float | None = None
        self.rc_lost = False                      # pilot input ran out (RC_FS_TIMEOUT), reported once
        self.rc_failsafe = False                  # ... and FS_THR_ENABLE acted on it
        self._manual_thrust = False                  # the last tick flew the pilot's collective (STABILIZE)
        self.thrust_n: float | None = None           # this tick's collective [N], if the pilot's
        self._pilot_landing = False                  # the pilot is asking to descend: touchdown lands the vehicle
        body, rotors = model.body, model.rotors
        self.hover_thrust_n = body.mass_kg * body.gravity_mps2
        self.max_thrust_n = 6.0 * rotors.thrust_coeff * rotors.omega_max_radps ** 2
        # plans: the mission AUTO flies, the geofence, the rally points; home may move (DO_SET_HOME)
        self.home_offset: Place = (0.0, 0.0, 0.0)
        self.mission = MissionRunner(self.notify)
        self.fence = Geofence()
        self.fence.configure(params.get)
        self.rally_points: tuple[Place, ...] = ()
        # one object per registered mode, for the autopilot's life (a mode keeps its own state: RTL its phase)
        self.modes: dict[Mode, FlightMode] = {Mode(m.number): m(self) for m in REGISTRY}
        self.auto = self.modes[Mode.AUTO]
        params.listeners.append(self._on_param)
        # --sensors raw: the frames are the estimator's, and its health gates arming and may fail safe
        self.estimator: Estimator | None = None
        self.ekf_check = EkfCheck()
        self.ekf_failsafe = False
        self._ekf_next_s = 0.0
        self._ekf_origin = False

    @property
    def flight_mode(self) -> FlightMode:
        """The mode in force."""
        return self.modes[self.mode]

    @property
    def rtl_phase(self) -> str:
        """RTL's phase: "" until RTL was first entered, then "climb", "return", "land" (the last RTL's)."""
        return self.modes[Mode.RTL].phase

    # --- configuration -------------------------------------------------------------------------------
    def _make(self, kind: str) -> Controller:
        return SlidingModeController(self.smc, self.model) if kind == "smc" else PidController(self.pid, self.model)

    def _on_param(self, name: str, value: float) -> None:
        if name == "HX_CTRL" and self.plugin is not None:
            # short: the ground station sees it as "Param refused: ..." in a 50-character STATUSTEXT
            raise ParamError("HX_CTRL off: plug-in controller")
        if name.startswith(("SMC_", "PID_", "HX_PID_")):
            smc, pid = gains_from(self.params, self._smc0, self._pid0)   # raises on a value the gains refuse
            self.smc, self.pid = smc, pid
            channel = gain_channel(name)
            if channel is not None:
                self._warn_gains(channel[0], (channel[1],))
            if self.plugin is not None:
                return                    # stored for the built-in laws; the plug-in flies on untouched
            ctrl = self.law.controller
            if isinstance(ctrl, BlendedController):
                ctrl = ctrl.new
                self.law.controller = ctrl
            if ctrl.name.startswith("pid"):
                fresh = PidController(pid, self.model)
                fresh.state = list(ctrl.state)
                if self.armed and self._last_meas is not None:
                    # new gains (or feed-forward on/off) must not step the output: re-preset the integrators
                    preload_pid(fresh, self.law.last_wrench, self._last_meas, self._last_sp)
                self.law.controller = fresh
            else:
                self.law.controller = SlidingModeController(smc, self.model)
        elif name == "HX_CTRL":
            kind = controller_kind(self.params)
            if kind != self.kind:
                self._switch_controller(kind)
                self._warn_gains(kind)
        elif name in FLIGHT_PARAM_NAMES:
            self.settings = settings_from(self.params)
        elif name.startswith("FENCE_"):
            self.fence.configure(self.params.get)

    def _switch_controller(self, kind: str) -> None:
        old = self.law.controller
        if isinstance(old, BlendedController):
            old = old.new
        new = self._make(kind)
        if isinstance(new, PidController) and self._last_meas is not None:
            preload_pid(new, self.law.last_wrench, self._last_meas, self._last_sp)
        steps = int(round(self.settings.blend_s / self.period_s))
        self.law.controller = BlendedController(old, new, steps) if self.armed and steps > 0 else new
        self.kind = kind
        self.notify(6, f"Controller: {kind.upper()} (cross-fade {self.settings.blend_s:g} s)")

    # --- gain sanity: warnings, never refusals (the paper's own gains break the limits at 400 Hz) -----------
    def gain_limits_broken(self, controller: str, axes: tuple[str, ...] = AXES) -> list[ChannelLimit]:
        """The channels of ``controller`` whose gains break the sampled-control limit at this controller rate
        (``firmware_model.control.sampling_limits``, with the controller's own airframe)."""
        return broken_limits(controller, self.smc, self.pid, self.model, 1.0 / self.period_s, axes)

    def _warn_gains(self, controller: str, axes: tuple[str, ...] = AXES) -> None:
        for lim in self.gain_limits_broken(controller, axes):
            self.notify(4, lim.message())                                   # MAV_SEVERITY_WARNING

    def _warn_prearm(self) -> None:
        """Pre-arm warnings: reported with the pre-arm checks, never a reason to refuse."""
        if self.plugin is None and self.params.get("ARMING_CHECK") != 0:
            for lim in self.gain_limits_broken(self.kind):
                self.notify(4, lim.prearm_message())

    def run_prearm_checks(self) -> Result:
        """MAV_CMD_RUN_PREARM_CHECKS, as ArduCopter answers it: refused while armed; otherwise the pre-arm
        warnings and the first failure as STATUSTEXTs (nothing when all pass) and ACCEPTED."""
        if self.armed:
            return self._refuse("temporarily_rejected", "PreArm: checks: already armed")
        self._warn_prearm()
        why = self.prearm_failure()
        if why:
            self.notify(4, why)
        return ACCEPTED

    # --- health --------------------------------------------------------------------------------------
    @property
    def sim_link_ok(self) -> bool:
        return self.last_frame_wall is not None and self.wall() - self.last_frame_wall <= self.settings.sim_timeout_s

    def prearm_failure(self) -> str | None:
        if not self.sim_link_ok:
            return "PreArm: no sensor frames from the simulator"
        if self.params.get("ARMING_CHECK") == 0:
            return None
        if self.estimator is not None:
            why = self.estimator.prearm_failure(need_position=self.flight_mode.holds_xy)
            if why:
                return why
        battery = self.battery.prearm_failure()
        if battery:
            return battery
        fence = self.fence.prearm_failure()
        if fence:
            return fence
        f = self.frame
        tilt = math.radians(self.settings.arm_max_tilt_deg)
        if abs(f.roll) > tilt or abs(f.pitch) > tilt:
            return f"PreArm: leaning more than {self.settings.arm_max_tilt_deg:g} deg"
        if f.z > 0.3 or math.sqrt(f.vx ** 2 + f.vy ** 2 + f.vz ** 2) > 0.3:
            return "PreArm: not landed and still"
        return None

    # --- commands ------------------------------------------------------------------------------------
    def arm(self, force: bool = False) -> Result:
        if self.armed:
            return ACCEPTED
        if not self.flight_mode.armable and not force:
            return self._refuse("failed", f"Arm: mode {self.mode.name} not armable")
        if not force:
            self._warn_prearm()
            why = self.prearm_failure()
            if why:
                return self._refuse("failed", why)
        elif not self.sim_link_ok:
            return self._refuse("failed", "Arm: no sensor frames from the simulator")
        if not force and self.params.get("ARMING_CHECK") != 0 and self._throttle_too_high():
            return self._refuse("failed", "Arm: Throttle too high")
        self.armed = True
        self._changed = True
        self.armed_at = self.ground_since = self.t
        self.landed = Landed.ON_GROUND if self._on_ground() else Landed.IN_AIR
        self.flown = self.landed != Landed.ON_GROUND
        f = self.frame
        self.target = [f.x, f.y, f.z]
        self.z_ref, self.z_rate_ref = f.z, 0.0
        self.yaw_target = self.armed_yaw = f.yaw
        self.law.controller.reset()
        self.notify(6, "Arming motors")
        return ACCEPTED

    def _throttle_too_high(self) -> bool:
        """ArduCopter's arming check with pilot input: in STABILIZE the throttle must be at zero, in ALT_HOLD and
        LOITER it must not ask for a climb (GUIDED, armed by a ground station, takes any throttle)."""
        sticks = self.sticks
        mode = self.flight_mode
        if sticks is None or not mode.pilot_flown:
            return False
        if mode.manual_throttle:
            return sticks.throttle > THROTTLE_ZERO
        return self._climb_demand(sticks) > 0.0

    def disarm(self, force: bool = False, why: str = "Disarming motors", severity: int = 6) -> Result:
        if not self.armed:
            return ACCEPTED
        if self.landed != Landed.ON_GROUND and not force:
            return self._refuse("failed", "Disarm: flying (force with param2 = 21196)")
        self.armed = False
        self._changed = True
        self.landed = Landed.ON_GROUND if self._on_ground() else self.landed
        self.crash_s = 0.0
        self.notify(severity, why)
        if self.mode == Mode.AUTO:
            self.auto.disarmed()
        else:
            self.mission.reset()                 # ArduCopter resets the mission on disarming
        return ACCEPTED

    def set_mode(self, number: int) -> Result:
        try:
            mode = Mode(int(number))
        except (ValueError, OverflowError, TypeError):
            return self._refuse("failed", f"Mode change: unknown mode {number}")
        if mode == self.mode:
            return ACCEPTED
        if self.modes[mode].refuses_entry(self.armed and self.landed == Landed.ON_GROUND):
            return self._refuse("failed", f"Mode change to {mode.name} failed: init failed")
        self.flight_mode.exit()
        self.mode = mode
        self._changed = True
        if self.frame is not None:
            self.modes[mode].enter(self.frame)
        self.still_since = None
        return ACCEPTED

    def takeoff(self, alt_m: float) -> Result:
        if not (isinstance(alt_m, (int, float)) and math.isfinite(alt_m) and 0 < alt_m <= MAX_TAKEOFF_ALT_M):
            return self._refuse("denied", f"Takeoff: altitude {alt_m!r} m is not in (0, {MAX_TAKEOFF_ALT_M:g}]")
        if not self.armed:
            return self._refuse("failed", "Takeoff: not armed")
        if not self.flight_mode.guided:
            return self._refuse("failed", f"Takeoff: needs GUIDED (mode is {self.mode.name})")
        if self.landed == Landed.TAKEOFF and abs(self.takeoff_alt - alt_m) < 1e-6:
            return ACCEPTED                                  # a retry of the takeoff in progress
        if self.landed != Landed.ON_GROUND:
            return self._refuse("failed", "Takeoff: already flying")
        alt = max(alt_m, self.settings.takeoff_alt_m)
        self.takeoff_alt = alt_m
        self.start_takeoff(self.frame, alt)
        self.notify(6, f"Takeoff to {alt:g} m")
        return ACCEPTED

    def start_takeoff(self, f: SensorFrame, z_target: float) -> None:
        self.target = [f.x, f.y, z_target]
        self.z_ref, self.z_rate_ref = f.z, 0.0
        self.landed = Landed.TAKEOFF
        self.vel_int = [0.0, 0.0]
        self.law.controller.reset()

    def land(self) -> Result:
        return self.set_mode(Mode.LAND)

    def rtl(self) -> Result:
        return self.set_mode(Mode.RTL)

    def set_position_target(self, x: float | None, y: float | None, z: float | None) -> Result:
        """A GUIDED target in NWU metres from home (None keeps that coordinate)."""
        far = [v for v in (x, y) if v is not None and not -MAX_TARGET_DISTANCE_M <= v <= MAX_TARGET_DISTANCE_M]
        if far or (z is not None and not 0 <= z <= MAX_TAKEOFF_ALT_M):
            return self._refuse("denied", "Guided: target out of range")
        if not self.flight_mode.guided or not self.armed or self.landed in (Landed.ON_GROUND, Landed.LANDING):
            return self._refuse("temporarily_rejected", "Guided: take off in GUIDED first")
        if self.fence.active and not self.fence.destination_ok(*(self.target[i] if v is None else v
                                                                 for i, v in enumerate((x, y, z))), self.home_offset):
            return self._refuse("failed", "Guided: destination outside the fence")
        for i, v in enumerate((x, y, z)):
            if v is not None:
                self.target[i] = v
        return ACCEPTED

    # --- failsafes -----------------------------------------------------------------------------------
    def flying(self) -> bool:
        return self.armed and self.landed != Landed.ON_GROUND

    def gcs_lost(self) -> None:
        """The ground station's heartbeat stopped (FS_GCS_TIMEOUT): if flying, RTL or LAND as FS_GCS_ENABLE says
        (ArduCopter's numbers; 0, its default, is off)."""
        action = int(self.settings.gcs_fs_enable)
        if action and self.flying() and not self.flight_mode.lands_by_itself:
            land = action in GCS_FS_LAND
            self.notify(2, "Failsafe: GCS heartbeat lost, " + ("landing" if land else "returning home"))
            self.gcs_failsafe = True
            self.set_mode(Mode.LAND if land else Mode.RTL)

    def hardware_fault(self, severity: int, text: str) -> None:
        """A fault the hardware reports (the simulator's ESCs), passed on to ground stations; while it is critical
        or worse (MAV_SEVERITY <= 2) it is shown as MAV_STATE_CRITICAL."""
        self.notify(severity, text)
        self.hardware_failsafe = text if severity <= 2 else ""
        self._changed = True

    def use_estimator(self, estimator: Estimator) -> None:
        """Fly on ``estimator``'s state (the raw-sensor link): its pre-arm checks and ArduCopter's EKF failsafe."""
        self.estimator = estimator
        self.ekf_check = EkfCheck()
        self.ekf_failsafe = False
        self._ekf_next_s = 0.0
        self._ekf_origin = False

    def _ekf_tick(self) -> None:
        """ArduCopter's EKF check, 10 times a simulated second (``firmware_model.estimator.failsafe``): the failsafe
        says "EKF variance" and takes FS_EKF_ACTION's mode ("EKF Failsafe: changed to LAND Mode"; a mode without a
        position carries on unless the action is 3)."""
        if self.t < self._ekf_next_s - 1e-3:           # 1 ms: the tick clock is a float
            return
        self._ekf_next_s = self.t + EKF_CHECK_S
        health = self.estimator.health()
        if not self._ekf_origin:                        # ArduCopter checks once the EKF has had a position (an origin)
            self._ekf_origin = has_position(health)
            if not self._ekf_origin:
                return
        on = self.ekf_check.update(self.t, health, self.armed, self.params.get("FS_EKF_THRESH"))
        if on == self.ekf_failsafe:
            return
        self.ekf_failsafe = on
        self._changed = True
        if not on:
            self.notify(2, "EKF failsafe cleared")
            return
        self.notify(2, "EKF variance")
        target = failsafe_mode(int(self.params.get("FS_EKF_ACTION")), self.flight_mode.holds_xy)
        if target is not None and self.mode != Mode[target] and self.set_mode(Mode[target]).result == "accepted":
            self.notify(2, f"EKF Failsafe: changed to {target} Mode")          # ArduCopter's words

    def simulator_reset(self) -> None:
        self.disarm(force=True, why="Simulator reset: disarmed")
        self.law.controller.reset()
        self.battery.reset()

    def battery_report(self, t_us: int, report: BatteryReport) -> None:
        """The pack's monitor reported: ArduCopter's battery failsafe (BATT_*, firmware_model.battery). On a rise
        to low or critical: its announcement, then its action. On the ground that is a disarm; already landing, the
        landing goes on; else LAND or RTL (terminate: motors stopped)."""
        t = t_us / 1e6
        monitor = self.battery
        monitor.update(t, report)
        fired = monitor.check(t, self.armed)
        if fired is None:
            return
        level, action = fired
        self.notify(4, monitor.announcement(level))               # MAV_SEVERITY_WARNING, as ArduPilot
        self._changed = True
        if action is None:
            return
        if self.landed == Landed.ON_GROUND:
            self.disarm(force=True, why="Battery Failsafe - Disarming", severity=2)
        elif action == "terminate":
            self.disarm(force=True, why="Battery Failsafe - Terminate: motors stopped", severity=2)
        elif self.flight_mode.is_landing():
            self.notify(2, "Battery Failsafe - Continuing Landing")
        else:
            mode = Mode.LAND if action == "land" else Mode.RTL
            self.notify(2, f"Battery Failsafe - {mode.name}")
            self.set_mode(mode)

    def gcs_back(self) -> None:
        self.gcs_failsafe = False
        self.notify(5, "GCS heartbeat back")

    # --- pilot input ---------------------------------------------------------------------------------
    def rc_input(self, pwm: tuple[int, int, int, int]) -> None:
        """Checked stick values from a ground station: roll, pitch, throttle, yaw [us] (firmware_model.pilot:
        RELEASED centres a channel, IGNORED leaves it). A message that overrides none of the four is no pilot
        input (it does not keep the input alive); with RC_OVERRIDE_TIME 0 overrides are not used at all."""
        if self.settings.rc_override_time_s <= 0 or all(v in (RELEASED, IGNORED) for v in pwm):
            return
        self.sticks = sticks_from_pwm(pwm, self.sticks or CENTRED)
        self.rc_last_wall = self.wall()
        if not self.rc_seen:
            self.rc_seen = True
            self.notify(6, f"RC: pilot input, the sticks fly {', '.join(STICK_MODES)}")
        if self.rc_lost:
            self.rc_lost = False
            self.notify(5, "Radio Failsafe Cleared" if self.rc_failsafe else "RC: pilot input back")
            self.rc_failsafe = False
            self._changed = True

    def rc_age_s(self) -> float | None:
        """Wall-clock seconds since the last pilot input; None if there never was any."""
        return None if self.rc_last_wall is None else self.wall() - self.rc_last_wall

    def rc_check(self) -> None:
        """The ground-station side calls this often (wall clock): RC_FS_TIMEOUT after the last pilot input the RC
        failsafe fires once (FS_THR_ENABLE 0: it is only reported), and after RC_OVERRIDE_TIME the sticks are no
        longer used (the vehicle holds level and altitude where it is, as before any input)."""
        age = self.rc_age_s()
        if age is None:
            return
        s = self.settings
        if age > s.rc_fs_timeout_s and not self.rc_lost:
            self.rc_lost = True
            self._radio_failsafe()
        if self.sticks is not None and age > s.rc_override_time_s:
            self.sticks = None
            self.notify(4, "RC: pilot input timed out, sticks centred")

    def _radio_failsafe(self) -> None:
        """ArduCopter's radio failsafe: disarm on the ground (or in STABILIZE with the throttle at zero), else
        LAND or RTL per FS_THR_ENABLE in the modes the sticks fly; GUIDED, RTL and LAND carry on."""
        self._changed = True
        action = int(self.settings.thr_fs_enable)
        if not self.armed or action == 0:
            self.notify(4, "RC: no pilot input" + (" (FS_THR_ENABLE 0)" if self.armed else ""))
            return
        self.rc_failsafe = True
        sticks = self.sticks or CENTRED
        mode = self.flight_mode
        if self.landed == Landed.ON_GROUND or (mode.manual_throttle and sticks.throttle <= THROTTLE_ZERO):
            self.disarm(force=True, why="Radio Failsafe: disarming", severity=2)
        elif mode.pilot_flown:
            land = action in RC_FS_LAND
            self.notify(2, "Radio Failsafe: " + ("landing" if land else "returning home"))
            self.set_mode(Mode.LAND if land else Mode.RTL)
        else:
            self.notify(4, f"Radio Failsafe: {self.mode.name} carries on")

    def _climb_demand(self, sticks: Sticks) -> float:
        s = self.settings
        down = s.pilot_speed_dn_mps or s.pilot_speed_up_mps
        return climb_rate(sticks.throttle, s.thr_dz_us / 1000.0, s.pilot_speed_up_mps, down)

    def _collective(self, sticks: Sticks, f: SensorFrame) -> float:
        """STABILIZE: the pilot's thrust [N], ArduCopter's throttle curve with mid stick at the hover thrust of the
        controller's own airframe, and its angle boost (thrust / cos(tilt), at most doubled)."""
        frac = collective_fraction(sticks.throttle, self.hover_thrust_n / self.max_thrust_n)
        tilt = max(ANGLE_BOOST_MIN_COS, math.cos(f.roll) * math.cos(f.pitch))
        return min(frac * self.max_thrust_n / tilt, self.max_thrust_n)

    def _handover_from_thrust(self) -> None:
        """The pilot's collective stops (mode change, input lost): the altitude law takes over where the vehicle
        is (the z reference followed it), and a PID starts from the thrust in force (its integrators preset), so
        the thrust does not step."""
        ctrl = self.law.controller
        ctrl = ctrl.new if isinstance(ctrl, BlendedController) else ctrl
        if isinstance(ctrl, PidController) and self._last_meas is not None:
            preload_pid(ctrl, self.law.last_wrench, self._last_meas, self._last_sp)

    def sensor_gap(self, age_s: float) -> list[int] | None:
        """Realtime: no new sensor frame for ``age_s``. None while within HX_FS_SENS_S (the controller goes on
        with the last frame); then LAND and, until frames return, the last output held for another HX_FS_SENS_S
        and a blind, level descent at HX_FS_SENS_THR of hover thrust; on the ground, motors off."""
        s = self.settings
        if age_s <= s.sensor_fs_s or not self.armed:
            return None
        if not self.sensor_failsafe:
            self.sensor_failsafe = True
            self.notify(2, f"Failsafe: no sensor frames for {age_s:.2f} s, landing")
            self.set_mode(Mode.LAND)
        if self.landed == Landed.ON_GROUND:
            self.disarm(force=True, why="Failsafe: on the ground without sensors, disarmed")
            return [self.esc_min] * 6
        if age_s <= 2 * s.sensor_fs_s:
            return list(self.pwm)
        m = self.model.body
        u1 = s.sensor_fs_throttle * m.mass_kg * m.gravity_mps2
        self.pwm = tuple(self.law.pwm(self.law.mixer.rotor_speed_sq(u1, 0.0, 0.0, 0.0)))
        return list(self.pwm)

    def _refuse(self, result: str, text: str) -> Result:
        self.notify(4, text)        # MAV_SEVERITY_WARNING
        return Result(result, text)

    # --- the tick ------------------------------------------------------------------------------------
    def _on_ground(self) -> bool:
        f = self.frame
        return f is None or (f.z < GROUND_Z_M and abs(f.vz) < STILL_MPS)

    def _idle_pwm(self) -> tuple[int, ...]:
        return (self.esc_min + int(round(self.settings.spin_armed * self.esc_span)),) * 6

    def step(self, t_us: int, frame: SensorFrame, received_wall: float | None = None) -> list[int]:
        """One controller tick with the sensor frame of simulation time ``t_us`` (received at wall time
        ``received_wall``: in realtime a tick may reuse an old frame, which must not look like a live link)."""
        self.t = t_us / 1e6
        self.frame = frame
        self.last_frame_wall = self.wall() if received_wall is None else received_wall
        if self.sensor_failsafe:
            self.sensor_failsafe = False
            self.notify(5, "Sensor frames back")
        if self.estimator is not None:
            self._ekf_tick()
        if self.fence.active:                 # no fence enabled: nothing
            self._fence_tick(frame)
        if not self.armed:
            if self.landed != Landed.ON_GROUND and self._on_ground():     # e.g. fell after a forced disarm
                self.landed = Landed.ON_GROUND
                self._changed = True
            self.pwm = (self.esc_min,) * 6
            return list(self.pwm)
        if isinstance(self.law.controller, BlendedController) and self.law.controller.done:
            self.law.controller = self.law.controller.new
        mode = self.flight_mode
        sticks = self.sticks if mode.pilot_flown else None
        thrust = None
        if sticks is not None and mode.manual_throttle and self.law.takes_thrust:
            thrust = self._collective(sticks, frame)
        elif self._manual_thrust:
            self._handover_from_thrust()
        self._manual_thrust = thrust is not None
        self.thrust_n = thrust
        if self.landed == Landed.ON_GROUND:
            if not (mode.takes_off_itself and mode.ground_takeoff(frame)) and \
                    (sticks is None or not self._pilot_takeoff(sticks, thrust, frame)):
                return list(self._on_ground_tick(thrust))
        self.flown = True
        sp = mode.setpoint(frame, sticks)
        if self.landed == Landed.LANDING and self._touchdown(frame):
            self.landed = Landed.ON_GROUND
            self.disarm(why="Land complete: disarming")
            self.pwm = (self.esc_min,) * 6
            return list(self.pwm)
        if sticks is not None and self._pilot_landed(sticks, thrust, frame):
            return list(self._on_ground_tick(thrust))
        if self._crashed(frame, sp):
            self.crashes += 1
            self.disarm(force=True, why="Crash: disarming", severity=0)          # MAV_SEVERITY_EMERGENCY
            self.pwm = (self.esc_min,) * 6
            return list(self.pwm)
        self._last_meas = measurement_from_frame(frame)
        self._last_sp = sp
        self.pwm = tuple(self.law.pwm(self.law.tick(frame, sp, self.period_s, self.t, thrust)))
        return list(self.pwm)

    def _pilot_takeoff(self, sticks: Sticks, thrust: float | None, f: SensorFrame) -> bool:
        """Armed on the ground: the sticks lift it off when STABILIZE's collective exceeds the hover thrust, or
        ALT_HOLD's / LOITER's throttle asks for a climb (the altitude reference then starts where it is)."""
        if thrust is not None:
            lift = thrust > self.hover_thrust_n
        else:
            lift = self._climb_demand(sticks) > 0.0
        if lift:
            self.landed = Landed.IN_AIR
            self._changed = True
            self.target = [f.x, f.y, max(f.z, 0.0)]
            self.z_ref, self.z_rate_ref = f.z, 0.0
            self.yaw_target = f.yaw
            self.vel_int = [0.0, 0.0]
            self.still_since = None
        return lift

    def _pilot_landed(self, sticks: Sticks, thrust: float | None, f: SensorFrame) -> bool:
        """Flying by hand: on the ground and still for HX_LAND_DET_S while the pilot's collective is below hover
        (STABILIZE) or the throttle asks to descend (ALT_HOLD, LOITER) is a landing (armed, motors at idle;
        DISARM_DELAY then disarms, as ArduCopter's auto-disarm does)."""
        if not (self._pilot_landing and self._touchdown(f)):
            return False
        self.landed = Landed.ON_GROUND
        self.ground_since = self.t
        self._changed = True
        self.notify(6, "Landed")
        return True

    def _crashed(self, f: SensorFrame, sp: Setpoint) -> bool:
        """ArduCopter's crash check (FS_CRASH_CHECK): armed in the air, the attitude more than 30 degrees off what
        the controller is asked for and not climbing, for 2 s of simulated time. A vehicle tumbling on the ground
        passes through level now and then, so the time is a leaky sum (down as fast as up), not a strict run."""
        if not self.settings.crash_check:
            return False
        off = abs(f.roll - sp.roll) > CRASH_ANGLE_RAD or abs(f.pitch - sp.pitch) > CRASH_ANGLE_RAD
        dt = self.period_s
        self.crash_s = self.crash_s + dt if off and f.vz <= CRASH_CLIMB_MPS else max(0.0, self.crash_s - dt)
        return self.crash_s >= CRASH_TRIGGER_S

    def _on_ground_tick(self, thrust: float | None = None) -> tuple[int, ...]:
        """Armed on the ground: controllers held reset, motors at idle (in STABILIZE with pilot input, at the
        pilot's collective if that is more); LAND and RTL disarm; DISARM_DELAY after coming to rest with the
        throttle at zero (or with no pilot input at all), it disarms itself."""
        self.law.controller.reset()
        self.vel_int = [0.0, 0.0]
        sticks = self.sticks
        if sticks is not None and sticks.throttle > THROTTLE_ZERO:
            self.ground_since = self.t
        if self.flight_mode.disarms_on_ground():
            self.disarm(why="Land complete: disarming")
        elif self.settings.disarm_delay_s > 0 and self.t - self.ground_since >= self.settings.disarm_delay_s:
            self.disarm(why="Disarming: landed" if self.flown else "Disarming: armed on the ground without takeoff")
        if not self.armed:
            self.pwm = (self.esc_min,) * 6
        elif thrust is not None:
            spin = self.law.pwm(self.law.mixer.rotor_speed_sq(thrust, 0.0, 0.0, 0.0))
            self.pwm = tuple(max(a, b) for a, b in zip(self._idle_pwm(), spin))
        else:
            self.pwm = self._idle_pwm()
        return self.pwm

    def _touchdown(self, f: SensorFrame) -> bool:
        if f.z < GROUND_Z_M and abs(f.vz) < STILL_MPS:
            if self.still_since is None:
                self.still_since = self.t
            return self.t - self.still_since >= self.settings.land_detect_s
        self.still_since = None
        return False

    # --- the steps a mode's setpoint is made of (firmware_model.modes.base.ModeHost) --------------------------
    def start_from(self, f: SensorFrame, z_target: float) -> None:
        self.target = [f.x, f.y, z_target]
        self.z_ref, self.z_rate_ref = f.z, f.vz

    def z_to_target(self, f: SensorFrame, up: float | None = None, down: float | None = None) -> None:
        """The z reference towards the target's z: accelerate at PILOT_ACCEL_Z, cruise at WPNAV_SPEED_UP or _DN
        (``up`` / ``down`` instead: AUTO's DO_CHANGE_SPEED), brake to arrive with zero rate; there it snaps to the
        target (and a takeoff is complete). Not landing."""
        s = self.settings
        a = s.vertical_accel_mps2
        if self.landed == Landed.LANDING:
            self.landed = Landed.IN_AIR
        self.still_since = None
        err = self.target[2] - self.z_ref
        if err > 0:
            cap = s.takeoff_speed_mps if up is None else up
        else:
            cap = s.descent_speed_mps if down is None else down
        self._z_step(math.copysign(min(cap, math.sqrt(2.0 * a * abs(err))), err))
        if abs(self.target[2] - self.z_ref) < 1e-3 and abs(self.z_rate_ref) <= 2 * a * self.period_s:
            self.z_ref, self.z_rate_ref = self.target[2], 0.0
            if self.landed == Landed.TAKEOFF:
                self.landed = Landed.IN_AIR

    def descend(self, f: SensorFrame) -> None:
        """Landing: the z reference down at LAND_SPEED, at most 1 m below the vehicle and 1 m below home."""
        self.landed = Landed.LANDING
        self._z_step(-self.settings.land_speed_mps)
        self.z_ref = max(self.z_ref, f.z - 1.0, -1.0)

    def _z_step(self, rate_d: float) -> None:
        """The z reference's rate one tick towards ``rate_d``, within PILOT_ACCEL_Z, and the reference on at it."""
        a, dt = self.settings.vertical_accel_mps2, self.period_s
        dv = min(max(rate_d - self.z_rate_ref, -a * dt), a * dt)
        self.z_rate_ref += dv
        self.z_ref += self.z_rate_ref * dt

    def pilot_vertical(self, sticks: Sticks, f: SensorFrame) -> float:
        """The sticks' yaw and vertical (a mode the sticks fly, with pilot input): the yaw reference turns at the yaw
        stick's rate (returned); with the pilot's collective (STABILIZE) the z reference follows the vehicle, so the
        altitude law's state stays quiet; otherwise it moves at the throttle's climb rate (within PILOT_ACCEL_Z)."""
        s, dt = self.settings, self.period_s
        rate = yaw_rate(sticks, math.radians(s.pilot_yaw_rate_dps))
        if rate:
            self.yaw_target = math.remainder(self.yaw_target + rate * dt, math.tau)
        if self.landed == Landed.LANDING:
            self.landed = Landed.IN_AIR
        if self.thrust_n is not None:
            self.z_ref, self.z_rate_ref = f.z, f.vz
            self.target[2] = max(f.z, 0.0)
            self._pilot_landing = self.thrust_n < self.hover_thrust_n
        else:
            climb = self._climb_demand(sticks)
            a = s.vertical_accel_mps2
            self.z_rate_ref += min(max(climb - self.z_rate_ref, -a * dt), a * dt)
            self.z_ref = max(self.z_ref + self.z_rate_ref * dt, f.z - 1.0, -1.0)
            self.target[2] = max(self.z_ref, 0.0)
            self._pilot_landing = climb < 0.0
        if not self._pilot_landing:
            self.still_since = None
        return rate

    def setpoint_for(self, roll: float, pitch: float, yaw_rate: float = 0.0) -> Setpoint:
        return Setpoint(z=self.z_ref, roll=roll, pitch=pitch, yaw=self.yaw_target, z_rate=self.z_rate_ref,
                        yaw_rate=yaw_rate)

    def position_loop(self, f: SensorFrame, velocity: tuple[float, float] | None = None,
                      speed: float | None = None, accel: tuple[float, float] | None = None) -> tuple[float, float]:
        """Roll and pitch to the target (the module's docstring); ``velocity`` (LOITER's sticks, AUTO's circle) is
        fed forward and may exceed WPNAV_SPEED; ``speed`` replaces WPNAV_SPEED (AUTO's DO_CHANGE_SPEED); ``accel``
        (NWU, m/s^2: the circle's centripetal acceleration) is fed forward too."""
        s = self.settings
        g = self.model.body.gravity_mps2
        vx = s.pos_p * (self.target[0] - f.x)
        vy = s.pos_p * (self.target[1] - f.y)
        v_max = s.horizontal_speed_mps if speed is None else speed
        if velocity is not None:
            ffx, ffy = velocity
            vx, vy = vx + ffx, vy + ffy
            v_max = max(v_max, math.hypot(ffx, ffy))
        v = math.hypot(vx, vy)
        if v > v_max:
            vx, vy = vx * v_max / v, vy * v_max / v
        a_max = g * math.tan(math.radians(s.angle_max_deg))
        # the integral of the velocity error holds station against a steady push (wind): clamped to half the
        # tilt, and integrating only near the target, so a move's own velocity error does not wind it up
        dt, lim = self.period_s, 0.5 * a_max
        ix, iy = self.vel_int
        if math.hypot(self.target[0] - f.x, self.target[1] - f.y) < INTEGRATE_WITHIN_M \
                and math.hypot(f.vx, f.vy) < INTEGRATE_BELOW_MPS:
            ix = min(max(ix + s.vel_i * (vx - f.vx) * dt, -lim), lim)
            iy = min(max(iy + s.vel_i * (vy - f.vy) * dt, -lim), lim)
            self.vel_int = [ix, iy]
        ax = s.vel_p * (vx - f.vx) + ix
        ay = s.vel_p * (vy - f.vy) + iy
        if accel is not None:
            ax, ay = ax + accel[0], ay + accel[1]
        a = math.hypot(ax, ay)
        if a > a_max:
            ax, ay = ax * a_max / a, ay * a_max / a
        c, sn = math.cos(f.yaw), math.sin(f.yaw)
        a_fwd = c * ax + sn * ay
        a_left = -sn * ax + c * ay
        return -math.atan(a_left / g), math.atan(a_fwd / g)

    # --- plans (firmware_model.mission) ------------------------------------------------------------------------
    def set_plan(self, mission_type: int, items: tuple[PlanItem, ...]) -> None:
        """A whole plan is now the one in use. A new MISSION while AUTO flies a waypoint leg restarts the item in
        force from the new plan if it is still there (ArduCopter: "Auto mission changed, restarted command"); other
        legs fly on with the item they started with."""
        items = tuple(items)
        if mission_type == MISSION:
            changed = items != self.mission.items
            self.mission.load(items)
            auto = self.auto
            if changed and self.mode == Mode.AUTO and self.mission.state == RUNNING and \
                    auto.submode in RESTART_ON_CHANGE:
                if self.mission.restart_current_nav(auto):
                    self.notify(2, "Auto mission changed, restarted command")
                else:
                    self.notify(2, "Auto mission changed but failed to restart command")
        elif mission_type == FENCE:
            self.fence.load(items)
        elif mission_type == RALLY:
            self.rally_points = rally_points(items)

    def set_mission_current(self, seq: int) -> Result:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: in AUTO the item is flown at once; otherwise AUTO resumes
        there (0: from the start, DO_JUMP counts cleared)."""
        if not self.mission.set_current(int(seq), self.auto):
            return self._refuse("failed", f"Mission: no item {seq} to fly")
        return ACCEPTED

    def start_mission(self, first: int = 0, last: int = 0) -> Result:
        """MAV_CMD_MISSION_START as ArduCopter takes it: first and last items are not supported (DENIED unless
        0); AUTO, and a mission not running (stopped, complete) resumed or restarted (MIS_RESTART)."""
        if first or last:
            return self._refuse("denied", "Mission start: first and last item not supported")
        result = self.set_mode(Mode.AUTO)
        if result != ACCEPTED:
            return result
        if self.mission.state != RUNNING:
            self.mission.start_or_resume(bool(self.params.get("MIS_RESTART")), self.auto)
        return ACCEPTED

    def drain_reached(self) -> list[int]:
        out, self.mission.reached = self.mission.reached, []
        return out

    def fence_enable(self, on: bool | int) -> Result:
        """MAV_CMD_DO_FENCE_ENABLE (p1 1 / 0): the fence on or off until FENCE_ENABLE is set again (ArduPilot does
        not store it); off clears its breaches. p1 2: only the floor off (FENCE_TYPE 8), until the next enable."""
        if int(on) == 2:
            self.fence.disable_floor(manual=True)
        else:
            self.fence.enable(bool(on))
        return ACCEPTED

    def set_home(self, x: float, y: float, z: float) -> Result:
        """DO_SET_HOME (the command, or a mission's): home at (x, y, z), NWU metres from the origin: where RTL returns
        and what the fences are measured from. Refused more than 50 km from the origin, as ArduCopter refuses a home
        far from its EKF origin. Ground stations get HOME_POSITION at once (``Status.home``)."""
        if not all(math.isfinite(v) for v in (x, y, z)) or math.hypot(x, y) > MAX_HOME_DISTANCE_M:
            return self._refuse("failed", "Home: more than 50 km from the origin")
        self.home_offset = (float(x), float(y), float(z))
        return ACCEPTED

    def set_home_here(self) -> Result:
        """DO_SET_HOME p1 1: home where the vehicle is."""
        f = self.frame
        if f is None:
            return self._refuse("failed", "Home: no position yet")
        return self.set_home(f.x, f.y, f.z)

    def guided_item(self, item: PlanItem) -> Result:
        """MISSION_ITEM(_INT) with current 2, as ArduCopter's do_guided: only in GUIDED; a NAV_WAYPOINT is a position
        target (every check of ``set_position_target``; no latitude and longitude: the target's x and y kept); any
        other command is refused."""
        if not self.flight_mode.guided:
            return self._refuse("failed", f"Guided: mission item needs GUIDED (mode is {self.mode.name})")
        if item.command != NAV_WAYPOINT:
            return self._refuse("failed", f"Guided: command {item.command} not taken (NAV_WAYPOINT only)")
        if item.has_position:
            return self.set_position_target(item.x, item.y, item.z)
        return self.set_position_target(None, None, item.z)

    def change_alt(self, z: float) -> Result:
        """MISSION_ITEM(_INT) with current 3: the GUIDED target's altitude only (ArduCopter acknowledges it and
        changes nothing: its handler is a to-do)."""
        if not self.flight_mode.guided:
            return self._refuse("failed", f"Guided: altitude change needs GUIDED (mode is {self.mode.name})")
        return self.set_position_target(None, None, z)

    def rtl_destination(self, f: SensorFrame) -> tuple[float, float, float]:
        """RTL's return point from here and the altitude it flies at: home or the nearest rally point (RALLY_*),
        at least RTL_ALT above home and the rally point's altitude, below FENCE_ALT_MAX less FENCE_MARGIN when the
        altitude fence is on, never below where it is (ArduCopter's ModeRTL::compute_return_target)."""
        home = self.home_offset
        place, rally = rtl_destination(self.rally_points, f.x, f.y, home, self.params.get("RALLY_LIMIT_KM"),
                                       bool(self.params.get("RALLY_INCL_HOME")))
        z = home[2] + self.settings.rtl_alt_m
        if rally:
            z = max(z, place[2])
        ceiling = self.fence.safe_ceiling(home[2]) if self.fence.active else None
        if ceiling is not None:
            z = min(z, ceiling)
        return place[0], place[1], max(z, f.z)

    def _fence_tick(self, f: SensorFrame) -> None:
        """The geofence each tick (while enabled; disarmed too, for the pre-arm check): a new breach is announced
        and, armed, acted on as ArduCopter's fence_check: on the ground (or STABILIZE with the throttle at zero,
        not the altitude fence) disarm; more than 100 m out LAND; else FENCE_ACTION."""
        fence = self.fence
        before = fence.breaches
        on_ground = self.landed == Landed.ON_GROUND
        landing = not self.armed or on_ground or self.flight_mode.is_landing()
        new = fence.check(f.x, f.y, f.z, self.home_offset, self.t, landing)
        if fence.floor_changed:
            self.notify(5, "Min Alt fence enabled (auto enable)" if fence.floor_changed == "enabled"
                        else "Min Alt fence auto-disabled")
            fence.floor_changed = ""
        if not new:
            if before and not fence.breaches and not on_ground:
                self.notify(5, "Fence breach cleared")
            return
        if not self.armed:
            return
        if not on_ground:
            self.notify(5, f"{fence_names(new)} breached")
        if fence.action == 0:
            return
        sticks = self.sticks
        idle = (self.flight_mode.manual_throttle and sticks is not None and sticks.throttle <= THROTTLE_ZERO
                and not self.rc_failsafe and not fence.breaches & ALT_MAX)
        if on_ground or idle:
            self.disarm(force=True)
        elif fence.breach_depth(new) > GIVE_UP_M or fence.action not in FENCE_RTL_ACTIONS:
            self.set_mode(Mode.LAND)
        else:
            self.set_mode(Mode.RTL)

    # --- what the GCS shows --------------------------------------------------------------------------
    def status(self) -> Status:
        prearm_ok = self.frame is not None and self.prearm_failure() is None
        failsafe = ("sensors" if self.sensor_failsafe else "ekf" if self.ekf_failsafe and self.armed
                    else "gcs" if self.gcs_failsafe and self.armed
                    else "radio" if self.rc_failsafe and self.armed else "motors" if self.hardware_failsafe
                    else "battery" if self.battery.level and self.armed else "")
        age = self.rc_age_s()
        rc = RC_NONE if age is None else RC_LOST if age > self.settings.rc_fs_timeout_s else RC_OK
        fence = self.fence
        return Status(self.armed, self.mode, self.landed, self.frame, self.t, self.pwm, self.sim_link_ok,
                      prearm_ok, self.kind, tuple(self.target), failsafe, rc,
                      self.sticks.pwm if self.sticks is not None else (), self.battery.state(self.t),
                      mission_seq=self.mission.current_seq,
                      fence=FenceState(bool(fence.breaches), fence.count, fence.breach_type, fence.breach_time_s)
                      if fence.enabled else None, home=self.home_offset,
                      ekf=self.estimator.health().report() if self.estimator is not None else None,
                      gps=self.estimator.gps_reading if self.estimator is not None else None)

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
