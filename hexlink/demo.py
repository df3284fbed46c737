"""`hexlink demo`: the pair on its defaults, flown through the ground-station link as an outside client would.

Takeoff to 5 m in GUIDED, a hold, a move of 5 m north, a hold, LAND, and the vehicle's own disarm on
touchdown. Prints a flight summary (altitude error in the hold, settle time, horizontal error after the
move, touchdown speed, link statistics), writes plots and keeps the logs. Exits non-zero if a step fails.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from hexlink.flight.plots import legend, pyplot, save_figure
from hexlink.gcs.client import ClientError, Vehicle, default_url
from hexlink.link.logs import write_json
from hexlink.sitl.options import PairOptions
from hexlink.sitl.pair import Pair
from hexlink.sitl.processes import LaunchError

TAKEOFF_ALT_M = 5.0
MOVE_NORTH_M = 5.0
HOLD_S = 5.0
SETTLE_BAND_M = 0.1
SETTLE_HOLD_S = 1.0        # settled: inside the band and still inside it this long after
LIFTOFF_M = 0.2            # the true altitude above this: off the ground (the settle time's start)


def _log(msg: str) -> None:
    print(f"demo: {msg}", flush=True)


def run_demo(out_dir: str = "out/demo", controller: str = "smc", speedup: float = 1.0, instance: int = 0,
             timeout_scale: float = 1.0, plots: bool = True) -> int:
    out = Path(out_dir)
    log_dir = out / "logs"
    opts = PairOptions.of(instance=instance, speedup=speedup, controller=controller, log_dir=str(log_dir))
    try:
        pair = Pair(opts)
        pair.start()
    except LaunchError as exc:
        _log(f"FAILED to start: {exc}")
        return 1
    _log(pair.ready_line())
    steps: dict[str, float] = {}
    failed = None
    vehicle = None
    pace = max(speedup, 1e-9) if speedup > 0 else 20.0       # wall seconds per simulated second, roughly 1/pace
    wall = lambda sim_s: timeout_scale * (5.0 + sim_s / pace)  # noqa: E731 - a bound for a step of sim_s seconds

    def within(predicate, sim_s: float, what: str):
        """The flight's waits count simulated seconds: a pair slower than --speedup (a busy machine) only takes
        longer. The wall clock is the backstop for a pair whose time stopped."""
        return vehicle.wait_sim_until(predicate, sim_s, what, 4.0 * wall(sim_s))

    try:
        vehicle = Vehicle(default_url(instance), timeout_s=20)      # TCP: a station on UDP 14550 keeps its telemetry
        _log(f"connected to system {vehicle.target_system} on {vehicle.url}: {vehicle.mode}, "
             f"{'armed' if vehicle.armed else 'disarmed'}")
        vehicle.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, wall(10),
                     "the pre-arm checks to pass and a position")
        for name, action in (("mode GUIDED", lambda: vehicle.set_mode("GUIDED")), ("arm", vehicle.arm),
                             (f"takeoff {TAKEOFF_ALT_M:g}", lambda: vehicle.takeoff(TAKEOFF_ALT_M))):
            result = action()
            if result != 0:
                raise ClientError(f"{name} refused (MAV_RESULT {result}): {list(vehicle.statustexts)[-1:]}")
            _log(f"{name}: accepted")
        t0 = _sim_time(vehicle)
        within(lambda v: v.altitude_m > TAKEOFF_ALT_M - SETTLE_BAND_M, 15, "the takeoff altitude")
        steps["reached_s"] = _sim_time(vehicle) - t0
        _log(reached_line(vehicle.altitude_m, steps["reached_s"]))
        vehicle.pump(HOLD_S / pace if speedup > 0 else 0.5)
        vehicle.goto_local(MOVE_NORTH_M, 0.0, TAKEOFF_ALT_M)
        _log(f"GUIDED target {MOVE_NORTH_M:g} m north")
        within(lambda v: abs(v.local_ned[0] - MOVE_NORTH_M) < 0.2 and abs(v.local_ned[1]) < 0.2, 20,
               "the GUIDED target")
        vehicle.pump(3.0 / pace if speedup > 0 else 0.3)
        result = vehicle.set_mode("LAND")
        if result != 0:
            raise ClientError(f"mode LAND refused (MAV_RESULT {result})")
        _log("mode LAND: accepted")
        within(lambda v: not v.armed, 30, "the vehicle to land and disarm itself")
        vehicle.pump(0.3)
        _log(f"landed and disarmed at {vehicle.altitude_m:.2f} m: {list(vehicle.statustexts)[-1:]}")
        gcs_rx, gcs_rate = vehicle.received, vehicle.received / max(1e-9, time.monotonic() - vehicle.first_rx)
    except ClientError as exc:
        failed = str(exc)
        gcs_rx = vehicle.received if vehicle else 0
        gcs_rate = 0.0
    finally:
        if vehicle:
            vehicle.close()
        flight, died = pair.finish()
    if failed is None:
        failed = died
    summary = _summary(flight, steps, gcs_rx, gcs_rate)
    summary["result"] = "ok" if failed is None else f"FAILED: {failed}"
    write_json(out / "demo.json", summary)
    if plots and flight.states is not None and len(flight.states):
        summary["plots"] = _plots(flight.states, out)
    _print_summary(summary, out)
    return 0 if failed is None else 1


def _sim_time(v: Vehicle) -> float:
    g = v.latest.get("GLOBAL_POSITION_INT")
    return g.time_boot_ms / 1000.0 if g else math.nan


def _summary(flight, steps: dict, gcs_rx: int, gcs_rate: float) -> dict:
    out: dict = {"controller": flight.summary.get("controller"), "steps": steps,
                 "link": {"sim_frames_lost": flight.summary.get("frames_lost"),
                          "sim_resends": flight.summary.get("sim", {}).get("resends"),
                          "fc_gaps": flight.summary.get("fc", {}).get("gaps"),
                          "gcs_messages_received": gcs_rx, "gcs_messages_per_s": gcs_rate}}
    s = flight.states
    if s is None or len(s) < 2:
        return out
    t, x, y, z, vz = s[:, 0], s[:, 1], s[:, 2], s[:, 3], s[:, 6]
    airborne = np.nonzero(z > LIFTOFF_M)[0]
    if len(airborne):
        start = airborne[0]
        hold = (t > t[start] + 6.0) & (t < t[start] + 9.0) & (np.abs(x) < 0.5)
        near = np.abs(z - TAKEOFF_ALT_M) <= SETTLE_BAND_M
        run = int(SETTLE_HOLD_S / (t[1] - t[0]))
        settled = next((i for i in range(start, len(z)) if near[i:i + run].all()), None)
        touch = airborne[-1]
        window = (t > t[touch] - 0.5) & (t <= t[touch] + 0.05)
        out["altitude_error_hold_m"] = {"mean": float(np.mean(np.abs(z[hold] - TAKEOFF_ALT_M))) if hold.any() else None,
                                        "max": float(np.max(np.abs(z[hold] - TAKEOFF_ALT_M))) if hold.any() else None}
        out["max_altitude_m"] = float(np.max(z))
        out["settle_time_s"] = float(t[settled] - t[start]) if settled is not None else None
        out["touchdown_speed_mps"] = float(np.max(-vz[window])) if window.any() else None
        out["final_position_m"] = {"north": float(x[-1]), "east": float(-y[-1]), "up": float(z[-1])}
        out["flight_time_s"] = float(t[touch] - t[start])
    return out


def _plots(states: np.ndarray, out: Path) -> list[str]:
    t, x, y, z = states[:, 0], states[:, 1], states[:, 2], states[:, 3]
    fig, axes = pyplot().subplots(1, 2, figsize=(11, 4))
    axes[0].plot(t, z, label="altitude (up)")
    axes[0].plot(t, x, label="north")
    axes[0].plot(t, -y, label="east")
    axes[0].axhline(TAKEOFF_ALT_M, color="k", lw=0.6, alpha=0.5)
    axes[0].set_xlabel("simulated time [s]")
    axes[0].set_ylabel("m")
    legend(axes[0])
    axes[1].plot(x, z)
    axes[1].set_xlabel("north [m]")
    axes[1].set_ylabel("up [m]")
    axes[1].set_title("path (north-up plane)")
    return [str(save_figure(fig, out / "demo_flight.png", "hexlink demo: takeoff, hold, move, land"))]


def reached_line(altitude_m: float, after_s: float) -> str:
    """The takeoff's first mark, as the ground station saw it (GLOBAL_POSITION_INT, the vehicle's telemetry)."""
    return (f"reached {altitude_m:.2f} m (the first telemetry above {TAKEOFF_ALT_M - SETTLE_BAND_M:g} m = "
            f"{TAKEOFF_ALT_M:g} m - {SETTLE_BAND_M:g} m) {after_s:.1f} s after the takeoff was accepted "
            "(simulated time)")


def settle_text(settle_s: float | None) -> str:
    """The settle time and what it measures: in the simulator's true state, from lift-off until the altitude is
    within the band and stays there for SETTLE_HOLD_S."""
    return (f"settle time {_fmt(settle_s, ' s')} (from lift-off above {LIFTOFF_M:g} m until the true altitude is "
            f"within {SETTLE_BAND_M:g} m of {TAKEOFF_ALT_M:g} m and stays there {SETTLE_HOLD_S:g} s)")


def _fmt(v, unit: str = "", digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}g}{unit}"


def _print_summary(s: dict, out: Path) -> None:
    lines = [f"demo: {s['result']}  (controller {s.get('controller')})"]
    if "max_altitude_m" in s:
        e = s["altitude_error_hold_m"]
        lines += [f"  takeoff to {TAKEOFF_ALT_M:g} m: {settle_text(s['settle_time_s'])}, max altitude "
                  f"{_fmt(s['max_altitude_m'], ' m')}",
                  f"  hold: altitude error mean {_fmt(e['mean'], ' m')}, max {_fmt(e['max'], ' m')}",
                  f"  final position: north {s['final_position_m']['north']:.2f} m, east "
                  f"{s['final_position_m']['east']:.2f} m, up {s['final_position_m']['up']:.2f} m",
                  f"  touchdown speed {_fmt(s['touchdown_speed_mps'], ' m/s')}, flight time "
                  f"{_fmt(s['flight_time_s'], ' s')}"]
    link = s["link"]
    lines.append(f"  link: sim frames lost {link['sim_frames_lost']}, resent {link['sim_resends']}, controller gaps "
                 f"{link['fc_gaps']}; ground station received {link['gcs_messages_received']} messages "
                 f"({link['gcs_messages_per_s']:.0f}/s)")
    lines.append(f"  summary {out / 'demo.json'}, logs {out / 'logs'}"
                 + (f", plot {s['plots'][0]}" if s.get("plots") else ""))
    print("\n".join(lines), flush=True)
