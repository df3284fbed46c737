"""The batch kernel's compiled loop: ``hexlink.flight.loop.SampledLoop``'s scheme for N vehicles at once, one vehicle
per iteration of a parallel loop, compiled with numba.

Every law it calls is the per-vehicle path's own function, compiled as it stands (``LAWS``, through
``hexlink.link.batch.compile_modules``): the plants, the disturbance schedule, the noise, the SMC, the PID, the
mixer, the reference schedule, the IAE and the frame times. The loop itself holds only the scheme: the sensor path
(every frame, or the frames the link's faults deliver, the newest held), the answer path (at once or held back by
whole physics steps), the physics steps with their state jumps and motor failure, the IAE and the traces.

A vehicle is a ``case`` (one record of ``hexlink.flight.kernel.Case``: its configuration, plant, controller, mixers,
reference and disturbances) and a ``state`` (its loop state, kept between chunks of ticks); what is random (sensor
noise) or fated (the link's deliveries) comes in as arrays made by the per-vehicle path's own generators.
"""

from __future__ import annotations

import os
import sys
import threading

import numba
import numpy as np
from numba import njit, prange

import firmware_model.flight
from firmware_model import reference
from firmware_model.control import mixer, model, pid, smc
from hexlink.flight import metrics
from hexlink.flight.loop import LIFT_OFF_M
from hexlink.link import batch, kinematics, wire
from sim import disturbances, noise, paper_model, rigid_body

# numba's own thread pool, unless the user chose one: a process pool forked after a batch (ProcessPoolExecutor's
# default on Linux, as the experiments use) then works, where GNU OpenMP's pool aborts the children. It takes one
# parallel loop at a time, so the loop runs under a lock.
if "NUMBA_THREADING_LAYER" not in os.environ and numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER = "workqueue"
LOOP_LOCK = threading.Lock()

LAW_MODULES = (kinematics, wire, rigid_body, paper_model, disturbances, noise, model, smc, pid, mixer, reference,
               firmware_model.flight, metrics)
LAWS = batch.compile_modules(*LAW_MODULES)
rb = LAWS["sim.rigid_body"]
pm = LAWS["sim.paper_model"]
dist = LAWS["sim.disturbances"]
sensor_noise = LAWS["sim.noise"]
ctl = LAWS["firmware_model.control.model"]
smc_law = LAWS["firmware_model.control.smc"]
pid_law = LAWS["firmware_model.control.pid"]
mixing = LAWS["firmware_model.control.mixer"]
ref = LAWS["firmware_model.reference"]
frame_time_us = LAWS["hexlink.link.wire"].frame_time_us
frame_time_s = LAWS["firmware_model.flight"].frame_time_s
iae_law = LAWS["hexlink.flight.metrics"]

PAPER, RIGID = 0, 1
SMC, PID = 0, 1


@njit(fastmath=False)
def _sensor_frame(fid, x):
    return pm.sensor_frame(x) if fid == PAPER else rb.sensor_frame(x)


@njit(fastmath=False)
def _truth(fid, x):
    return pm.truth(x) if fid == PAPER else rb.truth(x)


@njit(fastmath=False)
def _command(case, state, omega_sq):
    """``Simulator.set_command``: the command kept, the plant's input from it (each motor's share of it once a motor
    has failed)."""
    for k in range(6):
        state.cmd[k] = omega_sq[k]
    w2 = (omega_sq[0], omega_sq[1], omega_sq[2], omega_sq[3], omega_sq[4], omega_sq[5])
    if state.failed:
        hl = case.motor_health
        w2 = (w2[0] * hl[0], w2[1] * hl[1], w2[2] * hl[2], w2[3] * hl[3], w2[4] * hl[4], w2[5] * hl[5])
    if case.fidelity == PAPER:
        u_paper = pm.command(case.paper, w2)
        for k in range(5):
            state.u[k] = u_paper[k]
    else:
        u_rigid = rb.command(case.rigid, w2)
        for k in range(6):
            state.u[k] = u_rigid[k]


@njit(fastmath=False)
def _record(state, rec_t, rec_y, rec_u, t, truth):
    n = state.rec
    rec_t[n] = t
    for k in range(6):
        rec_y[n, k] = truth[k]
    for k in range(4):
        rec_u[n, k] = state.force[k]
    state.rec = n + 1


@njit(fastmath=False)
def _controller_tick(case, state, frame, t_ctrl):
    """The control law on the frame of time ``t_ctrl``: the squared rotor speeds and the wrench (``LawSide.tick``)."""
    meas = ctl.euler_measurement(frame)
    sp = table_setpoint(case, t_ctrl)
    if case.controller == SMC:
        wrench = smc_law.smc_wrench(case.smc, meas, sp, state.omega)
    else:
        wrench, xc = pid_law.pid_step(case.pid, meas, sp, state.xc, case.period)
        for k in range(8):
            state.xc[k] = xc[k]
    mixer_table = case.mixer_lost if state.detected else case.mixer
    w2 = mixing.mix(mixer_table, wrench[0], wrench[1], wrench[2], wrench[3])
    state.omega = mixing.gyro_omega(mixer_table, w2)
    return w2, wrench


@njit(fastmath=False)
def fly_vehicle(c0, c1, case, state, rec_t, rec_y, rec_u, noise_rows, sources, ring):
    """Ticks [c0, c1) of one vehicle; ``noise_rows`` are its noise draws from tick c0 on (unused without noise),
    ``sources`` and ``ring`` its link's frame sources and recent frames (unused without link faults)."""
    end = min(c1, case.ticks)
    if c0 >= end:
        return
    fid, sub, every, delay, rate, h = case.fidelity, case.substeps, case.record_every, case.delay_steps, \
        case.rate_hz, case.h
    x = state.x
    depth = state.pend_due.shape[0]
    jumps = case.jumps
    for tick in range(c0, end):
        if state.detected == 0 and case.motor_detect_s <= state.steps * h + 1e-12:
            state.detected = 1                      # LawSide.lose_motors: mix without the motor from now on
        t_us = frame_time_us(tick, rate)
        t_ctrl = frame_time_s(t_us)
        frame = _sensor_frame(fid, x)
        if case.noise:
            frame = sensor_noise.add_noise(frame, noise_rows[tick - c0])
        ticked = True
        if case.link:                               # Frames.deliver: the newest frame delivered, held
            slot = ring[tick % ring.shape[0]]
            for k in range(12):
                slot[k] = frame[k]
            src = sources[tick]
            if src > state.src:
                got = ring[src % ring.shape[0]]
                for k in range(12):
                    state.held[k] = got[k]
                state.src = src
                state.held_t = frame_time_s(frame_time_us(src, rate))
            if state.src < 0:
                ticked = False
            else:
                hv = state.held
                frame = (hv[0], hv[1], hv[2], hv[3], hv[4], hv[5], hv[6], hv[7], hv[8], hv[9], hv[10], hv[11])
                t_ctrl = state.held_t
        if ticked:                                  # Answers.send: due delay physics steps from now
            w2, wrench = _controller_tick(case, state, frame, t_ctrl)
            slot_p = (state.p_head + state.p_count) % depth
            state.pend_due[slot_p] = state.steps + delay
            for k in range(6):
                state.pend_w2[slot_p, k] = w2[k]
            for k in range(4):
                state.pend_u[slot_p, k] = wrench[k]
            state.p_count += 1
        for j in range(sub):
            due = -1                                # Answers.due_at_step: the last command due by now
            while state.p_count > 0 and state.pend_due[state.p_head] <= state.steps:
                due = state.p_head
                state.p_head = (state.p_head + 1) % depth
                state.p_count -= 1
            if due >= 0:
                _command(case, state, state.pend_w2[due])
                for k in range(4):
                    state.force[k] = state.pend_u[due, k]
            t = state.steps * h
            if every > 0 and (tick * sub + j) % every == 0:
                _record(state, rec_t, rec_y, rec_u, t, _truth(fid, x))
            while state.jump < case.n_jumps and jumps[state.jump, 0] <= t + 1e-12:    # Simulator.advance
                jp = jumps[state.jump]
                pos, eul = (jp[1], jp[2], jp[3]), (jp[4], jp[5], jp[6])
                if fid == PAPER:
                    xp = pm.apply_jump(x, pos, eul)
                    for k in range(12):
                        x[k] = xp[k]
                else:
                    xr = rb.apply_jump(x, pos, eul)
                    for k in range(19):
                        x[k] = xr[k]
                state.jump += 1
            if state.failed == 0 and case.motor_fail_s <= t + 1e-12:
                state.failed = 1                    # Simulator._motor_event: the held command, each motor's share
                _command(case, state, state.cmd)
            schedule = case.disturbance
            d0 = dist.disturbance_at(schedule, t)
            dh = dist.disturbance_at(schedule, t + 0.5 * h)
            d1 = dist.disturbance_at(schedule, t + h)
            if fid == PAPER:
                xp = pm.step(case.paper, x, state.u, h, d0, dh, d1)
                for k in range(12):
                    x[k] = xp[k]
            else:
                fe = state.f_end
                xr, f1 = rb.step(case.rigid, x, state.u, h, case.lag, d0, dh, d1, (fe[0], fe[1], fe[2], fe[3], fe[4]))
                for k in range(19):
                    x[k] = xr[k]
                for k in range(5):
                    state.f_end[k] = f1[k]
            state.steps += 1
            t = state.steps * h
            truth = _truth(fid, x)                  # IaeAccumulator.add
            err = iae_law.axis_errors(table_setpoint(case, t), truth[0], truth[1], truth[2], truth[3])
            ep, acc = state.err_prev, state.iae
            new = iae_law.trapezoid((acc[0], acc[1], acc[2], acc[3]), (ep[0], ep[1], ep[2], ep[3]), err,
                                    t - state.t_prev)
            for k in range(4):
                acc[k] = new[k]
                ep[k] = err[k]
            state.t_prev = t
            if x[2] > LIFT_OFF_M:
                state.lifted = 1
        if tick == case.ticks - 1:
            _record(state, rec_t, rec_y, rec_u, state.steps * h, _truth(fid, x))


@njit(fastmath=False)
def table_setpoint(case, t):
    table = case.reference
    return table.setpoints[ref.segment_index(table.starts, table.n, t)]


@njit(cache=True, fastmath=False, parallel=True)
def fly_all(c0, c1, cases, states, rec_t, rec_y, rec_u, noise, sources, ring):
    """Ticks [c0, c1) of every vehicle, the vehicles shared among numba's threads."""
    for i in prange(cases.shape[0]):
        case = cases[i]
        fly_vehicle(c0, c1, case, states[i], rec_t[i], rec_y[i], rec_u[i], noise[max(case.noise_row, 0)],
                    sources[max(case.link_row, 0)], ring[max(case.link_row, 0)])


batch.refresh_stale_cache(fly_all, [sys.modules[__name__], *LAW_MODULES], "kernel")


def fly(c0: int, c1: int, cases: np.ndarray, states: np.ndarray, rec_t: np.ndarray, rec_y: np.ndarray,
        rec_u: np.ndarray, noise: np.ndarray, sources: np.ndarray, ring: np.ndarray, threads: int) -> None:
    """``fly_all`` on ``threads`` of numba's threads (never more than it has), one parallel loop at a time."""
    with LOOP_LOCK:
        if not fly_all.signatures:
            batch.compile_once(fly_all, (c0, c1, cases, states, rec_t, rec_y, rec_u, noise, sources, ring),
                               "kernel")
        before = numba.get_num_threads()
        numba.set_num_threads(max(1, min(before, threads)))
        try:
            fly_all(c0, c1, cases, states, rec_t, rec_y, rec_u, noise, sources, ring)
        finally:
            numba.set_num_threads(before)
