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

import math
from pathlib import Path

from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot
from firmware_model.control.gains import load_preset
from firmware_model.control.loader import is_plugin_spec, load_controller
from firmware_model.interface import Mode
from firmware_model.params import ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.link.faults import FaultModel, parse_faults
from hexlink.link.wire import frame_time_us
from sim.params import load_vehicle
from sim.simulator import Simulator

RATE_HZ = 400.0
SUBSTEPS = 2
ALT_M = 5.0
HOLD_S = 10.0


def fly_cell(controller: str, loss: float, delay_ms: float, seed: int = 0) -> dict:
    vehicle, airframe = load_vehicle(), load_fc_airframe()
    preset, settings = load_preset("default"), load_flight_settings()
    plugin = load_controller(controller, airframe) if is_plugin_spec(controller) else None
    store = ParamStore(parameter_table(preset.smc, preset.pid, settings, "smc" if plugin else controller, RATE_HZ, 1))
    store.set("HX_FS_SENS_S", 10.0)                      # keep the failsafe out of it: laws only
    clock = [0.0]
    ap = Autopilot(airframe, preset.smc, preset.pid, store, RATE_HZ, wall_clock=lambda: clock[0], plugin=plugin)
    sim = Simulator(vehicle, "rigid_body", 1.0 / (RATE_HZ * SUBSTEPS))
    spec = parse_faults(f"loss={loss},delay={delay_ms}ms,jitter={0.3 * delay_ms}ms,seed={seed}")
    down, up = FaultModel(spec, 0), FaultModel(spec, 1)
    frames: list[tuple[float, int, tuple]] = []          # (delivery time, t_us, frame)
    answers: list[tuple[float, list[int]]] = []
    last_frame = None
    period = 1.0 / RATE_HZ
    phase, t_phase = "arm", 0.0
    reached = False
    iae = err_max = descent_max = 0.0
    min_z_hold = math.inf
    z_max = 0.0
    k = 0
    while k < int(90 / period):
        t = k * period
        clock[0] = t
        t_us = frame_time_us(k, RATE_HZ)
        for delay, _ in down.decide(b"", t, t, t_us).copies:
            frames.append((t + delay, t_us, sim.sensor_frame()))
        ready = [x for x in frames if x[0] <= t + 1e-12]
        if ready:
            newest = max(ready, key=lambda x: x[1])
            frames = [x for x in frames if x[0] > t + 1e-12]
            if last_frame is None or newest[1] > last_frame[0]:
                last_frame = (newest[1], newest[2])
        if last_frame is not None:
            pwm = ap.step(last_frame[0], last_frame[1], received_wall=t)
            if phase == "arm":                   # as a pilot would: once the vehicle has its sensors
                ap.set_mode(Mode.GUIDED)
                if ap.arm().result == "accepted" and ap.takeoff(ALT_M).result == "accepted":
                    phase, t_phase = "takeoff", t
            for delay, _ in up.decide(b"", t, t, t_us).copies:
                answers.append((t + delay, pwm))
        due = [a for a in answers if a[0] <= t + 1e-12]
        if due:
            sim.set_pwm(due[-1][1])
            answers = [a for a in answers if a[0] > t + 1e-12]
        sim.advance(SUBSTEPS)
        z, vz = sim.x[2], sim.x[5]
        z_max = max(z_max, z)
        if phase == "takeoff":
            reached = reached or z > ALT_M - 0.3
            if reached and sim.t - t_phase > 6.0:
                phase, t_phase = "hold", sim.t
        elif phase == "hold":
            e = abs(z - ALT_M)
            iae += e * period
            err_max = max(err_max, e)
            min_z_hold = min(min_z_hold, z)
            if sim.t - t_phase >= HOLD_S:
                ap.land()
                phase = "land"
        elif phase == "land":
            if z < 0.5:
                descent_max = max(descent_max, -vz)
            if not ap.armed:
                phase = "done"
                break
        if phase == "takeoff" and sim.t - t_phase > 20.0:
            break                                # never got there
        k += 1
    landed = phase == "done"
    held = phase in ("land", "done")
    success = bool(reached and held and err_max < 0.5 and min_z_hold > 0.3 and landed and descent_max < 1.0)
    return {"controller": controller, "loss": loss, "delay_ms": delay_ms, "hold_iae": iae if held else None,
            "hold_max_error_m": err_max if held else None, "reached": reached, "landed": landed,
            "touchdown_speed_mps": descent_max if landed else None, "success": success, "max_altitude_m": z_max}


CELL_METRICS = ("hold_iae", "hold_max_error_m", "reached", "landed", "touchdown_speed_mps", "success",
                "max_altitude_m")


def run_link_sweep(losses=(0.0, 0.1, 0.2, 0.3), delays_ms=(0.0, 10.0, 25.0, 50.0),
                   controllers=("smc", "pid"), seed: int = 0, workers: int | None = None, progress: bool = True,
                   plots_dir: str | None = None) -> dict:
    """The grid as a campaign (the shipped ``link-sweep`` campaign's flights), flown by the campaign runner."""
    import tempfile

    from hexlink.campaign.runner import run_campaign
    from hexlink.campaign.spec import from_dict
    from hexlink.campaign.table import ResultStore
    spec = from_dict({"name": "link-sweep", "engine": "inprocess", "chunk": 1,
                      "base": {"mission": "takeoff-hold-land", "seed": seed},
                      "grid": {"controller": list(controllers), "loss": [float(v) for v in losses],
                               "link_delay_ms": [float(v) for v in delays_ms]}})
    with tempfile.TemporaryDirectory(prefix="hexlink-link-sweep-") as tmp:
        run = run_campaign(spec, tmp, workers=workers, progress=progress)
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
    import numpy as np
    g = np.full((len(out["losses"]), len(out["delays_ms"])), np.nan)
    for c in out["cells"]:
        if c["controller"] == controller:
            i, j = out["losses"].index(c["loss"]), out["delays_ms"].index(c["delay_ms"])
            v = c[key]
            g[i, j] = np.nan if v is None else float(v)
    return g


def heat_maps(out: dict, plots: Path) -> list[str]:
    import numpy as np

    from hexlink.experiments.plots import plt, save_figure
    ctrls = out["controllers"]
    fig, axes = plt.subplots(1, len(ctrls), figsize=(5.5 * len(ctrls), 4.2), squeeze=False)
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
