"""Child processes started, watched and stopped together: what every pair of processes shares.

A pair (``hexlink.sitl.pair.Pair``: hexlink's simulator and flight controller; ``hexlink.sitl.ardupilot
.ArduPilotPair``: hexlink's simulator and a real ArduCopter) is a ``Processes``: it claims its instance (``--instance
auto`` claims the first free one from ``$HEXLINK_INSTANCE_START``, default 0, and holds the claim until the pair
stops; ``hexlink.link.endpoints``), starts its ``Child`` processes in order, names the one that died and why, stops
them in its own order and merges their summaries into a ``Flight``.
"""

from __future__ import annotations

import abc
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
from typing import Any

from firmware_model.options import FcOptions
from hexlink.link.clock import StopFlag
from hexlink.link.endpoints import MAX_INSTANCE, InstanceClaim, PairLock, claim_free_instance
from hexlink.link.logs import load_states
from hexlink.sitl.options import PairOptions

NAMES = {"sim": "simulator", "fc": "flight controller", "relay": "sim-link relay", "gcs_relay": "GCS-link relay"}


START_TIMEOUT_S = 30.0


STOP_GRACE_S = 5.0


INSTANCE_START_ENV = "HEXLINK_INSTANCE_START"   # --instance auto searches from here (default 0)


# hexlink's controller options that mean nothing to a real firmware: refused rather than silently ignored.
FC_ONLY = ("controller", "preset", "feedforward", "ideal_actuator", "airframe", "airframe_set", "reference", "gcs",
           "params_save", "mission_file")


AUTO_ATTEMPTS = 3              # --instance auto: a port taken between the probe and the bind moves to the next one


class LaunchError(RuntimeError):
    """A process failed to start, died, or the pair never linked; the message says which and why."""


def refuse_options(opts: PairOptions, firmware: str, reasons: dict[str, str], takes: str) -> None:
    """One LaunchError naming every option given that ``firmware`` cannot honour: those of ``reasons`` (a flag of
    --clock realtime, --rate, --faults, --gcs-faults mapped to why) and hexlink's controller options (``FC_ONLY``;
    ``takes`` says what the firmware takes instead)."""
    given = {"--clock realtime": opts.sim.clock != "lockstep", "--rate": opts.sim.rate is not None,
             "--faults": opts.faults is not None, "--gcs-faults": opts.gcs_faults is not None}
    problems = [f"{flag} ({why})" for flag, why in reasons.items() if given[flag]]
    defaults = FcOptions()
    problems += [f"--{name.replace('_', '-')} (hexlink's controller only; {takes})" for name in FC_ONLY
                 if getattr(opts.fc, name) != getattr(defaults, name)]
    if problems:
        raise LaunchError(f"not with --firmware {firmware}: " + "; ".join(problems))


class Child:
    """One process, its output read by threads: lines are kept (the last error line names a failure)
    and optionally echoed with a prefix."""

    STOP_SIGNAL = signal.SIGTERM           # what ``stop`` sends first (``join`` kills what outlives it)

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
        if rc == 0:
            return f"the {self.name} (pid {self.proc.pid}) {how}"      # a clean exit: its last error line is old news
        return f"the {self.name} (pid {self.proc.pid}) {how}: {self.last_error()}"

    def stop(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(self.STOP_SIGNAL)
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
    """Child processes started, watched and stopped together (``Pair``; ``hexlink.sitl.ardupilot.ArduPilotPair``):
    a context manager that stops them, ``poll_dead``, and the flight's summaries merged from the log directory."""

    STOP_ORDER: tuple[str, ...] = ()
    SUMMARIES: tuple[str, ...] = ()
    # Processes that only ever take turns (a lockstep pair of single-threaded processes) run best on one CPU
    # (``--cpu``); a firmware with threads of its own is left to the scheduler.
    KEEP_TOGETHER = False

    def __init__(self, opts: PairOptions, echo: bool = False, instance_start: int | None = None):
        """``opts.instance`` None (``--instance auto``): claim a free instance from ``instance_start`` (default
        ``$HEXLINK_INSTANCE_START`` or 0) now, and ``opts`` becomes the options with it."""
        self.opts = opts
        self.echo = echo
        self.children: dict[str, Child] = {}
        self.started_wall = time.monotonic()
        self.auto = opts.instance is None
        self.claim: InstanceClaim | None = None
        self.pair_lock: PairLock | None = None
        if self.auto:
            self._claim_free(self._auto_start(instance_start))
        else:
            self._claim_fixed(opts.instance)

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

    def _claim_fixed(self, number: int) -> None:
        """A fixed ``--instance N``: refused while another pair runs on N; N's claim is taken too when free, so
        choosers skip it (a test's ``free_instance`` that started this pair may hold it). No lock directory: the
        pair starts as it always has and its processes' binds decide."""
        try:
            self.pair_lock = PairLock.take(number)
            if self.pair_lock is None:
                holder = PairLock.holder(number)
                raise LaunchError(f"instance {number} is in use by another hexlink pair"
                                  + (f" (its launcher is pid {holder})" if holder else "")
                                  + ": stop it, or choose another --instance (--instance auto takes a free one)")
            self.claim = InstanceClaim.take(number)
        except OSError:
            pass

    def _claim_free(self, start: int) -> None:
        if self.claim is not None:
            self.claim.release()
        try:
            claim = claim_free_instance(start, MAX_INSTANCE, running=True)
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
        self._place(c)
        if ready is not None:
            self._await_ready(c, ready, timeout)
        return c

    def _await_ready(self, child: Child, ready: str, timeout: float) -> None:
        """Wait for ``child``'s ``ready`` line, or name why it never came."""
        if not child.wait_for(ready, timeout):
            raise LaunchError(self._failure(child, "did not start"))

    def _place(self, child: Child) -> None:
        """Hold a process to the pair's CPUs (``--cpu``), if the pair keeps its processes together."""
        cpus = self.opts.cpus() if self.KEEP_TOGETHER else None
        if cpus is None:
            return
        try:
            os.sched_setaffinity(child.proc.pid, cpus)
        except OSError:                 # it died at once (its error says why), or the CPU went away
            pass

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
        if self.pair_lock is not None:
            self.pair_lock.release()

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
