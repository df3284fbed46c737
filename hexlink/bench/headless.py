"""`hexlink bench sim`: closed-loop headless flight speed (simulated seconds per wall second).

The flight: rigid_body plant, SMC with the default gains, take-off step to 5 m and hold, default
rates; the loop is exactly one SITL tick in-process (sensor frame -> control law -> rotor command ->
physics sub-steps) without any transport. Printed next to a floor measured in the same run: a plain
numpy RK4 of the paper's 12-state model at 1 kHz with the same controller (the usual way to write it), and the
compiled batch kernel (``hexlink.flight.kernel``) flying the same 1 kHz flight for one vehicle.
"""

from __future__ import annotations

import cProfile
import math
import pstats
import statistics
import time
from dataclasses import replace

import numpy as np

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.control_law import ControlLaw
from firmware_model.control.controllers import Setpoint, SlidingModeController
from firmware_model.control.gains import load_preset
from firmware_model.flight import ControllerChoice, build_law
from hexlink.bench import profiling
from hexlink.flight.closed_loop import RunSpec
from hexlink.flight.kernel import fly_batch, kernel_supports
from hexlink.link.rates import Rates, load_rates
from sim.params import load_vehicle
from sim.simulator import Simulator

HOLD_5M = Setpoint(z=5.0)


def flight(seconds: float, rates: Rates, fidelity: str = "rigid_body", controller: str = "smc") -> tuple[float, float]:
    """Fly; return (wall seconds, final altitude)."""
    vehicle, airframe = load_vehicle(), load_fc_airframe()
    law = (ControlLaw(SlidingModeController(load_preset("default").smc, airframe), airframe) if controller == "smc"
           else build_law(ControllerChoice(controller, "default"), airframe))
    sim = Simulator(vehicle, fidelity, rates.physics_dt)
    period, sub = 1.0 / rates.controller_hz, rates.physics_substeps
    ticks = int(round(seconds * rates.controller_hz))
    tick, frame, command, advance = law.tick, sim.sensor_frame, sim.set_command, sim.advance
    t0 = time.perf_counter()
    for _ in range(ticks):
        command(tick(frame(), HOLD_5M, period))
        advance(sub)
    return time.perf_counter() - t0, sim.x[2]


def numpy_floor(seconds: float) -> float:
    """Wall seconds of a straightforward numpy RK4 (paper model, 1 kHz, same SMC) for ``seconds``."""
    vehicle = load_vehicle()
    b = vehicle.body
    m, g, ix, iy, iz = b.mass_kg, b.gravity_mps2, b.ixx_kgm2, b.iyy_kgm2, b.izz_kgm2
    l = vehicle.rotors.arm_length_m
    smc = load_preset("default").smc
    lam = np.array([smc.z.lam, smc.roll.lam, smc.pitch.lam, smc.yaw.lam])
    kd = np.array([smc.z.k_d, smc.roll.k_d, smc.pitch.k_d, smc.yaw.k_d])
    dl = np.array([smc.z.delta, smc.roll.delta, smc.pitch.delta, smc.yaw.delta])
    ref = np.array([5.0, 0.0, 0.0, 0.0])
    scale = np.array([m, ix / l, iy / l, iz])
    idx, didx = np.array([2, 6, 7, 8]), np.array([5, 9, 10, 11])

    def f(s: np.ndarray) -> np.ndarray:
        e, de = ref - s[idx], -s[didx]
        sl = de + lam * e
        u = lam * de * scale + kd * sl / (np.abs(sl) + dl)
        u[0] += m * g
        u[0] = max(u[0], 0.0)
        phi, th, psi = s[6], s[7], s[8]
        acc = np.array([
            (math.cos(phi) * math.sin(th) * math.cos(psi) + math.sin(phi) * math.sin(psi)) * u[0] / m,
            (math.cos(phi) * math.sin(th) * math.sin(psi) - math.sin(phi) * math.cos(psi)) * u[0] / m,
            -g + math.cos(phi) * math.cos(th) * u[0] / m,
            s[10] * s[11] * (iy - iz) / ix + l / ix * u[1],
            s[9] * s[11] * (iz - ix) / iy + l / iy * u[2],
            s[9] * s[10] * (ix - iy) / iz + u[3] / iz,
        ])
        return np.concatenate((s[3:6], acc[:3], s[9:12], acc[3:]))

    s = np.zeros(12)
    h = 1e-3
    t0 = time.perf_counter()
    for _ in range(int(round(seconds / h))):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        s = s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return time.perf_counter() - t0


def kernel_flight(seconds: float, controller: str = "smc") -> tuple[float, float] | str:
    """The 1 kHz flight (500 Hz control x 2) through the batch kernel at N = 1: (wall seconds, final altitude), or
    why the kernel cannot fly this controller. The wall time includes the batch's set-up, not the compile."""
    spec = RunSpec(controller=controller, preset="default", fidelity="rigid_body", reference=HOLD_5M,
                   rate_hz=500.0, substeps=2, duration_s=seconds)
    why = kernel_supports(spec)
    if why is not None:
        return why
    fly_batch([replace(spec, duration_s=0.01)])          # compile or load the cache first
    t0 = time.perf_counter()
    (res,) = fly_batch([spec])
    return time.perf_counter() - t0, float(res.y[-1, 0])


def _profile(seconds: float, rates: Rates, controller: str = "smc") -> str:
    prof = cProfile.Profile()
    prof.enable()
    flight(seconds, rates, controller=controller)
    prof.disable()
    return "\n".join(profiling.report(pstats.Stats(prof), int(round(seconds * rates.controller_hz))))


def measure(seconds: float = 20.0, repeat: int = 3, controller: str = "smc") -> dict:
    """The figures of the benchmark: the floor and each configuration in x real time (best and median)."""
    default = load_rates()
    one_khz = Rates(controller_hz=500.0, physics_substeps=2)
    floor = [numpy_floor(min(seconds, 5.0)) / min(seconds, 5.0) for _ in range(repeat)]
    out = {"seconds": seconds, "repeat": repeat, "floor_x": 1.0 / min(floor), "runs": []}
    for label, rates in ((f"default rates ({default.controller_hz:g} Hz control, {default.physics_hz:g} Hz physics)",
                          default),
                         (f"1 kHz physics ({one_khz.controller_hz:g} Hz control x {one_khz.physics_substeps})",
                          one_khz)):
        walls, z_end = [], math.nan
        for _ in range(repeat):
            wall, z_end = flight(seconds, rates, controller=controller)
            walls.append(wall)
        out["runs"].append({"label": label, "controller_hz": rates.controller_hz, "best_x": seconds / min(walls),
                            "median_x": seconds / statistics.median(walls), "final_z_m": z_end})
    walls = []
    for _ in range(repeat):
        got = kernel_flight(seconds, controller)
        if isinstance(got, str):
            out["kernel_unsupported"] = got
            break
        walls.append(got[0])
        z_end = got[1]
    if walls:
        out["runs"].append({"label": f"compiled batch kernel, N = 1, 1 kHz physics ({one_khz.controller_hz:g} Hz "
                                     f"control x {one_khz.physics_substeps})", "controller_hz": one_khz.controller_hz,
                            "best_x": seconds / min(walls), "median_x": seconds / statistics.median(walls),
                            "final_z_m": z_end})
    return out


def bench_sim(seconds: float = 20.0, repeat: int = 3, profile: bool = False, controller: str = "smc") -> str:
    m = measure(seconds, repeat, controller)
    floor_x = m["floor_x"]
    lines = [f"hexlink bench sim: closed-loop flight (rigid_body, {controller} default gains, climb to 5 m and hold), "
             f"{seconds:g} simulated s per run, best and median of {repeat}",
             f"  floor: numpy RK4, paper model, 1 kHz: {floor_x:6.1f} x real time (best)"]
    for r in m["runs"]:
        best = r["best_x"]
        lines.append(f"  {r['label']}: {best:6.1f} x real time best, {r['median_x']:6.1f} x median, "
                     f"{best / floor_x:4.1f} x the floor; {r['controller_hz'] * best:,.0f} ticks/s; "
                     f"final z {r['final_z_m']:.3f} m")
    if "kernel_unsupported" in m:
        lines.append(f"  compiled batch kernel: not for this controller ({m['kernel_unsupported']})")
    if profile:
        lines.append("")
        lines.append("Where a tick's time goes (cProfile, default rates, 5 simulated s; profiling slows it down):")
        lines.append(_profile(5.0, load_rates(), controller))
    return "\n".join(lines)
