"""The flight-controller process (``python -m firmware_model``, ``hexlink fc``).

Listens on the sim link (default 127.0.0.1:9002 + 10 N) and answers the sender of each sensor frame.

Lockstep (default): every new frame is one controller tick; the answer (SERVO_OUTPUT_RAW echoing the
frame's time) goes back at once. A duplicate frame (same time) gets the cached answer again and does
not tick the controller; a gap is counted; a frame whose time goes backwards is a simulator reset: the
controller starts afresh. Realtime: the loop ticks on absolute wall-clock deadlines at ``--rate`` and
uses the newest frame received (counting ticks with no new frame and overruns).

docs/sitl.md has the whole contract.
"""

from __future__ import annotations

import argparse
import sys
import time
from array import array
from dataclasses import replace
from pathlib import Path

from firmware_model.autopilot import Autopilot
from firmware_model.control_law import ControlLaw
from firmware_model.controllers import make_controller
from firmware_model.flight import ControllerChoice, FlightCore, ScriptedFlight
from firmware_model.gains import load_preset
from firmware_model.params import ParamError, ParamStore, controller_kind, gains_from, parameter_table
from firmware_model.reference import ReferenceError, parse_reference
from firmware_model.settings import load_flight_settings
from hexlink.clock import DeadlineLoop, StopFlag, Stopped
from hexlink.config import ConfigError, apply_overrides
from hexlink.endpoints import Instance, format_addr, parse_addr
from hexlink.gcs import GcsServer, LinkSpec, parse_gcs_url
from hexlink.linkstats import LinkStats
from hexlink.logs import write_json
from hexlink.looptiming import LoopTiming
from hexlink.rates import load_rates
from hexlink.stats import percentiles_ms
from hexlink.udp import LinkError, UdpLink
from hexlink.wire import FC_COMPONENT_ID, Codec, FrameAssembler, encode_servo_output, frame_is_finite
from sim.params import load_vehicle

RESET_BACK_US = 1_000_000   # a frame more than 1 s older than the last one is a simulator reset; less is just late
IDLE_WAKE_S = 0.02            # lockstep: wake this often without frames (ground stations, stop signals)
ALIGN_AFTER_FRAME_S = 0.0005  # realtime: ticks fall this long after the sensor frames arrive


def build_parser(prog: str = "python -m firmware_model") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="hexlink flight-controller process")
    p.add_argument("--instance", type=int, default=0, help="shift ports by 10 x N, system id N + 1")
    p.add_argument("--listen", metavar="HOST:PORT", help="sim-link address (default 127.0.0.1:9002+10N)")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--rate", type=float, default=None, help="controller rate [Hz] (default rates.toml: 400)")
    p.add_argument("--controller", choices=("smc", "pid"), default="smc")
    p.add_argument("--preset", default="default", help="gain preset in controllers.toml (default, paper)")
    p.add_argument("--feedforward", choices=("on", "off"), help="PID hover feed-forward (default: the preset's)")
    p.add_argument("--ideal-actuator", action="store_true", help="mix without clipping (a diagnostic)")
    p.add_argument("--vehicle", metavar="FILE.toml", help="the controller's vehicle model (default: nominal)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a model parameter, e.g. body.mass_kg=2.5 (repeatable)")
    p.add_argument("--reference", help="fly this scripted reference from start-up (see firmware_model.reference; "
                                        "'paper' = 5 m and 5 deg steps); without it the motors stay stopped")
    p.add_argument("--gcs", metavar="URL", action="append", default=[],
                   help="another ground-station link: udpout:HOST:PORT, udpin:HOST:PORT or tcpin:HOST:PORT "
                        "(repeatable; defaults udpout:127.0.0.1:14550+10N and tcpin:127.0.0.1:5760+10N; "
                        "'none' drops the defaults)")
    p.add_argument("--params", metavar="FILE.parm",
                   help="parameters: loaded at start if the file exists, saved (atomically) on every change")
    p.add_argument("--log-dir", metavar="DIR", help="write gcs_*.tlog and fc_summary.json")
    return p


class FcProcess:
    def __init__(self, args: argparse.Namespace, stop: StopFlag):
        self.args = args
        self.stop = stop
        inst = Instance(args.instance)
        rate = args.rate if args.rate is not None else load_rates().controller_hz
        if not (rate == rate and 1.0 <= rate <= 10000.0):
            raise ValueError(f"--rate must be in [1, 10000] Hz, got {rate}")
        self.rate_hz = rate
        self.period_us = 1e6 / rate
        self.model = apply_overrides(load_vehicle(args.vehicle), args.set, "vehicle model")
        ff = None if args.feedforward is None else args.feedforward == "on"
        self.choice = ControllerChoice(args.controller, args.preset, ff, args.ideal_actuator)
        self.reference = parse_reference(args.reference) if args.reference else None
        self.preset = load_preset(args.preset)
        pid0 = self.preset.pid if ff is None else replace(self.preset.pid, hover_feedforward=ff)
        self.params = ParamStore(parameter_table(self.preset.smc, pid0, load_flight_settings(), args.controller, rate,
                                                 inst.system_id))
        self.param_warnings: list[str] = []
        if args.params and Path(args.params).exists():
            self.param_warnings = self.params.load(args.params)
        if args.params:
            self.params.path = Path(args.params)
            self.params.save(self.params.path)
        self.brain = self._new_brain()
        self.codec = Codec(inst.system_id, FC_COMPONENT_ID)
        listen = parse_addr(args.listen) if args.listen else inst.fc_sim_addr
        self.link = UdpLink(listen, what="sim link")
        self.log_dir = Path(args.log_dir) if args.log_dir else None
        specs = [parse_gcs_url(u) for u in args.gcs if u.lower() != "none"]
        if not any(u.lower() == "none" for u in args.gcs):
            specs = [LinkSpec("udpout", inst.gcs_udp_addr), LinkSpec("tcpin", inst.gcs_tcp_addr)] + specs
        esc = self.model.esc
        try:
            self.gcs = GcsServer(specs, self.brain, self.params, self.model.home, inst.system_id,
                                 (esc.pwm_min_us, esc.pwm_max_us), self.log_dir, self._link_stats, self._live_values)
        except LinkError:
            self.link.close()
            raise
        self.assembler = FrameAssembler()
        self.rx_stats = LinkStats("sim->fc")
        self.hardware_text = ""
        self.frame_latency = array("d")
        self.best_skew = float("inf")
        self.timing = LoopTiming(1.0 / rate, self.log_dir / "fc_loop.f64" if self.log_dir else None)
        self.counts = dict(frames=0, ticks=0, duplicates=0, gaps=0, frames_missed=0, resets=0,
                           rejected_frames=0, foreign_messages=0, stale_ticks=0,
                           failsafe_ticks=0, late_frames=0)
        self.last_new_frame_wall = time.monotonic()
        self.last_t_us: int | None = None
        self.last_frame = None
        self.last_answer: bytes | None = None
        self.sim_addr = None
        self.loop: DeadlineLoop | None = None
        self.wall0 = time.monotonic()
        self.exit_reason = "running"

    def _new_brain(self):
        """The scripted flight (--reference) or the autopilot, with the gains of the parameters."""
        smc, pid = gains_from(self.params, self.preset.smc, self.preset.pid)
        if self.reference is not None:
            kind = controller_kind(self.params)
            law = ControlLaw(make_controller(kind, smc, pid, self.model), self.model,
                             ideal_actuator=self.choice.ideal_actuator)
            return ScriptedFlight(FlightCore(law, self.rate_hz, self.reference))
        return Autopilot(self.model, self.preset.smc, self.preset.pid, self.params, self.rate_hz)

    def _reset_brain(self) -> None:
        if isinstance(self.brain, ScriptedFlight):
            self.brain = self._new_brain()
            self.gcs.brain = self.brain
        else:
            self.brain.disarm(force=True, why="Simulator reset: disarmed")
            self.brain.law.controller.reset()

    def _live_values(self) -> dict[str, float]:
        """For the ground station, once a second: loop timing p99s [ms] and the sim-link loss [%]."""
        return {**self.timing.live(), "SIM_LOSS": 100.0 * self.rx_stats.loss_fraction(),
                "LOOP_OVR": float(self.timing.overruns)}

    def _link_stats(self) -> tuple[float, int]:
        """SYS_STATUS drop rate and error count: sim-link messages lost (sequence gaps) and rejected."""
        c = self.counts
        return (self.rx_stats.loss_fraction(), c["rejected_frames"] + self.codec.bad_data + self.assembler.ignored)

    def _frames(self, data: bytes):
        c = self.counts
        msgs = self.codec.parse(data)
        self.rx_stats.observe(msgs, len(data))
        sysid = self.codec.system_id
        own = []
        for m in msgs:
            if m.get_srcSystem() != sysid:
                c["foreign_messages"] += 1
            else:
                own.append(m)
        frames, others = self.assembler.feed(own)
        for m in others:
            if m.get_type() == "STATUSTEXT":             # the simulator's hardware reporting (an ESC fault)
                text = m.text if isinstance(m.text, str) else m.text.decode("ascii", "replace")
                if text != self.hardware_text:           # repeated while it lasts: pass each change on once
                    self.hardware_text = text
                    self.brain.messages.append((m.severity, text))
                    if hasattr(self.brain, "hardware_fault"):
                        self.brain.hardware_fault(text, m.severity <= 2)
        for f in frames:
            if not frame_is_finite(f.frame):
                c["rejected_frames"] += 1
                continue
            c["frames"] += 1
            self.rx_stats.arrival("frame")
            yield f

    def _tick(self, f, received_wall: float | None = None) -> bytes:
        pwm = self.brain.step(f.t_us, f.frame, received_wall)
        self.counts["ticks"] += 1
        return encode_servo_output(self.codec, f.t_us, pwm)

    def _service_gcs(self) -> None:
        self.stop.check_parent()
        self.gcs.service()

    # --- lockstep ------------------------------------------------------------------------------------
    def run_lockstep(self) -> None:
        link, c = self.link, self.counts
        while not self.stop.stop:
            self.stop.blocking = True
            try:
                data = link.recv(IDLE_WAKE_S)
            finally:
                self.stop.blocking = False
            if data is not None:
                arrived = time.monotonic()
                for f in self._frames(data):
                    last = self.last_t_us
                    if last is not None:
                        if f.t_us == last:
                            c["duplicates"] += 1
                            link.send(self.last_answer, link.last_sender)
                            continue
                        if last - RESET_BACK_US < f.t_us < last:
                            c["late_frames"] += 1          # a delayed copy of an answered frame: ignore it
                            continue
                        if f.t_us < last:
                            c["resets"] += 1
                            print(f"fc: simulation time went back from {last} to {f.t_us} us: controller reset",
                                  file=sys.stderr, flush=True)
                            self._reset_brain()
                        elif f.t_us - last > 1.5 * self.period_us:
                            c["gaps"] += 1
                            c["frames_missed"] += int(round((f.t_us - last) / self.period_us)) - 1
                    start = time.monotonic()
                    self.last_answer = self._tick(f)
                    self.last_t_us, self.last_frame = f.t_us, f
                    link.send(self.last_answer, link.last_sender)
                    self.timing.tick(start, time.monotonic(), arrived)
            self._service_gcs()

    # --- realtime ------------------------------------------------------------------------------------
    def run_realtime(self) -> None:
        link, c = self.link, self.counts
        loop = self.loop = DeadlineLoop(1.0 / self.rate_hz)
        aligned = False
        while not self.stop.stop:
            loop.wait()
            newest = None
            for data in link.drain():
                for f in self._frames(data):
                    if newest is None or f.t_us > newest.t_us:
                        newest = f
            if newest is not None and not aligned:
                # Once: catch the next frame's arrival and put the ticks just after it, as an autopilot runs
                # its loop on its sensor sample. Without this the loop's phase is chance, and a tick that falls
                # just before each frame adds a whole period of latency.
                aligned = True
                data = link.recv(2.0 / self.rate_hz)
                if data is not None:
                    arrival = time.monotonic()
                    loop.align(arrival, ALIGN_AFTER_FRAME_S)
                    for f in self._frames(data):
                        if f.t_us > newest.t_us:
                            newest = f
            if newest is not None and self.last_t_us is not None and newest.t_us < self.last_t_us:
                if newest.t_us > self.last_t_us - RESET_BACK_US:
                    c["late_frames"] += 1                  # overtaken by a newer frame: keep the newer one
                    newest = None
                else:
                    c["resets"] += 1
                    self._reset_brain()
            now = start = time.monotonic()
            if newest is not None and newest.t_us != self.last_t_us:
                # one-way age of the frame at use, above the best case seen: simulated time runs on the
                # simulator's wall clock here, so (now - frame time) minus its running minimum is the delay
                # the link and the loop added beyond the fastest frame (queueing, jitter, the wait for a tick)
                skew = now - newest.t_us / 1e6
                self.best_skew = min(self.best_skew, skew)
                self.frame_latency.append(skew - self.best_skew)
                self.last_t_us, self.last_frame = newest.t_us, newest
                self.sim_addr = link.last_sender
                self.last_new_frame_wall = now           # drained at this tick's start: its age at use is 0..1 tick
            elif self.last_frame is not None:
                c["stale_ticks"] += 1
            if self.last_frame is not None:
                gap = getattr(self.brain, "sensor_gap", None)
                pwm = gap(now - self.last_new_frame_wall) if gap else None
                if pwm is None:
                    link.send(self._tick(self.last_frame, self.last_new_frame_wall), self.sim_addr)
                else:
                    c["failsafe_ticks"] += 1
                    link.send(encode_servo_output(self.codec, self.last_t_us, pwm), self.sim_addr)
                self.timing.tick(start, time.monotonic(), self.last_new_frame_wall)
            self._service_gcs()

    # --- end -----------------------------------------------------------------------------------------
    def summary(self) -> dict:
        wall = time.monotonic() - self.wall0
        out = {"process": "fc", "clock": self.args.clock, "rate_hz": self.rate_hz,
               "controller": self.choice.kind, "preset": self.choice.preset,
               "reference": self.reference.describe() if self.reference else None,
               "system_id": self.codec.system_id, "listen": format_addr(self.link.local),
               "wall_time_s": wall, "last_frame_time_s": (self.last_t_us or 0) / 1e6,
               **self.counts, "bad_data": self.codec.bad_data, "unknown_ids": self.codec.unknown,
               "incomplete_frames": self.assembler.ignored,
               "gcs": self.gcs.describe(), "gcs_counts": dict(self.gcs.counts),
               "gcs_links": self.gcs.link_summary(wall),
               "exit": self.exit_reason}
        self.rx_stats.rejected = self.codec.bad_data + self.codec.unknown + self.counts["rejected_frames"]
        out["link_in"] = self.rx_stats.summary(wall)
        out["loop"] = self.timing.summary()
        if self.frame_latency:
            out["sim_frame_latency_above_best_ms"] = percentiles_ms(self.frame_latency)
        if self.loop is not None:
            out["overruns"] = self.loop.overruns
            out["skipped_ticks"] = self.loop.skipped
            out["tick_lateness_ms"] = percentiles_ms(self.loop.lateness_s)
        return out

    def close(self) -> None:
        self.timing.close()
        self.gcs.close()
        if self.log_dir:
            write_json(self.log_dir / "fc_summary.json", self.summary())
        self.link.close()


def main(argv: list[str] | None = None, prog: str = "python -m firmware_model") -> int:
    args = build_parser(prog).parse_args(argv)
    stop = StopFlag()
    try:
        proc = FcProcess(args, stop)
    except (ConfigError, ReferenceError, ParamError, ValueError, LinkError, OSError) as exc:
        print(f"fc: error: {exc}", file=sys.stderr)
        return 2
    for w in proc.param_warnings:
        print(f"fc: warning: {w}", file=sys.stderr)
    gcs = proc.gcs.describe()
    print(f"fc ready: sim link {format_addr(proc.link.local)}, GCS {gcs}, {args.clock}, {proc.rate_hz:g} Hz, "
          f"{proc.choice.kind} ({proc.choice.preset}), system {proc.codec.system_id}, "
          f"reference {proc.reference.describe() if proc.reference else 'none (motors stopped)'}", flush=True)
    try:
        (proc.run_lockstep if args.clock == "lockstep" else proc.run_realtime)()
        proc.exit_reason = f"signal {stop.signal}"
    except Stopped as exc:
        proc.exit_reason = f"stopped by {exc}"
    finally:
        proc.close()
    c = proc.counts
    print(f"fc done: {c['ticks']} ticks, {c['duplicates']} duplicate frames, {c['gaps']} gaps, "
          f"{c['resets']} resets ({proc.exit_reason})", flush=True)
    return 0
