"""Flying a scenario: the pair started with its options, its timeline sent by a ground station in simulated time,
and its expectations judged on the true state the simulator logged.

The ground station is ``hexlink.gcs.client.Vehicle``; the vehicle's simulated clock is the ``time_boot_ms`` of its
telemetry, so a step at 12 s is sent once the ground station has heard 12 s of simulated time (at ``--speedup 0``
up to a few tenths of a second later: the telemetry arrives at wall-clock rates). Each step's own time is when the
vehicle acknowledged it; windows counted ``after`` a step start there, so a late step moves its window with it.
A sensor step is not sent: it is in the sensor-fault file the simulator starts with, at the time the timeline gives
it (``Scenario.fault_steps``), and that is its own time.
"""

from __future__ import annotations

import math
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from hexlink.gcs import plans
from hexlink.gcs.client import ClientError, Vehicle
from hexlink.link.config import dump_toml
from hexlink.link.endpoints import Instance
from hexlink.scenario.expectations import Check, judge
from hexlink.scenario.spec import FENCE_KINDS, Scenario, Step
from hexlink.sitl.launcher import make_pair
from hexlink.sitl.processes import LaunchError

START_WALL_S = 60.0                 # the most the pair and the ground station's first heartbeat may take
COMMAND_ROUNDS = 5                  # a command the link lost (no ack after the client's retries) is sent again
TELEMETRY = ("ATTITUDE", "GLOBAL_POSITION_INT")
# FENCE_STATUS's breach_type (MAVLink FENCE_BREACH): which fences each may be
BREACH_TYPES = {1: frozenset({"min_alt"}), 2: frozenset({"max_alt"}), 3: frozenset({"circle", "polygon"})}
TELEMETRY_HZ = 50.0                 # of wall clock: at --speedup 0 (about 10x) a step lands within about 0.2 s


@dataclass
class Flown:
    """What the ground station saw, in the vehicle's simulated time."""

    step_times: dict[str, float] = field(default_factory=dict)        # step id -> when it was acknowledged
    steps: list[tuple[float, str, str]] = field(default_factory=list)  # (t, do, outcome)
    modes: list[tuple[float, str]] = field(default_factory=list)      # every change of the reported mode
    armed: list[tuple[float, bool]] = field(default_factory=list)     # every change of the armed flag
    texts: list[tuple[float, str]] = field(default_factory=list)      # STATUSTEXTs
    retries: int = 0
    reached: list[tuple[float, int]] = field(default_factory=list)    # MISSION_ITEM_REACHED: (t, seq)
    breaches: list[tuple[float, frozenset[str]]] = field(default_factory=list)   # fence breaches: (t, which)
    # the plans uploaded: kind -> each item's (north, east, up) from home, None without a position
    plans: dict[str, list[tuple[float, float, float] | None]] = field(default_factory=dict)


@dataclass
class Result:
    scenario: Scenario
    checks: list[Check]
    error: str | None
    sim_s: float
    wall_s: float
    start_wall_s: float                 # starting the pair and connecting (the harness's own overhead)
    log_dir: str
    flown: Flown
    flight_wall_s: float = math.nan     # from connected to the simulator's end (the rest: start-up, stop, judging)

    @property
    def passed(self) -> bool:
        return self.error is None and all(c.passed for c in self.checks)

    @property
    def verdict(self) -> str:
        """PASS, FAIL, XFAIL (failed as its ``known_failures`` says) or XPASS (passed despite it)."""
        known = self.scenario.known_failure
        if known and self.error is None:
            return "XPASS" if self.passed else "XFAIL"
        return "PASS" if self.passed else "FAIL"

    @property
    def ok(self) -> bool:
        """Nothing unexpected: passed, or failed the way the scenario says its controller does."""
        return self.verdict != "FAIL"


class Stopped(Exception):
    """The flight was asked to stop (Ctrl-C): how far it got."""

    def __init__(self, sc: Scenario, sim_t: float, steps: int):
        super().__init__(f"{sc.name} stopped at {sim_t:.1f} s of {sc.duration_s:g} s simulated, after "
                         f"{steps} of {len(sc.timeline)} steps")


class ScenarioInterrupted(KeyboardInterrupt):
    """Ctrl-C on `hexlink scenario run`: which scenarios finished, and how far the ones in the air got."""

    def __init__(self, finished: list[Result], stopped: list[Stopped], total: int, out_dir: str | Path | None):
        verdicts = ", ".join(f"{sum(r.verdict == v for r in finished)} {v}" for v in ("PASS", "FAIL", "XFAIL", "XPASS")
                             if any(r.verdict == v for r in finished))
        text = f"interrupted: {len(finished)} of {total} scenarios finished" + (f" ({verdicts})" if verdicts else "")
        text += "".join(f"; {s}" for s in stopped)
        if out_dir is not None:
            text += f"; logs kept in {out_dir}"
        super().__init__(text)
        self.finished, self.stopped = finished, stopped


class _Station(Vehicle):
    """A ground station that writes down, in simulated time, every mode and arming change and STATUSTEXT."""

    def __init__(self, url: str, flown: Flown, timeout_s: float):
        self.flown = flown                      # before the base class reads the first heartbeat
        self._breach_count = 0
        super().__init__(url, timeout_s=timeout_s)

    @property
    def sim_t(self) -> float:
        t = self.sim_time_s
        return 0.0 if math.isnan(t) else t

    def _store(self, m) -> None:
        super()._store(m)
        if m.get_srcSystem() != self.target_system or m.get_srcComponent() != 1:
            return
        kind = m.get_type()
        if kind == "HEARTBEAT" and m.type != mavutil.mavlink.MAV_TYPE_GCS:
            mode, armed = self.mode, self.armed
            if not self.flown.modes or self.flown.modes[-1][1] != mode:
                self.flown.modes.append((self.sim_t, mode))
            if not self.flown.armed or self.flown.armed[-1][1] != armed:
                self.flown.armed.append((self.sim_t, armed))
        elif kind == "STATUSTEXT":
            self.flown.texts.append((self.sim_t, m.text))
            if "breach" in m.text.lower() and "clear" not in m.text.lower():
                which = frozenset(k for k, words in FENCE_KINDS.items() if words.lower() in m.text.lower())
                self.flown.breaches.append((self.sim_t, which))
        elif kind == "MISSION_ITEM_REACHED":
            self.flown.reached.append((self.sim_t, int(m.seq)))
        elif kind == "FENCE_STATUS":
            if m.breach_count > self._breach_count:         # a breach whose STATUSTEXT the link lost is seen here
                self.flown.breaches.append((self.sim_t, BREACH_TYPES.get(m.breach_type, frozenset())))
            self._breach_count = m.breach_count


def _connect(instance: int, flown: Flown, out: list) -> None:
    try:
        v = _Station(f"udpin:127.0.0.1:{Instance(instance).port(14550)}", flown, START_WALL_S)
        v.instance = instance
        for message in TELEMETRY:               # the clock the timeline waits on, finer than the default 10 Hz
            v.set_message_rate(message, TELEMETRY_HZ)
        out.append(v)
    except (ClientError, OSError) as exc:
        out.append(exc)


def _upload(v: _Station, sc: Scenario, kind: str) -> int:
    """The scenario's [mission], [fence] or [rally] uploaded from the vehicle's home; their positions recorded."""
    home = v.wait_home()
    items = sc.plan_items(kind, home)
    result = v.upload_mission(items, kind)
    if result == 0:
        v.flown.plans[kind] = [plans.local_of(home, it) or
                               ((math.nan, math.nan, it.z) if it.frame in plans.GLOBAL_FRAMES else None)
                               for it in items]
    return result


def _send(v: _Station, step: Step, sc: Scenario) -> str:
    """One timeline step; returns how it went (a refusal is an outcome, not an error: expectations judge it)."""
    a, args = step.action, step.args
    if a == "gcs":
        v.send_heartbeats = args[0].lower() == "on"
        return "ground station " + args[0].lower()
    if a == "goto":
        v.goto_local(*(float(x) for x in args))
        return "sent"
    for _ in range(COMMAND_ROUNDS):
        try:
            if a == "mode":
                rc = v.set_mode(args[0].upper())
            elif a == "arm":
                rc = v.arm()
            elif a == "disarm":
                rc = v.disarm()
            elif a == "takeoff":
                rc = v.takeoff(float(args[0]))
            elif a in ("land", "rtl"):
                rc = v.set_mode(a.upper())
            elif a == "upload":
                rc = _upload(v, sc, args[0].lower())
                return "accepted" if rc == 0 else f"refused (MISSION_ACK {plans.RESULT_NAMES.get(rc, rc)})"
            elif a == "start":
                rc = v.start_mission()
            else:                                   # param
                got = v.param_set(args[0].upper(), float(args[1]))
                return f"set to {got:g}"
            return "accepted" if rc == 0 else f"refused (result {rc})"
        except ClientError:
            v.flown.retries += 1
    raise ClientError(f"{step.do!r}: no acknowledgement after {COMMAND_ROUNDS} rounds of retries")


def _wait_sim(v: _Station, t_sim: float, sim_proc, bound_wall_s: float, stop: threading.Event) -> bool:
    """Pump until the vehicle's clock reads ``t_sim``; False if the simulator ended first or ``stop`` was set
    (bounded)."""
    v.wait_sim_until(lambda v: v.sim_t >= t_sim or sim_proc.poll() is not None or stop.is_set(), None,
                     f"simulated time {t_sim:.1f} s", bound_wall_s)
    return v.sim_t >= t_sim and not stop.is_set()


def wall_bound_s(sc: Scenario) -> float:
    """The most a scenario may take on the wall clock: its duration at its speed-up (as fast as possible counted
    as twice real time, which the pair beats several times over), plus start-up."""
    speedup = float(sc.sitl.get("speedup", 1.0))
    return START_WALL_S + sc.duration_s / (speedup if speedup > 0 else 2.0) * 1.5


def run(sc: Scenario, instance: int | None = None, log_dir: str | Path | None = None,
        instance_start: int | None = None, stop: threading.Event | None = None) -> Result:
    """Fly ``sc`` on ``instance`` (None: a free one from ``instance_start``, as ``--instance auto``); logs in
    ``log_dir`` (a temporary directory, removed, if None). ``stop`` set while it flies: the pair is stopped and
    ``Stopped`` raised."""
    if log_dir is None:
        with tempfile.TemporaryDirectory(prefix="hexlink-scenario-") as tmp:
            return run(sc, instance, tmp, instance_start, stop)
    stop = stop or threading.Event()
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    extra = {}
    if sc.disturbances:
        path = log_dir / "disturbances.toml"
        path.write_text(dump_toml(sc.disturbances))
        extra["disturbances"] = str(path)
    faults = sc.sensor_fault_table()                # the [sensor_faults] table and the timeline's sensor steps
    if faults:
        path = log_dir / "sensor_faults.toml"
        path.write_text(dump_toml({"sensor_faults": faults}))
        extra["sensor_faults"] = str(path)
    opts = sc.options(instance=instance, log_dir=str(log_dir), **extra)
    if opts.sim.clock == "lockstep" and opts.firmware == "hexlink":
        # simulated time starts once the ground station is connected
        opts = replace(opts, sim=replace(opts.sim, wait_for_start=True))
    flown = Flown()
    t0 = time.monotonic()
    start_wall = flight_wall = math.nan
    error: str | None = None
    stopped: Stopped | None = None
    pair = make_pair(opts, instance_start=instance_start)
    v: _Station | None = None
    # The ground station connects while the pair starts (the controller's heartbeat comes before the simulator's
    # first frame). In lockstep the simulator holds its first frame until then (--wait-for-start), so simulated
    # time starts with the ground station however long it took to connect: on a busy machine the pair once ran
    # 12 s of a flight at --speedup 0 before the timeline's first step could be sent.
    connected: list = []
    connecting = threading.Thread(target=_connect, args=(pair.opts.instance, flown, connected), daemon=True)
    connecting.start()
    try:
        pair.start()
        connecting.join(START_WALL_S)
        if connected and isinstance(connected[0], _Station) and pair.opts.instance != connected[0].instance:
            connected[0].close()                # the launcher moved to another free instance: connect there
            connected.clear()
            _connect(pair.opts.instance, flown, connected)
        if not connected or isinstance(connected[0], Exception):
            raise ClientError(f"the ground station did not connect: {connected[0] if connected else 'timed out'}")
        v = connected[0]
        if pair.opts.sim.wait_for_start:
            pair.go()
        start_wall = time.monotonic() - t0
        sim = pair.children["sim"]
        bound = wall_bound_s(sc)
        scheduled = {id(step): t for step, t in sc.fault_steps()}
        for step in sc.timeline:
            if id(step) in scheduled:              # in the simulator's schedule already: nothing to send
                flown.steps.append((scheduled[id(step)], step.do, "scheduled in the simulator"))
                if step.id:
                    flown.step_times[step.id] = scheduled[id(step)]
                continue
            at = step.at_s + (flown.step_times[step.after] if step.after else 0.0)
            if not _wait_sim(v, at, sim.proc, bound, stop):
                if stop.is_set():
                    break
                error = f"the flight ended at {sc.duration_s:g} s before {step.do!r} (due at {at:.1f} s)"
                break
            outcome = _send(v, step, sc)
            flown.steps.append((v.sim_t, step.do, outcome))
            if step.id:
                flown.step_times[step.id] = v.sim_t
        # the simulator stops itself at duration_s
        v.wait(lambda v: sim.proc.poll() is not None or stop.is_set(), bound,
               f"the simulator to finish {sc.duration_s:g} s")
        flight_wall = time.monotonic() - t0 - start_wall
        if stop.is_set():
            stopped = Stopped(sc, v.sim_t, len(flown.steps))
        elif sim.proc.returncode != 0:
            error = sim.describe_exit()
    except (ClientError, LaunchError, OSError) as exc:
        error = str(exc)
    finally:
        pair.stop()
        connecting.join(START_WALL_S)
        if v is None and connected and isinstance(connected[0], _Station):
            v = connected[0]
        if v is not None:
            v.close()
    flight = pair.flight()
    if stopped is not None:
        raise stopped
    states = flight.states if flight.states is not None else np.zeros((0, 13))
    checks = [] if error else [judge(e, states, flown, log_dir) for e in sc.expect]
    return Result(sc, checks, error, float(states[-1, 0]) if len(states) else 0.0, time.monotonic() - t0,
                  start_wall, str(log_dir), flown, flight_wall)


def run_many(scenarios: list[Scenario], workers: int = 1, instance_start: int | None = None,
             out_dir: str | Path | None = None, on_result=None) -> list[Result]:
    """Each scenario on a free instance of its own (from ``instance_start``), ``workers`` at a time (threads: the
    work is in the processes); results in the order given. ``on_result(result)`` is called as each one ends.
    Ctrl-C stops the flights in the air (their pairs stopped) and raises ``ScenarioInterrupted``."""
    root = Path(out_dir) if out_dir else None
    results: list[Result | None] = [None] * len(scenarios)
    stop = threading.Event()
    stopped: list[Stopped] = []

    def one(i: int) -> None:
        if stop.is_set():
            return
        d = root / f"{i:03d}-{_slug(scenarios[i].name)}" if root else None
        try:
            results[i] = run(scenarios[i], None, d, instance_start, stop)
        except Stopped as exc:
            stopped.append(exc)
            return
        except Exception as exc:                   # one scenario's failure to start is its own result
            results[i] = Result(scenarios[i], [], f"{type(exc).__name__}: {exc}", 0.0, 0.0, math.nan,
                                str(d or ""), Flown())
        if on_result is not None:
            on_result(results[i])

    pool = ThreadPoolExecutor(max_workers=max(1, workers))
    try:
        for f in [pool.submit(one, i) for i in range(len(scenarios))]:
            f.result()
    except KeyboardInterrupt:
        stop.set()
        pool.shutdown(wait=True, cancel_futures=True)      # the flights in the air stop their pairs: a few s
        raise ScenarioInterrupted([r for r in results if r is not None], stopped, len(scenarios), out_dir) from None
    pool.shutdown()
    return [r for r in results if r is not None]


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:60]
