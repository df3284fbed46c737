"""`hexlink experiment link-sweep`: SMC vs PID under a bad sim link, over a grid of loss and delay.

Each cell flies the autopilot in-process (the same Autopilot, Simulator and fault model as the SITL, no
sockets, so the grid runs in seconds and is exact): GUIDED takeoff to 5 m, a 10 s hold, LAND. The link is
the realtime one, in simulated time: every sensor frame and every PWM answer goes through
``hexlink.link.faults.FaultModel`` (random loss, a fixed delay with +-30% jitter), the controller ticks on the
newest frame delivered by its tick and the simulator applies the newest answer delivered by its tick.
The controller's sensor failsafe is off here (a lost frame is only stale data), so what shows is the
control laws' own tolerance.

Per cell: IAE of altitude against 5 m over a 10 s hold that starts 6 s after the takeoff command, the
largest altitude error in it, and success: 4.7 m reached, the hold within 0.5 m, then LAND to a touchdown
under 1 m/s (the fastest descent below 0.5 m) and the vehicle's own disarm.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from hexlink.campaign.runner import run_campaign
from hexlink.campaign.spec import from_dict
from hexlink.campaign.table import ResultStore
from hexlink.experiments.paper import ExperimentInterrupted
from hexlink.flight.plots import pyplot, save_figure

CELL_METRICS = ("hold_iae", "hold_max_error_m", "reached", "landed", "touchdown_speed_mps", "success",
                "max_altitude_m")


def run_link_sweep(losses=(0.0, 0.1, 0.2, 0.3), delays_ms=(0.0, 10.0, 25.0, 50.0),
                   controllers=("smc", "pid"), seed: int = 0, workers: int | None = None, progress: bool = True,
                   plots_dir: str | None = None) -> dict:
    """The grid as a campaign (the shipped ``link-sweep`` campaign's flights), flown by the campaign runner."""

    spec = from_dict({"name": "link-sweep", "engine": "inprocess", "chunk": 1,
                      "base": {"mission": "takeoff-hold-land", "seed": seed},
                      "grid": {"controller": list(controllers), "loss": [float(v) for v in losses],
                               "link_delay_ms": [float(v) for v in delays_ms]}})
    with tempfile.TemporaryDirectory(prefix="hexlink-link-sweep-") as tmp:
        try:
            run = run_campaign(spec, tmp, workers=workers, progress=progress)
        except KeyboardInterrupt:                # the campaign's own message would name this temporary directory
            raise ExperimentInterrupted(len(ResultStore(tmp).row_keys()), len(spec.flights()), "cells") from None
        rows = ResultStore(tmp).rows({f.key: f.index for f in spec.flights()})
    failed = [r for r in rows if r.get("error")]
    if run.lost_chunks or failed or len(rows) != run.flights:
        raise RuntimeError(f"link sweep: {len(failed)} cell(s) failed ({failed[0]['error'] if failed else 'lost'})")
    cells = [{"controller": r["controller"], "loss": r["loss"], "delay_ms": r["link_delay_ms"],
              **{k: r[k] for k in CELL_METRICS}} for r in rows]
    out = {"losses": list(losses), "delays_ms": list(delays_ms), "controllers": list(controllers), "seed": seed,
           "cells": cells}
    if plots_dir:
        out["plots"] = heat_maps(out, Path(plots_dir))
    return out


def _grid(out: dict, controller: str, key: str):
    g = np.full((len(out["losses"]), len(out["delays_ms"])), np.nan)
    for c in out["cells"]:
        if c["controller"] == controller:
            i, j = out["losses"].index(c["loss"]), out["delays_ms"].index(c["delay_ms"])
            v = c[key]
            g[i, j] = np.nan if v is None else float(v)
    return g


def heat_maps(out: dict, plots: Path) -> list[str]:

    ctrls = out["controllers"]
    fig, axes = pyplot().subplots(1, len(ctrls), figsize=(5.5 * len(ctrls), 4.2), squeeze=False)
    vmax = max(np.nanmax(_grid(out, c, "hold_iae")) for c in ctrls)
    for ax, c in zip(axes[0], ctrls):
        g = _grid(out, c, "hold_iae")
        im = ax.imshow(g, origin="lower", cmap="viridis", vmin=0, vmax=vmax, aspect="auto")
        ok = _grid(out, c, "success")
        for i in range(g.shape[0]):
            for j in range(g.shape[1]):
                ax.text(j, i, f"{g[i, j]:.3g}\n{'ok' if ok[i, j] == 1 else 'FAIL'}", ha="center", va="center",
                        color="w", fontsize=8)
        ax.set_xticks(range(len(out["delays_ms"])), [f"{d:g}" for d in out["delays_ms"]])
        ax.set_yticks(range(len(out["losses"])), [f"{100 * v:g}%" for v in out["losses"]])
        ax.set_xlabel("one-way delay [ms] (+-30% jitter)")
        ax.set_ylabel("loss (each way)")
        ax.set_title(c.upper())
        fig.colorbar(im, ax=ax, label="hold IAE z [m s]")
    return [str(save_figure(fig, plots / "link_sweep.png", "Altitude hold IAE and takeoff/hold/land success"))]


def format_link_sweep(out: dict) -> str:
    lines = ["Link sweep: hold IAE z [m s] / max hold error [m] / success, per controller; rows loss, columns "
             "one-way delay (+-30% jitter), both directions of the sim link"]
    for c in out["controllers"]:
        lines.append(f"{c.upper():<8}" + "".join(f"{f'{d:g} ms':>24}" for d in out["delays_ms"]))
        for loss in out["losses"]:
            cells = [x for x in out["cells"] if x["controller"] == c and x["loss"] == loss]
            cells.sort(key=lambda x: x["delay_ms"])
            row = "".join(f"{_f(x['hold_iae']):>10}{_f(x['hold_max_error_m']):>8} {'ok' if x['success'] else 'FAIL':>5}"
                          for x in cells)
            lines.append(f"{100 * loss:>6g}% {row}")
    return "\n".join(lines)


def _f(v) -> str:
    return "-" if v is None else f"{v:.3g}"
