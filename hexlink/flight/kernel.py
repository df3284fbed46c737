"""The vectorised flight kernel: the sampled closed loop (``hexlink.flight.loop.SampledLoop``, as
``closed_loop.run`` flies it) for N vehicles at once, compiled.

Each vehicle has its own plant (paper or rigid_body, its own parameters), controller (smc or pid, its own gains and
model), reference schedule, disturbances, sensor noise, sensor-link faults, rate, substeps, added delay and duration.
The loop (``hexlink.flight.kernel_loop``) calls the very functions of the laws the per-vehicle path calls, compiled
with numba, and runs vehicle by vehicle, the vehicles shared among the machine's cores; the two give the same floats
(tests/campaign/test_kernel.py asserts it with ==).

Here, in Python: each spec becomes a ``Case`` (a typed record of the laws' own parameter records and the loop's
configuration) and the cases one structured array; what is random or scheduled is made with the generators the
per-vehicle path uses (``SensorNoise`` rows, the link's ``FaultModel`` fates) and passed in as arrays.

``fly_batch(specs)`` flies them and returns ``RunResult``s; ``kernel_supports(spec)`` says why a spec cannot be flown
here (None if it can): continuous-time control, wire mode and plug-in controllers need ``closed_loop.run``. numba is
imported with the loop, on the first batch: importing this module costs nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.controllers import PidController, SlidingModeController
from firmware_model.control.gains import load_preset
from firmware_model.control.mixer import MixerTable
from firmware_model.control.pid import PidLaw
from firmware_model.control.smc import SmcLaw
from firmware_model.flight import build_law
from firmware_model.reference import Reference, ReferenceTable
from hexlink.flight.closed_loop import (
    AXES,
    RunResult,
    RunSpec,
    controller_choice,
    motor_detections,
    reference_of,
    sampled_mode,
)
from hexlink.flight.metrics import axis_errors
from hexlink.flight.sensor_link import frame_sources, sensor_deliveries
from hexlink.link.records import records_array
from sim.disturbances import DisturbanceSchedule, DisturbanceTable
from sim.noise import SensorNoise
from sim.paper_model import PaperModel
from sim.params import load_vehicle
from sim.plants import FIDELITIES, make_plant
from sim.rigid_body import RigidBody, motor_lag, start_wrench

PAPER, RIGID = 0, 1                 # Case.fidelity (kernel_loop's PAPER, RIGID)
SMC, PID = 0, 1                     # Case.controller
NOISE_CHUNK_TICKS = 1024            # ticks of noise handed to the loop at a time (bounds the memory of big batches)
MAX_EVENTS = 8                      # force, thrust and jump events per vehicle
MAX_SEGMENTS = 32                   # reference segments per vehicle
MAX_PENDING = 16                    # commands held back by an added delay at once
# One layout for every batch, so the compiled loop has one signature (compiled once, then loaded from numba's cache).
TABLE_SHAPES = {"forces": (MAX_EVENTS, 8), "thrust": (MAX_EVENTS, 3), "jumps": (MAX_EVENTS, 7),
                "starts": (MAX_SEGMENTS,), "setpoints": (MAX_SEGMENTS, 12)}


class Case(NamedTuple):
    """One vehicle of a batch: the loop's configuration and every law's own parameter record (both plants and both
    controllers, from its own vehicle file and gains: ``fidelity`` and ``controller`` say which fly)."""

    fidelity: int
    controller: int
    ticks: int
    substeps: int
    record_every: int
    delay_steps: int
    noise: bool
    noise_row: int
    link: bool
    link_row: int
    rate_hz: float
    period: float
    h: float
    rigid: RigidBody
    lag: tuple[float, float]
    paper: PaperModel
    smc: SmcLaw
    pid: PidLaw
    mixer: MixerTable
    mixer_lost: MixerTable            # the mixer the controller switches to when told a motor died
    reference: ReferenceTable
    disturbance: DisturbanceTable
    jumps: tuple[tuple[float, ...], ...]     # rows t, position (3), Euler angles (3), in time order
    n_jumps: int
    motor_fail_s: float               # when a motor fails (inf: none)
    motor_health: tuple[float, ...]   # then what each motor makes of its command
    motor_detect_s: float             # when the controller is told (inf: never)


def kernel_supports(spec: RunSpec) -> str | None:
    """None if ``fly_batch`` can fly ``spec``, else why not (then fly it with ``closed_loop.run``)."""
    if spec.rate_hz is None:
        return "continuous-time control (rate_hz None): the kernel flies the sampled loop only"
    if spec.wire:
        return "wire mode (MAVLink messages and whole-microsecond PWMs): closed_loop.run only"
    if spec.controller not in ("smc", "pid"):
        return f"controller {spec.controller!r} is a plug-in: only the built-in smc and pid are compiled"
    if spec.fidelity not in FIDELITIES:
        return f"unknown plant fidelity {spec.fidelity!r}"
    if not (spec.rate_hz > 0 and math.isfinite(spec.rate_hz)):
        return "rate_hz must be positive"
    if len({m.t_start_s for m in spec.disturbance.motors}) > 1:
        return "motor failures at more than one time: the kernel flies one failure event per vehicle"
    d = spec.disturbance
    if max(len(d.forces), len(d.thrust), len(d.jumps)) > MAX_EVENTS:
        return f"more than {MAX_EVENTS} force, thrust or jump events"
    if isinstance(spec.reference, Reference) and len(spec.reference.segments) > MAX_SEGMENTS:
        return f"a reference of more than {MAX_SEGMENTS} segments"
    sub = spec.resolved_substeps()
    if _pending(sub, int(round(spec.delay_s / (1.0 / spec.rate_hz / sub)))) > MAX_PENDING:
        return f"a loop delay that holds back more than {MAX_PENDING} commands at once"
    return None


def _pending(substeps: int, delay_steps: int) -> int:
    """Commands held back by an added delay at most at once: ceil(delay / substeps) + 1 (and one spare)."""
    return 1 + -(-delay_steps // substeps) + 1


def _record_rows(steps: int, every: int) -> int:
    """Rows of a trace: every ``every``-th physics step, plus the final state."""
    return -(-steps // every) + 1


def fly_batch(specs: Sequence[RunSpec], record_every: int | None = None,
              parallel: bool = True) -> list[RunResult]:
    """Fly every spec (each ``kernel_supports``) and return one ``RunResult`` per spec, in order.

    ``record_every``: keep every n-th physics step in the traces t, y, u (as ``RunSpec.record_every``); None keeps
    only the first and the final state. ``parallel``: the vehicles are shared among numba's threads (one per core
    unless NUMBA_NUM_THREADS or numba.set_num_threads say fewer; never more than vehicles); False flies them on one
    thread (for a caller that runs several processes itself). One compiled loop serves both: numba's parallel build
    of it runs 1.5x faster than its plain build even on one thread (measured), so there is no serial build.
    """
    specs = list(specs)
    for spec in specs:
        why = kernel_supports(spec)
        if why is not None:
            raise ValueError(f"the batch kernel cannot fly this spec: {why}")
    if not specs:
        return []
    if record_every is not None and record_every < 1:
        raise ValueError("record_every must be >= 1 (or None)")
    from hexlink.flight import kernel_loop  # noqa: PLC0415 - numba: loaded (and the loop compiled) by the first batch
    batch = Batch(specs, record_every)
    batch.fly(kernel_loop.fly, threads=len(specs) if parallel else 1)
    return batch.results()


class Batch:
    """The arrays of one call: the cases, the loop's state per vehicle, the traces, the noise and the link's
    fates."""

    def __init__(self, specs: list[RunSpec], record_every: int | None):
        self.specs = specs
        default_vehicle, default_model = load_vehicle(), load_fc_airframe()
        laws: dict = {}
        presets: dict = {}
        idle_rigid, idle_paper = RigidBody.of(default_vehicle), PaperModel.of(default_vehicle)
        cases, x0s, u0s, f0s, err0s = [], [], [], [], []
        self.noises: list[tuple[int, SensorNoise]] = []
        links: list[np.ndarray] = []
        self.sub_h: list[tuple[int, float, int]] = []
        steps_of = []
        for i, spec in enumerate(specs):
            vehicle = spec.vehicle or default_vehicle
            model = spec.model or default_model
            choice = controller_choice(spec)
            key = (choice, id(model))
            if key not in laws:
                if choice.preset not in presets:
                    presets[choice.preset] = load_preset(choice.preset)
                laws[key] = (build_law(choice, model, presets[choice.preset]), model)
            law = laws[key][0]
            sub = spec.resolved_substeps()
            period = 1.0 / spec.rate_hz
            h = period / sub
            ticks = int(round(spec.duration_s / period))
            delay = int(round(spec.delay_s / h))
            self.sub_h.append((sub, h, delay))
            steps_of.append(ticks * sub)
            plant = make_plant(spec.fidelity, vehicle)
            # the plant that does not fly keeps the default vehicle's numbers, made once: the loop never reads them
            rigid = plant.params if spec.fidelity == "rigid_body" else idle_rigid
            paper = plant.params if spec.fidelity == "paper" else idle_paper
            ctrl = law.controller
            noise_row = link_row = -1
            if spec.noise is not None:
                noise_row = len(self.noises)
                self.noises.append((i, SensorNoise(spec.noise)))
            if spec.link is not None:
                link_row = len(links)
                links.append(frame_sources(sensor_deliveries(spec.link, ticks, spec.rate_hz), spec.rate_hz))
            schedule = DisturbanceSchedule(spec.disturbance)
            fail_s, health, detect_s, lost = self._motor_failure(spec, schedule, law.mixer)
            reference = reference_of(spec)
            x0 = plant.initial_state()
            x0s.append(x0)
            u0s.append(plant.command((0.0,) * 6))
            f0s.append(start_wrench(rigid, x0) if spec.fidelity == "rigid_body" else (0.0,) * 5)
            truth = plant.truth(x0)
            err0s.append(axis_errors(reference.at(0.0), truth[0], truth[1], truth[2], truth[3]))
            gains = presets[choice.preset]
            smc = ctrl.law if type(ctrl) is SlidingModeController else SmcLaw.of(gains.smc, ctrl.model)
            pid = ctrl.gains if type(ctrl) is PidController else gains.pid
            cases.append(Case(
                fidelity=RIGID if spec.fidelity == "rigid_body" else PAPER,
                controller=SMC if type(ctrl) is SlidingModeController else PID,
                ticks=ticks, substeps=sub, record_every=0, delay_steps=delay, noise=noise_row >= 0,
                noise_row=noise_row, link=link_row >= 0, link_row=link_row, rate_hz=spec.rate_hz, period=period, h=h,
                rigid=rigid, lag=motor_lag(rigid, h), paper=paper, smc=smc, pid=PidLaw.of(pid, ctrl.model, period),
                mixer=law.mixer.table, mixer_lost=lost.table, reference=reference.table(),
                disturbance=schedule.table,
                jumps=tuple((j.t_s, *j.position_m, *j.euler_rad) for j in sorted(spec.disturbance.jumps,
                                                                                  key=lambda j: j.t_s)),
                n_jumps=len(spec.disturbance.jumps), motor_fail_s=fail_s, motor_health=health,
                motor_detect_s=detect_s))
        # None: only the first and the last state (a stride no flight reaches)
        self.every = record_every or max(steps_of) + 1
        cases = [c._replace(record_every=self.every) for c in cases]
        self.cases = records_array(cases, TABLE_SHAPES)
        self.max_ticks = int(self.cases["ticks"].max())
        # Sensor-link sources per tick and a ring of recent frames deep enough for the oldest frame accepted.
        self.sources = np.full((max(1, len(links)), max(1, self.max_ticks)), -1, dtype=np.int64)
        depth = 1
        for row, sources in enumerate(links):
            self.sources[row, :len(sources)] = sources
            ticks_idx = np.arange(len(sources))
            changed = np.nonzero(np.diff(np.concatenate(([-1], sources))) > 0)[0]
            if len(changed):
                depth = max(depth, int((ticks_idx[changed] - sources[changed]).max()) + 1)
        self.ring = np.zeros((max(1, len(links)), depth, 12))
        n = len(specs)
        self.states = np.zeros(n, dtype=_state_dtype(MAX_PENDING))
        self.states["src"] = -1
        self.states["x"] = [x + (0.0,) * (19 - len(x)) for x in x0s]
        self.states["u"] = [u + (0.0,) * (6 - len(u)) for u in u0s]
        self.states["f_end"] = f0s
        self.states["err_prev"] = err0s
        self.rows = [_record_rows(steps, self.every) for steps in steps_of]
        self.rec_t = np.zeros((n, max(self.rows)))
        self.rec_y = np.zeros((n, max(self.rows), 6))
        self.rec_u = np.zeros((n, max(self.rows), 4))
        for i in np.nonzero(self.cases["ticks"] == 0)[0]:       # no tick: the trace is the initial state
            vehicle = specs[i].vehicle or default_vehicle
            self.rec_y[i, 0] = make_plant(specs[i].fidelity, vehicle).truth(x0s[i])
            self.states[i]["rec"] = 1

    @staticmethod
    def _motor_failure(spec: RunSpec, schedule: DisturbanceSchedule, mixer):
        """(when a motor fails, each motor's share after it, when the controller is told, the mixer it then
        switches to: ``closed_loop.motor_detections``)."""
        motors = spec.disturbance.motors
        if not motors:
            return math.inf, (1.0,) * 6, math.inf, mixer
        t_fail = motors[0].t_start_s
        health = schedule.motor_health(t_fail) or (1.0,) * 6
        lost = motor_detections(spec)
        for _, motor in lost:
            mixer = mixer.without(motor)
        return t_fail, tuple(health), lost[0][0] if lost else math.inf, mixer

    def fly(self, loop, threads: int) -> None:
        chunk = NOISE_CHUNK_TICKS if self.noises else max(1, self.max_ticks)
        noise = np.zeros((max(1, len(self.noises)), chunk, 12))
        for c0 in range(0, self.max_ticks, chunk):
            c1 = min(c0 + chunk, self.max_ticks)
            for row, (i, gen) in enumerate(self.noises):
                take = max(0, min(c1, int(self.cases[i]["ticks"])) - c0)
                if take:
                    noise[row, :take] = gen.draw_rows(take)
            loop(c0, c1, self.cases, self.states, self.rec_t, self.rec_y, self.rec_u, noise, self.sources, self.ring,
                 threads)

    def results(self) -> list[RunResult]:
        out = []
        for i, spec in enumerate(self.specs):
            sub, h, delay = self.sub_h[i]
            st = self.states[i]
            rows = int(st["rec"])
            out.append(RunResult(spec, dict(zip(AXES, (float(v) for v in st["iae"]))), self.rec_t[i, :rows].copy(),
                                 self.rec_y[i, :rows].copy(), self.rec_u[i, :rows].copy(),
                                 sampled_mode(spec, sub, h, delay), lifted_off=bool(st["lifted"])))
        return out


def _state_dtype(pending: int) -> np.dtype:
    """A vehicle's loop state: the plant's state and input, the command held, the wrench in force, the PID's state,
    the IAE, the rotor wrench at the end of the last step, the frame held, the clocks and counters, the commands
    held back by an added delay (a ring of ``pending``)."""
    return np.dtype([
        ("x", "f8", (19,)), ("u", "f8", (6,)), ("cmd", "f8", (6,)), ("force", "f8", (4,)), ("xc", "f8", (8,)),
        ("iae", "f8", (4,)), ("err_prev", "f8", (4,)), ("f_end", "f8", (5,)), ("held", "f8", (12,)),
        ("t_prev", "f8"), ("omega", "f8"), ("held_t", "f8"),
        ("steps", "i8"), ("lifted", "i8"), ("jump", "i8"), ("src", "i8"), ("p_head", "i8"), ("p_count", "i8"),
        ("rec", "i8"), ("failed", "i8"), ("detected", "i8"),
        ("pend_due", "i8", (pending,)), ("pend_w2", "f8", (pending, 6)), ("pend_u", "f8", (pending, 4)),
    ])
