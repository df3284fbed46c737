"""`hexlink experiment paper`: the paper's comparison and robustness tests (docs/paper.md, section 4).

Runs, each T = 20 s from rest with the 5 m / 5 degree steps at t = 0:
- tables: disturbances none, jump, load, loss (at 10 s), noise x controllers smc, pid, pid_ff and the
  ideal-actuator diagnostics pid_unclipped, pid_ff_unclipped;
- mass sweep: plant mass 1.83 ... 10 kg for smc (nominal model mass), smc_true_mass, pid, pid_ff;
- inertia: plant Ix, Iy, Iz x0.5 and x1.5 for smc, pid, pid_ff.
"""

from __future__ import annotations

import math
import os
import signal
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

from tqdm import tqdm

from firmware_model.airframe import load_fc_airframe
from hexlink.campaign.runner import _abandon as abandon_pool
from hexlink.flight.closed_loop import AXES, RunResult, RunSpec, run
from hexlink.flight.kernel import fly_batch, kernel_supports
from hexlink.flight.metrics import REF_VALUES, delta_percent, run_metrics
from hexlink.flight.plots import paper_figures
from hexlink.flight.variants import controller_spec
from hexlink.link.logs import write_json
from sim.disturbances import paper_disturbance
from sim.noise import NoiseSpec
from sim.params import load_vehicle

DISTURBANCES = ("none", "jump", "load", "loss", "noise")
TABLE_CONTROLLERS = ("smc", "pid", "pid_ff", "pid_unclipped", "pid_ff_unclipped")
MASSES_KG = (1.83, 2.5, 4.0, 6.0, 8.0, 10.0)
MASS_CONTROLLERS = ("smc", "smc_true_mass", "pid", "pid_ff")
INERTIA_SCALES = (0.5, 1.5)
INERTIA_CONTROLLERS = ("smc", "pid", "pid_ff")
DISTURBANCE_TIME_S = 10.0

# The paper's printed values (Table 4: no disturbance; Table 5: with disturbances).
PAPER_TABLE4 = {"smc": {"z": 3.95, "roll": 1.54e-4, "pitch": 1.54e-4, "yaw": 7.89e-4},
                "pid": {"z": 4.26, "roll": 8.19e-5, "pitch": 8.19e-5, "yaw": 1.6e-4}}
PAPER_TABLE5 = {"smc": {"z": 4.18, "roll": 1.59e-4, "pitch": 1.59e-4, "yaw": 8.20e-4},
                "pid": {"z": 4.26, "roll": 8.51e-4, "pitch": 3.04e-2, "yaw": 1.6e-4}}


class ExperimentInterrupted(KeyboardInterrupt):
    """Ctrl-C on an experiment: how many of its runs were done. Nothing is written: the results come at the end."""

    def __init__(self, done: int, total: int, what: str = "runs"):
        super().__init__(f"interrupted: {done} of {total} {what} done; nothing written (the results are written "
                         f"once all {total} are done)")


@dataclass(frozen=True)
class Job:
    group: str          # tables | mass | inertia
    key: str            # disturbance name, mass or scale
    controller: str     # the JSON controller key
    spec: RunSpec


def build_jobs(rate_hz: float | None = None, fidelity: str = "paper", duration_s: float = 20.0,
               preset: str = "paper", groups: tuple[str, ...] = ("tables", "mass", "inertia"),
               record_every: int = 10) -> list[Job]:
    nominal, fc_nominal = load_vehicle(), load_fc_airframe()
    g = nominal.body.gravity_mps2
    base = RunSpec(preset=preset, fidelity=fidelity, rate_hz=rate_hz, duration_s=duration_s,
                   vehicle=nominal, model=fc_nominal, record_every=record_every)
    jobs: list[Job] = []
    if "tables" in groups:
        for dist in DISTURBANCES:
            spec = replace(base, disturbance=paper_disturbance(dist, nominal.body.mass_kg, g, DISTURBANCE_TIME_S),
                           noise=NoiseSpec(seed=0) if dist == "noise" else None)
            for c in TABLE_CONTROLLERS:
                jobs.append(Job("tables", dist, c, controller_spec(c, spec)))
    if "mass" in groups:
        for m in MASSES_KG:
            plant = nominal.with_body(mass_kg=m)
            for c in MASS_CONTROLLERS:
                spec = replace(base, vehicle=plant, model=plant.airframe() if c == "smc_true_mass" else fc_nominal)
                jobs.append(Job("mass", repr(m), c, controller_spec(c, spec)))
    if "inertia" in groups:
        for s in INERTIA_SCALES:
            plant = nominal.with_inertia_scale(s)
            for c in INERTIA_CONTROLLERS:
                jobs.append(Job("inertia", repr(s), c, controller_spec(c, replace(base, vehicle=plant))))
    return jobs


def _finish(job: Job, res: RunResult) -> tuple[Job, RunResult]:
    t_d = DISTURBANCE_TIME_S if job.group == "tables" and job.key in ("jump", "load", "loss") else None
    res.metrics = run_metrics(res, REF_VALUES, disturbance_time=t_d)
    res.spec = replace(res.spec, vehicle=None, model=None)  # keep the pickles small
    return job, res


def _execute(job: Job) -> tuple[Job, RunResult]:
    return _finish(job, run(job.spec))


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)     # a terminal's Ctrl-C reaches the workers too: the parent ends them


def run_jobs(jobs: list[Job], workers: int | None = None, progress: bool = True) -> list[tuple[Job, RunResult]]:
    """Every job's result, in order: the sampled runs through the batch kernel (``hexlink.flight.kernel``, which
    gives the per-vehicle loop's numbers to the last bit), the rest (continuous-time, wire mode, plug-ins) one by one
    on a process pool of ``workers``. Ctrl-C raises ``ExperimentInterrupted`` at once (the pool's workers ended)."""
    bar = None
    if progress:
        bar = tqdm(total=len(jobs), desc="runs", unit="run", dynamic_ncols=True)
    done: dict[int, tuple[Job, RunResult]] = {}
    pool = None
    try:
        by_every: dict[int, list[int]] = {}
        for i, job in enumerate(jobs):
            if kernel_supports(job.spec) is None:
                by_every.setdefault(job.spec.record_every, []).append(i)
        for every, idx in by_every.items():
            for i, res in zip(idx, fly_batch([jobs[i].spec for i in idx], record_every=every)):
                done[i] = _finish(jobs[i], res)
            if bar:
                bar.update(len(idx))
        rest = [i for i in range(len(jobs)) if i not in done]
        workers = workers or min(max(1, len(rest)), os.cpu_count() or 1)
        if workers > 1 and len(rest) > 1:
            pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
        todo = (jobs[i] for i in rest)
        results = pool.map(_execute, todo, chunksize=1) if pool else map(_execute, todo)
        for i, item in zip(rest, results):
            done[i] = item
            if bar:
                bar.update()
    except KeyboardInterrupt:
        if pool:
            abandon_pool(pool)                       # the runs in flight are not waited for
        raise ExperimentInterrupted(len(done), len(jobs)) from None
    finally:
        if pool:
            pool.shutdown()
        if bar:
            bar.close()
    return [done[i] for i in range(len(jobs))]


def assemble(done: list[tuple[Job, RunResult]], rate_hz: float | None, fidelity: str, preset: str) -> dict:
    tables: dict = {}
    mass_rows: dict[str, dict] = {}
    inertia_rows: dict[str, dict] = {}
    metrics: dict = {"tables": {}, "mass_sweep": {}, "inertia": {}}
    mode = None
    for job, res in done:
        mode = res.mode
        if job.group == "tables":
            tables.setdefault(job.key, {})[job.controller] = {a: res.iae[a] for a in AXES}
            metrics["tables"].setdefault(job.key, {})[job.controller] = res.metrics
        elif job.group == "mass":
            row = mass_rows.setdefault(job.key, {"mass_kg": float(job.key)})
            row[job.controller] = {"iae_z": res.iae["z"], "final_error_z_m": res.metrics["z"]["final_error_m"],
                                   "lifted_off": bool(res.lifted_off),
                                   "settling_time_s": res.metrics["z"]["settling_time_s"],
                                   "peak_thrust_N": res.metrics["z"]["peak_thrust_N"]}
            metrics["mass_sweep"].setdefault(job.key, {})[job.controller] = res.metrics
        else:
            row = inertia_rows.setdefault(job.key, {"scale": float(job.key)})
            row[job.controller] = {a: res.iae[a] for a in AXES}
            metrics["inertia"].setdefault(job.key, {})[job.controller] = res.metrics
    return {
        "control": mode,
        "rate_hz": rate_hz,
        "plant": fidelity,
        "preset": preset,
        "tables": tables,
        "mass_sweep": sorted(mass_rows.values(), key=lambda r: r["mass_kg"]),
        "inertia": sorted(inertia_rows.values(), key=lambda r: r["scale"]),
        "paper": {"table4": PAPER_TABLE4, "table5": PAPER_TABLE5},
        "metrics": metrics,
    }


def _fmt(v: float) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


def format_report(out: dict) -> str:
    lines = [f"Control: {out['control']}; plant: {out['plant']}; gains: preset '{out['preset']}'", ""]
    tables = out["tables"]
    for dist, paper, title in (("none", PAPER_TABLE4, "Table 4 (no disturbance)"),
                               ("jump", PAPER_TABLE5, "Table 5 (disturbance 'jump' at 10 s)"),
                               ("load", PAPER_TABLE5, "Table 5 (disturbance 'load' at 10 s)"),
                               ("loss", PAPER_TABLE5, "Table 5 (disturbance 'loss' at 10 s)"),
                               ("noise", None, "Measurement noise (no paper table)")):
        if dist not in tables:
            continue
        row = tables[dist]
        lines.append(f"{title}: IAE per axis; delta % = eq (32) SMC vs PID")
        head = f"{'':8}{'SMC':>10}{'PID':>10}{'delta%':>8}{'PID+FF':>10}{'PID ideal':>11}{'PID+FF id.':>11}"
        if paper:
            head += f" |{'paperSMC':>10}{'paperPID':>10}{'delta%':>8}"
        lines.append(head)
        for axis in AXES:
            smc, pid = row["smc"][axis], row["pid"][axis]
            line = (f"IAE {axis:<4}{_fmt(smc):>10}{_fmt(pid):>10}{_fmt(delta_percent(smc, pid)):>8}"
                    f"{_fmt(row['pid_ff'][axis]):>10}{_fmt(row['pid_unclipped'][axis]):>11}"
                    f"{_fmt(row['pid_ff_unclipped'][axis]):>11}")
            if paper:
                ps, pp = paper["smc"][axis], paper["pid"][axis]
                line += f" |{_fmt(ps):>10}{_fmt(pp):>10}{_fmt(delta_percent(ps, pp)):>8}"
            lines.append(line)
        lines.append("")
    if out["metrics"]["tables"]:
        lines.append("Step response per run (before any disturbance): z settling [s] / overshoot [%] / "
                     "steady-state error [m] / peak U1 [N] / chattering U1, U2 [per s]")
        for dist, per in out["metrics"]["tables"].items():
            for c, m in per.items():
                z = m["z"]
                lines.append(f"  {dist:<6}{c:<18}{_fmt(z['settling_time_s']):>8}{_fmt(z['overshoot_pct']):>9}"
                             f"{_fmt(z['steady_state_error']):>10}{_fmt(z['peak_thrust_N']):>9}"
                             f"{_fmt(z['chattering_per_s']):>10}{_fmt(m['roll']['chattering_per_s']):>10}")
        lines.append("")
    if out["mass_sweep"]:
        lines.append("Mass sweep: IAE z / final z error [m] / lifted off  (SMC model mass nominal vs true)")
        cols = [c for c in MASS_CONTROLLERS if c in out["mass_sweep"][0]]
        lines.append(f"{'mass kg':>8}" + "".join(f"{c:>26}" for c in cols))
        for row in out["mass_sweep"]:
            cells = []
            for c in cols:
                r = row[c]
                cells.append(f"{_fmt(r['iae_z']):>9} {_fmt(r['final_error_z_m']):>9} "
                             f"{'yes' if r['lifted_off'] else 'no':>5}")
            lines.append(f"{row['mass_kg']:>8.3g}" + "".join(f"{c:>26}" for c in cells))
        lines.append("")
    if out["inertia"]:
        lines.append("Inertia errors (plant Ix, Iy, Iz scaled; controllers nominal): IAE z / roll / pitch / yaw")
        for row in out["inertia"]:
            for c in INERTIA_CONTROLLERS:
                if c in row:
                    r = row[c]
                    lines.append(f"  x{row['scale']:<4}{c:<8}" + "".join(f"{_fmt(r[a]):>11}" for a in AXES))
        lines.append("")
    return "\n".join(lines)


def run_paper(rate_hz: float | None = None, fidelity: str = "paper", duration_s: float = 20.0,
              preset: str = "paper", json_path: str | None = None, plots_dir: str | None = None,
              workers: int | None = None, progress: bool = True,
              groups: tuple[str, ...] = ("tables", "mass", "inertia")) -> dict:
    jobs = build_jobs(rate_hz, fidelity, duration_s, preset, groups)
    done = run_jobs(jobs, workers=workers, progress=progress)
    out = assemble(done, rate_hz, fidelity, preset)
    if json_path:
        write_json(json_path, out)
    if plots_dir:
        out["plots"] = [str(p) for p in paper_figures(done, Path(plots_dir))]
    return out
