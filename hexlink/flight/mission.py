"""A mission flown in-process: the autopilot, the simulator and the sim link's fault model in one process, in
simulated time (the flights of `hexlink experiment link-sweep` and of campaign inputs ``mission``).

``fly_cell``: GUIDED takeoff to 5 m, a 10 s hold, LAND, on the realtime sim link in simulated time: every sensor
frame and every PWM answer goes through ``hexlink.link.faults.FaultModel`` (random loss, a fixed delay with +-30%
jitter), the controller ticks on the newest frame delivered by its tick and the simulator applies the newest
answer delivered by its tick. The controller's sensor failsafe is off here (a lost frame is only stale data), so
what shows is the control laws' own tolerance.

Per cell: IAE of altitude against 5 m over a 10 s hold that starts 6 s after the takeoff command, the largest
altitude error in it, and success: 4.7 m reached, the hold within 0.5 m, then LAND to a touchdown under 1 m/s (the
fastest descent below 0.5 m) and the vehicle's own disarm. On its estimator (``sensors``) also: the hold's IAE of the
estimated altitude the autopilot flew on, the farthest the true position got from where the hold began
(horizontally), when the hold started (simulated s), the estimate's worst z error, whether
the EKF failsafe set in, whether the vehicle crashed, and how often it refused the takeoff once armed. The
autopilot decides at arming whether it is on the ground from the one frame it has; on the estimate that frame may
not look landed (the takeoff is then refused, "already flying"). The pilot disarms (forced), arms again and retries,
for REFUSED_S at most (then the cell fails, takeoff_refused).

``fly_waypoints``: the same link and vehicle, a small AUTO mission: takeoff to 5 m, a 20 m square of four waypoints
at 5 m flown on through its corners (reached within WPNAV_RADIUS, ArduCopter's 2 m), LAND at the last one. Per
flight: the cross-track error of the true horizontal position against each straight leg while it is flown, away
from the corners the vehicle turns inside WPNAV_RADIUS (RMS and maximum, ``hexlink.flight.metrics.cross_track``);
the largest altitude error on the legs; the time each item was reached (MISSION_ITEM_REACHED) and the whole
mission's (AUTO to the vehicle's own disarm, landed); whether it crashed; and success: every item reached in
order, a touchdown under 1 m/s and the vehicle's own disarm, no crash.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot
from firmware_model.control.gains import load_preset
from firmware_model.control.loader import is_plugin_spec, load_controller
from firmware_model.interface import Mode
from firmware_model.mission.items import MISSION, NAV_LAND, NAV_TAKEOFF, NAV_WAYPOINT, PlanItem
from firmware_model.params import ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.flight.loop import Answers, Command, Frames, LoopClock, SampledLoop
from hexlink.flight.metrics import cross_track_stats
from hexlink.flight.raw_side import RawSensorSide, with_sensors
from hexlink.flight.sensor_link import ANSWER_DIRECTION, frame_sources, sensor_deliveries
from hexlink.link.faults import FaultModel, parse_faults
from hexlink.link.state import SensorFrame
from sim.params import load_vehicle
from sim.sensors.faults import SensorFaultSpec, parse_sensor_faults
from sim.simulator import Simulator

RATE_HZ = 400.0
SUBSTEPS = 2
ALT_M = 5.0
HOLD_S = 10.0
MAX_S = 90.0                  # a cell ends by then, landed or not
SQUARE_M = 20.0               # the waypoint mission's square, flown at ALT_M
MISSION_MAX_S = 120.0         # a waypoint mission ends by then, landed or not
TOUCHDOWN_MPS = 1.0           # a landing faster than this fails the flight
REFUSED_S = 5.0               # a vehicle that refuses the takeoff (disarmed, armed again) this long fails the cell


class AutopilotSide:
    """The autopilot as the flight controller of an in-process flight: it steps on the frame it has, at the loop's
    time (its wall clock)."""

    def __init__(self, ap: Autopilot, clock: LoopClock):
        self.ap, self.clock = ap, clock
        self.stepped = False                  # the autopilot stepped in the tick just flown

    def tick(self, tick: int, t_us: int, frame: SensorFrame, sim_t: float) -> Command:
        self.stepped = True
        pwm = self.ap.step(t_us, frame, received_wall=self.clock.now)
        return Command(None, pwm, self.ap.law.last_wrench)


class TakeoffHoldLand:
    """The cell's pilot and its judge: GUIDED, arm and take off once the vehicle has its sensors; after 6 s at
    altitude a 10 s hold (its IAE and worst error against 5 m), then LAND and the vehicle's own disarm."""

    def __init__(self, ap: Autopilot, side: AutopilotSide):
        self.ap, self.side = ap, side
        self.phase, self.t_phase = "arm", 0.0
        self.reached = False
        self.iae = self.err_max = self.descent_max = self.z_max = 0.0
        self.iae_estimate = 0.0               # on a raw-sensor flight: of the estimate the autopilot flew on
        self.t_hold = math.nan
        self.xy_hold = (0.0, 0.0)             # the true horizontal position when the hold began
        self.drift_max = 0.0                  # the farthest the vehicle got from it in the hold [m]
        self.t_refused = math.nan             # when an armed vehicle first refused the takeoff
        self.retries = 0                      # takeoffs refused once armed (each followed by a disarm)
        self.min_z_hold = math.inf

    def after_tick(self, loop: SampledLoop) -> bool:
        """The tick just flown, as the pilot saw it; True ends the flight."""
        ap, sim, period = self.ap, loop.sim, 1.0 / loop.rate_hz
        if self.side.stepped and self.phase == "arm":
            ap.set_mode(Mode.GUIDED)
            if ap.arm().result == "accepted":
                if ap.takeoff(ALT_M).result == "accepted":
                    self.phase, self.t_phase = "takeoff", loop.clock.now
                else:                         # armed "in the air" on the ground: disarm, arm again next tick
                    self.t_refused = sim.t if math.isnan(self.t_refused) else self.t_refused
                    self.retries += 1
                    ap.disarm(force=True, why="Disarming: the takeoff was refused")
        self.side.stepped = False
        if self.phase == "arm" and sim.t - self.t_refused > REFUSED_S:     # refused all along: give up
            return True
        z, vz = sim.x[2], sim.x[5]
        self.z_max = max(self.z_max, z)
        if self.phase == "takeoff":
            self.reached = self.reached or z > ALT_M - 0.3
            if self.reached and sim.t - self.t_phase > 6.0:
                self.phase, self.t_phase = "hold", sim.t
                self.t_hold, self.xy_hold = sim.t, (sim.x[0], sim.x[1])
        elif self.phase == "hold":
            e = abs(z - ALT_M)
            self.iae += e * period
            if isinstance(self.side, RawSensorSide):
                self.iae_estimate += abs(self.side.estimate_z - ALT_M) * period
            self.err_max = max(self.err_max, e)
            self.min_z_hold = min(self.min_z_hold, z)
            self.drift_max = max(self.drift_max, math.hypot(sim.x[0] - self.xy_hold[0], sim.x[1] - self.xy_hold[1]))
            if sim.t - self.t_phase >= HOLD_S:
                ap.land()
                self.phase = "land"
        elif self.phase == "land":
            if z < 0.5:
                self.descent_max = max(self.descent_max, -vz)
            if not ap.armed:
                self.phase = "done"
                return True
        return self.phase == "takeoff" and sim.t - self.t_phase > 20.0         # never got there


def _flight(controller: str, loss: float, delay_ms: float, seed: int, max_s: float, sensors: Sensors | None = None,
            **params: float) -> tuple[Autopilot, AutopilotSide | RawSensorSide, SampledLoop, int]:
    """The autopilot (``params`` set in its store) and the default vehicle on the faulty realtime link, ready to fly
    ``max_s`` simulated seconds: the autopilot, its side of the loop, the loop and its ticks. ``sensors``: fly on the
    estimator from the raw sensors instead (on a clean link)."""
    vehicle, airframe = load_vehicle(), load_fc_airframe()
    if sensors is not None:
        if loss or delay_ms:
            raise ValueError("a raw-sensor mission flight flies a clean link (loss 0, link_delay_ms 0)")
        vehicle = with_sensors(vehicle, sensors.imu_noise_x, sensors.gps_rate_hz, sensors.gps_latency_s, seed)
    preset, settings = load_preset("default"), load_flight_settings()
    plugin = load_controller(controller, airframe) if is_plugin_spec(controller) else None
    store = ParamStore(parameter_table(preset.smc, preset.pid, settings, "smc" if plugin else controller, RATE_HZ, 1))
    store.set("HX_FS_SENS_S", 10.0)                      # keep the failsafe out of it: laws only
    for name, value in params.items():
        store.set(name, value)
    clock = LoopClock()
    ap = Autopilot(airframe, preset.smc, preset.pid, store, RATE_HZ, wall_clock=clock, plugin=plugin)
    sim = Simulator(vehicle, "rigid_body", 1.0 / (RATE_HZ * SUBSTEPS))
    spec = parse_faults(f"loss={loss},delay={delay_ms}ms,jitter={0.3 * delay_ms}ms,seed={seed}")
    ticks = int(max_s * RATE_HZ)
    frames = Frames(RATE_HZ, frame_sources(sensor_deliveries(spec, ticks, RATE_HZ), RATE_HZ))
    # a clean link applies each answer at once, as the fault model would, without drawing its fate
    answers = Answers() if spec.empty else Answers(faults=FaultModel(spec, ANSWER_DIRECTION))
    side = AutopilotSide(ap, clock) if sensors is None else \
        RawSensorSide(ap, clock, sim, vehicle, airframe.home, sensor_faults(sensors.faults))
    loop = SampledLoop(sim, RATE_HZ, SUBSTEPS, side, frames, answers, clock=clock)
    return ap, side, loop, ticks


class Sensors(NamedTuple):
    """A raw-sensor flight's sensors (``hexlink.flight.raw_side.with_sensors``)."""

    imu_noise_x: float = 1.0
    gps_rate_hz: float | None = None
    gps_latency_s: float | None = None
    faults: str | SensorFaultSpec | None = None    # sensor faults, inline (``sim.sensors.faults``): "gps_lost@28"


def sensor_faults(faults: str | SensorFaultSpec | None) -> SensorFaultSpec | None:
    """``Sensors.faults`` as a spec: an inline text parsed, a spec as it is."""
    if isinstance(faults, str):
        return parse_sensor_faults(faults) if faults else None
    return faults


def fly_cell(controller: str, loss: float, delay_ms: float, seed: int = 0, sensors: Sensors | None = None) -> dict:
    """The takeoff-hold-land cell; with ``sensors`` the autopilot flies on its estimator (docs/campaigns.md)."""
    ap, side, loop, ticks = _flight(controller, loss, delay_ms, seed, MAX_S + (30.0 if sensors else 0.0), sensors)
    pilot = TakeoffHoldLand(ap, side)
    loop.fly(ticks, pilot.after_tick)
    phase, reached, iae, err_max, min_z_hold = pilot.phase, pilot.reached, pilot.iae, pilot.err_max, pilot.min_z_hold
    descent_max, z_max = pilot.descent_max, pilot.z_max
    landed = phase == "done"
    held = phase in ("land", "done")
    success = bool(reached and held and err_max < 0.5 and min_z_hold > 0.3 and landed and descent_max < 1.0)
    return {"controller": controller, "loss": loss, "delay_ms": delay_ms, "hold_iae": iae if held else None,
            "hold_max_error_m": err_max if held else None, "reached": reached, "landed": landed,
            "touchdown_speed_mps": descent_max if landed else None, "success": success, "max_altitude_m": z_max,
            **({"estimate_z_error_max_m": side.estimate_error, "ekf_failsafe": side.ekf_failsafes > 0,
                "hold_iae_estimate": pilot.iae_estimate if held else None,
                "hold_start_s": pilot.t_hold if held else None, "crashed": ap.crashes > 0,
                "hold_drift_max_m": pilot.drift_max if held else None,
                "takeoff_retries": pilot.retries, "takeoff_refused": phase == "arm" and pilot.retries > 0}
               if sensors is not None else {})}


def fly_seconds(controller: str, seconds: float, sensors: Sensors | None = None) -> int:
    """The takeoff-hold-land cell on a clean link for exactly ``seconds`` of simulated time: the pilot's part, then
    the vehicle left as it is (the scenario bench's floor for flights on the estimator). The ticks flown."""
    ap, side, loop, _ = _flight(controller, 0.0, 0.0, 0, seconds, sensors)
    ticks = int(round(seconds * RATE_HZ))
    loop.fly(ticks, TakeoffHoldLand(ap, side).after_tick)
    loop.fly(ticks - loop.tick)
    return loop.tick


def square_plan(side_m: float = SQUARE_M, alt_m: float = ALT_M) -> tuple[PlanItem, ...]:
    """Home, a takeoff where the vehicle is, the four corners of a square from home (x north, y west, z up) and a
    LAND where the last one is."""
    corners = ((side_m, 0.0), (side_m, side_m), (0.0, side_m), (0.0, 0.0))
    items = [PlanItem(0, NAV_WAYPOINT, (0.0,) * 4, 0.0, 0.0, 0.0, True),
             PlanItem(1, NAV_TAKEOFF, (0.0,) * 4, 0.0, 0.0, alt_m, False)]
    items += [PlanItem(2 + i, NAV_WAYPOINT, (0.0,) * 4, x, y, alt_m, True) for i, (x, y) in enumerate(corners)]
    items.append(PlanItem(len(items), NAV_LAND, (0.0,) * 4, 0.0, 0.0, 0.0, False))
    return tuple(items)


class WaypointPilot:
    """The waypoint mission's pilot and its judge: GUIDED, arm, AUTO once the vehicle has its sensors (the plan's
    takeoff lifts off); the items reached and when, the true path on each leg (from the item before a waypoint
    reached to that waypoint reached), the touchdown and the vehicle's own disarm."""

    def __init__(self, ap: Autopilot, side: AutopilotSide, plan: tuple[PlanItem, ...]):
        self.ap, self.side, self.plan = ap, side, plan
        self.phase, self.t0 = "arm", 0.0
        self.reached: dict[int, float] = {}                 # seq -> seconds after the AUTO command
        self.order: list[int] = []
        self.legs = {it.seq: [] for it in plan if it.command == NAV_WAYPOINT and it.seq > 0}
        self.alt_err_max = self.descent_max = 0.0
        self.t_end: float | None = None

    def leg(self) -> int | None:
        """The waypoint being flown to: its item before it reached, itself not yet."""
        for seq in self.legs:
            if seq - 1 in self.reached and seq not in self.reached:
                return seq
        return None

    def after_tick(self, loop: SampledLoop) -> bool:
        ap, sim = self.ap, loop.sim
        if self.side.stepped and self.phase == "arm":
            ap.set_plan(MISSION, self.plan)
            ap.set_mode(Mode.GUIDED)
            if ap.arm().result == "accepted" and ap.set_mode(Mode.AUTO).result == "accepted":
                self.phase, self.t0 = "mission", loop.clock.now
        self.side.stepped = False
        if self.phase != "mission":
            return False
        for seq in ap.drain_reached():
            self.order.append(seq)
            self.reached.setdefault(seq, sim.t - self.t0)
        leg = self.leg()
        if leg is not None:
            self.legs[leg].append((sim.x[0], sim.x[1]))
            self.alt_err_max = max(self.alt_err_max, abs(sim.x[2] - self.plan[leg].z))
        if self.order and self.order[-1] == max(self.legs) and sim.x[2] < 0.5:
            self.descent_max = max(self.descent_max, -sim.x[5])
        if not ap.armed:
            self.phase, self.t_end = "done", sim.t - self.t0
            return True
        return False

    def leg_paths(self) -> list[tuple[np.ndarray, tuple[float, float], tuple[float, float]]]:
        """Per leg flown: its true horizontal path, and the leg's start (the item before, or for the takeoff, where
        the vehicle took off: home) and end."""
        items = {it.seq: it for it in self.plan}
        out = []
        for seq, path in self.legs.items():
            before = items[seq - 1]
            a = (before.x, before.y) if before.has_position else (0.0, 0.0)
            out.append((np.array(path).reshape(-1, 2), a, (items[seq].x, items[seq].y)))
        return out


def fly_waypoints(controller: str, loss: float, delay_ms: float, seed: int = 0, sensors: Sensors | None = None) -> dict:
    """The waypoint mission on the faulty link: its row of metrics (the module's docstring); with ``sensors`` on the
    estimator."""
    ap, side, loop, ticks = _flight(controller, loss, delay_ms, seed, MISSION_MAX_S + (30.0 if sensors else 0.0),
                                    sensors)
    plan = square_plan()
    pilot = WaypointPilot(ap, side, plan)
    loop.fly(ticks, pilot.after_tick)
    rms, worst = cross_track_stats(pilot.leg_paths(), trim_m=ap.params.get("WPNAV_RADIUS") / 100.0)
    nav = [it.seq for it in plan[1:] if it.command != NAV_LAND]
    landed = pilot.phase == "done" and ap.crashes == 0
    all_reached = pilot.order == nav
    row = {"xtrack_rms_m": None if math.isnan(rms) else rms, "xtrack_max_m": None if math.isnan(worst) else worst,
           "leg_alt_max_error_m": pilot.alt_err_max if pilot.order else None,
           **{f"wp{seq}_s": pilot.reached.get(seq) for seq in nav},
           "mission_s": pilot.t_end if landed else None, "crashed": ap.crashes > 0,
           "reached": len(set(pilot.order) & set(nav)), "landed": landed,
           "touchdown_speed_mps": pilot.descent_max if landed else None}
    row["success"] = bool(all_reached and landed and pilot.descent_max < TOUCHDOWN_MPS)
    return row


# the campaign input ``mission``: its name -> the flight, (controller, loss, one-way delay [ms], seed, sensors) -> its
# row
MISSIONS: dict[str, Callable[..., dict]] = {"takeoff-hold-land": fly_cell,
                                                                "waypoints": fly_waypoints}
