"""The closed loop, in-process: a simulated vehicle and a controller, continuous or sampled.

- continuous (``rate_hz=None``): the control law is evaluated in every RK4 stage and the controller
  states are integrated with the plant, as the paper's Simulink model (docs/paper.md, section 4);
  IAE is integrated as extra ODE states.
- sampled (``rate_hz=f``): the controller ticks at f with a zero-order hold; physics runs ``substeps`` RK4 steps
  per tick, exactly the scheme of the SITL pair (``hexlink.flight.loop.SampledLoop``); an optional loop delay holds
  each command back by a whole number of physics steps. IAE is the trapezoid rule on the physics steps.
- sampled with ``link``: faults on the sensor frames (``hexlink.link.faults.FaultSpec``: loss, delay, jitter, seeded;
  ``sensor_link``): the controller ticks on the newest frame delivered by its tick, with that frame's time, and
  holds the last one while frames are lost or late; before the first frame arrives it does not tick.
- sampled with ``wire=True``: the SITL pair's computation without its sockets. Each tick's sensor frame
  is packed into the MAVLink messages of the sim link and parsed back, the flight controller's core
  (``firmware_model.flight.FlightCore``) answers with whole-microsecond PWMs in a SERVO_OUTPUT_RAW, and
  the simulator applies those PWMs. A lockstep SITL flight gives the same numbers bit for bit.

The batch kernel (``hexlink.flight.kernel``) flies the sampled loop of many vehicles at once, compiled from the very
functions of the laws this loop calls, and gives the same floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.control_law import ControlLaw, measurement_from_frame
from firmware_model.control.gains import PidGains, SmcGains
from firmware_model.control.plugin import WRENCH, ContinuousTime, Setpoint
from firmware_model.flight import ControllerChoice, build_law
from firmware_model.reference import PAPER_STEP, Reference
from hexlink.flight.loop import LIFT_OFF_M, Answers, Frames, LawSide, SampledLoop, WireSide
from hexlink.flight.metrics import axis_errors
from hexlink.flight.sensor_link import frame_sources, sensor_deliveries
from hexlink.link.airframe import Airframe
from hexlink.link.faults import FaultSpec
from sim.disturbances import DisturbanceSpec
from sim.integrator import rk4_step
from sim.noise import NoiseSpec, add_noise
from sim.params import VehicleParams, load_vehicle
from sim.simulator import Simulator

AXES = ("z", "roll", "pitch", "yaw")


@dataclass
class RunSpec:
    controller: str = "smc"                 # smc | pid | a plug-in package.module:Class (docs/controllers.md)
    preset: str = "paper"
    gains: SmcGains | PidGains | None = None   # the controller's own gains instead of the preset's (smc or pid)
    feedforward: bool | None = None         # PID: override the preset's hover feed-forward
    ideal_actuator: bool = False            # apply U unclipped (the paper's ideal-actuator diagnostic)
    fidelity: str = "paper"                 # paper | rigid_body
    vehicle: VehicleParams | None = None    # the true plant (default: hexacopter.toml)
    model: Airframe | None = None           # the controller's airframe (default: its nominal configuration)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    noise: NoiseSpec | None = None
    reference: Setpoint | Reference = PAPER_STEP
    duration_s: float = 20.0
    rate_hz: float | None = None            # None: continuous-time control
    physics_dt: float = 1e-3                # continuous mode step; sampled: see substeps
    substeps: int | None = None             # physics steps per controller tick (sampled)
    delay_s: float = 0.0                    # added loop delay (sampled only)
    record_every: int = 1                   # keep every n-th physics step in the trace
    wire: bool = False                      # sampled: through the sim link's MAVLink messages and PWMs
    link: FaultSpec | None = None           # sampled: faults on the sensor frames (module docstring)
    motor_detect_s: float | None = None     # sampled: the controller learns of a dead motor this long after it
    #                                         fails (disturbance.motors, factor 0) and mixes without it; None: never

    def resolved_substeps(self) -> int:
        if self.rate_hz is None:
            return 1
        if self.substeps is not None:
            return self.substeps
        return max(1, math.ceil(1.0 / (self.rate_hz * self.physics_dt) - 1e-9))


@dataclass
class RunResult:
    spec: RunSpec
    iae: dict[str, float]
    t: np.ndarray                # recorded times [s]
    y: np.ndarray                # true z, roll, pitch, yaw, x, y at those times
    u: np.ndarray                # commanded U1..U4 in force at those times
    mode: str                    # "continuous" or "sampled at f Hz (n physics steps)"
    lifted_off: bool = False
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)


def controller_choice(spec: RunSpec) -> ControllerChoice:
    return ControllerChoice(spec.controller, spec.preset, spec.feedforward, spec.ideal_actuator, spec.gains)


def reference_of(spec: RunSpec) -> Reference:
    ref = spec.reference
    return ref if isinstance(ref, Reference) else Reference.constant(ref)


def run(spec: RunSpec) -> RunResult:
    vehicle = spec.vehicle or load_vehicle()
    model = spec.model or load_fc_airframe()
    law = build_law(controller_choice(spec), model)
    if spec.rate_hz is None:
        return _run_continuous(spec, vehicle, law)
    return _run_sampled(spec, vehicle, law)


def _run_continuous(spec: RunSpec, vehicle: VehicleParams, law: ControlLaw) -> RunResult:
    if spec.link is not None:
        raise ValueError("sensor-link faults need a sampled controller (rate_hz)")
    sim = Simulator(vehicle, spec.fidelity, spec.physics_dt, spec.disturbance, spec.noise)
    reference = reference_of(spec)
    if len(reference.segments) > 1:
        raise ValueError("continuous-time control flies a constant reference; sample it (rate_hz) for a schedule")
    plant, ctrl, mixer, ref = sim.plant, law.controller, law.mixer, reference.segments[0][1]
    if ctrl.commands != WRENCH or not isinstance(ctrl, ContinuousTime):
        raise ValueError(f"controller {spec.controller!r} has no continuous-time form (n_states, output, derivative "
                         "returning a wrench; docs/controllers.md): sample it (rate_hz)")
    n, nc = plant.n_states, ctrl.n_states
    h = spec.physics_dt
    steps = int(round(spec.duration_s / h))
    dist_at = sim.disturbances.at
    noise = sim.noise
    held_noise = [0.0] * 12
    omega_fb = [0.0]
    last_u = [(0.0, 0.0, 0.0, 0.0)]

    def f(t: float, xa: list[float]) -> list[float]:
        x, xc = xa[:n], xa[n:n + nc]
        frame = plant.sensor_frame(x)
        if noise is not None:
            frame = add_noise(frame, held_noise)
        meas = measurement_from_frame(frame)
        u = ctrl.output(xc, meas, ref, omega_fb[0])
        last_u[0] = u
        u_plant = plant.command(mixer.rotor_speed_sq(*u))
        z, roll, pitch, yaw = plant.truth(x)[:4]
        return [*plant.derivative(x, u_plant, dist_at(t)), *ctrl.derivative(xc, meas, ref),
                *axis_errors(ref, z, roll, pitch, yaw)]

    xa = [*plant.initial_state(), *([0.0] * nc), 0.0, 0.0, 0.0, 0.0]
    rec_t, rec_y, rec_u = [], [], []
    t = 0.0
    lifted = False
    for k in range(steps):
        for jump in sim.disturbances.jumps_due(t):
            xa[:n] = plant.apply_jump(xa[:n], jump.position_m, jump.euler_rad)
        if noise is not None:
            held_noise[:] = noise.draw()
        # omega of eq (12) fed back to the SMC: from the command at the start of the step.
        frame0 = plant.sensor_frame(xa[:n])
        if noise is not None:
            frame0 = add_noise(frame0, held_noise)
        u0 = ctrl.output(xa[n:n + nc], measurement_from_frame(frame0), ref, omega_fb[0])
        omega_fb[0] = mixer.gyro_omega(mixer.rotor_speed_sq(*u0))
        if k % spec.record_every == 0:
            rec_t.append(t)
            rec_y.append(plant.truth(xa[:n]))
            rec_u.append(u0)
        xa = rk4_step(f, t, xa, h)
        xa[:n] = plant.post_step(xa[:n])
        t = (k + 1) * h
        if xa[2] > LIFT_OFF_M:
            lifted = True
    rec_t.append(t)
    rec_y.append(plant.truth(xa[:n]))
    rec_u.append(last_u[0])
    iae = dict(zip(AXES, xa[n + nc:n + nc + 4]))
    return RunResult(spec, iae, np.array(rec_t), np.array(rec_y), np.array(rec_u), "continuous",
                     lifted_off=lifted)


def _run_sampled(spec: RunSpec, vehicle: VehicleParams, law: ControlLaw) -> RunResult:
    sub = spec.resolved_substeps()
    period = 1.0 / spec.rate_hz
    h = period / sub
    sim = Simulator(vehicle, spec.fidelity, h, spec.disturbance, spec.noise)
    reference = reference_of(spec)
    ticks = int(round(spec.duration_s / period))
    delay_steps = int(round(spec.delay_s / h))
    if spec.wire and delay_steps:
        raise ValueError("wire mode has no added delay (the lockstep link answers every frame at once)")
    if spec.wire and spec.link is not None:
        raise ValueError("wire mode has no sensor-link faults (fly the SITL pair with --faults for that)")
    side = (WireSide if spec.wire else LawSide)(law, reference, spec.rate_hz, motor_detections(spec))
    sources = None
    if spec.link is not None:
        sources = frame_sources(sensor_deliveries(spec.link, ticks, spec.rate_hz), spec.rate_hz)
    loop = SampledLoop(sim, spec.rate_hz, sub, side, Frames(spec.rate_hz, sources), Answers(delay_steps),
                       reference, spec.record_every)
    loop.fly(ticks)
    loop.record()
    return RunResult(spec, loop.iae.result(), np.array(loop.rec_t), np.array(loop.rec_y), np.array(loop.rec_u),
                     sampled_mode(spec, sub, h, delay_steps), lifted_off=loop.lifted_off)


def sampled_mode(spec: RunSpec, sub: int, h: float, delay_steps: int) -> str:
    """RunResult.mode of a sampled run."""
    mode = f"sampled at {spec.rate_hz:g} Hz ({sub} physics step{'s' if sub > 1 else ''} of {h * 1e3:.3g} ms)"
    if delay_steps:
        mode += f", {delay_steps * h * 1e3:.3g} ms added delay"
    if spec.link is not None:
        mode += f", sensor-link faults {spec.link.describe()}"
    if spec.wire:
        mode += ", through the sim link's MAVLink messages"
    return mode


def motor_detections(spec: RunSpec) -> list[tuple[float, int]]:
    """(time, motor) at which the controller is told a dead motor is lost, in time order."""
    if spec.motor_detect_s is None:
        return []
    return sorted((m.t_start_s + spec.motor_detect_s, m.motor) for m in spec.disturbance.motors if m.factor == 0.0)
