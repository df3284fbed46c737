"""`hexlink experiment rate`: what sampling the paper's continuous-time controllers changes
(docs/paper.md, section 5).

The analytic limit (docs/paper.md section 5, docs/rates.md) is the flight controller's own:
``firmware_model.control.sampling_limits``, the sampled boundary layer (a / delta) h against its stability
limit (2 without delay, less with a loop delay), which also warns when a parameter write breaks it. Below
the resulting minimum rate a channel chatters: its control jumps between +-k_D every tick.

The study runs the paper step (sampled, paper plant unless asked otherwise) over a grid of controller
rates and added loop delays, for SMC and PID of each gain preset, and compares the measured onset of
chattering with the analytic limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.gains import ControllerPreset, load_preset
from firmware_model.control.sampling_limits import min_stable_rate, smc_a_over_delta
from hexlink.experiments.paper import run_jobs
from hexlink.flight.closed_loop import AXES, RunSpec
from hexlink.flight.metrics import chatter_scale, steady_chatter
from hexlink.flight.plots import rate_figures
from sim.params import VehicleParams, load_vehicle

CHATTER_THRESHOLD = 1.0    # full +-k_D swings per second of the settled control signal


def analytic_limits(preset: ControllerPreset, vehicle: VehicleParams, delays_s: list[float]) -> dict:
    out = {}
    for axis in AXES:
        a_over_delta = smc_a_over_delta(axis, preset.smc.axis(axis), vehicle)
        out[axis] = {"a_over_delta_per_s": a_over_delta,
                     "min_rate_hz": {f"{d * 1e3:g}": min_stable_rate(a_over_delta, d) for d in delays_s}}
    return out


@dataclass(frozen=True)
class RateJob:
    group: str
    key: str
    controller: str
    spec: RunSpec


def build_rate_jobs(rates_hz, delays_s, presets, fidelity, duration_s) -> list[RateJob]:
    nominal, fc_nominal = load_vehicle(), load_fc_airframe()
    jobs = []
    for preset in presets:
        for ctrl in ("smc", "pid"):
            for f in rates_hz:
                for d in delays_s:
                    spec = RunSpec(controller=ctrl, preset=preset, fidelity=fidelity, rate_hz=f,
                                   duration_s=duration_s, delay_s=d, vehicle=nominal, model=fc_nominal,
                                   record_every=1)
                    jobs.append(RateJob("rate", f"{preset}|{f:g}|{d * 1e3:g}", ctrl, spec))
    return jobs


def run_rate_study(rates_hz: list[float], delays_s: list[float], presets=("paper", "default"),
                   fidelity: str = "paper", duration_s: float = 6.0, workers: int | None = None,
                   progress: bool = True, plots_dir: str | None = None) -> dict:
    jobs = build_rate_jobs(rates_hz, delays_s, presets, fidelity, duration_s)
    done = run_jobs(jobs, workers=workers, progress=progress)  # type: ignore[arg-type]
    nominal = load_vehicle()
    results: dict = {}
    for job, res in done:
        preset_name, f, d = job.key.split("|")
        preset = load_preset(preset_name)
        row = {"iae": dict(res.iae), "mode": res.mode}
        for i, axis in enumerate(AXES):
            row.setdefault("chatter", {})[axis] = steady_chatter(res.t, res.u[:, i],
                                                                 chatter_scale(preset, job.controller, axis))
        row["diverged"] = bool(not np.all(np.isfinite(res.y)) or abs(res.y[-1, 0]) > 100)
        results.setdefault(preset_name, {}).setdefault(job.controller, {}).setdefault(f, {})[d] = row
    out: dict = {"rates_hz": rates_hz, "delays_ms": [d * 1e3 for d in delays_s], "plant": fidelity,
                 "duration_s": duration_s, "chatter_threshold": CHATTER_THRESHOLD, "results": results,
                 "analytic": {}, "measured_onset_hz": {}}
    for preset_name in presets:
        preset = load_preset(preset_name)
        out["analytic"][preset_name] = analytic_limits(preset, nominal, delays_s)
        onset = {}
        for axis in AXES:
            onset[axis] = {}
            for d in delays_s:
                dk = f"{d * 1e3:g}"
                smooth = [f for f in rates_hz
                          if results[preset_name]["smc"][f"{f:g}"][dk]["chatter"][axis] < CHATTER_THRESHOLD]
                # the lowest rate from which every higher tested rate is smooth
                first = None
                for f in sorted(rates_hz, reverse=True):
                    if f in smooth:
                        first = f
                    else:
                        break
                onset[axis][dk] = first
        out["measured_onset_hz"][preset_name] = onset
    if plots_dir:
        out["plots"] = [str(p) for p in rate_figures(out, Path(plots_dir))]
    return out


def _cell(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return f"{v:.3g}"


def format_rate_report(out: dict) -> str:
    rates, delays = out["rates_hz"], out["delays_ms"]
    lines = [f"Sampled control on the '{out['plant']}' plant, paper step, {out['duration_s']:g} s per run.",
             "Cells: IAE z / IAE roll / chattering of U2 over the last 2 s (full +-k_D swings per second; "
             f"chattering above {out['chatter_threshold']:g}; '!' diverged)", ""]
    for preset, per_ctrl in out["results"].items():
        for ctrl, per_rate in per_ctrl.items():
            lines.append(f"[{preset}] {ctrl.upper()}   delay [ms] ->")
            lines.append(f"{'rate Hz':>8}" + "".join(f"{d:>24g}" for d in delays))
            for f in rates:
                cells = []
                for d in delays:
                    r = per_rate[f"{f:g}"][f"{d:g}"]
                    flag = "!" if r["diverged"] else ""
                    cells.append(f"{_cell(r['iae']['z'])}/{_cell(r['iae']['roll'])}/"
                                 f"{_cell(r['chatter']['roll'])}{flag}")
                lines.append(f"{f:>8g}" + "".join(f"{c:>24}" for c in cells))
            lines.append("")
    lines.append("SMC: analytic minimum stable rate vs measured onset of smooth control [Hz], per delay [ms]")
    for preset, per_axis in out["analytic"].items():
        lines.append(f"[{preset}]" + "".join(f"{d:>18g}" for d in delays))
        for axis, a in per_axis.items():
            cells = []
            for d in delays:
                dk = f"{d:g}"
                cells.append(f"{_cell(a['min_rate_hz'][dk])} / {_cell(out['measured_onset_hz'][preset][axis][dk])}")
            lines.append(f"  {axis:<5} a/delta={a['a_over_delta_per_s']:<7.4g}" + "".join(f"{c:>18}" for c in cells))
        lines.append("")
    lines.append("(analytic / measured: 'none' means no tested rate was smooth; a measured onset at or just "
                 "above the analytic limit is the expected agreement, given the grid)")
    return "\n".join(lines)
