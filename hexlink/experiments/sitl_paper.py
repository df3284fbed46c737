"""`hexlink experiment paper --via sitl`: the paper's runs through the two real processes, in lockstep.

Each run is flown three ways, side by side:
- in-process, float: the sampled loop of ``closed_loop`` (commands as floats, no messages), with the rotor
  speed clipped at omega_max as the ESC's 2000 us ceiling clips it on the link (the plain paper runs have
  no ceiling: that is most of the difference between them and a SITL flight);
- in-process, wire: the same loop through the sim link's MAVLink messages and whole-microsecond PWMs,
  without sockets (``RunSpec.wire``);
- SITL: ``hexlink.sitl.launcher.fly`` starts the simulator and flight-controller processes on 127.0.0.1 at
  speed-up 0; the IAE is computed from the simulator's state log.
Lockstep makes the SITL run deterministic, so it must equal the wire run bit for bit; float vs wire shows what the
link's quantisation alone (float32 fields, whole-microsecond PWM) changes. The ideal-actuator PID diagnostics
cannot be flown over PWM (it has no negative thrust) and are left out.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import replace
from pathlib import Path

from tqdm import tqdm

from firmware_model.airframe import load_fc_airframe
from hexlink.experiments.paper import DISTURBANCE_TIME_S, Job, build_jobs, run_jobs
from hexlink.flight.closed_loop import AXES, RunSpec
from hexlink.link.rates import load_rates
from hexlink.sitl.launcher import fly
from hexlink.sitl.options import PairOptions, body_overrides
from sim.params import VehicleParams, load_vehicle

FIRST_INSTANCE = 60          # experiments fly as instances 60, 61, ... (ports 9602 ...), away from the default 0


def pair_options(job: Job, instance: int, log_dir: Path) -> PairOptions:
    s: RunSpec = job.spec
    nominal = load_vehicle()
    dist = job.key if job.group == "tables" else "none"
    return PairOptions.of(
        instance=instance, clock="lockstep", speedup=0.0, rate=s.rate_hz,
        physics_substeps=s.resolved_substeps(), controller=s.controller, preset=s.preset,
        feedforward=s.feedforward, reference="paper", duration=s.duration_s, log_dir=str(log_dir),
        plant=s.fidelity, vehicle_set=body_overrides(s.vehicle, nominal),
        airframe_set=body_overrides(s.model.airframe() if s.model else None, load_fc_airframe()),
        paper_disturbance=dist if dist in ("jump", "load", "loss") else None,
        disturbance_time=DISTURBANCE_TIME_S, noise=dist == "noise", seed=s.noise.seed if s.noise else 0)


def run_paper_via_sitl(rate_hz: float | None = None, fidelity: str = "paper", duration_s: float = 20.0,
                       preset: str = "paper", groups: tuple[str, ...] = ("tables",), workers: int | None = None,
                       progress: bool = True, keep_logs: str | None = None,
                       controllers: tuple[str, ...] | None = None) -> dict:
    rate_hz = rate_hz or load_rates().controller_hz
    jobs = [j for j in build_jobs(rate_hz, fidelity, duration_s, preset, groups)
            if not j.spec.ideal_actuator and (controllers is None or j.controller in controllers)]
    floats = run_jobs([replace(j, spec=replace(j.spec, vehicle=_esc_ceiling(j.spec.vehicle))) for j in jobs],
                      workers=workers, progress=progress)
    wires = run_jobs([replace(j, spec=replace(j.spec, wire=True)) for j in jobs], workers=workers,
                     progress=progress)
    rows = []
    bar = None
    if progress:
        bar = tqdm(total=len(jobs), desc="SITL flights", unit="flight", dynamic_ncols=True)
    with tempfile.TemporaryDirectory(prefix="hexlink-sitl-") as tmp:
        base = Path(keep_logs) if keep_logs else Path(tmp)
        for i, (job, (_, f_res), (_, w_res)) in enumerate(zip(jobs, floats, wires)):
            log_dir = base / f"{job.group}-{job.key}-{job.controller}"
            flight = fly(pair_options(job, FIRST_INSTANCE + i % 2, log_dir), timeout_s=max(120.0, 20 * duration_s))
            sim = flight.summary.get("sim", {})
            rel = max(_rel(flight.iae[a], w_res.iae[a]) for a in AXES)
            rows.append({"group": job.group, "key": job.key, "controller": job.controller,
                         "iae_inprocess_float": f_res.iae, "iae_inprocess_wire": w_res.iae, "iae_sitl": flight.iae,
                         "max_rel_diff_sitl_vs_wire": rel,
                         "identical": all(flight.iae[a] == w_res.iae[a] for a in AXES),
                         "frames_lost": sim.get("dropped_frames"), "resends": sim.get("resends"),
                         "ticks": sim.get("ticks"), "wall_time_s": sim.get("wall_time_s")})
            if bar:
                bar.update()
    if bar:
        bar.close()
    return {"rate_hz": rate_hz, "plant": fidelity, "preset": preset, "duration_s": duration_s,
            "control": floats[0][1].mode if floats else None, "runs": rows}


def _esc_ceiling(vehicle: VehicleParams | None) -> VehicleParams:
    v = vehicle or load_vehicle()
    return replace(v, rotors=replace(v.rotors, limit_rotor_speed=True))


def _rel(a: float, b: float) -> float:
    if a == b:
        return 0.0
    d = abs(a - b) / max(abs(a), abs(b))
    return d if math.isfinite(d) else math.inf


def format_sitl_report(out: dict) -> str:
    lines = [f"Paper runs through the SITL pair (two processes, MAVLink over UDP, lockstep) at {out['rate_hz']:g} Hz; "
             f"plant {out['plant']}; gains '{out['preset']}'; T = {out['duration_s']:g} s",
             "IAE z / roll: in-process float (rotor speed clipped at the ESC ceiling) | in-process wire | SITL; "
             "max relative difference SITL vs wire over all four axes",
             f"{'run':<28}{'z float':>10}{'z wire':>10}{'z SITL':>10}{'roll float':>12}{'roll wire':>11}"
             f"{'roll SITL':>11}{'max diff':>10}{'lost':>6}{'wall s':>8}"]
    for r in out["runs"]:
        f, w, s = r["iae_inprocess_float"], r["iae_inprocess_wire"], r["iae_sitl"]
        name = f"{r['group']}:{r['key']}:{r['controller']}"
        diff = "identical" if r["identical"] else f"{r['max_rel_diff_sitl_vs_wire']:.2e}"
        lines.append(f"{name:<28}{f['z']:>10.4g}{w['z']:>10.4g}{s['z']:>10.4g}{f['roll']:>12.4g}{w['roll']:>11.4g}"
                     f"{s['roll']:>11.4g}{diff:>10}{r['frames_lost']:>6}{r['wall_time_s']:>8.2f}")
    n_same = sum(r["identical"] for r in out["runs"])
    worst = max((r["max_rel_diff_sitl_vs_wire"] for r in out["runs"]), default=0.0)
    lines.append(f"{n_same} of {len(out['runs'])} SITL runs identical to the in-process wire run; "
                 f"largest relative difference {worst:.3g}")
    return "\n".join(lines)
