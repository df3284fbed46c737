"""Matplotlib figures (PNG) for the experiments: the paper's Figures 3, 5 and 6 redone, and the rate study."""

from __future__ import annotations

import math
from pathlib import Path

from hexlink.flight.closed_loop import PAPER_STEP

LABELS = {"smc": "SMC", "pid": "PID", "pid_ff": "PID+FF", "smc_true_mass": "SMC (true m)",
          "pid_unclipped": "PID ideal", "pid_ff_unclipped": "PID+FF ideal"}
ANGLE_NAMES = ("roll", "pitch", "yaw")


def pyplot():
    """matplotlib's pyplot on the Agg backend (files, no screen), imported when the first figure is drawn: the rest
    of hexlink (the processes, the CLI, headless campaigns) never pays for it."""
    import matplotlib  # noqa: PLC0415 - deferred on purpose: matplotlib takes a second to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def log_norm(lo: float, hi: float):
    """A logarithmic colour scale from ``lo`` to ``hi``."""
    from matplotlib.colors import LogNorm  # noqa: PLC0415 - as ``pyplot``

    return LogNorm(lo, hi)


def legend(ax, **kwargs) -> None:
    """``ax.legend(**kwargs)`` when something on ``ax`` has a label: with nothing to list, matplotlib warns "No
    artists with labels found to put in legend" (an empty campaign panel, a scenario nobody flew)."""
    if ax.get_legend_handles_labels()[1]:
        ax.legend(**kwargs)


def save_figure(fig, path: Path, title: str) -> Path:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path


def _find(done, group, key, controller):
    for job, res in done:
        if job.group == group and job.key == key and job.controller == controller:
            return res
    return None


def figure3(done, out: Path) -> list[Path]:
    """Altitude and angle responses, SMC vs PID, without and with each disturbance."""
    paths = []
    for dist in ("none", "jump", "load", "loss", "noise"):
        fig, axes = pyplot().subplots(2, 2, figsize=(11, 7), sharex=True)
        refs = (PAPER_STEP.z, PAPER_STEP.roll, PAPER_STEP.pitch, PAPER_STEP.yaw)
        titles = ("Altitude z [m]", "Roll [deg]", "Pitch [deg]", "Yaw [deg]")
        found = False
        for c, style in (("smc", "-"), ("pid", "--"), ("pid_ff", ":")):
            res = _find(done, "tables", dist, c)
            if res is None:
                continue
            found = True
            for i, ax in enumerate(axes.flat):
                scale = 1.0 if i == 0 else 180.0 / math.pi
                ax.plot(res.t, res.y[:, i] * scale, style, label=LABELS[c])
        if not found:
            pyplot().close(fig)
            continue
        for i, ax in enumerate(axes.flat):
            scale = 1.0 if i == 0 else 180.0 / math.pi
            ax.axhline(refs[i] * scale, color="k", lw=0.8, alpha=0.5, label="reference")
            ax.set_title(titles[i])
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_ylim(-1, 3 * PAPER_STEP.z)
            else:
                ax.set_ylim(-2, 15)
        for ax in axes[1]:
            ax.set_xlabel("time [s]")
        legend(axes[0, 0])
        paths.append(save_figure(fig, out / f"fig3_responses_{dist}.png",
                           f"Figure 3 redone: responses, disturbance '{dist}'"))
    return paths


def figure5(done, out: Path) -> list[Path]:
    """Mass sweep: altitude trajectories and U1 for each controller."""
    ctrls = [c for c in ("smc", "smc_true_mass", "pid", "pid_ff") if any(
        j.group == "mass" and j.controller == c for j, _ in done)]
    if not ctrls:
        return []
    fig, axes = pyplot().subplots(2, len(ctrls), figsize=(4 * len(ctrls), 7), squeeze=False)
    for col, c in enumerate(ctrls):
        for job, res in done:
            if job.group != "mass" or job.controller != c:
                continue
            axes[0, col].plot(res.t, res.y[:, 0], label=f"{float(job.key):g} kg")
            axes[1, col].plot(res.t, res.u[:, 0], label=f"{float(job.key):g} kg")
        axes[0, col].axhline(PAPER_STEP.z, color="k", lw=0.8, alpha=0.5)
        axes[0, col].set_title(f"{LABELS[c]}: altitude [m]")
        axes[0, col].set_ylim(-1, 3 * PAPER_STEP.z)
        axes[1, col].set_title(f"{LABELS[c]}: U1 [N]")
        axes[1, col].set_ylim(-10, 200)
        axes[1, col].set_xlabel("time [s]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
    legend(axes[0, 0], fontsize=8)
    return [save_figure(fig, out / "fig5_mass_sweep.png",
                  "Figure 5 redone: mass sweep (U1 clipped to 200 N in view; PID's t = 0 kick is larger)")]


def figure6(done, out: Path) -> list[Path]:
    """Inertia errors: responses with plant inertia x0.5 and x1.5."""
    runs = [(j, r) for j, r in done if j.group == "inertia"]
    if not runs:
        return []
    fig, axes = pyplot().subplots(2, 2, figsize=(11, 7), sharex=True)
    titles = ("Altitude z [m]", "Roll [deg]", "Pitch [deg]", "Yaw [deg]")
    for job, res in runs:
        for i, ax in enumerate(axes.flat):
            scale = 1.0 if i == 0 else 180.0 / math.pi
            ax.plot(res.t, res.y[:, i] * scale, label=f"{LABELS[job.controller]} I x{job.key}")
    for i, ax in enumerate(axes.flat):
        ax.set_title(titles[i])
        ax.grid(alpha=0.3)
        ax.set_ylim(*((-1, 3 * PAPER_STEP.z) if i == 0 else (-2, 15)))
    legend(axes[0, 0], fontsize=7)
    return [save_figure(fig, out / "fig6_inertia.png", "Figure 6 redone: inertia errors")]


def paper_figures(done, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    return figure3(done, out) + figure5(done, out) + figure6(done, out)


def rate_figures(out: dict, path: Path) -> list[Path]:
    """IAE and chattering of SMC and PID against controller rate, one line per added delay."""
    path.mkdir(parents=True, exist_ok=True)
    rates, delays = out["rates_hz"], out["delays_ms"]
    paths = []
    for preset, per_ctrl in out["results"].items():
        fig, axes = pyplot().subplots(2, 2, figsize=(11, 7), sharex=True)
        for col, ctrl in enumerate(("smc", "pid")):
            per_rate = per_ctrl[ctrl]
            for d in delays:
                iae = [per_rate[f"{f:g}"][f"{d:g}"]["iae"]["roll"] for f in rates]
                chat = [per_rate[f"{f:g}"][f"{d:g}"]["chatter"]["roll"] for f in rates]
                axes[0, col].loglog(rates, iae, "o-", label=f"delay {d:g} ms")
                axes[1, col].loglog(rates, [max(c, 1e-3) for c in chat], "o-", label=f"delay {d:g} ms")
            axes[0, col].set_title(f"{ctrl.upper()} [{preset}]: IAE roll")
            axes[1, col].set_title(f"{ctrl.upper()} [{preset}]: U2 chattering (full swings per s)")
            axes[1, col].set_xlabel("controller rate [Hz]")
            if ctrl == "smc":
                a = out["analytic"][preset]["roll"]["min_rate_hz"]
                for d in delays:
                    f_min = a[f"{d:g}"]
                    if f_min != float("inf") and f_min is not None:
                        for ax in axes[:, col]:
                            ax.axvline(f_min, color="gray", lw=0.6, ls="--")
            for ax in axes[:, col]:
                ax.grid(alpha=0.3, which="both")
        legend(axes[0, 0], fontsize=8)
        paths.append(save_figure(fig, path / f"rate_{preset}.png", f"Sampled controllers, preset '{preset}' "
                           "(dashed: analytic SMC roll stability limit per delay)"))
    return paths
