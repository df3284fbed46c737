"""`hexlink sitl`: start the simulator and the flight controller as two OS processes and watch them.

The flight controller starts first (it listens), then the simulator (it owns the clock); the pair is
ready when the simulator reports its first answered frame. If either process exits before it is asked
to, the launcher stops the other and reports which one died, its exit code and its last error line.
With a ``duration`` the simulator's normal end (exit 0 after the last tick) ends the flight.

``--instance auto`` (``instance=None``): the launcher claims the first instance from ``$HEXLINK_INSTANCE_START``
(default 0) that no other launcher claims and whose every port is free (``hexlink.link.endpoints``), and holds the
claim until the pair stops; every pair also claims its instance when it can, so launchers choosing one skip it.
"""

from __future__ import annotations

import abc
import collections
import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_model.options import FcOptions
from hexlink.link.clock import StopFlag
from hexlink.link.endpoints import (
    GCS_RELAY_PORT,
    MAX_INSTANCE,
    SIM_RELAY_PORT,
    Instance,
    InstanceClaim,
    claim_free_instance,
    format_addr,
)
from hexlink.link.faults import REORDER_EXTRA_S, parse_faults
from hexlink.link.logs import load_states, write_json
from hexlink.link.options import ProcessOptions, fields_of, from_args, option, to_argv
from hexlink.link.rates import load_rates
from sim.options import SimOptions

NAMES = {"sim": "simulator", "fc": "flight controller", "relay": "sim-link relay", "gcs_relay": "GCS-link relay"}
START_TIMEOUT_S = 30.0
STOP_GRACE_S = 5.0
PAIR_MANAGED = ("fc", "bind", "listen")   # the launcher wires the two processes to each other itself
INSTANCE_START_ENV = "HEXLINK_INSTANCE_START"   # --instance auto searches from here (default 0)
AUTO_ATTEMPTS = 3              # --instance auto: a port taken between the probe and the bind moves to the next one


class LaunchError(RuntimeError):
    """A process failed to start, died, or the pair never linked; the message says which and why."""


@dataclass(frozen=True)
class PairOptions:
    """A pair: the simulator's options, the controller's options, and the links' faults. The `hexlink sitl`
    parser is derived from these three classes; ``PairOptions.of(...)`` sends each keyword to its owner (a
    field both processes have, such as ``instance`` or ``rate``, to both)."""

    sim: SimOptions = field(default_factory=SimOptions)
    fc: FcOptions = field(default_factory=FcOptions)
    faults: str | None = option(None, "inject faults on the sim <-> controller link through a relay, e.g. "
                                      "'loss=0.1,delay=5ms,jitter=3ms,seed=1' (docs/faults.md)", metavar="SPEC")
    gcs_faults: str | None = option(None, "inject faults on the UDP ground-station link (14550 + 10 N)",
                                    metavar="SPEC")
    firmware: str = option("hexlink", "the flight controller: hexlink (firmware_model) or ardupilot (a real "
                                      "ArduCopter SITL on hexlink's physics, docs/ardupilot.md)",
                           choices=("hexlink", "ardupilot"))
    ardupilot_bin: str | None = option(None, "--firmware ardupilot: the arducopter SITL binary", metavar="PATH")
    env: dict[str, str] = field(default_factory=dict)   # added to every process's environment
    extra_sim: tuple[str, ...] = ()
    extra_fc: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for spec in (self.faults, self.gcs_faults):
            if spec is not None:
                parse_faults(spec)                  # a bad SPEC is refused before anything starts
        shared = [f.name for f in dataclasses.fields(ProcessOptions)]
        differ = [n for n in shared if getattr(self.sim, n) != getattr(self.fc, n)]
        if differ:
            raise ValueError(f"the simulator and the controller must agree on {', '.join(differ)}")

    @classmethod
    def of(cls, **kw: Any) -> PairOptions:
        """Options from flat keywords: ``PairOptions.of(controller="pid", speedup=0, duration=5)``."""
        sim_names, fc_names = fields_of(SimOptions), fields_of(FcOptions)
        own = {k: kw.pop(k) for k in list(kw) if k in fields_of(cls) - {"sim", "fc"}}
        unknown = set(kw) - sim_names - fc_names
        if unknown:
            raise TypeError(f"unknown pair option(s): {', '.join(sorted(unknown))}")
        sim = SimOptions(**{k: v for k, v in kw.items() if k in sim_names})
        fc = FcOptions(**{k: v for k, v in kw.items() if k in fc_names})
        return cls(sim=sim, fc=fc, **own)

    @classmethod
    def from_args(cls, args) -> PairOptions:
        """From a namespace parsed with ``add_options(parser, SimOptions, FcOptions, PairOptions)``."""
        return from_args(cls, args, sim=from_args(SimOptions, args), fc=from_args(FcOptions, args))

    def replace(self, **kw: Any) -> PairOptions:
        """A copy with flat keywords changed, as ``of`` takes them."""
        flat = {f.name: getattr(self.sim, f.name) for f in dataclasses.fields(SimOptions)}
        flat.update({f.name: getattr(self.fc, f.name) for f in dataclasses.fields(FcOptions)})
        flat.update({k: getattr(self, k) for k in fields_of(PairOptions) - {"sim", "fc"}})
        flat.update(kw)
        return PairOptions.of(**flat)

    # --- shortcuts -------------------------------------------------------------------------------------
    @property
    def instance(self) -> int | None:
        """The instance, or None for ``--instance auto`` (the pair resolves it when it is made)."""
        return self.sim.instance

    @property
    def log_dir(self) -> str | None:
        return self.sim.log_dir

    def _inst(self) -> Instance:
        return Instance(self.instance)

    # --- the processes' command lines ------------------------------------------------------------------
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

    def sim_options(self) -> SimOptions:
        """The simulator as the launcher starts it: through the relay when the sim link has faults."""
        sim = self.sim
        if self.faults is not None:
            f = parse_faults(self.faults)
            # resend a lost frame soon after its answer is overdue: twice the worst injected one-way delay (unless
            # the user chose the timeout)
            overdue = 2 * (f.delay_s + 2 * f.jitter_s + (REORDER_EXTRA_S if f.reorder else 0.0)) + 0.01
            timeout = sim.answer_timeout if sim.answer_timeout != SimOptions.answer_timeout else \
                round(max(0.02, overdue), 4)
            sim = dataclasses.replace(sim, fc=f"127.0.0.1:{self._inst().port(SIM_RELAY_PORT)}", answer_timeout=timeout)
        return sim

    def fc_options(self) -> FcOptions:
        """The controller as the launcher starts it: its UDP ground-station link through the relay if faulty."""
        fc = self.fc
        if self.gcs_faults is not None and "none" not in fc.gcs:
            inst = self._inst()
            fc = dataclasses.replace(fc, gcs=("none", f"udpout:127.0.0.1:{inst.port(GCS_RELAY_PORT)}",
                                              f"tcpin:{format_addr(inst.gcs_tcp_addr)}") + fc.gcs)
        return fc

    def sim_argv(self) -> list[str]:
        self._inst()                # an instance left to choose ('auto') would reach the process as 0
        return [sys.executable, "-m", "sim", *to_argv(self.sim_options()),
                *self.extra_sim]

    def fc_argv(self) -> list[str]:
        self._inst()
        return [sys.executable, "-m", "firmware_model",
                *to_argv(self.fc_options()), *self.extra_fc]


class Child:
    """One process, its output read by threads: lines are kept (the last error line names a failure)
    and optionally echoed with a prefix."""

    def __init__(self, key: str, argv: list[str], echo: bool, env: dict[str, str] | None = None):
        self.key = key
        self.name = NAMES[key]
        env = dict(os.environ, **(env or {}), **{StopFlag.PARENT_ENV: str(os.getpid()), "PYTHONUNBUFFERED": "1"})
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
    states: object = None                       # numpy (n, 13) array, hexlink.link.logs.STATE_COLUMNS
    iae: dict[str, float] = field(default_factory=dict)


class Processes(abc.ABC):
    """Child processes started, watched and stopped together (``Pair``; ``hexlink.ardupilot.ArduPilotPair``):
    a context manager that stops them, ``poll_dead``, and the flight's summaries merged from the log directory."""

    STOP_ORDER: tuple[str, ...] = ()
    SUMMARIES: tuple[str, ...] = ()

    def __init__(self, opts: PairOptions, echo: bool = False, instance_start: int | None = None):
        """``opts.instance`` None (``--instance auto``): claim a free instance from ``instance_start`` (default
        ``$HEXLINK_INSTANCE_START`` or 0) now, and ``opts`` becomes the options with it."""
        self.opts = opts
        self.echo = echo
        self.children: dict[str, Child] = {}
        self.started_wall = time.monotonic()
        self.auto = opts.instance is None
        self.claim: InstanceClaim | None = None
        if self.auto:
            self._claim_free(self._auto_start(instance_start))
        else:
            try:
                # held while the pair runs, so launchers choosing an instance skip this one; held elsewhere (or
                # no lock directory), the pair starts as it always has and its processes' binds decide
                self.claim = InstanceClaim.take(opts.instance)
            except OSError:
                self.claim = None

    @staticmethod
    def _auto_start(given: int | None) -> int:
        text = str(given) if given is not None else os.environ.get(INSTANCE_START_ENV, "0")
        try:
            start = int(text)
        except ValueError:
            start = -1
        if not 0 <= start <= MAX_INSTANCE:
            raise LaunchError(f"--instance auto: the first instance to try must be in 0..{MAX_INSTANCE}, "
                              f"got {text!r} (${INSTANCE_START_ENV})")
        return start

    def _claim_free(self, start: int) -> None:
        try:
            claim = claim_free_instance(start, MAX_INSTANCE)
        except (RuntimeError, OSError, ValueError) as exc:
            raise LaunchError(f"--instance auto: {exc}") from None
        self.claim = claim
        self.opts = self.opts.replace(instance=claim.number)

    def start(self, timeout: float = START_TIMEOUT_S) -> None:
        """Start the processes; with ``--instance auto`` a port someone took between the probe and the processes'
        binds (``claim_free_instance`` says who can) moves the pair to the next free instance, up to
        ``AUTO_ATTEMPTS`` times."""
        for attempt in range(AUTO_ATTEMPTS if self.auto else 1):
            try:
                self._start(timeout)
                return
            except LaunchError as exc:
                taken = self.opts.instance
                if not (self.auto and attempt + 1 < AUTO_ATTEMPTS and "already in use" in str(exc)
                        and taken < MAX_INSTANCE):
                    raise
                print(f"hexlink sitl: instance {taken}: {exc}; trying the next free instance", file=sys.stderr,
                      flush=True)
                self.children.clear()
                self._claim_free(taken + 1)

    @abc.abstractmethod
    def _start(self, timeout: float) -> None:
        """Start the processes in order (``_launch``, ``_await_link``); on any failure stop them and raise."""

    def _launch(self, key: str, argv: list[str], ready: str | None, timeout: float, child: type[Child] = Child,
                env: dict[str, str] | None = None) -> Child:
        """Start one process as ``children[key]``; with ``ready``, wait for that line or name why it never came."""
        c = self.children[key] = child(key, argv, self.echo, self.opts.env if env is None else env)
        if ready is not None and not c.wait_for(ready, timeout):
            raise LaunchError(self._failure(c, "did not start"))
        return c

    def _await_link(self, sim: Child, timeout: float, suspect: Child) -> None:
        """Wait for the simulator's first answered frame; if it never comes, name a dead process (else ``suspect``)."""
        if not sim.wait_for("sim linked", timeout):
            dead = next((c for c in self.children.values() if c.proc.poll() is not None), suspect)
            raise LaunchError(self._failure(dead, "did not link"))

    def finish(self) -> tuple[Flight, str | None]:
        """Stop every process and merge the flight; with it, how a process that died before being asked to
        ended (None if none did)."""
        dead = self.poll_dead()
        self.stop()
        return self.flight(), dead.describe_exit() if dead is not None else None

    @abc.abstractmethod
    def flight(self) -> Flight:
        """The summaries merged into flight.json (after the processes stopped)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _failure(self, child: Child, what: str) -> str:
        if child.proc.poll() is not None:
            return child.describe_exit()
        return f"the {child.name} {what} within the time allowed: {child.last_error()}"

    def poll_dead(self) -> Child | None:
        for c in self.children.values():
            if c.proc.poll() is not None:
                return c
        return None

    def stop(self) -> None:
        for key in self.STOP_ORDER:
            if key in self.children:
                self.children[key].stop()
                self.children[key].join(STOP_GRACE_S)
        if self.claim is not None:
            self.claim.release()

    def _summary(self, **fields: Any) -> dict:
        o = self.opts
        return {"instance": o.instance, **fields, "launcher_wall_time_s": time.monotonic() - self.started_wall}

    def _collect(self, summary: dict) -> Flight:
        """The processes' summaries (``SUMMARIES``) and the state log read into ``summary`` and a ``Flight``."""
        log_dir = Path(self.opts.log_dir) if self.opts.log_dir else None
        flight = Flight(summary, log_dir)
        if log_dir is None:
            return flight
        for key in self.SUMMARIES:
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
        return flight


class Pair(Processes):
    """hexlink's simulator and hexlink's flight controller (and the relays a fault spec asks for)."""

    # The simulator first: it owns the clock, so the controller's last answer is in the sim's log.
    STOP_ORDER = ("sim", "relay", "fc", "gcs_relay")
    SUMMARIES = ("sim", "fc", "relay", "gcs_relay")

    def _start(self, timeout: float) -> None:
        if self.opts.log_dir:
            Path(self.opts.log_dir).mkdir(parents=True, exist_ok=True)
        try:
            self._launch("fc", self.opts.fc_argv(), "fc ready", timeout)
            for key, spec in (("relay", self.opts.faults), ("gcs_relay", self.opts.gcs_faults)):
                if spec is not None:
                    self._launch(key, self.opts.relay_argv(key), "relay ready", timeout)
            sim = self._launch("sim", self.opts.sim_argv(), None, timeout)
            self._await_link(sim, timeout, sim)
        except BaseException:
            self.stop()
            raise

    def ready_line(self) -> str:
        o, inst = self.opts, Instance(self.opts.instance)
        sim, fc = o.sim, o.fc
        rates = load_rates()
        rate = sim.rate or rates.controller_hz
        sub = sim.physics_substeps or rates.physics_substeps
        gcs = ", ".join([] if "none" in fc.gcs else [f"udp {format_addr(inst.gcs_udp_addr)}",
                                                     f"tcp {format_addr(inst.gcs_tcp_addr)}"]
                        + [u for u in fc.gcs if u != "none"]) or "none"
        clock = f"lockstep x{sim.speedup:g}" if sim.clock == "lockstep" else "realtime"
        if sim.clock == "lockstep" and sim.speedup == 0:
            clock = "lockstep, as fast as possible"
        return (f"hexlink sitl ready: instance {o.instance} (system {inst.system_id}); "
                f"sim {format_addr(inst.sim_addr)} <-> fc {format_addr(inst.fc_sim_addr)}; GCS {gcs}; "
                f"{clock}; {fc.controller} ({fc.preset}) at {rate:g} Hz, physics {rate * sub:g} Hz; "
                f"pids sim {self.children['sim'].proc.pid} fc {self.children['fc'].proc.pid}"
                + (f"; logs {o.log_dir}" if o.log_dir else ""))

    def flight(self) -> Flight:
        """Merge the processes' summaries (after they stopped) into flight.json; IAE if a reference was flown."""
        o = self.opts
        summary = self._summary(clock=o.sim.clock, speedup=o.sim.speedup, controller=o.fc.controller,
                                preset=o.fc.preset, reference=o.fc.reference)
        flight = self._collect(summary)
        if flight.log_dir is None:
            return flight
        if flight.states is not None and o.fc.reference:
            from firmware_model.reference import parse_reference
            from hexlink.experiments.metrics import iae_from_states
            flight.iae = iae_from_states(flight.states, parse_reference(o.fc.reference).at)
            summary["iae"] = flight.iae
        write_json(flight.log_dir / "flight.json", summary)
        return flight


def fly(opts: PairOptions, timeout_s: float = 600.0, echo: bool = False,
        instance_start: int | None = None) -> Flight:
    """A whole flight of ``opts.sim.duration`` simulated seconds: start, wait for the simulator's end, stop
    (``opts.instance`` None: on a free instance searched from ``instance_start``, as ``make_pair``)."""
    if opts.sim.duration is None:
        raise ValueError("fly() needs a duration")
    pair = make_pair(opts, echo, instance_start)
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


def make_pair(opts: PairOptions, echo: bool = False, instance_start: int | None = None) -> Processes:
    """The pair the options ask for: hexlink's simulator with hexlink's flight controller, or with ArduCopter.
    ``opts.instance`` None: a free instance is claimed now, searched from ``instance_start`` (default
    ``$HEXLINK_INSTANCE_START`` or 0)."""
    if opts.firmware == "ardupilot":
        from hexlink.ardupilot import ArduPilotPair
        return ArduPilotPair(opts, echo, instance_start)
    return Pair(opts, echo, instance_start)


def run_sitl(opts: PairOptions, echo: bool = True) -> int:
    """The `hexlink sitl` command: returns the exit code."""
    stopping = threading.Event()

    def on_signal(signum, frame):
        stopping.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    try:
        pair = make_pair(opts, echo)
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
                if dead.key == "sim" and dead.proc.returncode == 0 and opts.sim.duration is not None:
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
