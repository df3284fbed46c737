"""`hexlink report FLIGHT_DIR`: a timing-and-loss report of a flight, recovered after the fact from its logs.

Reads what `hexlink sitl --log-dir` (or `hexlink demo`) left: the .tlog files (re-parsed with pymavlink,
so a log from any MAVLink program with the same messages works), the state log and the controller's loop
log. Prints per link and direction the messages, sequence-gap loss, duplicates and out-of-order arrivals,
the sim link's round trip (frame sent -> its answer received) and loss over time, the controller's period
error, compute time and sensor age, and writes PNG plots (altitude, with the reference if one was flown, loss over
time, latency histogram, loop-period histogram).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from firmware_model.reference import parse_reference
from hexlink.flight.plots import legend, pyplot, save_figure
from hexlink.link.linkstats import LinkStats
from hexlink.link.logs import ESTIMATE_LOG, load_states, write_json
from hexlink.link.stats import percentiles_ms
from hexlink.link.wire import SIM_COMPONENT_ID

LOOP_COLUMNS = 4


def read_tlog(path: Path) -> list:
    """Every message of a .tlog with its logged time (``m._timestamp``, Unix seconds)."""
    conn = mavutil.mavlink_connection(str(path), robust_parsing=True)
    out = []
    try:
        while True:
            m = conn.recv_match()
            if m is None:
                break
            if m.get_type() != "BAD_DATA":
                out.append(m)
    finally:
        conn.close()
    return out


def sim_link_report(msgs: list) -> dict:
    """The simulator's log: what it sent (component 25) and what it received (the controller's answers)."""
    sent, received = LinkStats("sim->fc (as sent)"), LinkStats("fc->sim (as received)")
    frame_sent: dict[int, float] = {}
    rtt, answered = [], set()
    times = []
    for m in msgs:
        t = m._timestamp
        if m.get_srcComponent() == SIM_COMPONENT_ID:
            sent.observe([m])
            if m.get_type() == "SYSTEM_TIME":
                frame_sent.setdefault(int(m.time_unix_usec) & 0xFFFFFFFF, t)
        else:
            received.observe([m])
            if m.get_type() == "SERVO_OUTPUT_RAW":
                key = int(m.time_usec)
                if key in frame_sent and key not in answered:
                    answered.add(key)
                    rtt.append(t - frame_sent[key])
                times.append((t, received.lost))
    span = (msgs[-1]._timestamp - msgs[0]._timestamp) if len(msgs) > 1 else 0.0
    return {"sent": sent.summary(span), "received": received.summary(span), "round_trip_ms": percentiles_ms(rtt),
            "frames_sent": len(frame_sent), "frames_answered": len(answered), "_rtt": rtt, "_loss_t": times}


def gcs_link_report(msgs: list, vehicle_component: int = 1) -> dict:
    out_stats, in_stats = LinkStats("vehicle->gcs"), LinkStats("gcs->vehicle")
    sysid = None
    for m in msgs:
        if m.get_srcComponent() == vehicle_component and m.get_type() == "HEARTBEAT" and sysid is None:
            sysid = m.get_srcSystem()
    for m in msgs:
        (out_stats if m.get_srcSystem() == sysid and m.get_srcComponent() == vehicle_component
         else in_stats).observe([m])
    span = (msgs[-1]._timestamp - msgs[0]._timestamp) if len(msgs) > 1 else 0.0
    return {"vehicle_system": sysid, "sent": out_stats.summary(span), "received": in_stats.summary(span)}


def load_loop(path: Path) -> np.ndarray:
    raw = np.fromfile(path, dtype="<f8")
    return raw[: len(raw) // LOOP_COLUMNS * LOOP_COLUMNS].reshape(-1, LOOP_COLUMNS)


def build_report(flight_dir: str | Path) -> dict:
    d = Path(flight_dir)
    if not d.is_dir():
        raise FileNotFoundError(f"{d}: no such flight directory")
    rep: dict = {"dir": str(d)}
    flight = d / "flight.json"
    if flight.exists():
        rep["flight"] = json.loads(flight.read_text())
    sim_tlog = d / "sim_link.tlog"
    if sim_tlog.exists():
        rep["sim_link"] = sim_link_report(read_tlog(sim_tlog))
    rep["gcs_links"] = {p.name: gcs_link_report(read_tlog(p)) for p in sorted(d.glob("gcs_*.tlog"))}
    loop = d / "fc_loop.f64"
    if loop.exists():
        a = load_loop(loop)
        rep["loop"] = {"ticks": len(a), "period_error_ms": percentiles_ms(a[:, 1].copy()),
                       "compute_ms": percentiles_ms(a[:, 2].copy()), "sensor_age_ms": percentiles_ms(a[:, 3].copy()),
                       "_a": a}
    states = d / "sim_states.f64"
    if states.exists():
        rep["_states"] = load_states(states)
    estimates = d / ESTIMATE_LOG
    if estimates.exists() and "_states" in rep:
        rep["estimate"] = estimate_errors(load_states(estimates), rep["_states"])
    if not any(k in rep for k in ("sim_link", "loop", "_states")) and not rep["gcs_links"]:
        raise FileNotFoundError(f"{d}: no hexlink logs (sim_link.tlog, gcs_*.tlog, fc_loop.f64, sim_states.f64)")
    return rep


def _line(name: str, s: dict) -> str:
    return (f"  {name:<26} {s['received']:>7} msgs  lost {s['lost']:>5} ({100 * s['loss_fraction']:.2f} %)  "
            f"dup {s['duplicates']:>3}  out-of-order {s['out_of_order']:>3}")


def _fmt_p(p: dict) -> str:
    if not p or p.get("n", 0) == 0:
        return "-"
    return f"p50 {p['p50']:.3f} / p99 {p['p99']:.3f} / max {p['max']:.3f} ms"


def estimate_errors(est: np.ndarray, truth: np.ndarray) -> dict:
    """The flight controller's estimate (``fc_estimate.f64``: t, x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r)
    against the simulator's truth at the same times (interpolated between its physics steps): RMS and largest
    error of the horizontal position, the altitude, the velocity, the tilt and the heading."""
    t = est[:, 0]
    keep = (t >= truth[0, 0]) & (t <= truth[-1, 0])
    est, t = est[keep], t[keep]
    tr = np.column_stack([np.interp(t, truth[:, 0], truth[:, i]) for i in range(1, 10)])
    def wrapped(a):
        return (a + np.pi) % (2 * np.pi) - np.pi

    roll_err, yaw_err = wrapped(est[:, 7] - tr[:, 6]), wrapped(est[:, 9] - tr[:, 8])
    errs = {"horizontal_m": np.hypot(est[:, 1] - tr[:, 0], est[:, 2] - tr[:, 1]),
            "altitude_m": np.abs(est[:, 3] - tr[:, 2]),
            "velocity_mps": np.linalg.norm(est[:, 4:7] - tr[:, 3:6], axis=1),
            "tilt_deg": np.degrees(np.hypot(roll_err, est[:, 8] - tr[:, 7])),
            "heading_deg": np.degrees(np.abs(yaw_err))}
    out = {k: {"rms": float(np.sqrt(np.mean(v * v))) if len(v) else None, "max": float(v.max()) if len(v) else None}
           for k, v in errs.items()}
    out["ticks"] = int(len(t))
    out["_t"], out["_z"], out["_z_true"] = t, est[:, 3], tr[:, 2]
    return out


def format_report(rep: dict) -> str:
    lines = [f"Flight {rep['dir']}"]
    f = rep.get("flight")
    if f:
        lines.append(f"  {f.get('clock')} clock, controller {f.get('controller')}, {f.get('ticks')} ticks, "
                     f"{(f.get('duration_s') or 0):.2f} s simulated, frames lost {f.get('frames_lost')}"
                     + (f", IAE z {f['iae']['z']:.4g}" if f.get("iae") else ""))
        for key in ("relay", "gcs_relay"):
            r = f.get(key)
            if r:
                lines.append(f"  {key}: faults {r['faults']['forward']}; forward {r['forward']['packets']} in, "
                             f"{r['forward']['delivered']} out; backward {r['backward']['packets']} in, "
                             f"{r['backward']['delivered']} out; own lateness {_fmt_p(r['own_lateness_ms'])}")
    s = rep.get("sim_link")
    if s:
        lines.append("Sim link (sim_link.tlog, the simulator's view):")
        lines.append(_line("sent by the simulator", s["sent"]))
        lines.append(_line("answers received", s["received"]))
        lines.append(f"  frames {s['frames_sent']}, answered {s['frames_answered']}; "
                     f"round trip {_fmt_p(s['round_trip_ms'])}")
    for name, g in rep.get("gcs_links", {}).items():
        lines.append(f"GCS link {name} (vehicle system {g['vehicle_system']}):")
        lines.append(_line("sent by the vehicle", g["sent"]))
        lines.append(_line("received from GCS", g["received"]))
        rates = g["sent"].get("rates_per_s", {})
        if rates:
            top = ", ".join(f"{k} {v:.1f}" for k, v in sorted(rates.items(), key=lambda kv: -kv[1])[:6])
            lines.append(f"  vehicle message rates per s: {top}")
    lp = rep.get("loop")
    if lp:
        lines.append(f"Controller loop ({lp['ticks']} ticks): period error {_fmt_p(lp['period_error_ms'])}; "
                     f"compute {_fmt_p(lp['compute_ms'])}; sensor age {_fmt_p(lp['sensor_age_ms'])}")
    e = rep.get("estimate")
    if e and e["ticks"]:
        lines.append(f"Estimate vs truth ({e['ticks']} ticks, {ESTIMATE_LOG}), RMS / largest: " + "; ".join(
            f"{k.rsplit('_', 1)[0]} {e[k]['rms']:.3g} / {e[k]['max']:.3g} {k.rsplit('_', 1)[1]}"
            for k in ("horizontal_m", "altitude_m", "velocity_mps", "tilt_deg", "heading_deg")))
    return "\n".join(lines)


def write_plots(rep: dict, out: Path) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    st = rep.get("_states")
    if st is not None and len(st):
        fig, ax = pyplot().subplots(figsize=(8, 4))
        ax.plot(st[:, 0], st[:, 3], label="altitude")
        ref = (rep.get("flight") or {}).get("reference")
        if ref:
            r = parse_reference(ref)
            ax.plot(st[:, 0], [r.at(t).z for t in st[:, 0]], "k--", lw=0.8, label=f"reference ({ref})")
            legend(ax)
        ax.set_xlabel("simulated time [s]")
        ax.set_ylabel("z up [m]")
        title = "Altitude vs reference" if ref else "Altitude (no reference flown)"
        paths.append(str(save_figure(fig, out / "report_altitude.png", title)))
    e = rep.get("estimate")
    if e and e["ticks"]:
        fig, (ax, ax2) = pyplot().subplots(2, 1, figsize=(8, 6), sharex=True)
        ax.plot(e["_t"], e["_z_true"], label="truth")
        ax.plot(e["_t"], e["_z"], lw=0.8, label="estimate")
        ax.set_ylabel("z up [m]")
        legend(ax)
        ax2.plot(e["_t"], e["_z"] - e["_z_true"], lw=0.8)
        ax2.set_ylabel("estimate - truth [m]")
        ax2.set_xlabel("simulated time [s]")
        paths.append(str(save_figure(fig, out / "report_estimate.png", "The flight controller's altitude estimate")))
    s = rep.get("sim_link")
    if s and s["_loss_t"]:
        t = np.array([x[0] for x in s["_loss_t"]])
        lost = np.array([x[1] for x in s["_loss_t"]])
        fig, ax = pyplot().subplots(figsize=(8, 4))
        ax.plot(t - t[0], lost)
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel("answers lost (cumulative, sequence gaps)")
        paths.append(str(save_figure(fig, out / "report_loss.png", "Sim link: loss over time")))
    if s and s["_rtt"]:
        fig, ax = pyplot().subplots(figsize=(8, 4))
        ax.hist(np.array(s["_rtt"]) * 1e3, bins=80)
        ax.set_xlabel("frame sent -> answer received [ms]")
        ax.set_ylabel("frames")
        ax.set_yscale("log")
        paths.append(str(save_figure(fig, out / "report_latency.png", "Sim link round trip")))
    lp = rep.get("loop")
    if lp and lp["ticks"]:
        fig, ax = pyplot().subplots(figsize=(8, 4))
        ax.hist(lp["_a"][:, 1] * 1e3, bins=100)
        ax.set_xlabel("period error [ms] (tick start-to-start minus the period)")
        ax.set_ylabel("ticks")
        ax.set_yscale("log")
        paths.append(str(save_figure(fig, out / "report_loop.png", "Controller loop period")))
    return paths


def public(rep: dict) -> dict:
    """The report without the raw arrays (for JSON)."""
    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if not k.startswith("_")}
        return v
    return strip(rep)


def run_report(flight_dir: str, plots_dir: str | None = None, json_path: str | None = None) -> str:
    rep = build_report(flight_dir)
    text = format_report(rep)
    paths = write_plots(rep, Path(plots_dir) if plots_dir else Path(flight_dir) / "report")
    if json_path:
        write_json(json_path, public(rep))
    return text + "\n" + "\n".join(f"plot: {p}" for p in paths)
