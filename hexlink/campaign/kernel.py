"""The vectorised flight kernel: the sampled closed loop of ``closed_loop._run_sampled`` for N vehicles at once.

Each vehicle has its own plant (paper or rigid_body, its own parameters), controller (smc or pid, its own gains and
model), reference schedule, disturbances, sensor noise, sensor-link faults, rate, substeps, added delay and duration.
The loop is compiled with numba (``sim.batch``, ``firmware_model.control.batch``, ``hexlink.link.batch``) and runs
vehicle by vehicle, the vehicles shared among the machine's cores.

What is random or scheduled is made outside the compiled loop with the generators the per-vehicle path uses
(``SensorNoise`` rows, the link's ``FaultModel`` fates, disturbance tables from ``DisturbanceSchedule``) and passed in
as arrays, so the kernel is arithmetic in the per-vehicle path's operation order and the two agree to rounding
(tests/campaign/test_kernel.py: IAE to 1e-9 relative, trajectories to 1e-9).

``fly_batch(specs)`` flies them and returns ``RunResult``s; ``kernel_supports(spec)`` says why a spec cannot be flown
here (None if it can): continuous-time control, wire mode and plug-in controllers need ``closed_loop.run``.
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange
from numba.core.dispatcher import Dispatcher

from firmware_model.airframe import load_fc_airframe
from firmware_model.control import batch as fc
from firmware_model.control.gains import load_preset
from firmware_model.flight import build_law
from hexlink.experiments.closed_loop import (
    AXES,
    LIFT_OFF_M,
    RunResult,
    RunSpec,
    controller_choice,
    motor_detections,
    reference_of,
    sampled_mode,
    traced_truth,
)
from hexlink.experiments.metrics import abs_errors
from hexlink.experiments.sensor_link import frame_sources, sensor_deliveries
from hexlink.link import batch as link_batch
from hexlink.link import kinematics
from hexlink.link.batch import wrap_pi
from sim import batch as sb
from sim.disturbances import DisturbanceSchedule
from sim.noise import SensorNoise
from sim.params import load_vehicle
from sim.plants import FIDELITIES, make_plant

# numba's own thread pool, unless the user chose one: a process pool forked after a batch (ProcessPoolExecutor's
# default on Linux, as the experiments use) then works, where GNU OpenMP's pool aborts the children. It takes one
# parallel loop at a time, so the loop runs under a lock.
if "NUMBA_THREADING_LAYER" not in os.environ and numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "workqueue"
_LOOP_LOCK = threading.Lock()

PAPER, RIGID = 0, 1
NOISE_CHUNK_TICKS = 1024          # ticks of noise handed to the loop at a time (bounds the memory of big batches)

# per-vehicle integers
K_FID, K_CTRL, K_TICKS, K_SUB, K_REC, K_NOISE, K_LINK, K_DELAY = range(8)
N_KCFG = 8
# per-vehicle floats
F_RATE, F_PERIOD, F_H = range(3)
N_FCFG = 3
# integer state
I_STEPS, I_LIFTED, I_JUMP, I_SRC, I_PHEAD, I_PCOUNT, I_REC, I_FAILED, I_DETECTED = range(9)
N_ISTATE = 9
MOT_T, MOT_HEALTH, MOT_DETECT = 0, 1, 7             # a vehicle's motor failure: its time, health per motor, detection
N_MOT = 8
# float state
S_OMEGA, S_TPREV, S_HELD_T = range(3)
N_FSTATE = 3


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
    return None


# --- the compiled loop -----------------------------------------------------------------------------------------------

@njit(cache=True, fastmath=False)
def _record(i, x, fid, t, force, rec_t, rec_y, rec_u, ist):
    n = ist[i, I_REC]
    truth = sb.paper_truth(x) if fid == PAPER else sb.rigid_truth(x)
    rec_t[i, n] = t
    for k in range(6):
        rec_y[i, n, k] = truth[k]
    for k in range(4):
        rec_u[i, n, k] = force[k]
    ist[i, I_REC] = n + 1


@njit(cache=True, fastmath=False)
def _command(fid, w2, plant_row, u):
    if fid == PAPER:
        sb.paper_command(w2, plant_row, u)
    else:
        sb.rigid_command(w2, plant_row, u)


@njit(cache=True, fastmath=False)
def _set_command(i, fid, w2, plant_row, u, cmd, mot, ist, scaled):
    """``Simulator.set_command``: the command kept, and each motor's share of it once a motor has failed."""
    for k in range(6):
        cmd[i, k] = w2[k]
    if ist[i, I_FAILED] == 0:
        _command(fid, w2, plant_row, u)
        return
    for k in range(6):
        scaled[k] = w2[k] * mot[i, MOT_HEALTH + k]
    _command(fid, scaled, plant_row, u)


@njit(cache=True, fastmath=False)
def _fly_vehicle(i, c0, c1, kcfg, fcfg, paper_p, rigid_p, ctrl_p, mix_p, ref_tab, ref_n,
                 d_forces, d_nf, d_thrust, d_nt, d_wind, d_jumps, d_nj,
                 noise, src, ring,
                 X, U, force, xc, iae, errp, fst, ist, held, w2, pend_due, pend_w2, pend_u,
                 rec_t, rec_y, rec_u, mot, mix_lost, cmd):
    """Ticks [c0, c1) of vehicle i (``closed_loop._run_sampled``, step by step)."""
    ticks = kcfg[i, K_TICKS]
    end = min(c1, ticks)
    if c0 >= end:
        return
    fid, ctrl, sub, rec = kcfg[i, K_FID], kcfg[i, K_CTRL], kcfg[i, K_SUB], kcfg[i, K_REC]
    nrow, lrow, delay = kcfg[i, K_NOISE], kcfg[i, K_LINK], kcfg[i, K_DELAY]
    rate, period, h = fcfg[i, F_RATE], fcfg[i, F_PERIOD], fcfg[i, F_H]
    x, u, fi, wi = X[i], U[i], force[i], w2[i]
    P = paper_p[i] if fid == PAPER else rigid_p[i]
    C = ctrl_p[i]
    M = mix_lost[i] if ist[i, I_DETECTED] else mix_p[i]
    scaled = np.empty(6)
    table, n_seg = ref_tab[i], ref_n[i]
    forces, nf, thrust, nt, wind = d_forces[i], d_nf[i], d_thrust[i], d_nt[i], d_wind[i]
    jumps, nj = d_jumps[i], d_nj[i]
    work = np.empty((5, 12))
    f_end = sb.rigid_start_wrench(x, P) if fid == RIGID else (0.0, 0.0, 0.0, 0.0, 0.0)
    steps = ist[i, I_STEPS]
    depth = pend_due.shape[1]
    ep0, ep1, ep2, ep3 = errp[i, 0], errp[i, 1], errp[i, 2], errp[i, 3]
    t_prev = fst[i, S_TPREV]
    for tick in range(c0, end):
        if ist[i, I_DETECTED] == 0 and mot[i, MOT_DETECT] <= steps * h + 1e-12:
            ist[i, I_DETECTED] = 1                                # ControlLaw.lose_motor: mix without it
            M = mix_lost[i]
        t_ctrl = np.rint(tick * 1000000 / rate) / 1e6            # frame_time_s(frame_time_us(tick, rate))
        fr = sb.paper_sensor_frame(x) if fid == PAPER else sb.rigid_sensor_frame(x)
        if nrow >= 0:
            nz = noise[nrow, tick - c0]
            fr = (fr[0] + nz[0], fr[1] + nz[1], fr[2] + nz[2], fr[3] + nz[3], fr[4] + nz[4], fr[5] + nz[5],
                  fr[6] + nz[6], fr[7] + nz[7], fr[8] + nz[8], fr[9] + nz[9], fr[10] + nz[10], fr[11] + nz[11])
        ticked = True
        if lrow >= 0:
            depth_r = ring.shape[1]
            slot = ring[lrow, tick % depth_r]
            for k in range(12):
                slot[k] = fr[k]
            s = src[lrow, tick]
            if s > ist[i, I_SRC]:
                got = ring[lrow, s % depth_r]
                for k in range(12):
                    held[i, k] = got[k]
                ist[i, I_SRC] = s
                fst[i, S_HELD_T] = np.rint(s * 1000000 / rate) / 1e6
            if ist[i, I_SRC] < 0:
                ticked = False
            else:
                hv = held[i]
                fr = (hv[0], hv[1], hv[2], hv[3], hv[4], hv[5], hv[6], hv[7], hv[8], hv[9], hv[10], hv[11])
                t_ctrl = fst[i, S_HELD_T]
        if ticked:
            meas = fc.measurement_from_frame(fr)
            sp = fc.reference_at(t_ctrl, table, n_seg)
            if ctrl == fc.SMC:
                uw = fc.smc_output(meas, sp, C, fst[i, S_OMEGA])
            else:
                uw = fc.pid_control(meas, sp, C, xc[i], period)
            fst[i, S_OMEGA] = fc.mix(uw, M, wi)
            if delay == 0:
                _set_command(i, fid, wi, P, u, cmd, mot, ist, scaled)
                fi[0], fi[1], fi[2], fi[3] = uw
            else:
                slot_p = (ist[i, I_PHEAD] + ist[i, I_PCOUNT]) % depth
                pend_due[i, slot_p] = steps + delay
                for k in range(6):
                    pend_w2[i, slot_p, k] = wi[k]
                for k in range(4):
                    pend_u[i, slot_p, k] = uw[k]
                ist[i, I_PCOUNT] += 1
        for j in range(sub):
            while ist[i, I_PCOUNT] > 0 and pend_due[i, ist[i, I_PHEAD]] <= steps:
                head = ist[i, I_PHEAD]
                _set_command(i, fid, pend_w2[i, head], P, u, cmd, mot, ist, scaled)
                for k in range(4):
                    fi[k] = pend_u[i, head, k]
                ist[i, I_PHEAD] = (head + 1) % depth
                ist[i, I_PCOUNT] -= 1
            k_step = tick * sub + j
            t = steps * h
            if (rec > 0 and k_step % rec == 0) or (rec == 0 and k_step == 0):
                _record(i, x, fid, t, fi, rec_t, rec_y, rec_u, ist)
            jp = ist[i, I_JUMP]
            while jp < nj and jumps[jp, 0] <= t + 1e-12:
                if fid == PAPER:
                    sb.paper_apply_jump(x, jumps[jp])
                else:
                    sb.rigid_apply_jump(x, jumps[jp])
                jp += 1
            ist[i, I_JUMP] = jp
            if ist[i, I_FAILED] == 0 and mot[i, MOT_T] <= t + 1e-12:
                ist[i, I_FAILED] = 1                              # Simulator._motor_event: the held command, cut
                _set_command(i, fid, cmd[i], P, u, cmd, mot, ist, scaled)
            d0 = sb.disturbance_at(t, forces, nf, thrust, nt, wind)
            dh = sb.disturbance_at(t + 0.5 * h, forces, nf, thrust, nt, wind)
            d1 = sb.disturbance_at(t + h, forces, nf, thrust, nt, wind)
            if fid == PAPER:
                sb.paper_step(x, u, h, P, d0, dh, d1, work)
                truth = sb.paper_truth(x)
            else:
                f_end = sb.rigid_step(x, u, t, h, P, d0, dh, d1, f_end)
                truth = sb.rigid_truth(x)
            steps += 1
            t = steps * h
            # IaeAccumulator.add: the trapezoid rule on the physics steps.
            sp = fc.reference_at(t, table, n_seg)
            e0 = abs(sp[1] - truth[0])
            e1 = abs(sp[2] - truth[1])
            e2 = abs(sp[3] - truth[2])
            e3 = abs(wrap_pi(sp[4] - truth[3]))
            dt_i = t - t_prev
            iae[i, 0] += 0.5 * dt_i * (e0 + ep0)
            iae[i, 1] += 0.5 * dt_i * (e1 + ep1)
            iae[i, 2] += 0.5 * dt_i * (e2 + ep2)
            iae[i, 3] += 0.5 * dt_i * (e3 + ep3)
            ep0, ep1, ep2, ep3 = e0, e1, e2, e3
            t_prev = t
            if x[2] > LIFT_OFF_M:
                ist[i, I_LIFTED] = 1
        if tick == ticks - 1:
            _record(i, x, fid, steps * h, fi, rec_t, rec_y, rec_u, ist)
    ist[i, I_STEPS] = steps
    errp[i, 0], errp[i, 1], errp[i, 2], errp[i, 3] = ep0, ep1, ep2, ep3
    fst[i, S_TPREV] = t_prev


@njit(cache=True, fastmath=False, parallel=True)
def _fly_all(c0, c1, kcfg, fcfg, paper_p, rigid_p, ctrl_p, mix_p, ref_tab, ref_n,
                  d_forces, d_nf, d_thrust, d_nt, d_wind, d_jumps, d_nj, noise, src, ring,
                  X, U, force, xc, iae, errp, fst, ist, held, w2, pend_due, pend_w2, pend_u, rec_t, rec_y, rec_u,
                  mot, mix_lost, cmd):
    for i in prange(kcfg.shape[0]):
        _fly_vehicle(i, c0, c1, kcfg, fcfg, paper_p, rigid_p, ctrl_p, mix_p, ref_tab, ref_n,
                     d_forces, d_nf, d_thrust, d_nt, d_wind, d_jumps, d_nj, noise, src, ring,
                     X, U, force, xc, iae, errp, fst, ist, held, w2, pend_due, pend_w2, pend_u, rec_t, rec_y, rec_u,
                     mot, mix_lost, cmd)


def _refresh_stale_cache() -> None:
    """numba's cache of a compiled function checks only the function's own file, so a cached loop would keep an
    older copy of a function it calls from another module. Keep a digest of the batch modules and of the
    kinematics they compile beside the cache, and drop every cached batch function when any of them has changed."""
    modules = [sys.modules[__name__], sb, fc, link_batch]
    sources = [*modules, kinematics]
    digest = hashlib.sha256(b"".join(Path(m.__file__).read_bytes() for m in sources)).hexdigest()
    stamp = Path(_fly_all._cache._cache_path) / "kernel.batch-sources.sha256"
    try:
        if stamp.is_file() and stamp.read_text() == digest:
            return
        compiled = {id(obj): obj for module in modules for obj in vars(module).values()
                    if isinstance(obj, Dispatcher)}
        for obj in compiled.values():
            obj._cache.flush()
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except (OSError, AttributeError):   # a read-only install (numba caches elsewhere), or numba's cache API moved
        pass


_refresh_stale_cache()


# --- the batch, in Python ------------------------------------------------------------------------------------------

def _record_rows(steps: int, every: int) -> int:
    """Rows of a trace: every ``every``-th physics step (only the first with 0), plus the final state."""
    return (1 if every == 0 else -(-steps // every)) + 1


def fly_batch(specs: Sequence[RunSpec], record_every: int | None = None,
              parallel: bool = True) -> list[RunResult]:
    """Fly every spec (each ``kernel_supports``) and return one ``RunResult`` per spec, in order.

    ``record_every``: keep every n-th physics step in the traces t, y, u (as ``RunSpec.record_every``); None keeps
    only the first and the final state. ``parallel``: the vehicles are shared among numba's threads (one per core
    unless NUMBA_NUM_THREADS or numba.set_num_threads say fewer; never more than vehicles); False flies them on one
    thread (for a
    caller that runs several processes itself). One compiled loop serves both: numba's parallel build of it runs
    1.5x faster than its plain build even on one thread (measured), so there is no serial build.
    """
    specs = list(specs)
    for spec in specs:
        why = kernel_supports(spec)
        if why is not None:
            raise ValueError(f"the batch kernel cannot fly this spec: {why}")
    n = len(specs)
    if n == 0:
        return []
    if record_every is not None and record_every < 1:
        raise ValueError("record_every must be >= 1 (or None)")
    batch = _Batch(specs, record_every or 0)
    with _LOOP_LOCK:
        before = numba.get_num_threads()
        numba.set_num_threads(min(before, n) if parallel else 1)
        try:
            batch.fly(_fly_all)
        finally:
            numba.set_num_threads(before)
    return batch.results()


class _Batch:
    """The arrays of one call: configuration and parameters per vehicle, the loop's state, the traces."""

    def __init__(self, specs: list[RunSpec], every: int):
        self.specs = specs
        n = len(specs)
        default_vehicle, default_model = load_vehicle(), load_fc_airframe()
        laws: dict = {}
        presets: dict = {}
        self.kcfg = np.zeros((n, N_KCFG), dtype=np.int64)
        self.fcfg = np.zeros((n, N_FCFG))
        self.paper_p = np.zeros((n, sb.PAPER_WIDTH))
        self.rigid_p = np.zeros((n, sb.RIGID_WIDTH))
        self.ctrl_p = np.zeros((n, fc.CONTROLLER_WIDTH))
        self.mix_p = np.zeros((n, fc.MIXER_WIDTH))
        self.mix_lost = np.zeros((n, fc.MIXER_WIDTH))
        self.mot = np.full((n, N_MOT), math.inf)
        self.cmd = np.zeros((n, 6))
        self.X = np.zeros((n, sb.N_STATES))
        self.U = np.zeros((n, sb.N_COMMAND))
        self.errp = np.zeros((n, 4))
        self.noises: list[tuple[int, SensorNoise]] = []
        links: list[np.ndarray] = []
        self.sub_h: list[tuple[int, float, int]] = []
        references = []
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
            fid = PAPER if spec.fidelity == "paper" else RIGID
            kind, self.ctrl_p[i] = fc.controller_row(law, period)
            self.mix_p[i] = self.mix_lost[i] = fc.mixer_row(law.mixer)
            self._motor_failure(i, spec, law)
            plant = make_plant(spec.fidelity, vehicle)
            if fid == PAPER:
                self.paper_p[i] = sb.paper_params(vehicle)
            else:
                self.rigid_p[i] = sb.rigid_params(vehicle, h)
            x0 = plant.initial_state()
            self.X[i, :len(x0)] = x0
            u0 = plant.command([0.0] * 6)
            self.U[i, :len(u0)] = u0
            reference = reference_of(spec)
            references.append(reference)
            self.errp[i] = abs_errors(reference.at(0.0), plant.euler_state(x0))
            noise_row = link_row = -1
            if spec.noise is not None:
                noise_row = len(self.noises)
                self.noises.append((i, SensorNoise(spec.noise)))
            if spec.link is not None:
                link_row = len(links)
                links.append(frame_sources(sensor_deliveries(spec.link, ticks, spec.rate_hz), spec.rate_hz))
            self.kcfg[i] = (fid, kind, ticks, sub, every, noise_row, link_row, delay)
            self.fcfg[i] = (spec.rate_hz, period, h)
        self.ref_tab, self.ref_n = fc.reference_tables(references)
        self.dist = sb.DisturbanceTables.from_specs([s.disturbance for s in specs])
        self.max_ticks = int(self.kcfg[:, K_TICKS].max())
        # Sensor-link sources per tick and a ring of recent frames deep enough for the oldest frame accepted.
        self.src = np.full((max(1, len(links)), max(1, self.max_ticks)), -1, dtype=np.int64)
        depth = 1
        for row, sources in enumerate(links):
            self.src[row, :len(sources)] = sources
            ticks_idx = np.arange(len(sources))
            changed = np.nonzero(np.diff(np.concatenate(([-1], sources))) > 0)[0]
            if len(changed):
                depth = max(depth, int((ticks_idx[changed] - sources[changed]).max()) + 1)
        self.ring = np.zeros((max(1, len(links)), depth, 12))
        # Commands held back by an added delay: at most ceil(delay / substeps) + 1 are pending at once.
        pend = max(1 + -(-d // s) + 1 for s, _, d in self.sub_h)
        self.pend_due = np.zeros((n, pend), dtype=np.int64)
        self.pend_w2 = np.zeros((n, pend, 6))
        self.pend_u = np.zeros((n, pend, 4))
        self.force = np.zeros((n, 4))
        self.xc = np.zeros((n, fc.PID_STATES))
        self.iae = np.zeros((n, 4))
        self.fst = np.zeros((n, N_FSTATE))
        self.ist = np.zeros((n, N_ISTATE), dtype=np.int64)
        self.ist[:, I_SRC] = -1
        self.held = np.zeros((n, 12))
        self.w2 = np.zeros((n, 6))
        rows = [_record_rows(int(self.kcfg[i, K_TICKS] * self.kcfg[i, K_SUB]), every) for i in range(n)]
        self.rows = rows
        self.rec_t = np.zeros((n, max(rows)))
        self.rec_y = np.zeros((n, max(rows), 6))
        self.rec_u = np.zeros((n, max(rows), 4))
        for i in np.nonzero(self.kcfg[:, K_TICKS] == 0)[0]:       # no tick: the trace is the initial state
            plant = make_plant(specs[i].fidelity, specs[i].vehicle or default_vehicle)
            self.rec_y[i, 0] = traced_truth(plant.euler_state(plant.initial_state()))
            self.ist[i, I_REC] = 1

    def _motor_failure(self, i: int, spec: RunSpec, law) -> None:
        """The vehicle's motor failure (its time, each motor's share after it) and the mixer the controller switches
        to when it is told (``closed_loop.motor_detections``)."""
        motors = spec.disturbance.motors
        if not motors:
            return
        t_fail = motors[0].t_start_s
        self.mot[i, MOT_T] = t_fail
        health = DisturbanceSchedule(spec.disturbance).motor_health(t_fail)
        self.mot[i, MOT_HEALTH:MOT_HEALTH + 6] = health or (1.0,) * 6
        lost = motor_detections(spec)
        if lost:
            mixer = law.mixer
            for _, motor in lost:
                mixer = mixer.without(motor)
            self.mix_lost[i] = fc.mixer_row(mixer)
            self.mot[i, MOT_DETECT] = lost[0][0]

    def fly(self, loop) -> None:
        chunk = NOISE_CHUNK_TICKS if self.noises else max(1, self.max_ticks)
        noise = np.zeros((max(1, len(self.noises)), chunk, 12))
        d = self.dist
        for c0 in range(0, self.max_ticks, chunk):
            c1 = min(c0 + chunk, self.max_ticks)
            for row, (i, gen) in enumerate(self.noises):
                take = max(0, min(c1, int(self.kcfg[i, K_TICKS])) - c0)
                if take:
                    noise[row, :take] = gen.draw_rows(take)
            loop(c0, c1, self.kcfg, self.fcfg, self.paper_p, self.rigid_p, self.ctrl_p, self.mix_p, self.ref_tab,
                 self.ref_n, d.forces, d.n_forces, d.thrust, d.n_thrust, d.wind, d.jumps, d.n_jumps, noise, self.src,
                 self.ring, self.X, self.U, self.force, self.xc, self.iae, self.errp, self.fst, self.ist, self.held,
                 self.w2, self.pend_due, self.pend_w2, self.pend_u, self.rec_t, self.rec_y, self.rec_u, self.mot,
                 self.mix_lost, self.cmd)

    def results(self) -> list[RunResult]:
        out = []
        for i, spec in enumerate(self.specs):
            sub, h, delay = self.sub_h[i]
            rows = int(self.ist[i, I_REC])
            out.append(RunResult(spec, dict(zip(AXES, (float(v) for v in self.iae[i]))), self.rec_t[i, :rows].copy(),
                                 self.rec_y[i, :rows].copy(), self.rec_u[i, :rows].copy(),
                                 sampled_mode(spec, sub, h, delay), lifted_off=bool(self.ist[i, I_LIFTED])))
        return out
