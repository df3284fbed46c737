"""The simulator process's one serve loop, whatever the physics link (``--protocol``, ``sim.links``).

The loop owns what every link shares: the vehicle built from the options (vehicle file, ``--set``, disturbances,
noise, plant, rates), the logs directory and the state log's place, the stop flag and the launcher check, the
peer's silence rules (``PeerSilent``), the duration, flushing, the life-cycle lines (``ready:``, ``linked:``,
``done:``), the summary's common fields, the exit code and the close. A link owns only its wire: how its frames
go out and its peer's come in, and when the physics steps. As in ArduPilot's SITL, where one loop asks whichever
backend was chosen by name for one model update at a time, this loop calls ``link.step()`` until the duration,
a signal or the peer's silence.

Exit codes: 0 done (duration or signal), 2 a bad option or address, 3 the peer silent or the physics diverged.
"""

from __future__ import annotations

import logging
import signal
import threading
import time
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import NamedTuple, Protocol

from hexlink.link.clock import StopFlag, Stopped, freeze_startup_objects, loop_profile
from hexlink.link.config import ConfigError, apply_overrides, load_toml
from hexlink.link.console import NOTICE
from hexlink.link.logs import StateLog, write_json
from hexlink.link.rates import Rates, load_rates
from hexlink.link.udp import LinkError
from sim.disturbances import DisturbanceSpec
from sim.disturbances import from_options as disturbances_from_options
from sim.imu import ImuNoiseSpec
from sim.noise import NoiseSpec
from sim.options import SimOptions
from sim.params import VehicleParams, load_vehicle
from sim.plants import compiled_steps
from sim.rigid_body import RigidBody
from sim.sensors.faults import SensorFaultSpec, parse_sensor_faults
from sim.simulator import Simulator

log = logging.getLogger("hexlink.sim")
STATE_LOG = "sim_states.f64"
SUMMARY = "sim_summary.json"


class PeerSilent(RuntimeError):
    """The peer never sent anything valid within --link-timeout, or stopped for --peer-timeout."""


class Diverged(RuntimeError):
    """The physics reached a state the link cannot send (not finite)."""


@dataclass(frozen=True)
class Vehicle:
    """The simulated vehicle as the options describe it: what a link builds its simulator from."""

    params: VehicleParams
    plant: str
    disturbances: DisturbanceSpec
    noise: NoiseSpec | None               # the sensor frame's, seeded by --seed (--noise)
    imu_noise: ImuNoiseSpec | None        # an IMU's, for a link that sends specific force (--noise)
    sensor_faults: SensorFaultSpec | None = None   # the raw sensors' faults (--sensor-faults)
    compiled: bool = True                 # the rigid body's step compiled (--physics-step)

    def simulator(self, physics_dt: float) -> Simulator:
        return Simulator(self.params, self.plant, physics_dt, self.disturbances, self.noise, self.compiled)


def build_vehicle(opts: SimOptions) -> Vehicle:
    params = apply_overrides(load_vehicle(opts.vehicle), list(opts.vehicle_set), "vehicle")
    dist = disturbances_from_options(opts, params.body.mass_kg, params.body.gravity_mps2)
    if opts.seed:                        # --seed moves the raw sensors' streams too
        params = replace(params, sensors=replace(params.sensors, seed=params.sensors.seed + opts.seed))
    return Vehicle(params, opts.plant, dist, NoiseSpec(seed=opts.seed) if opts.noise else None,
                   ImuNoiseSpec(seed=opts.seed) if opts.noise else None, sensor_faults_from_options(opts),
                   opts.compiled_physics())


def sensor_faults_from_options(opts: SimOptions) -> SensorFaultSpec | None:
    """``--sensor-faults``: a TOML file's ``[sensor_faults]`` table, or the inline form (``sim.sensors.faults``)."""
    spec = opts.sensor_faults
    if not spec:
        return None
    if spec.endswith(".toml"):
        data = load_toml(spec)
        return SensorFaultSpec.from_dict(data.get("sensor_faults", data), spec)
    return parse_sensor_faults(spec)


def tick_rates(opts: SimOptions) -> Rates:
    """The controller's tick rate and the physics steps per tick: --rate and --physics-substeps over rates.toml."""
    rates = load_rates()
    return Rates(opts.rate if opts.rate is not None else rates.controller_hz,
                 opts.physics_substeps if opts.physics_substeps is not None else rates.physics_substeps)


class SummaryParts(NamedTuple):
    """A link's part of ``sim_summary.json``, around the common fields: ``process``, then ``head``, then the
    ticks and times, then ``counts``, then ``exit``, then ``tail``, then the state log."""

    head: dict
    counts: dict
    tail: dict


class PhysicsLink(Protocol):
    """One physics link, built as ``LinkClass(session)`` (a class of ``sim.links.LINKS``); it raises
    ``ConfigError``, ``ValueError``, ``LinkError`` or ``OSError`` for an option it cannot serve or an address it
    cannot open (exit 2). The transport is the link's
    own (a UDP socket, or a listening socket its peer connects to): the loop never sees it."""

    flush_every: int                      # ticks between flushes of the logs

    @property
    def sim(self) -> Simulator:
        """The vehicle now (a link may start a fresh one when its peer restarts)."""

    @property
    def states(self) -> StateLog | None:
        """The state log, opened at ``session.state_log_path``; None without --log-dir."""

    @property
    def ticks(self) -> int:
        """Ticks (frames) simulated so far."""

    def ready(self) -> str:
        """The ready line after ``ready: ``: where the link listens and what it serves."""

    def start(self) -> None:
        """Just before the first step (a link on the wall clock starts its schedule here)."""

    def step(self) -> bool:
        """One exchange with the peer: whatever came in handled, the physics stepped if it was due, the answer
        sent. False when it waited and heard nothing (the loop then checks the peer's silence)."""

    def finished(self) -> bool:
        """--duration reached, in the link's own measure: ticks when it owns the clock, else its peer's time."""

    def linked(self, after_s: float) -> str:
        """The linked line after ``linked: ``, the peer first heard ``after_s`` after the start."""

    def never_heard(self, timeout_s: float) -> str:
        """Why the process gives up on a peer it never heard from within ``timeout_s``."""

    def fell_silent(self, silent_s: float) -> str:
        """Why it gives up on a peer silent for ``silent_s`` (the loop adds the simulated time)."""

    def done(self) -> str:
        """The link's counts in the done line."""

    def summary(self, wall_s: float) -> SummaryParts:
        """Its fields of the summary, after ``wall_s`` of wall clock."""

    def flush(self) -> None:
        """Write what the link's own logs hold, if it is time (the loop flushes the state log)."""

    def close(self) -> None:
        """Close the link's logs, the state log and the transport."""


class Session:
    """One run of the simulator process on one link: what the links share, and the loop."""

    def __init__(self, opts: SimOptions, stop: StopFlag):
        self.opts, self.stop = opts, stop
        self.log_dir = Path(opts.log_dir) if opts.log_dir else None
        self.state_log_path = self.log_dir / STATE_LOG if self.log_dir else None
        self.link: PhysicsLink | None = None
        self.wall0 = time.monotonic()
        self.linked_at: float | None = None   # wall clock (monotonic) when the peer was first heard
        self.last_heard = 0.0                 # and last heard
        self.exit_reason = "running"
        self.loop_cpu_s = 0.0                 # CPU time [s] of the serve loop (start-up left out)
        self.go: threading.Event | None = None   # --wait-for-start: set by SIGUSR1

    @cached_property
    def vehicle(self) -> Vehicle:
        """Built when a link first asks, so a link's own checks of the options come first."""
        return build_vehicle(self.opts)

    def log_path(self, name: str) -> Path | None:
        """A log file of the link's own in the logs directory; None without --log-dir."""
        return self.log_dir / name if self.log_dir else None

    def open(self, link_cls: type) -> PhysicsLink:
        self.link = link_cls(self)
        self.wall0 = time.monotonic()
        return self.link

    # --- what the links call -------------------------------------------------------------------------------------
    def heard(self, now: float) -> None:
        """The peer sent something valid at ``now`` (``time.monotonic()``); the first time, the link is up."""
        self.last_heard = now
        if self.linked_at is None:
            self.linked_at = now
            log.log(NOTICE, "linked: %s", self.link.linked(now - self.wall0))

    def check_peer(self) -> None:
        """Raise ``PeerSilent`` if the peer was never heard within --link-timeout, or not for --peer-timeout."""
        now = time.monotonic()
        opts = self.opts
        if self.linked_at is None:
            if now - self.wall0 > opts.link_timeout:
                raise PeerSilent(self.link.never_heard(opts.link_timeout))
        elif now - self.last_heard > opts.peer_timeout:
            raise PeerSilent(f"{self.link.fell_silent(now - self.last_heard)} (sim time {self.link.sim.t:.3f} s)")

    # --- the loop ---------------------------------------------------------------------------------------------
    def wait_for_start(self) -> bool:
        """``--wait-for-start``: until SIGUSR1 (True), a stop signal or the launcher gone (False). The wall clock of
        the link's timeouts and of the summary starts after it."""
        go = self.go
        while not go.is_set():
            if self.stop.stop:
                return False
            self.stop.check_parent()
            go.wait(0.2)
        log.info("start signal: the first frame goes out")
        self.wall0 = time.monotonic()
        return True

    def serve(self) -> None:
        link, stop = self.link, self.stop
        every = link.flush_every
        link.sim.prepare(probe_blas=False)   # the plant takes the compiled step loaded above before its first frame
        if self.go is not None and not self.wait_for_start():
            self.exit_reason = f"signal {stop.signal} before the start signal"
            return
        link.start()
        while not stop.stop and not link.finished():
            if not link.step():
                self.check_peer()
                stop.check_parent()
            elif link.ticks % every == 0:
                stop.check_parent()
                states = link.states
                if states is not None:
                    states.maybe_flush()
                link.flush()
        self.exit_reason = f"signal {stop.signal}" if stop.stop else "duration reached"

    def run(self) -> int:
        """Serve until the end; close, write the summary, say done; the exit code."""
        link = self.link
        if self.opts.wait_for_start:            # before the ready line: a harness sends SIGUSR1 after it
            self.go = threading.Event()
            signal.signal(signal.SIGUSR1, lambda signum, frame: self.go.set())
        log.log(NOTICE, "ready: %s%s", link.ready(), "; waiting for SIGUSR1 to start" if self.go else "")
        rc = 0
        freeze_startup_objects()
        cpu0 = time.process_time()
        try:
            with loop_profile("sim"):
                self.serve()
        except Stopped as exc:
            self.exit_reason = f"stopped by {exc}"
        except PeerSilent as exc:
            self.exit_reason = f"error: {exc}"
            log.error("%s", exc)
            rc = 3
        except Diverged as exc:
            self.exit_reason = f"error: {exc}"
            log.error("%s at sim time %.3f s", exc, link.sim.t)
            rc = 3
        finally:
            self.loop_cpu_s = time.process_time() - cpu0
            link.close()
            s = self.summary()
            if self.log_dir:
                write_json(self.log_dir / SUMMARY, s)
        log.log(NOTICE, "done: %d ticks, %.3f s simulated in %.2f s, %s (%s); loop CPU %.3f s", s["ticks"],
                s["sim_time_s"], s["wall_time_s"], link.done(), self.exit_reason, self.loop_cpu_s)
        return rc

    def summary(self) -> dict:
        link = self.link
        wall = time.monotonic() - self.wall0
        t = link.sim.t
        head, counts, tail = link.summary(wall)
        out = {"process": "sim", **head, "ticks": link.ticks, "sim_time_s": t, "wall_time_s": wall,
               "real_time_factor": t / wall if wall > 0 else None, "loop_cpu_s": self.loop_cpu_s, **counts,
               "exit": self.exit_reason, **tail}
        states = link.states
        if states is not None:
            out["state_log"] = {"file": states.path.name, "rows": states.rows}
        return out


def serve(opts: SimOptions, link_cls: type) -> int:
    """The simulator process on ``link_cls`` with these options; its exit code."""
    session = Session(opts, StopFlag())
    try:
        if opts.plant == "rigid_body" and session.vehicle.compiled:
            # The compiled step loaded (compiled, on a cold cache) before the link binds its port: no peer's frame
            # waits in the socket meanwhile, and the loop's wall clock starts after it.
            compiled_steps(RigidBody.of(session.vehicle.params), probe_blas=False)
        session.open(link_cls)
    except (ConfigError, ValueError, LinkError, OSError) as exc:
        log.error("%s", exc)
        return 2
    return session.run()

