"""`hexlink sitl`: start the simulator and the flight controller as two OS processes and watch them.

The flight controller starts first (it listens), then the simulator (it owns the clock); the pair is
ready when the simulator reports its first answered frame. If either process exits before it is asked
to, the launcher stops the other and reports which one died, its exit code and its last error line.
With a ``duration`` the simulator's normal end (exit 0 after the last tick) ends the flight.
"""

from __future__ import annotations

import collections
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from hexlink.clock import StopFlag
from hexlink.endpoints import Instance, format_addr
from hexlink.faults import REORDER_EXTRA_S, parse_faults
from hexlink.logs import load_states, write_json
from hexlink.rates import load_rates

NAMES = {"sim": "simulator", "fc": "flight controller", "relay": "sim-link relay", "gcs_relay": "GCS-link relay"}
SIM_RELAY_PORT = 9004          # + 10 N: the fault-injecting relay between the simulator and the controller
GCS_RELAY_PORT = 14551         # + 10 N: the relay between the controller and ground stations on 14550
START_TIMEOUT_S = 30.0
STOP_GRACE_S = 5.0


class LaunchError(RuntimeError):
    """A process failed to start, died, or the pair never linked; the message says which and why."""


@dataclass
class PairOptions:
    instance: int = 0
    clock: str = "lockstep"
    speedup: float = 1.0
    rate_hz: float | None = None
    physics_substeps: int | None = None
    controller: str = "smc"
    preset: str = "default"
    feedforward: bool | None = None
    reference: str | None = None
    duration_s: float | None = None
    log_dir: str | None = None
    plant: str = "rigid_body"
    vehicle: str | None = None
    vehicle_set: tuple[str, ...] = ()      # the simulated vehicle's parameter errors
    model: str | None = None
    model_set: tuple[str, ...] = ()        # the controller's model
    disturbances: str | None = None
    paper_disturbance: str | None = None
    disturbance_time_s: float = 10.0
    noise: bool = False
    seed: int = 0
    gcs: tuple[str, ...] = ()              # more ground-station links (URLs), or ("none",)
    params: str | None = None              # .parm file: loaded at start, saved on every change
    extra_sim: tuple[str, ...] = ()
    extra_fc: tuple[str, ...] = ()
    python_prefix: dict[str, list[str]] = field(default_factory=dict)   # e.g. {"sim": ["-m", "cProfile", ...]}
    faults: str | None = None              # sim <-> FC link faults (hexlink.faults SPEC): a relay in between
    gcs_faults: str | None = None          # FC <-> ground station (UDP 14550) faults

    def _inst(self) -> Instance:
        return Instance(self.instance)

    def relay_argv(self, key: str) -> list[str]:
        inst = self._inst()
        if key == "relay":
            listen, target, spec = inst.port(SIM_RELAY_PORT), inst.fc_sim_addr, self.faults
        else:
            listen, target, spec = inst.port(GCS_RELAY_PORT), inst.gcs_udp_addr, self.gcs_faults
        a = [sys.executable, "-m", "hexlink.relay", "--listen", f"127.0.0.1:{listen}",
             "--target", format_addr(target), "--faults", spec or ""]
        if key == "gcs_relay":
            a.append("--wall-time")
        if self.log_dir:
            a += ["--summary", str(Path(self.log_dir) / f"{key}_summary.json")]
        return a

    def common(self) -> list[str]:
        out = ["--instance", str(self.instance), "--clock", self.clock]
        if self.rate_hz is not None:
            out += ["--rate", repr(float(self.rate_hz))]
        return out

    def sim_argv(self) -> list[str]:
        a = [sys.executable, *self.python_prefix.get("sim", []), "-m", "sim", *self.common(),
             "--speedup", repr(float(self.speedup)), "--plant", self.plant, "--seed", str(self.seed)]
        if self.physics_substeps is not None:
            a += ["--physics-substeps", str(self.physics_substeps)]
        if self.duration_s is not None:
            a += ["--duration", repr(float(self.duration_s))]
        if self.log_dir:
            a += ["--log-dir", str(self.log_dir)]
        if self.vehicle:
            a += ["--vehicle", self.vehicle]
        for s in self.vehicle_set:
            a += ["--set", s]
        if self.disturbances:
            a += ["--disturbances", self.disturbances]
        if self.paper_disturbance and self.paper_disturbance != "none":
            a += ["--paper-disturbance", self.paper_disturbance, "--disturbance-time", repr(self.disturbance_time_s)]
        if self.noise:
            a.append("--noise")
        if self.faults is not None:
            a += ["--fc", f"127.0.0.1:{self._inst().port(SIM_RELAY_PORT)}"]
            f = parse_faults(self.faults)
            # resend a lost frame soon after its answer is overdue: twice the worst injected one-way delay
            overdue = 2 * (f.delay_s + 2 * f.jitter_s + (REORDER_EXTRA_S if f.reorder else 0.0)) + 0.01
            a += ["--answer-timeout", repr(round(max(0.02, overdue), 4))]
        return a + list(self.extra_sim)

    def fc_argv(self) -> list[str]:
        a = [sys.executable, *self.python_prefix.get("fc", []), "-m", "firmware_model", *self.common(),
             "--controller", self.controller, "--preset", self.preset]
        if self.feedforward is not None:
            a += ["--feedforward", "on" if self.feedforward else "off"]
        if self.reference:
            a += ["--reference", self.reference]
        if self.log_dir:
            a += ["--log-dir", str(self.log_dir)]
        if self.model:
            a += ["--vehicle", self.model]
        for s in self.model_set:
            a += ["--set", s]
        gcs = list(self.gcs)
        if self.gcs_faults is not None and "none" not in gcs:
            inst = self._inst()
            gcs = ["none", f"udpout:127.0.0.1:{inst.port(GCS_RELAY_PORT)}",
                   f"tcpin:{format_addr(inst.gcs_tcp_addr)}"] + gcs
        for url in gcs:
            a += ["--gcs", url]
        if self.params:
            a += ["--params", self.params]
        return a + list(self.extra_fc)


class Child:
    """One process, its output read by threads: lines are kept (the last error line names a failure)
    and optionally echoed with a prefix."""

    def __init__(self, key: str, argv: list[str], echo: bool):
        self.key = key
        self.name = NAMES[key]
        env = dict(os.environ, **{StopFlag.PARENT_ENV: str(os.getpid()), "PYTHONUNBUFFERED": "1"})
        # Own session: a terminal's Ctrl-C reaches only the launcher, which then stops the pair in order.
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     start_new_session=True, env=env)
        self.lines: collections.deque[str] = collections.deque(maxlen=200)
        self.errors: collections.deque[str] = collections.deque(maxlen=20)
        self.seen = threading.Condition()
        self.echo = echo
        self._threads = [threading.Thread(target=self._read, args=(self.proc.stdout, False), daemon=True),
                         threading.Thread(target=self._read, args=(self.proc.stderr, True), daemon=True)]
        for t in self._threads:
            t.start()

    def _read(self, stream, is_err: bool) -> None:
        for line in stream:
            line = line.rstrip("\n")
            with self.seen:
                self.lines.append(line)
                if is_err and line.strip():
                    self.errors.append(line)
                self.seen.notify_all()
            if self.echo:
                print(f"[{self.key}] {line}", file=sys.stderr, flush=True)

    def wait_for(self, text: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        with self.seen:
            while True:
                if any(text in line for line in self.lines):
                    return True
                left = end - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    # the process may have printed it just before exiting
                    return any(text in line for line in self.lines)
                self.seen.wait(min(left, 0.05))

    def last_error(self) -> str:
        for line in reversed(self.errors):
            if "error" in line.lower() or "Error" in line:
                return line.strip()
        return self.errors[-1].strip() if self.errors else "(no error output)"

    def describe_exit(self) -> str:
        rc = self.proc.returncode
        how = f"was killed by {signal.Signals(-rc).name}" if rc is not None and rc < 0 else f"exited with code {rc}"
        return f"the {self.name} (pid {self.proc.pid}) {how}: {self.last_error()}"

    def stop(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGTERM)
            except ProcessLookupError:
                pass

    def join(self, timeout: float) -> None:
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5.0)
        for t in self._threads:
            t.join(1.0)


@dataclass
class Flight:
    """What a finished flight left: the summaries, and the state log if logs were written."""

    summary: dict
    log_dir: Path | None
    states: object = None                       # numpy (n, 13) array, hexlink.logs.STATE_COLUMNS
    iae: dict[str, float] = field(default_factory=dict)


class Pair:
    def __init__(self, opts: PairOptions, echo: bool = False):
        self.opts = opts
        self.echo = echo
        self.children: dict[str, Child] = {}
        self.started_wall = time.monotonic()

    def start(self, timeout: float = START_TIMEOUT_S) -> None:
        if self.opts.log_dir:
            Path(self.opts.log_dir).mkdir(parents=True, exist_ok=True)
        try:
            fc = self.children["fc"] = Child("fc", self.opts.fc_argv(), self.echo)
            if not fc.wait_for("fc ready", timeout):
                raise LaunchError(self._failure(fc, "did not start"))
            for key, spec in (("relay", self.opts.faults), ("gcs_relay", self.opts.gcs_faults)):
                if spec is not None:
                    relay = self.children[key] = Child(key, self.opts.relay_argv(key), self.echo)
                    if not relay.wait_for("relay ready", timeout):
                        raise LaunchError(self._failure(relay, "did not start"))
            sim = self.children["sim"] = Child("sim", self.opts.sim_argv(), self.echo)
            if not sim.wait_for("sim linked", timeout):
                dead = next((c for c in self.children.values() if c.proc.poll() is not None), sim)
                raise LaunchError(self._failure(dead, "did not link"))
        except BaseException:
            self.stop()
            raise

    def _failure(self, child: Child, what: str) -> str:
        if child.proc.poll() is not None:
            return child.describe_exit()
        return f"the {child.name} {what} within the time allowed: {child.last_error()}"

    def ready_line(self) -> str:
        o, inst = self.opts, Instance(self.opts.instance)
        rates = load_rates()
        rate = o.rate_hz or rates.controller_hz
        sub = o.physics_substeps or rates.physics_substeps
        gcs = ", ".join([] if "none" in o.gcs else [f"udp {format_addr(inst.gcs_udp_addr)}",
                                                    f"tcp {format_addr(inst.gcs_tcp_addr)}"]
                        + [u for u in o.gcs if u != "none"]) or "none"
        clock = f"lockstep x{o.speedup:g}" if o.clock == "lockstep" else "realtime"
        if o.clock == "lockstep" and o.speedup == 0:
            clock = "lockstep, as fast as possible"
        return (f"hexlink sitl ready: instance {o.instance} (system {inst.system_id}); "
                f"sim {format_addr(inst.sim_addr)} <-> fc {format_addr(inst.fc_sim_addr)}; GCS {gcs}; "
                f"{clock}; {o.controller} ({o.preset}) at {rate:g} Hz, physics {rate * sub:g} Hz; "
                f"pids sim {self.children['sim'].proc.pid} fc {self.children['fc'].proc.pid}"
                + (f"; logs {o.log_dir}" if o.log_dir else ""))

    def poll_dead(self) -> Child | None:
        for c in self.children.values():
            if c.proc.poll() is not None:
                return c
        return None

    def stop(self) -> None:
        # The simulator first: it owns the clock, so the controller's last answer is in the sim's log.
        for key in ("sim", "relay", "fc", "gcs_relay"):
            if key in self.children:
                self.children[key].stop()
                self.children[key].join(STOP_GRACE_S)

    def flight(self) -> Flight:
        """Merge the processes' summaries (after they stopped) into flight.json; IAE if a reference was flown."""
        o = self.opts
        log_dir = Path(o.log_dir) if o.log_dir else None
        summary: dict = {"instance": o.instance, "clock": o.clock, "speedup": o.speedup,
                         "controller": o.controller, "preset": o.preset, "reference": o.reference,
                         "launcher_wall_time_s": time.monotonic() - self.started_wall}
        flight = Flight(summary, log_dir)
        if log_dir is None:
            return flight
        for key in ("sim", "fc", "relay", "gcs_relay"):
            p = log_dir / f"{key}_summary.json"
            if p.exists():
                summary[key] = json.loads(p.read_text())
        sim = summary.get("sim", {})
        summary["duration_s"] = sim.get("sim_time_s")
        summary["ticks"] = sim.get("ticks")
        summary["frames_lost"] = sim.get("dropped_frames")
        states_path = log_dir / "sim_states.f64"
        if states_path.exists():
            flight.states = load_states(states_path)
            if o.reference:
                from firmware_model.reference import parse_reference
                from hexlink.experiments.metrics import iae_from_states
                flight.iae = iae_from_states(flight.states, parse_reference(o.reference).at)
                summary["iae"] = flight.iae
        write_json(log_dir / "flight.json", summary)
        return flight


def fly(opts: PairOptions, timeout_s: float = 600.0, echo: bool = False) -> Flight:
    """A whole flight of ``opts.duration_s`` simulated seconds: start, wait for the simulator's end, stop."""
    if opts.duration_s is None:
        raise ValueError("fly() needs a duration")
    pair = Pair(opts, echo)
    pair.start()
    try:
        end = time.monotonic() + timeout_s
        sim, fc = pair.children["sim"], pair.children["fc"]
        while sim.proc.poll() is None:
            if fc.proc.poll() is not None:
                raise LaunchError(fc.describe_exit())
            if time.monotonic() > end:
                raise LaunchError(f"the flight did not finish within {timeout_s:g} s")
            try:
                sim.proc.wait(0.1)
            except subprocess.TimeoutExpired:
                pass
        if sim.proc.returncode != 0:
            raise LaunchError(sim.describe_exit())
    finally:
        pair.stop()
    return pair.flight()


def run_sitl(opts: PairOptions, echo: bool = True) -> int:
    """The `hexlink sitl` command: returns the exit code."""
    stopping = threading.Event()

    def on_signal(signum, frame):
        stopping.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    pair = Pair(opts, echo)
    try:
        pair.start()
    except LaunchError as exc:
        print(f"hexlink sitl: {exc}", file=sys.stderr)
        return 1
    print(pair.ready_line(), flush=True)
    rc = 0
    try:
        while not stopping.is_set():
            dead = pair.poll_dead()
            if dead is not None:
                if dead.key == "sim" and dead.proc.returncode == 0 and opts.duration_s is not None:
                    print("hexlink sitl: flight finished (duration reached)", flush=True)
                else:
                    print(f"hexlink sitl: {dead.describe_exit()}; stopping the other process", file=sys.stderr,
                          flush=True)
                    rc = 1
                break
            stopping.wait(0.1)
    finally:
        pair.stop()
    flight = pair.flight()
    if flight.log_dir:
        s = flight.summary
        line = (f"hexlink sitl: {s.get('ticks')} ticks, {s.get('duration_s') or 0:.2f} s simulated, "
                f"{s.get('frames_lost')} frames lost")
        if flight.states is not None and len(flight.states):
            line += f"; altitude {flight.states[-1, 3]:.3f} m"
        if flight.iae:
            line += "; IAE " + ", ".join(f"{k} {v:.4g}" for k, v in flight.iae.items())
        print(line + f"; summary {flight.log_dir / 'flight.json'}", flush=True)
    return rc
