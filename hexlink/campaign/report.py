"""A campaign's summary: statistics per controller, and the plots (heat maps, distributions, SMC vs PID).

The ``[report]`` table of a campaign file chooses the plots; without it, a distribution of each IAE per controller,
a heat map over the first two numeric grid axes, and SMC against each PID variant on paired flights (the same
inputs but the controller).
"""

from __future__ import annotations

import math
import statistics
from collections import defaultdict
from pathlib import Path

from hexlink.campaign.spec import CampaignSpec
from hexlink.flight.plots import legend, log_norm, pyplot

IAE = ("iae_z", "iae_roll", "iae_pitch", "iae_yaw")


def _finite(values) -> list[float]:
    return [float(v) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)]


def input_columns(spec: CampaignSpec) -> set[str]:
    names = set(spec.base) | set(spec.grid) | set(spec.random_axes)
    if spec.seeds:
        names.add("seed")
    return names


def summary_table(rows: list[dict], spec: CampaignSpec) -> str:
    """Per group (``[report] by``, default the controller): the flights, the errors, and for each metric of
    ``[report] table`` (default the four IAEs) the median and the 90th percentile; a yes/no metric is the share of
    yes."""
    by = list(spec.report.get("by", ["controller"]))
    if "table" in spec.report:
        metrics = list(spec.report["table"])
    else:                                 # the IAEs, or what a mission or scenario flight's row has instead
        default = IAE if any(r.get("iae_z") is not None for r in rows) else ("passed", "failsafes", "hold_iae")
        metrics = [m for m in default if any(m in r for r in rows)]
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        groups[tuple(r.get(k, spec.base.get(k, "smc" if k == "controller" else None)) for k in by)].append(r)
    width = max(18, *(len(k) + 2 for k in by))
    head = "".join(f"{k:<{width}}" for k in by) + f"{'flights':>8}{'errors':>7}"
    for m in metrics:
        head += f"{m:>{max(16, len(m) + 2)}}{'p90':>10}"
    lines = [head]
    for key in sorted(groups, key=lambda k: tuple((v is None, str(type(v)), v) for v in k)):
        group = groups[key]
        errors = sum(1 for r in group if r.get("error"))
        line = "".join(f"{str(v):<{width}}" for v in key) + f"{len(group):>8}{errors:>7}"
        for m in metrics:
            w = max(16, len(m) + 2)
            flags = [r.get(m) for r in group if isinstance(r.get(m), bool)]
            if flags:
                line += f"{f'{sum(flags)}/{len(flags)} yes':>{w}}{'':>10}"
                continue
            v = sorted(_finite(r.get(m) for r in group))
            if v:
                p90 = v[min(len(v) - 1, int(math.ceil(0.9 * len(v))) - 1)]
                line += f"{statistics.median(v):>{w}.4g}{p90:>10.4g}"
            else:
                line += f"{'-':>{w}}{'-':>10}"
        lines.append(line)
    return "\n".join(lines)


def paired(rows: list[dict], spec: CampaignSpec, metric: str, a: str = "smc") -> dict[str, list[tuple[float, float]]]:
    """Per other controller b: (metric with a, metric with b) for flights equal in every input but the controller."""
    names = sorted(input_columns(spec) - {"controller"})
    table: dict[tuple, dict[str, float]] = defaultdict(dict)
    for r in rows:
        v = r.get(metric)
        if isinstance(v, (int, float)) and math.isfinite(v):
            table[tuple(repr(r.get(n)) for n in names)][str(r.get("controller"))] = float(v)
    out: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for cell in table.values():
        if a in cell:
            for b, vb in cell.items():
                if b != a:
                    out[b].append((cell[a], vb))
    return dict(out)


def default_plots(spec: CampaignSpec) -> dict:
    numeric = [k for k, vs in spec.grid.items() if k not in ("controller", "seed")
               and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vs)]
    plots: dict = {"distribution": list(IAE)}
    if len(numeric) >= 2:
        plots["heatmap"] = [numeric[0], numeric[1], "iae_z"]
    controllers = spec.grid.get("controller", [])
    if "smc" in controllers and len(controllers) > 1:
        plots["compare"] = ["iae_z", "iae_roll"]
    return plots


def _axis(rows: list[dict], spec: CampaignSpec, name: str) -> list:
    """A heat map axis: the values the rows have, numbers in order, names in the order of the file's
    [sensor_faults] table (for ``sensor_fault``) or of the grid."""
    values = {r.get(name) for r in rows if r.get(name) is not None}
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return sorted(values)
    declared = list(spec.sensor_faults) if name == "sensor_fault" else spec.grid.get(name, [])
    order = [v for v in declared if v in values]
    return order + sorted((v for v in values if v not in order), key=str)


def _tick(v) -> str:
    return f"{v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)


def write_plots(rows: list[dict], spec: CampaignSpec, out_dir: Path) -> list[Path]:
    plt = pyplot()
    plots = {**default_plots(spec), **spec.report}
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    ok = [r for r in rows if not r.get("error")]
    by: dict[str, list[dict]] = defaultdict(list)
    for r in ok:
        by[str(r.get("controller", spec.base.get("controller", "smc")))].append(r)
    controllers = sorted(by)

    if plots.get("distribution"):
        metrics = list(plots["distribution"])
        fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.4), squeeze=False)
        for ax, m in zip(axes[0], metrics):
            data = [_finite(r.get(m) for r in by[c]) for c in controllers]
            keep = [(c, d) for c, d in zip(controllers, data) if d]
            if keep:
                ax.boxplot([d for _, d in keep], tick_labels=[c for c, _ in keep], showfliers=True)
                if all(min(d) > 0 for _, d in keep):
                    ax.set_yscale("log")
            ax.set_title(m)
            ax.tick_params(axis="x", rotation=30)
        fig.suptitle(f"{spec.name}: distributions per controller")
        fig.tight_layout()
        path = out_dir / "distributions.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    if plots.get("heatmap"):
        xk, yk, m = plots["heatmap"]
        xs, ys = _axis(ok, spec, xk), _axis(ok, spec, yk)
        if xs and ys:
            grids = {}
            for c in controllers:
                grid = [[math.nan] * len(xs) for _ in ys]
                for j, y in enumerate(ys):
                    for i, x in enumerate(xs):
                        v = _finite(r.get(m) for r in by[c] if r.get(xk) == x and r.get(yk) == y)
                        grid[j][i] = statistics.median(v) if v else math.nan
                grids[c] = grid
            values = [v for g in grids.values() for row in g for v in row if math.isfinite(v)]
            norm = None
            if values and min(values) > 0 and max(values) > 10 * min(values):
                norm = log_norm(min(values), max(values))
            scale = {} if norm else {"vmin": min(values, default=0.0), "vmax": max(values, default=1.0)}
            fig, axes = plt.subplots(1, len(controllers), figsize=(3.8 * len(controllers), 3.4), squeeze=False,
                                     layout="constrained")
            for ax, c in zip(axes[0], controllers):      # one colour scale for every panel: compare them
                im = ax.imshow(grids[c], origin="lower", aspect="auto", cmap="viridis", norm=norm, **scale)
                for j in range(len(ys)):
                    for i in range(len(xs)):
                        v = grids[c][j][i]
                        if math.isfinite(v):
                            ax.text(i, j, f"{v:.3g}", ha="center", va="center", color="w", fontsize=7)
                names = not all(isinstance(x, (int, float)) for x in xs)
                ax.set_xticks(range(len(xs)), [_tick(x) for x in xs], rotation=35 if names else 0,
                              ha="right" if names else "center")
                ax.set_yticks(range(len(ys)), [_tick(y) for y in ys])
                ax.set_xlabel(xk)
                ax.set_ylabel(yk)
                ax.set_title(c)
            fig.colorbar(im, ax=list(axes[0]), shrink=0.8)
            fig.suptitle(f"{spec.name}: median {m}")
            path = out_dir / "heatmap.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            written.append(path)

    if plots.get("compare"):
        metrics = list(plots["compare"])
        fig, axes = plt.subplots(1, len(metrics), figsize=(3.6 * len(metrics), 3.4), squeeze=False)
        drawn = False
        for ax, m in zip(axes[0], metrics):
            for b, pts in sorted(paired(ok, spec, m).items()):
                ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=10, label=b)
                drawn = True
            lo, hi = ax.get_xlim()
            ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
            ax.set_xlabel(f"{m}, smc")
            ax.set_ylabel(f"{m}, other")
            legend(ax, fontsize=7)
        fig.suptitle(f"{spec.name}: SMC against the others, flight by flight (above the line: SMC better)")
        fig.tight_layout()
        path = out_dir / "smc_vs_others.png"
        if drawn:
            fig.savefig(path, dpi=110)
            written.append(path)
        plt.close(fig)
    return written
