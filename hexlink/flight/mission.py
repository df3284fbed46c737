"""A mission flown in-process: the autopilot, the simulator and the sim link's fault model in one process, in
simulated time (the flights of `hexlink experiment link-sweep` and of campaign inputs ``mission``).

``fly_cell``: GUIDED takeoff to 5 m, a 10 s hold, LAND, on the realtime sim link in simulated time: every sensor
frame and every PWM answer goes through ``hexlink.link.faults.FaultModel`` (random loss, a fixed delay with +-30%
jitter), the controller ticks on the newest frame delivered by its tick and the simulator applies the newest
answer delivered by its tick. The controller's sensor failsafe is off here (a lost frame is only stale data), so
what shows is the control laws' own tolerance.

Per cell: IAE of altitude against 5 m over a 10 s hold that starts 6 s after the takeoff command, the largest
altitude error in it, and success: 4.7 m reached, the hold within 0.5 m, then LAND to a touchdown under 1 m/s (the
fastest descent below 0.5 m) and the vehicle's own disarm.
"""

from __future__ import annotations

import math

from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot
from firmware_model.control.gains import load_preset
from firmware_model.control.loader import is_plugin_spec, load_controller
from firmware_model.interface import Mode
from firmware_model.params import ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.flight.loop import Answers, Command, Frames, LoopClock, SampledLoop
from hexlink.flight.sensor_link import ANSWER_DIRECTION, frame_sources, sensor_deliveries
from hexlink.link.faults import FaultModel, parse_faults
from hexlink.link.state import SensorFrame
from sim.params import load_vehicle
from sim.simulator import Simulator

RATE_HZ = 400.0
SUBSTEPS = 2
ALT_M = 5.0
HOLD_S = 10.0
MAX_S = 90.0                  # a cell ends by then, landed or not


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
        self.min_z_hold = math.inf

    def after_tick(self, loop: SampledLoop) -> bool:
        """The tick just flown, as the pilot saw it; True ends the flight."""
        ap, sim, period = self.ap, loop.sim, 1.0 / loop.rate_hz
        if self.side.stepped and self.phase == "arm":
            ap.set_mode(Mode.GUIDED)
            if ap.arm().result == "accepted" and ap.takeoff(ALT_M).result == "accepted":
                self.phase, self.t_phase = "takeoff", loop.clock.now
        self.side.stepped = False
        z, vz = sim.x[2], sim.x[5]
        self.z_max = max(self.z_max, z)
        if self.phase == "takeoff":
            self.reached = self.reached or z > ALT_M - 0.3
            if self.reached and sim.t - self.t_phase > 6.0:
                self.phase, self.t_phase = "hold", sim.t
        elif self.phase == "hold":
            e = abs(z - ALT_M)
            self.iae += e * period
            self.err_max = max(self.err_max, e)
            self.min_z_hold = min(self.min_z_hold, z)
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


def fly_cell(controller: str, loss: float, delay_ms: float, seed: int = 0) -> dict:
    vehicle, airframe = load_vehicle(), load_fc_airframe()
    preset, settings = load_preset("default"), load_flight_settings()
    plugin = load_controller(controller, airframe) if is_plugin_spec(controller) else None
    store = ParamStore(parameter_table(preset.smc, preset.pid, settings, "smc" if plugin else controller, RATE_HZ, 1))
    store.set("HX_FS_SENS_S", 10.0)                      # keep the failsafe out of it: laws only
    clock = LoopClock()
    ap = Autopilot(airframe, preset.smc, preset.pid, store, RATE_HZ, wall_clock=clock, plugin=plugin)
    sim = Simulator(vehicle, "rigid_body", 1.0 / (RATE_HZ * SUBSTEPS))
    spec = parse_faults(f"loss={loss},delay={delay_ms}ms,jitter={0.3 * delay_ms}ms,seed={seed}")
    ticks = int(MAX_S * RATE_HZ)
    frames = Frames(RATE_HZ, frame_sources(sensor_deliveries(spec, ticks, RATE_HZ), RATE_HZ))
    side = AutopilotSide(ap, clock)
    pilot = TakeoffHoldLand(ap, side)
    loop = SampledLoop(sim, RATE_HZ, SUBSTEPS, side, frames, Answers(faults=FaultModel(spec, ANSWER_DIRECTION)),
                       clock=clock)
    loop.fly(ticks, pilot.after_tick)
    phase, reached, iae, err_max, min_z_hold = pilot.phase, pilot.reached, pilot.iae, pilot.err_max, pilot.min_z_hold
    descent_max, z_max = pilot.descent_max, pilot.z_max
    landed = phase == "done"
    held = phase in ("land", "done")
    success = bool(reached and held and err_max < 0.5 and min_z_hold > 0.3 and landed and descent_max < 1.0)
    return {"controller": controller, "loss": loss, "delay_ms": delay_ms, "hold_iae": iae if held else None,
            "hold_max_error_m": err_max if held else None, "reached": reached, "landed": landed,
            "touchdown_speed_mps": descent_max if landed else None, "success": success, "max_altitude_m": z_max}
