"""`hexlink experiment vs-ardupilot`: ArduCopter's controllers, the paper's SMC and the paper's PID fly the same
scenarios on identical physics, judged on the true state the simulator logs.

Every run is a real pair: hexlink's simulator (rigid body, the paper's vehicle) with either a real ArduCopter SITL
on ArduPilot's JSON link (``hexlink.sitl.ardupilot``) or hexlink's own flight controller (``firmware_model``, its SMC or
PID with the ``default`` gains: the paper's own gains chatter at 400 Hz, docs/rates.md). One ground-station script
(``hexlink.gcs.client`` over the UDP GCS link, 14550 + 10 N) flies them all the same way: GUIDED, arm, NAV_TAKEOFF to
5 m, a hold until ``AFTER_EVENT_S`` after the scenario's event, LAND, the vehicle's own disarm. ArduCopter flies
hexlink's flight settings here (its climb, descent and landing speeds and GCS failsafe set to hexlink's,
``arducopter_params``), so what differs is the controllers, the estimators and the autopilots' logic.

Scenarios (T: the takeoff command; E: the event, at a fixed simulated time by which every vehicle hovers at 5 m):

- ``step``: the paper's 5 m step, flown as an autopilot flies it (a takeoff with its climb limit), judged from T;
- ``gust``: the hold hit by a gust: 3 N from the south for 3 s at E (12 m/s of wind through the drag model);
- ``loss``: the paper's loss of lift at E: thrust x 0.7 and pi/180 N m on every axis from then on;
- ``blackout``: the ground station falls silent at E (no heartbeats, nothing read) until the vehicle must have
  acted: both autopilots are set to LAND after 5 s without a GCS heartbeat. hexlink's controller times that on the
  wall clock (ArduCopter on its simulated clock), so hexlink's pairs fly this scenario at --speedup 1 (and
  ArduCopter at 4, so the ground station's view of its clock lags by little);
- ``gcs-faults``: the whole flight through the fault-injecting relay on the GCS link: 30 % loss each way, 30 ms
  +- 20 ms delay.

Figures of merit, from the simulator's state log: altitude IAE [m s] from T over 20 s (or up to E) against 5 m,
settling time (last exit from +-0.1 m before E), overshoot [% of 5 m], touchdown speed (the fastest descent in the
last 0.5 s before touchdown); over the 10 s from E the altitude IAE, and per scenario the largest drop and the
recovery into +-0.1 m (loss), the largest horizontal excursion from the hold point and its IAE (gust), when the
vehicle began its failsafe descent and the mode it showed (blackout); the command retries (gcs-faults). The
disturbances are scheduled in simulated time, and ArduCopter cannot take off before its EKF has a position (about
45 s), so E is ``EVENT_AT["arducopter"]`` for it and ``EVENT_AT["hexlink"]`` for hexlink's controllers: each
vehicle meets the event hovering, and the figures after E compare like with like. T is when the ground station
first sent NAV_TAKEOFF, on the vehicle's clock as the ground station last heard it.

With a PX4 binary (``px4`` in the controllers, ``--px4-bin`` or $HEXLINK_PX4) a real PX4 SITL flies the same
scenarios on the same physics (``hexlink.sitl.px4``), set to hexlink's flight settings too (``px4_params``), flown
over its MAVSDK port (14540 + N) by the same script in PX4's terms: arm, NAV_TAKEOFF to MIS_TAKEOFF_ALT, the hold,
NAV_LAND, its own disarm; its GCS failsafe is NAV_DLL_ACT 3 (land). PX4 opens its own ground-station ports, so it
sits out ``gcs-faults`` (no relay can be put in front of them), and its blackout's mode change is read from its
heartbeats as the ground station hears them after the silence. Without a binary the experiment is as before.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from firmware_model.settings import load_flight_settings
from hexlink.flight.metrics import touchdown_speed
from hexlink.flight.plots import legend, pyplot, save_figure
from hexlink.gcs.client import CLIENT_SYSTEM_ID, ClientError, Vehicle
from hexlink.link.endpoints import Instance
from hexlink.link.logs import load_states
from hexlink.sitl.launcher import make_pair
from hexlink.sitl.options import PairOptions
from hexlink.sitl.px4 import gcs_urls as px4_urls
from hexlink.sitl.report import read_tlog

SCENARIOS = ("step", "gust", "loss", "blackout", "gcs-faults")
CONTROLLERS = ("arducopter", "smc", "pid", "px4")
DEFAULT_CONTROLLERS = ("arducopter", "smc", "pid")     # and px4 when a PX4 binary is given
ALT_M = 5.0
AFTER_EVENT_S = 13.0               # the hold goes on this long after the event, then LAND
HOLD_S = 25.0                      # without an event (step, gcs-faults): the hold from the takeoff command to LAND
EVENTS = ("gust", "loss", "blackout")
EVENT_WINDOW_S = 10.0
IAE_WINDOW_S = 20.0
SETTLE_BAND_M = 0.1
# Simulated time of the event: every vehicle hovers at 5 m by then (ArduCopter arms at about 45-60 s, hexlink's
# controller at once, but at speed-up 0 its ground station's round trips cost seconds of simulated time).
EVENT_AT = {"arducopter": 85.0, "hexlink": 40.0, "hexlink-realtime": 15.0, "px4": 85.0}
SPEEDUP = {("arducopter", "blackout"): 4.0, ("hexlink", "blackout"): 1.0}      # otherwise 0: as fast as it goes
PX4_SITS_OUT = {"gcs-faults": "PX4 opens its own ground-station ports: no fault relay can sit in front of them"}
GUST_N = 3.0
GUST_S = 3.0
BLACKOUT_MIN_SIM_S = 12.0
BLACKOUT_MIN_WALL_S = 6.0
GCS_FAULTS = "loss=0.3,delay=30ms,jitter=20ms,seed=1"
HEARTBEAT_EVERY_S = 0.03           # wall: at 10x that is still 3 heartbeats per simulated second
WALL_S = 120.0                     # the most any one step may take


GCS_FS_LAND = 5                    # FS_GCS_ENABLE, the same number on both autopilots: LAND (both default to 0, off)


def arducopter_params() -> dict[str, float]:
    """ArduCopter set to fly hexlink's flight settings (firmware_model/data/flight.toml) and its GCS failsafe."""
    s = load_flight_settings()
    return {"WPNAV_SPEED_UP": 100 * s.takeoff_speed_mps, "WPNAV_SPEED_DN": 100 * s.descent_speed_mps,
            "LAND_SPEED": 100 * s.land_speed_mps, "PILOT_ACCEL_Z": 100 * s.vertical_accel_mps2,
            "WPNAV_SPEED": 100 * s.horizontal_speed_mps, "ANGLE_MAX": 100 * s.angle_max_deg,
            "DISARM_DELAY": s.disarm_delay_s,
            "FS_GCS_ENABLE": GCS_FS_LAND,                        # both land on a lost GCS (the blackout)
            "FS_GCS_TIMEOUT": s.gcs_fs_timeout_s,
            "MAV_GCS_SYSID": CLIENT_SYSTEM_ID}                   # whose heartbeats count (hexlink.gcs.client's)


def px4_params() -> dict[str, float]:
    """PX4 set to fly hexlink's flight settings (firmware_model/data/flight.toml) and its GCS failsafe (PX4's names)."""
    s = load_flight_settings()
    return {"MPC_Z_VEL_MAX_UP": s.takeoff_speed_mps, "MPC_Z_VEL_MAX_DN": s.descent_speed_mps,
            "MPC_LAND_SPEED": s.land_speed_mps, "MPC_XY_VEL_MAX": s.horizontal_speed_mps,
            "MPC_TILTMAX_AIR": s.angle_max_deg, "COM_DISARM_LAND": s.disarm_delay_s,
            "MIS_TAKEOFF_ALT": ALT_M,
            "NAV_DLL_ACT": PX4_DLL_LAND,                       # land on a lost GCS (the blackout)
            "COM_DL_LOSS_T": s.gcs_fs_timeout_s}


PX4_DLL_LAND = 3                   # NAV_DLL_ACT: land
PX4_MODES = {(4, 2): "AUTO.TAKEOFF", (4, 3): "AUTO.LOITER", (4, 5): "AUTO.RTL", (4, 6): "AUTO.LAND"}


def px4_mode(custom_mode: int) -> str:
    """PX4's heartbeat custom_mode by name (main mode in bits 16-23, sub mode in 24-31), or main.sub."""
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return PX4_MODES.get((main, sub), f"{main}.{sub}")


@dataclass(frozen=True)
class Run:
    scenario: str
    controller: str
    instance: int
    log_dir: Path

    @property
    def kind(self) -> str:
        return self.controller if self.controller in ("arducopter", "px4") else "hexlink"

    @property
    def has_event(self) -> bool:
        return self.scenario in EVENTS

    @property
    def speedup(self) -> float:
        return SPEEDUP.get((self.kind, self.scenario), 0.0)

    @property
    def event_at(self) -> float:
        return EVENT_AT["hexlink-realtime" if self.kind == "hexlink" and self.speedup == 1.0 else self.kind]


# A real firmware's runs: its name, --firmware, its binary's option, its parameter file's suffix and line, and the
# parameters.
FIRMWARE_RUNS = {
    "arducopter": ("ArduCopter", "ardupilot", "ardupilot_bin", "parm", "{} {:g}\n", arducopter_params),
    "px4": ("PX4", "px4", "px4_bin", "params", "param set-default {} {:g}\n", px4_params),
}


def _options(run: Run, arducopter_bin: str | None, preset: str, px4_bin: str | None = None) -> PairOptions:
    run.log_dir.mkdir(parents=True, exist_ok=True)
    kw: dict = {"instance": run.instance, "log_dir": str(run.log_dir), "quiet": True}
    event = run.event_at
    if run.scenario == "gust":
        f = run.log_dir / "gust.toml"
        f.write_text(f"[[forces]]\nt_start_s = {event!r}\nt_end_s = {event + GUST_S!r}\n"
                     f"force_N = [{GUST_N!r}, 0.0, 0.0]\n")
        kw["disturbances"] = str(f)
    elif run.scenario == "loss":
        kw.update(paper_disturbance="loss", disturbance_time=event)
    elif run.scenario == "gcs-faults":
        kw["gcs_faults"] = GCS_FAULTS
    if run.kind in FIRMWARE_RUNS:
        name, firmware, option, suffix, line, params = FIRMWARE_RUNS[run.kind]
        binary = {"arducopter": arducopter_bin, "px4": px4_bin}[run.kind]
        if not binary:
            raise ValueError(f"the {run.kind} runs need --{option.replace('_', '-')} (or HEXLINK_{run.kind.upper()})")
        p = run.log_dir / f"vs-hexlink.{suffix}"
        p.write_text(f"# {name} flying hexlink's flight settings "
                     "(hexlink.experiments.vs_ardupilot)\n" + "".join(line.format(k, v) for k, v in params().items()))
        kw.update({"firmware": firmware, option: binary, "params": str(p), "speedup": run.speedup})
    else:
        kw.update(controller=run.controller, preset=preset, speedup=run.speedup)
    return PairOptions.of(**kw)


class _Station(Vehicle):
    """``hexlink.gcs.client.Vehicle`` with its ground-station heartbeat every ``HEARTBEAT_EVERY_S`` of wall clock, in
    every wait (its commands' too): ArduCopter times its GCS failsafe on its simulated clock, which runs about ten
    times faster here, so a 1 Hz heartbeat would look lost."""

    def pump(self, duration_s: float = 0.0, until=None):
        end = time.monotonic() + duration_s
        while True:
            if self.send_heartbeats:
                self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                             0, 0, 0)
            self.send_heartbeats, sending = False, self.send_heartbeats
            try:
                got = super().pump(min(HEARTBEAT_EVERY_S, max(0.0, end - time.monotonic())), until)
            finally:
                self.send_heartbeats = sending
            if got or time.monotonic() >= end:
                return got


class GroundStation:
    """The script's link: a ``_Station``, commands retried when a lossy link loses them, the pace of simulated time,
    and a radio that can fall silent."""

    def __init__(self, instance: int, url: str | None = None):
        self.v = _Station(url or f"udpin:127.0.0.1:{Instance(instance).port(14550)}", timeout_s=60)
        self.retries = 0
        self._pace: list[tuple[float, float]] = []

    @property
    def t(self) -> float:
        g = self.v.latest.get("GLOBAL_POSITION_INT")
        return g.time_boot_ms / 1000.0 if g else 0.0

    def pump(self, seconds: float, until=None):
        end = time.monotonic() + seconds
        while True:
            got = self.v.pump(min(0.1, max(0.0, end - time.monotonic())), until)
            self._pace.append((time.monotonic(), self.t))
            del self._pace[:-100]
            if got or time.monotonic() >= end:
                return got

    def wait(self, until, what: str, seconds: float = WALL_S):
        if not self.pump(seconds, until):
            raise ClientError(f"timed out waiting for {what}; last message: {list(self.v.statustexts)[-2:]}")

    def until_sim(self, t_sim: float) -> None:
        self.wait(lambda v: self.t >= t_sim, f"simulated time {t_sim:.1f} s")

    def pace(self) -> float:
        """Simulated seconds per wall second lately."""
        (w0, s0), (w1, s1) = self._pace[0], self._pace[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 and s1 > s0 else 1.0

    def command(self, send) -> int:
        """A command that a lossy link may lose (no ack after the client's own retries): again, bounded."""
        for _ in range(10):
            try:
                return send()
            except ClientError:
                self.retries += 1
        raise ClientError("no acknowledgement after 10 rounds of retries")

    def silence(self, sim_s: float, wall_s: float) -> None:
        """The radio off: nothing sent, nothing read, for both that many simulated (at the recent pace) and wall
        seconds; then the backlog is read."""
        time.sleep(max(wall_s, sim_s / max(self.pace(), 1e-3)))
        self.v.pump(1.0)

    def close(self) -> None:
        self.v.close()


def _fly(gs: GroundStation, run: Run) -> dict:
    v = gs.v
    px4 = run.kind == "px4"
    rate = 10 if run.kind == "arducopter" else 50        # ArduCopter's rates are per simulated second, hexlink's wall
    end = time.monotonic() + WALL_S
    while "GLOBAL_POSITION_INT" not in v.latest:    # ArduPilot streams on request; a lossy link may lose the request
        if not px4:                                 # (PX4 streams to its MAVSDK port unasked)
            v.conn.mav.request_data_stream_send(v.target_system, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, rate, 1)
        gs.pump(0.5, lambda v: "GLOBAL_POSITION_INT" in v.latest)
        if time.monotonic() > end:
            raise ClientError("no position stream")
    if run.kind == "hexlink":                       # ArduCopter and PX4 have it from their parameter files
        if gs.command(lambda: v.param_set("FS_GCS_ENABLE", GCS_FS_LAND)) != GCS_FS_LAND:
            raise ClientError("hexlink's vehicle refused FS_GCS_ENABLE 5")
    end = time.monotonic() + WALL_S
    out: dict = {}
    while True:
        # GUIDED, armed, then NAV_TAKEOFF, again until it flies: ArduCopter refuses GUIDED and arming until its EKF
        # has a position, and a vehicle left armed on the ground disarms itself (DISARM_DELAY) if a lossy link
        # delays the takeoff.
        if time.monotonic() > end:
            raise ClientError(f"no takeoff: {list(v.statustexts)[-2:]}")
        if px4:                                     # PX4: armed, then NAV_TAKEOFF to MIS_TAKEOFF_ALT (no GUIDED)
            if not v.armed:
                if gs.command(v.arm) != 0:
                    gs.pump(0.5)
                continue
            out["t_takeoff"] = gs.t
            if gs.command(lambda: v.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, *_PX4_HERE)) == 0 \
                    or v.altitude_m > 0.3:
                break
            gs.pump(0.5)
        elif v.mode != "GUIDED":
            gs.command(lambda: v.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 4))
            gs.pump(0.3)
        elif not v.armed:
            if gs.command(v.arm) != 0:
                gs.pump(0.5)
        else:
            out["t_takeoff"] = gs.t           # the vehicle's clock as the ground station last heard it
            if gs.command(lambda: v.takeoff(ALT_M)) == 0 or v.altitude_m > 0.3:   # (a lost ack: it flies anyway)
                break
            gs.pump(0.5)
    if not run.has_event:
        gs.until_sim(out["t_takeoff"] + HOLD_S)
    else:
        if gs.t >= run.event_at - 8.0:
            raise ClientError(f"took off at {gs.t:.1f} s, too late for the event at {run.event_at:g} s")
        gs.until_sim(run.event_at)
        if run.scenario == "blackout":
            out["t_blackout"] = gs.t
            gs.silence(BLACKOUT_MIN_SIM_S, BLACKOUT_MIN_WALL_S)
            out["mode_after_blackout"] = px4_mode(v.heartbeat.custom_mode) if px4 and v.heartbeat else v.mode
            out["armed_after_blackout"] = v.armed
        gs.until_sim(run.event_at + AFTER_EVENT_S)
    if px4 and v.armed and v.heartbeat and px4_mode(v.heartbeat.custom_mode) != "AUTO.LAND":
        gs.command(lambda: v.command(mavutil.mavlink.MAV_CMD_NAV_LAND, *_PX4_HERE))
    elif not px4 and v.armed and v.mode != "LAND":
        gs.command(lambda: v.set_mode("LAND"))
    out["t_land"] = gs.t
    gs.wait(lambda v: not v.armed, "the landing and the vehicle's own disarm")
    out["disarmed"] = True
    out["command_retries"] = gs.retries
    return out


_PX4_HERE = (0, 0, 0, math.nan, math.nan, math.nan, math.nan)     # NAV_TAKEOFF / NAV_LAND where it is, PX4's way


def fly_run(run: Run, arducopter_bin: str | None, preset: str = "default", px4_bin: str | None = None) -> dict:
    """One scenario with one controller: the flight and its figures of merit."""
    if run.kind == "px4" and run.scenario in PX4_SITS_OUT:
        return {"scenario": run.scenario, "controller": run.controller, "skipped": PX4_SITS_OUT[run.scenario]}
    opts = _options(run, arducopter_bin, preset, px4_bin)
    pair = make_pair(opts)
    wall0 = time.monotonic()
    pair.start()
    gs = None
    try:
        gs = GroundStation(run.instance, px4_urls(run.instance)["mavsdk"] if run.kind == "px4" else None)
        marks = _fly(gs, run)
        error = None
    except ClientError as exc:
        marks, error = {}, str(exc)
    finally:
        if gs is not None:
            gs.close()
        flight, died = pair.finish()
    if error is None:
        error = died
    res = {"scenario": run.scenario, "controller": run.controller, "wall_s": time.monotonic() - wall0,
           "error": error, **marks}
    if flight.states is not None and len(flight.states) > 1 and "t_takeoff" in marks:
        res.update(figures(flight.states, run, marks))
        if "t_blackout" in marks:
            res["failsafe_mode_after_s"] = mode_change_after(run.log_dir, marks["t_blackout"], LAND)
    res["sim_link"] = {k: flight.summary.get("sim", {}).get(k) for k in ("ticks", "sim_time_s", "real_time_factor")}
    return res


LAND = 9


def mode_change_after(log_dir: Path, t0: float, mode: int) -> float | None:
    """When (on the vehicle's clock, after ``t0``) the vehicle first reported ``mode`` in its heartbeat, from the GCS
    link's .tlog (hexlink's controller writes its own; the launcher taps ArduCopter's)."""
    for path in sorted(log_dir.glob("gcs_*.tlog")):
        clock = None
        for m in read_tlog(path):
            kind = m.get_type()
            if kind == "GLOBAL_POSITION_INT":
                clock = m.time_boot_ms / 1000.0
            elif (kind == "HEARTBEAT" and m.get_srcComponent() == 1 and m.type != mavutil.mavlink.MAV_TYPE_GCS
                  and clock is not None and clock >= t0 and m.custom_mode == mode):
                return clock - t0
    return None


def _iae(t: np.ndarray, e: np.ndarray) -> float:
    return float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(t))) if len(t) > 1 else math.nan


def figures(states: np.ndarray, run: Run, marks: dict) -> dict:
    """The figures of merit of one flight from the true state (t, x, y, z, vx, vy, vz, ...; NWU)."""
    t, x, y, z, vz = states[:, 0], states[:, 1], states[:, 2], states[:, 3], states[:, 6]
    t0 = marks["t_takeoff"]
    event = run.event_at if run.has_event else t0 + HOLD_S
    w = (t >= t0) & (t <= min(t0 + IAE_WINDOW_S, event))
    out: dict = {"iae_z": _iae(t[w], np.abs(z[w] - ALT_M))}
    up = np.nonzero((t >= t0) & (z > 0.05))[0]
    out["liftoff_s"] = float(t[up[0]] - t0) if len(up) else math.nan
    outside = np.nonzero((t >= t0) & (t < event) & (np.abs(z - ALT_M) > SETTLE_BAND_M))[0]
    out["settling_s"] = float(t[outside[-1]] - t0) if len(outside) else 0.0
    climb = (t >= t0) & (t < event)
    out["overshoot_pct"] = max(0.0, float((z[climb].max() - ALT_M) / ALT_M * 100.0)) if climb.any() else math.nan
    before = (t >= event - 3.0) & (t < event)
    if run.has_event:
        out["steady_before_event"] = bool(before.any() and np.abs(z[before] - ALT_M).max() < SETTLE_BAND_M)
    touchdown = touchdown_speed(t, z, vz)
    if touchdown is not None and marks.get("disarmed"):
        out["touchdown_mps"] = touchdown
    after = (t >= event) & (t <= event + EVENT_WINDOW_S)
    if run.scenario in ("gust", "loss"):
        out["iae_z_event"] = _iae(t[after], np.abs(z[after] - ALT_M))
    if run.scenario == "loss":
        out["max_drop_m"] = float(ALT_M - z[after].min())
        back = np.nonzero(after & (np.abs(z - ALT_M) > SETTLE_BAND_M))[0]
        out["recovery_s"] = float(t[back[-1]] - event) if len(back) else 0.0
    if run.scenario == "gust":
        hx, hy = float(np.mean(x[before])), float(np.mean(y[before]))
        d = np.hypot(x - hx, y - hy)
        out["max_excursion_m"] = float(d[after].max())
        out["iae_xy_event"] = _iae(t[after], d[after])
    if run.scenario == "blackout" and "t_blackout" in marks:
        tb = marks["t_blackout"]
        falling = np.nonzero((t > tb) & (vz < -0.25))[0]
        out["failsafe_descent_after_s"] = float(t[falling[0]] - tb) if len(falling) else None
    return out


def run_vs_ardupilot(arducopter_bin: str | None, scenarios=SCENARIOS, controllers=DEFAULT_CONTROLLERS,
                     instance: int = 60, out_dir: str = "out/vs_ardupilot", preset: str = "default",
                     plots: bool = True, progress=None, px4_bin: str | None = None) -> dict:
    """Every scenario with every controller, one run after the other (each controller on its own instance)."""
    root = Path(out_dir)
    results: dict = {"scenarios": {}, "arducopter_params": arducopter_params(), "gcs_faults": GCS_FAULTS,
                     "event_at": EVENT_AT, "preset": preset}
    if "px4" in controllers:
        results["px4_params"] = px4_params()
    for scenario in scenarios:
        row = results["scenarios"].setdefault(scenario, {})
        for k, controller in enumerate(controllers):
            run = Run(scenario, controller, instance + k, root / scenario / controller)
            row[controller] = fly_run(run, arducopter_bin, preset, px4_bin)
            if progress:
                progress(row[controller])
    if plots:
        results["plots"] = plot(results, root, controllers)
    return results


def plot(results: dict, root: Path, controllers) -> list[str]:
    names = list(results["scenarios"])
    fig, axes = pyplot().subplots(len(names), 1, figsize=(9, 2.6 * len(names)), squeeze=False)
    for ax, scenario in zip(axes[:, 0], names):
        for controller in controllers:
            res = results["scenarios"][scenario].get(controller, {})
            p = root / scenario / controller / "sim_states.f64"
            if not p.exists() or "t_takeoff" not in res:
                continue
            s = load_states(p)
            run = Run(scenario, controller, 0, p.parent)
            t = s[:, 0] - (run.event_at if run.has_event else res["t_takeoff"])
            keep = (t > -15) & (t < (AFTER_EVENT_S if run.has_event else HOLD_S) + 20)
            if scenario == "gust":                # the gust moves the vehicle sideways: its distance from the hold
                hold = (t > -4) & (t < 0)
                y = np.hypot(s[:, 1] - s[hold, 1].mean(), s[:, 2] - s[hold, 2].mean())
            else:
                y = s[:, 3]
            ax.plot(t[keep], y[keep], label=LABELS.get(controller, controller))
        if scenario == "gust":
            ax.set_ylabel("from the hold [m]")
        else:
            ax.axhline(ALT_M, color="k", lw=0.5, ls="--")
            ax.set_ylabel("z up [m]")
        ax.set_xlabel("s after the event" if scenario in EVENTS else "s after the takeoff command", fontsize=8)
        ax.set_title(scenario, fontsize=9)
        legend(ax, fontsize=8, loc="lower right")
    title = "ArduCopter" + (", PX4" if "px4" in controllers else "") + " vs the paper's SMC and PID on hexlink"
    return [str(save_figure(fig, root / "vs_ardupilot.png", title))]


LABELS = {"arducopter": "ArduCopter", "smc": "SMC", "pid": "PID", "px4": "PX4"}
COLUMNS = (("iae_z", "IAE z [m s]", "{:.3f}"), ("liftoff_s", "liftoff [s]", "{:.2f}"),
           ("settling_s", "settle [s]", "{:.2f}"),
           ("overshoot_pct", "overshoot [%]", "{:.1f}"), ("touchdown_mps", "touchdown [m/s]", "{:.2f}"))
EXTRA = {"gust": (("iae_z_event", "IAE z 10 s [m s]", "{:.3f}"), ("max_excursion_m", "max excursion [m]", "{:.2f}"),
                  ("iae_xy_event", "IAE xy 10 s [m s]", "{:.2f}")),
         "loss": (("iae_z_event", "IAE z 10 s [m s]", "{:.3f}"), ("max_drop_m", "max drop [m]", "{:.2f}"),
                  ("recovery_s", "recovery [s]", "{:.2f}")),
         "blackout": (("failsafe_mode_after_s", "LAND after [s]", "{:.1f}"),
                      ("failsafe_descent_after_s", "descent after [s]", "{:.1f}")),
         "gcs-faults": (("command_retries", "command retries", "{}"),)}


def _cell(v, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return fmt.format(v)


def format_vs_ardupilot(results: dict) -> str:
    lines = []
    for scenario, row in results["scenarios"].items():
        cols = COLUMNS + EXTRA.get(scenario, ())
        lines.append(f"{scenario}:")
        lines.append(f"  {'':<11}" + "".join(f"{title:>{max(12, len(title) + 2)}}" for _, title, _ in cols))
        for controller, res in row.items():
            cells = "".join(f"{_cell(res.get(key), fmt):>{max(12, len(title) + 2)}}" for key, title, fmt in cols)
            if res.get("skipped"):
                lines.append(f"  {LABELS.get(controller, controller):<11}skipped: {res['skipped']}")
                continue
            lines.append(f"  {LABELS.get(controller, controller):<11}{cells}"
                         + (f"   FAILED: {res['error']}" if res.get("error") else ""))
    return "\n".join(lines)
