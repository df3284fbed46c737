"""The closed loop, in-process: a simulated vehicle and a controller, continuous or sampled.

- continuous (``rate_hz=None``): the control law is evaluated in every RK4 stage and the controller
  states are integrated with the plant, as the paper's Simulink model (CORRECTIONS.md section 4);
  IAE is integrated as extra ODE states.
- sampled (``rate_hz=f``): the controller ticks at f with a zero-order hold; physics runs
  ``substeps`` RK4 steps per tick, exactly the scheme of the SITL pair; an optional loop delay holds
  each command back by a whole number of physics steps. IAE is the trapezoid rule on the physics steps.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from firmware_model.control_law import ControlLaw, measurement_from_frame
from firmware_model.controllers import (
    Controller,
    PidController,
    Setpoint,
    SlidingModeController,
)
from firmware_model.gains import ControllerPreset, load_preset
from sim.disturbances import DisturbanceSpec
from sim.integrator import rk4_step
from sim.kinematics import wrap_pi
from sim.noise import NoiseSpec
from sim.params import VehicleParams, load_vehicle
from sim.simulator import Simulator

PAPER_STEP = Setpoint(z=5.0, roll=math.pi / 36, pitch=math.pi / 36, yaw=math.pi / 36)
AXES = ("z", "roll", "pitch", "yaw")


@dataclass
class RunSpec:
    controller: str = "smc"                 # smc | pid
    preset: str = "paper"
    feedforward: bool | None = None         # PID: override the preset's hover feed-forward
    ideal_actuator: bool = False            # apply U unclipped (the paper's ideal-actuator diagnostic)
    fidelity: str = "paper"                 # paper | rigid_body
    vehicle: VehicleParams | None = None    # the true plant (default: hexacopter.toml)
    model: VehicleParams | None = None      # the controller's model (default: nominal)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    noise: NoiseSpec | None = None
    reference: Setpoint = PAPER_STEP
    duration_s: float = 20.0
    rate_hz: float | None = None            # None: continuous-time control
    physics_dt: float = 1e-3                # continuous mode step; sampled: see substeps
    substeps: int | None = None             # physics steps per controller tick (sampled)
    delay_s: float = 0.0                    # added loop delay (sampled only)
    record_every: int = 1                   # keep every n-th physics step in the trace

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


def build_controller(spec: RunSpec, preset: ControllerPreset, model: VehicleParams) -> Controller:
    if spec.controller == "smc":
        return SlidingModeController(preset.smc, model)
    if spec.controller == "pid":
        gains = preset.pid
        if spec.feedforward is not None and spec.feedforward != gains.hover_feedforward:
            gains = replace(gains, hover_feedforward=spec.feedforward)
        return PidController(gains, model)
    raise ValueError(f"unknown controller {spec.controller!r}")


def _truth(euler_state: tuple[float, ...]) -> tuple[float, float, float, float, float, float]:
    s = euler_state
    return (s[2], s[6], s[7], s[8], s[0], s[1])


def _abs_errors(ref: Setpoint, s: tuple[float, ...]) -> tuple[float, float, float, float]:
    return (abs(ref.z - s[2]), abs(ref.roll - s[6]), abs(ref.pitch - s[7]), abs(wrap_pi(ref.yaw - s[8])))


def run(spec: RunSpec) -> RunResult:
    vehicle = spec.vehicle or load_vehicle()
    model = spec.model or load_vehicle()
    preset = load_preset(spec.preset)
    controller = build_controller(spec, preset, model)
    law = ControlLaw(controller, model, ideal_actuator=spec.ideal_actuator)
    if spec.rate_hz is None:
        return _run_continuous(spec, vehicle, law)
    return _run_sampled(spec, vehicle, law)


def _run_continuous(spec: RunSpec, vehicle: VehicleParams, law: ControlLaw) -> RunResult:
    sim = Simulator(vehicle, spec.fidelity, spec.physics_dt, spec.disturbance, spec.noise)
    plant, ctrl, mixer, ref = sim.plant, law.controller, law.mixer, spec.reference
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
            frame = [a + b for a, b in zip(frame, held_noise)]
        meas = measurement_from_frame(frame)
        u = ctrl.output(xc, meas, ref, omega_fb[0])
        last_u[0] = u
        u_plant = plant.command(mixer.rotor_speed_sq(*u))
        truth = plant.euler_state(x)
        return [*plant.derivative(x, u_plant, dist_at(t)), *ctrl.derivative(xc, meas, ref),
                *_abs_errors(ref, truth)]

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
            frame0 = [a + b for a, b in zip(frame0, held_noise)]
        u0 = ctrl.output(xa[n:n + nc], measurement_from_frame(frame0), ref, omega_fb[0])
        omega_fb[0] = mixer.gyro_omega(mixer.rotor_speed_sq(*u0))
        if k % spec.record_every == 0:
            rec_t.append(t)
            rec_y.append(_truth(plant.euler_state(xa[:n])))
            rec_u.append(u0)
        xa = rk4_step(f, t, xa, h)
        xa[:n] = plant.post_step(xa[:n])
        t = (k + 1) * h
        if xa[2] > 0.05:
            lifted = True
    rec_t.append(t)
    rec_y.append(_truth(plant.euler_state(xa[:n])))
    rec_u.append(last_u[0])
    iae = dict(zip(AXES, xa[n + nc:n + nc + 4]))
    return RunResult(spec, iae, np.array(rec_t), np.array(rec_y), np.array(rec_u), "continuous",
                     lifted_off=lifted)


def _run_sampled(spec: RunSpec, vehicle: VehicleParams, law: ControlLaw) -> RunResult:
    sub = spec.resolved_substeps()
    period = 1.0 / spec.rate_hz
    h = period / sub
    sim = Simulator(vehicle, spec.fidelity, h, spec.disturbance, spec.noise)
    ref = spec.reference
    ticks = int(round(spec.duration_s / period))
    delay_steps = int(round(spec.delay_s / h))
    pending: deque[tuple[int, list[float], tuple]] = deque()
    in_force = (0.0, 0.0, 0.0, 0.0)
    iae = [0.0, 0.0, 0.0, 0.0]
    err_prev = _abs_errors(ref, sim.euler_state())
    rec_t, rec_y, rec_u = [], [], []
    lifted = False
    for tick in range(ticks):
        w2 = law.tick(sim.sensor_frame(), ref, period)
        if delay_steps == 0:
            sim.set_command(w2)
            in_force = law.last_wrench
        else:
            pending.append((sim.steps + delay_steps, w2, law.last_wrench))
        for j in range(sub):
            while pending and pending[0][0] <= sim.steps:
                _, cmd, in_force = pending.popleft()
                sim.set_command(cmd)
            if (tick * sub + j) % spec.record_every == 0:
                rec_t.append(sim.t)
                rec_y.append(_truth(sim.euler_state()))
                rec_u.append(in_force)
            sim.advance(1)
            err = _abs_errors(ref, sim.euler_state())
            for i in range(4):
                iae[i] += 0.5 * h * (err[i] + err_prev[i])
            err_prev = err
            if sim.x[2] > 0.05:
                lifted = True
    rec_t.append(sim.t)
    rec_y.append(_truth(sim.euler_state()))
    rec_u.append(in_force)
    mode = f"sampled at {spec.rate_hz:g} Hz ({sub} physics step{'s' if sub > 1 else ''} of {h * 1e3:.3g} ms)"
    if delay_steps:
        mode += f", {delay_steps * h * 1e3:.3g} ms added delay"
    return RunResult(spec, dict(zip(AXES, iae)), np.array(rec_t), np.array(rec_y), np.array(rec_u), mode,
                     lifted_off=lifted)
