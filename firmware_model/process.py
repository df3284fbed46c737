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
import logging
import time
from pathlib import Path

from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot
from firmware_model.battery import BatteryMonitor
from firmware_model.control.control_law import ControlLaw
from firmware_model.control.controllers import make_controller
from firmware_model.control.gains import load_preset
from firmware_model.flight import ControllerChoice, FlightCore, ScriptedFlight
from firmware_model.gcs.links import LinkSpec, parse_gcs_url
from firmware_model.gcs.server import GcsServer
from firmware_model.gcs.signing import SigningKey
from firmware_model.interface import FlightSoftware
from firmware_model.options import FcOptions
from firmware_model.params import ParamError, controller_kind, gains_from, start_parameters
from firmware_model.raw_frames import RawFrameAssembler
from firmware_model.reference import ReferenceError, parse_reference
from hexlink.link.clock import DeadlineLoop, StopFlag, Stopped, freeze_startup_objects, loop_profile
from hexlink.link.config import ConfigError, apply_overrides
from hexlink.link.console import NOTICE, process_logger
from hexlink.link.endpoints import Instance, format_addr, parse_addr
from hexlink.link.linkstats import LinkStats
from hexlink.link.logs import ESTIMATE_LOG, StateLog, close_aside, write_json
from hexlink.link.looptiming import LoopTiming
from hexlink.link.options import add_options, parse_options
from hexlink.link.rates import load_rates
from hexlink.link.stats import Histogram, percentiles_ms
from hexlink.link.udp import LinkError, PeerLock, UdpLink
from hexlink.link.wire import (
    FC_COMPONENT_ID,
    Codec,
    FrameAssembler,
    decode_battery_status,
    encode_servo_output,
    frame_is_believable,
)

RESET_BACK_US = 1_000_000   # a frame more than 1 s older than the last one is a simulator reset; less is just late
IDLE_WAKE_S = 0.02            # lockstep: wake this often without frames (ground stations, stop signals)
ALIGN_AFTER_FRAME_S = 0.0005  # realtime: ticks fall this long after the sensor frames arrive
GCS_MARGIN_S = 0.0005        # realtime: ground-station work stops this long before the next tick is due
PEER_RELEASE_S = 2.0          # the simulator silent this long: the next sender of a valid frame is the simulator
log = logging.getLogger("hexlink.fc")
link_log = logging.getLogger("hexlink.fc.link")


def build_parser(prog: str = "python -m firmware_model") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="hexlink flight-controller process")
    add_options(p, FcOptions)
    return p


def mission_file(opts: FcOptions) -> Path | None:
    """--mission-file, or FILE.plans.json beside --params-save FILE.parm (the vehicle's store), or none."""
    if opts.mission_file:
        return Path(opts.mission_file)
    if opts.params_save:
        return Path(opts.params_save).with_suffix(".plans.json")
    return None


def signing_key(opts: FcOptions) -> SigningKey | None:
    if opts.signing_passphrase is not None:
        return SigningKey.from_passphrase(opts.signing_passphrase)
    if opts.signing_key_file is not None:
        return SigningKey.from_file(opts.signing_key_file)
    return None


class FcProcess:
    def __init__(self, args: FcOptions, stop: StopFlag):
        self.args = args
        self.stop = stop
        inst = Instance(args.instance)
        rate = args.rate if args.rate is not None else load_rates().controller_hz
        self.rate_hz = rate
        self.period_us = 1e6 / rate
        self.model = apply_overrides(load_fc_airframe(args.airframe), list(args.airframe_set), "airframe")
        ff = args.feedforward
        self.choice = ControllerChoice(args.controller, args.preset, ff, args.ideal_actuator)
        self.reference = parse_reference(args.reference) if args.reference else None
        self.preset = load_preset(args.preset)
        self.params, self.param_warnings, self.flies = start_parameters(args, self.preset, rate, inst.system_id)
        if args.params_save:
            self.params.path = Path(args.params_save)
            self.params.save(self.params.path)
        self.flight: FlightSoftware = self._new_flight()
        self.codec = Codec(inst.system_id, FC_COMPONENT_ID, mavlink2_only=True)
        listen = parse_addr(args.listen) if args.listen else inst.fc_sim_addr
        self.link = UdpLink(listen, what="sim link")
        self.link.spin = args.spin_wait()
        self.peer = PeerLock(PEER_RELEASE_S)
        self.log_dir = Path(args.log_dir) if args.log_dir else None
        specs = [parse_gcs_url(u) for u in args.gcs if u.lower() != "none"]
        if not any(u.lower() == "none" for u in args.gcs):
            specs = [LinkSpec("udpout", inst.gcs_udp_addr), LinkSpec("tcpin", inst.gcs_tcp_addr)] + specs
        esc = self.model.esc
        self.signing = signing_key(args)
        self.open_warnings = [f"GCS link {s.label} is open beyond this machine without signing: anyone there can "
                              f"command the vehicle (--signing-passphrase)" for s in specs
                              if not s.addr[0].startswith("127.") and self.signing is None]
        if not listen[0].startswith("127."):
            self.open_warnings.append(f"the sim link listens on {format_addr(listen)}: any program that reaches it "
                                      "before the simulator can feed it frames")
        try:
            self.gcs = GcsServer(specs, self.flight, self.params, self.model.home, inst.system_id,
                                 (esc.pwm_min_us, esc.pwm_max_us), self.log_dir, self._link_stats, self._live_values,
                                 signing=self.signing, mission_file=mission_file(args))
        except LinkError:
            self.link.close()
            raise
        self.assembler = self._new_assembler()
        self.rx_stats = LinkStats("sim->fc")
        self._unobserved: list[tuple[list, int]] = []
        self.hardware_text = ""
        self.frame_latency = Histogram()
        self.best_skew = float("inf")
        self.timing = LoopTiming(1.0 / rate, self.log_dir / "fc_loop.f64" if self.log_dir else None)
        # --sensors raw: the frame each tick flew on, the estimator's (beside the simulator's truth in `hexlink report`)
        self.estimates = StateLog(self.log_dir / ESTIMATE_LOG) if self.log_dir and args.sensors == "raw" else None
        self.counts = dict(frames=0, ticks=0, duplicates=0, gaps=0, frames_missed=0, resets=0,
                           rejected_frames=0, foreign_messages=0, foreign_datagrams=0, stale_ticks=0,
                           failsafe_ticks=0, late_frames=0, battery_reports=0, rejected_battery=0)
        self.last_new_frame_wall = time.monotonic()
        self.sim_silent = False
        self.last_t_us: int | None = None
        self.last_frame = None
        self.last_answer: bytes | None = None
        self.loop: DeadlineLoop | None = None
        self.wall0 = time.monotonic()
        self.exit_reason = "running"
        self.loop_cpu_s = 0.0                 # CPU time [s] of the loop (start-up left out)

    def _new_flight(self) -> FlightSoftware:
        """The scripted flight (--reference) or the autopilot, with the gains of the parameters; a plug-in
        controller (--controller package.module:Class) is imported and built here, or refused (PluginError)."""
        smc, pid = gains_from(self.params, self.preset.smc, self.preset.pid)
        kind = self.choice.kind if self.choice.plugin else controller_kind(self.params)
        if self.reference is not None:
            law = ControlLaw(make_controller(kind, smc, pid, self.model), self.model,
                             ideal_actuator=self.choice.ideal_actuator)
            return ScriptedFlight(FlightCore(law, self.rate_hz, self.reference), battery=BatteryMonitor(self.params))
        plugin = make_controller(kind, smc, pid, self.model) if self.choice.plugin else None
        return Autopilot(self.model, self.preset.smc, self.preset.pid, self.params, self.rate_hz, plugin=plugin)

    def _live_values(self) -> dict[str, float]:
        """For the ground station, once a second: loop timing p99s [ms] and the sim-link loss [%]."""
        return {**self.timing.live(), "SIM_LOSS": 100.0 * self.rx_stats.loss_fraction(),
                "LOOP_OVR": float(self.timing.overruns)}

    def _link_stats(self) -> tuple[float, int]:
        """SYS_STATUS drop rate and error count: sim-link messages lost (sequence gaps) and rejected."""
        return (self.rx_stats.loss_fraction(), self._rejected())

    def _rejected(self) -> int:
        c = self.counts
        return (c["rejected_frames"] + c["foreign_datagrams"] + self.codec.rejected + self.assembler.ignored
                + getattr(self.assembler, "rejected", 0))

    def _frames(self, data: bytes, sender: tuple[str, int], now: float) -> list:
        """The valid sensor frames in one datagram; anything else, and anyone but the peer, counted and dropped."""
        c = self.counts
        if not self.peer.admits(sender, now):
            c["foreign_datagrams"] += 1
            return []
        msgs = self.codec.parse(data)
        self._unobserved.append((msgs, len(data)))      # counted after the answer has gone (_service_gcs)
        sysid = self.codec.system_id
        own = []
        for m in msgs:
            if m.get_srcSystem() != sysid:
                c["foreign_messages"] += 1
            else:
                own.append(m)
        frames, others = self.assembler.feed(own)
        good = []
        for f in frames:
            if not frame_is_believable(f.frame):
                c["rejected_frames"] += 1
                continue
            c["frames"] += 1
            self.rx_stats.arrival("frame")
            good.append(f)
        if not good:
            return good
        last = self.last_t_us
        if last is not None and good[0].t_us < last and (sender != self.peer.peer
                                                          or now - self.peer.last_heard > self.peer.release_s):
            # A new simulator (after the old one fell silent, or from a new address) runs its own clock: time back by
            # any amount is its start, not a late copy of the old one's frames.
            self._simulator_reset(last, good[0].t_us)
        self.peer.heard(sender, now)                     # a valid frame: this is the simulator
        for m in others:
            kind = m.get_type()
            if kind == "STATUSTEXT":                     # the simulator's hardware reporting (an ESC fault)
                text = m.text if isinstance(m.text, str) else m.text.decode("ascii", "replace")
                if text != self.hardware_text:           # repeated while it lasts: pass each change on once
                    self.hardware_text = text
                    self.flight.hardware_fault(m.severity, text)
            elif kind == "BATTERY_STATUS":               # the pack's monitor, every few frames
                report = decode_battery_status(m)
                if report is None:
                    c["rejected_battery"] += 1
                else:
                    c["battery_reports"] += 1
                    self.flight.battery_report(good[-1].t_us, report)
        return good

    def _new_assembler(self) -> FrameAssembler | RawFrameAssembler:
        """The sensor frames' source: the state link's frames, or (``--sensors raw``) the estimator's, which the
        autopilot then asks for its health."""
        if self.args.sensors != "raw":
            return FrameAssembler()
        assembler = RawFrameAssembler.from_params(self.params.get, self.model.home)
        if isinstance(self.flight, Autopilot):
            self.flight.use_estimator(assembler.estimator)
        return assembler

    def _simulator_reset(self, last_us: int, t_us: int) -> None:
        """Simulation time went back: a new simulator run. The controller starts afresh; the next frame is new."""
        self.counts["resets"] += 1
        link_log.warning("simulation time went back from %d to %d us: controller reset", last_us, t_us)
        self.flight.simulator_reset()
        if self.args.sensors == "raw":
            self.assembler = self._new_assembler()              # the estimator starts again too
            if self.estimates is not None:                      # the run before's log kept aside, as the
                self.estimates = StateLog(close_aside(self.estimates, self.counts["resets"]))   # simulator's
        self.last_t_us = None

    def _tick(self, f, received_wall: float | None = None) -> bytes:
        pwm = self.flight.step(f.t_us, f.frame, received_wall)
        self.counts["ticks"] += 1
        if self.estimates is not None:
            self.estimates.append(f.t_us / 1e6, f.frame)
            self.estimates.maybe_flush()
        return encode_servo_output(self.codec, f.t_us, pwm)

    def _service_gcs(self, until: float | None = None) -> None:
        """Between ticks: the launcher and simulator watchdogs, then ground-station work (in realtime only until
        ``until``, shortly before the next tick)."""
        self._observe_received()
        self.stop.check_parent()
        self._watch_sim_link(time.monotonic())
        self.gcs.service(until=until)

    def _watch_sim_link(self, now: float) -> None:
        """A simulator silent for HX_SIM_TIMEOUT (dead, frozen, cut off) is reported to ground stations once, and
        so is its return. In lockstep, where no tick runs without a frame, the sensor failsafe is applied from
        here; in realtime the loop applies it itself."""
        if self.last_frame is None:
            return
        age = now - self.last_new_frame_wall
        lost = age > self.params.get("HX_SIM_TIMEOUT")
        if lost and not self.sim_silent:
            self.sim_silent = True
            self.flight.notify(2, f"Sim link: no sensor frames for {age:.1f} s")
            link_log.warning("no sensor frames for %.1f s", age)
        elif not lost and self.sim_silent:
            self.sim_silent = False
            self.flight.notify(5, "Sim link: sensor frames back")
            link_log.info("sensor frames back")
        if lost and self.args.clock == "lockstep":
            self.flight.sensor_gap(age)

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
                for f in self._frames(data, link.last_sender, arrived):
                    last = self.last_t_us
                    if last is not None:
                        if f.t_us == last:
                            c["duplicates"] += 1
                            link.send(self.last_answer, self.peer.peer)
                            continue
                        if last - RESET_BACK_US < f.t_us < last:
                            c["late_frames"] += 1          # a delayed copy of an answered frame: ignore it
                            continue
                        if f.t_us < last:
                            self._simulator_reset(last, f.t_us)
                        elif f.t_us - last > 1.5 * self.period_us:
                            c["gaps"] += 1
                            c["frames_missed"] += int(round((f.t_us - last) / self.period_us)) - 1
                    start = self.last_new_frame_wall = time.monotonic()
                    self.last_answer = self._tick(f)
                    self.last_t_us, self.last_frame = f.t_us, f
                    link.send(self.last_answer, self.peer.peer)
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
            drained = time.monotonic()
            for data, sender in link.drain():
                for f in self._frames(data, sender, drained):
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
                    for f in self._frames(data, link.last_sender, arrival):
                        if f.t_us > newest.t_us:
                            newest = f
            if newest is not None and self.last_t_us is not None and newest.t_us < self.last_t_us:
                if newest.t_us > self.last_t_us - RESET_BACK_US:
                    c["late_frames"] += 1                  # overtaken by a newer frame: keep the newer one
                    newest = None
                else:
                    self._simulator_reset(self.last_t_us, newest.t_us)
            now = start = time.monotonic()
            if newest is not None and newest.t_us != self.last_t_us:
                # one-way age of the frame at use, above the best case seen: simulated time runs on the
                # simulator's wall clock here, so (now - frame time) minus its running minimum is the delay
                # the link and the loop added beyond the fastest frame (queueing, jitter, the wait for a tick)
                skew = now - newest.t_us / 1e6
                self.best_skew = min(self.best_skew, skew)
                self.frame_latency.add(skew - self.best_skew)
                self.last_t_us, self.last_frame = newest.t_us, newest
                self.last_new_frame_wall = now           # drained at this tick's start: its age at use is 0..1 tick
            elif self.last_frame is not None:
                c["stale_ticks"] += 1
            if self.last_frame is not None:
                pwm = self.flight.sensor_gap(now - self.last_new_frame_wall)
                if pwm is None:
                    link.send(self._tick(self.last_frame, self.last_new_frame_wall), self.peer.peer)
                else:
                    c["failsafe_ticks"] += 1
                    link.send(encode_servo_output(self.codec, self.last_t_us, pwm), self.peer.peer)
                self.timing.tick(start, time.monotonic(), self.last_new_frame_wall)
            self._service_gcs(until=loop.next_deadline() - GCS_MARGIN_S)

    # --- end -----------------------------------------------------------------------------------------
    def _observe_received(self) -> None:
        """The receive statistics of the datagrams since the last call: counted after the answer has gone, they keep
        off the path from a frame to its answer."""
        for msgs, nbytes in self._unobserved:
            self.rx_stats.observe(msgs, nbytes)
        self._unobserved.clear()

    def summary(self) -> dict:
        self._observe_received()
        wall = time.monotonic() - self.wall0
        out = {"process": "fc", "clock": self.args.clock, "rate_hz": self.rate_hz,
               "controller": self.choice.kind, "preset": self.choice.preset,
               "reference": self.reference.describe() if self.reference else None,
               "system_id": self.codec.system_id, "listen": format_addr(self.link.local),
               "wall_time_s": wall, "last_frame_time_s": (self.last_t_us or 0) / 1e6,
               **self.counts, "bad_data": self.codec.bad_data, "unknown_ids": self.codec.unknown,
               "mavlink1_rejected": self.codec.mavlink1, "incomplete_frames": self.assembler.ignored,
               "sensors": self.args.sensors,
               **({"rejected_sensor_messages": self.assembler.rejected, "sensor_readings": self.assembler.readings}
                  if self.args.sensors == "raw" else {}),
               "sim_peer": format_addr(self.peer.peer) if self.peer.peer else None,
               "sim_peer_changes": self.peer.changes,
               "gcs": self.gcs.describe(), "gcs_counts": dict(self.gcs.counts),
               "gcs_links": self.gcs.link_summary(wall),
               "crashes": self.flight.crashes, "loop_cpu_s": self.loop_cpu_s,
               "exit": self.exit_reason}
        self.rx_stats.rejected = self._rejected()
        out["link_in"] = self.rx_stats.summary(wall)
        out["loop"] = self.timing.summary()
        if self.link.spin is not None:
            out["spin_wait"] = self.link.spin.summary()
        if self.frame_latency:
            out["sim_frame_latency_above_best_ms"] = percentiles_ms(self.frame_latency)
        if self.loop is not None:
            out["overruns"] = self.loop.overruns
            out["skipped_ticks"] = self.loop.skipped
            out["tick_lateness_ms"] = percentiles_ms(self.loop.lateness_s)
        return out

    def close(self) -> None:
        self.timing.close()
        if self.estimates is not None:
            self.estimates.close()
        self.gcs.close()
        if self.log_dir:
            write_json(self.log_dir / "fc_summary.json", self.summary())
        self.link.close()


def main(argv: list[str] | None = None, prog: str = "python -m firmware_model") -> int:
    return run(parse_options(FcOptions, build_parser(prog), argv))


def run(opts: FcOptions) -> int:
    """The flight-controller process with these options; returns its exit code."""
    process_logger("fc", opts.verbose, opts.quiet)
    stop = StopFlag()
    try:
        proc = FcProcess(opts, stop)
    except (ConfigError, ReferenceError, ParamError, ValueError, LinkError, OSError) as exc:
        log.error("%s", exc)
        return 2
    for w in proc.param_warnings + proc.open_warnings + proc.gcs.mission.warnings:
        log.warning("%s", w)
    log.log(NOTICE, "ready: sim link %s, GCS %s, %s, %g Hz, %s, system %d, reference %s, signing %s",
            format_addr(proc.link.local), proc.gcs.describe(), opts.clock, proc.rate_hz, proc.flies,
            proc.codec.system_id,
            proc.reference.describe() if proc.reference else "none (motors stopped)",
            "on" if proc.signing else "off")
    freeze_startup_objects()
    cpu0 = time.process_time()
    try:
        with loop_profile("fc"):
            (proc.run_lockstep if opts.clock == "lockstep" else proc.run_realtime)()
        proc.exit_reason = f"signal {stop.signal}"
    except Stopped as exc:
        proc.exit_reason = f"stopped by {exc}"
    finally:
        proc.loop_cpu_s = time.process_time() - cpu0
        proc.close()
    c = proc.counts
    log.log(NOTICE, "done: %d ticks, %d duplicate frames, %d gaps, %d resets (%s); loop CPU %.3f s", c["ticks"],
            c["duplicates"], c["gaps"], c["resets"], proc.exit_reason, proc.loop_cpu_s)
    return 0
