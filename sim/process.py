"""The simulator process: the vehicle on one end of the sim link (``python -m sim``, ``hexlink sim``).

Lockstep (default): the simulator owns time. Per controller tick it sends one datagram holding the
sensor frame, waits for the SERVO_OUTPUT_RAW (or HIL_ACTUATOR_CONTROLS) that answers that frame, applies
its PWMs, integrates ``substeps`` RK4 steps, then paces to ``--speedup`` x wall clock. A missing answer
is resent (same bytes), then counted as a dropped frame with the last PWMs held.

Every 40th frame's datagram (10 Hz at 400 Hz) also carries the pack's BATTERY_STATUS; the pack (``sim.battery``)
is drawn on once per tick.

Realtime: ticks on absolute wall-clock deadlines; at each it applies the newest answer received,
sends the frame and integrates one tick. A tick later than a whole period is an overrun: the physics
catches up without frames for the ticks missed.

docs/sitl.md has the whole contract.
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from hexlink.link.clock import DeadlineLoop, Pacer, StopFlag, Stopped, freeze_startup_objects, loop_profile
from hexlink.link.config import ConfigError, apply_overrides
from hexlink.link.console import NOTICE, process_logger
from hexlink.link.endpoints import Instance, format_addr, parse_addr, resolve_addr
from hexlink.link.linkstats import LinkStats
from hexlink.link.logs import StateLog, TlogWriter, write_json
from hexlink.link.options import add_options, parse_options
from hexlink.link.rates import Rates, load_rates
from hexlink.link.stats import Histogram, percentiles_ms
from hexlink.link.udp import LinkError, PeerLock, UdpLink
from hexlink.link.wire import (
    ANSWER_KINDS,
    SIM_COMPONENT_ID,
    Codec,
    decode_motor_answer,
    echo_age_us,
    encode_battery_status,
    encode_sensor_frame,
    frame_time_us,
    statustext,
)
from sim.ardupilot_json import run_json
from sim.disturbances import from_options as disturbances_from_options
from sim.noise import NoiseSpec
from sim.options import SimOptions
from sim.params import load_vehicle
from sim.simulator import Simulator

BATTERY_REPORT_HZ = 10.0      # BATTERY_STATUS on the sim link this often (ArduPilot reads its monitor at 10 Hz)
MAX_CATCHUP_S = 5.0           # realtime: physics catches up a stall up to this long; beyond, simulated time pauses
log = logging.getLogger("hexlink.sim")
link_log = logging.getLogger("hexlink.sim.link")


class PeerSilent(RuntimeError):
    """The flight controller stopped answering (or never did)."""


def build_parser(prog: str = "python -m sim") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog,
                                description="hexlink simulator process (the vehicle side of the sim link)")
    add_options(p, SimOptions)
    return p


class SimProcess:
    def __init__(self, args: SimOptions, stop: StopFlag):
        self.args = args
        self.stop = stop
        inst = Instance(args.instance)
        rates = load_rates()
        rates = Rates(args.rate if args.rate is not None else rates.controller_hz,
                      args.physics_substeps if args.physics_substeps is not None else rates.physics_substeps)
        self.rates = rates
        vehicle = apply_overrides(load_vehicle(args.vehicle), list(args.vehicle_set), "vehicle")
        dist = disturbances_from_options(args, vehicle.body.mass_kg, vehicle.body.gravity_mps2)
        noise = NoiseSpec(seed=args.seed) if args.noise else None
        self.sim = Simulator(vehicle, args.plant, rates.physics_dt, dist, noise)
        self.codec = Codec(inst.system_id, SIM_COMPONENT_ID, mavlink2_only=True)
        self.fc_addr = resolve_addr(parse_addr(args.fc) if args.fc else inst.fc_sim_addr)
        bind = parse_addr(args.bind) if args.bind else inst.sim_addr
        self.link = UdpLink(bind, self.fc_addr, what="sim link")
        self.peer = PeerLock(0.0, fixed=self.fc_addr)     # only the controller it sends to is ever read
        self.open_warning = None if bind[0].startswith("127.") else (
            f"the sim link listens on {format_addr(bind)}: only {format_addr(self.fc_addr)} is read, but the link "
            "is not authenticated")
        esc = vehicle.esc
        self.pwm_range = (esc.pwm_min_us, esc.pwm_max_us)
        self.log_dir = Path(args.log_dir) if args.log_dir else None
        self.tlog = TlogWriter(self.log_dir / "sim_link.tlog") if self.log_dir else None
        self.states = StateLog(self.log_dir / "sim_states.f64") if self.log_dir else None
        if self.states:
            self.states.append(self.sim.t, self.sim.euler_state())
        self.counts = dict(frames_sent=0, answers=0, resends=0, dropped_frames=0, late_answers=0,
                           future_answers=0, rejected_answers=0, foreign_messages=0, foreign_datagrams=0,
                           other_messages=0, pwm_timeouts=0, stalls=0)
        self.ticks_paused = 0                 # realtime: ticks not simulated because the process was frozen
        self.last_answer_t = 0.0              # simulation time of the last applied answer
        self.esc_report = None                # (STATUSTEXT, frames left or None) for the flight controller
        self.motors_cut = False
        self.rx_stats = LinkStats("fc->sim")
        self.sent_wall: dict[int, float] = {}
        self.round_trip = Histogram()
        self.linked_at_wall: float | None = None
        self.last_answer_wall = 0.0
        self.peer_lost = False                # lockstep: the controller stopped answering; frames go out unwaited
        self.tick = 0
        self.battery_every = max(1, int(round(rates.controller_hz / BATTERY_REPORT_HZ)))   # ticks
        self.tick_s = 1.0 / rates.controller_hz
        self.wall0 = time.monotonic()
        self.loop: DeadlineLoop | None = None
        self.exit_reason = "running"

    # --- helpers -------------------------------------------------------------------------------------
    def _frame_datagram(self, t_us: int) -> bytes:
        self.sent_wall[t_us & 0xFFFFFFFF] = time.monotonic()
        if len(self.sent_wall) > 4096:
            self.sent_wall.pop(next(iter(self.sent_wall)))
        bufs = encode_sensor_frame(self.codec, t_us, self.sim.sensor_frame())
        if self.tick % self.battery_every == 0:
            bufs.append(self._battery_message())
        if self.esc_report is not None:
            msg, left = self.esc_report
            bufs = [self.codec.pack(msg)] + bufs
            if left is not None:
                self.esc_report = (msg, left - 1) if left > 1 else None
        if self.tlog:
            self.tlog.write_many(bufs)
        self.counts["frames_sent"] += 1
        return b"".join(bufs)

    def _battery_message(self) -> bytes:
        b = self.sim.battery
        return encode_battery_status(self.codec, b.voltage_v, b.current_a, b.consumed_mah, b.energy_j,
                                     b.remaining_pct())

    def _answers(self, data: bytes, sender: tuple[str, int] | None):
        """Valid motor answers in a datagram, counting everything else (and anything not from the controller)."""
        if not self.peer.admits(sender, 0.0):
            self.counts["foreign_datagrams"] += 1
            return
        msgs = self.codec.parse(data)
        self.rx_stats.observe(msgs, len(data))
        if self.tlog:
            self.tlog.write_many([m.get_msgbuf() for m in msgs])
        c = self.counts
        sysid = self.codec.system_id
        for m in msgs:
            if m.get_srcSystem() != sysid:
                c["foreign_messages"] += 1
                continue
            if m.get_type() not in ANSWER_KINDS:
                c["other_messages"] += 1
                continue
            ans = decode_motor_answer(m, *self.pwm_range)
            if ans is None:
                c["rejected_answers"] += 1
                continue
            self.rx_stats.arrival("answer")
            yield ans

    def _linked(self) -> None:
        now = time.monotonic()
        self.last_answer_wall = now
        if self.linked_at_wall is None:
            self.linked_at_wall = now
            log.log(NOTICE, "linked: flight controller answering at %s (system %d) after %.2f s",
                    format_addr(self.fc_addr), self.codec.system_id, now - self.wall0)

    def _motor_signal(self, ans, silent_for_s: float) -> None:
        """Apply an answer; with none for --pwm-timeout, stop the motors as an ESC does on signal loss."""
        if ans is not None:
            self.sim.set_pwm(ans.pwm_us)
            sent = self.sent_wall.get(ans.echo_us & 0xFFFFFFFF)
            if sent is not None:                 # sensor frame out -> the PWMs answering it in force
                self.round_trip.add(time.monotonic() - sent)
            if self.motors_cut:
                self.motors_cut = False
                self._tell_fc(5, "ESC: motor signal back", repeats=20)
                link_log.info("motor answers back at t=%.3f s", self.sim.t)
            return
        if not self.motors_cut and self.linked_at_wall is not None and silent_for_s >= self.args.pwm_timeout:
            self.motors_cut = True
            self.counts["pwm_timeouts"] += 1
            self.sim.set_pwm([self.pwm_range[0]] * 6)
            self._tell_fc(2, "ESC: no motor signal, motors stopped", repeats=None)
            link_log.warning("no motor answer for %.2f s at t=%.3f s: motors stopped (ESC signal loss)",
                             silent_for_s, self.sim.t)

    def _tell_fc(self, severity: int, text: str, repeats: int | None) -> None:
        """Report an ESC state to the flight controller as a STATUSTEXT in the frame datagrams (it passes it on
        to ground stations), as real ESCs report to their autopilot: in every frame while it lasts
        (``repeats`` None) or in the next ``repeats`` frames, so a lossy link still delivers it."""
        self.esc_report = (statustext(severity, text), repeats)

    def _advance_tick(self) -> None:
        sim, states = self.sim, self.states
        if states is None:
            sim.advance(self.rates.physics_substeps)
        else:
            for _ in range(self.rates.physics_substeps):
                sim.advance(1)
                states.append(sim.t, sim.euler_state())
        sim.discharge(self.tick_s)
        self.tick += 1

    def _flush(self) -> None:
        self.stop.check_parent()
        if self.tlog:
            self.tlog.maybe_flush()
        if self.states:
            self.states.maybe_flush()

    def _check_peer(self) -> None:
        now = time.monotonic()
        if self.linked_at_wall is None:
            if now - self.wall0 > self.args.link_timeout:
                raise PeerSilent(f"no answer from the flight controller at {format_addr(self.fc_addr)} within "
                                 f"{self.args.link_timeout:g} s (is it running, on the same --instance/--rate?)")
        elif now - self.last_answer_wall > self.args.peer_timeout:
            raise PeerSilent(f"the flight controller at {format_addr(self.fc_addr)} has not answered for "
                             f"{now - self.last_answer_wall:.1f} s (sim time {self.sim.t:.3f} s)")

    def _total_ticks(self) -> int | None:
        d = self.args.duration
        return None if d is None else int(round(d * self.rates.controller_hz))

    # --- lockstep ------------------------------------------------------------------------------------
    def _exchange(self, t_us: int, datagram: bytes):
        link, args, c = self.link, self.args, self.counts
        link.send(datagram)
        attempts = 0
        # The controller silent for --pwm-timeout of wall clock (dead or frozen): stop waiting for it. Each frame
        # then goes out once and waits a single period, so simulated time runs on about the wall clock, the ESC
        # timeout stops the motors and the vehicle falls as physics says, until answers return.
        lost = self.linked_at_wall is not None and time.monotonic() - self.last_answer_wall > args.pwm_timeout
        if lost and not self.peer_lost:
            self.peer_lost = True
            link_log.warning("the flight controller has not answered for %.2f s: frames go out without waiting "
                             "(t=%.3f s)", time.monotonic() - self.last_answer_wall, self.sim.t)
        wait_s = 1.0 / self.rates.controller_hz if lost else args.answer_timeout
        retries = 0 if lost else args.retries
        deadline = time.monotonic() + wait_s
        while True:
            self.stop.blocking = True
            try:
                data = link.recv(max(0.0, deadline - time.monotonic()))
            finally:
                self.stop.blocking = False
            if data is not None:
                for ans in self._answers(data, link.last_sender):
                    age = echo_age_us(t_us, ans)
                    if age == 0:
                        c["answers"] += 1
                        self._linked()
                        if self.peer_lost:
                            self.peer_lost = False
                            link_log.info("the flight controller answers again at t=%.3f s", self.sim.t)
                        return ans
                    c["late_answers" if age > 0 else "future_answers"] += 1
                if time.monotonic() < deadline:
                    continue
            if self.stop.stop:
                return None
            self._check_peer()
            attempts += 1
            if self.linked_at_wall is not None and attempts > retries:
                c["dropped_frames"] += 1
                return None
            c["resends"] += 1
            link.send(datagram)
            deadline = time.monotonic() + wait_s

    def run_lockstep(self) -> None:
        total = self._total_ticks()
        pacer = Pacer(self.args.speedup)
        rate = self.rates.controller_hz
        sim = self.sim
        while not self.stop.stop and (total is None or self.tick < total):
            t_us = frame_time_us(self.tick, rate)
            ans = self._exchange(t_us, self._frame_datagram(t_us))
            if ans is None and self.stop.stop:
                break          # an answered frame completes its tick, so the logs end on a whole tick
            if ans is not None:
                self.last_answer_t = sim.t
            self._motor_signal(ans, sim.t - self.last_answer_t)
            if self.tick == 0:
                pacer.start(sim.t)
            self._advance_tick()
            pacer.wait(sim.t)
            self._flush()
        self.pace_resyncs = pacer.resyncs

    # --- realtime ------------------------------------------------------------------------------------
    def run_realtime(self) -> None:
        total = self._total_ticks()
        rate = self.rates.controller_hz
        link, c = self.link, self.counts
        loop = self.loop = DeadlineLoop(1.0 / rate)
        newest = applied = None
        max_catchup = int(MAX_CATCHUP_S * rate)
        while not self.stop.stop and (total is None or self.tick < total):
            k = loop.wait() - self.ticks_paused
            if k - self.tick > max_catchup:           # frozen longer than the world may run unobserved: pause
                self.ticks_paused += k - self.tick
                self.counts["stalls"] += 1
                link_log.warning("the simulator was held up for %.1f s: simulated time paused with it",
                                 (k - self.tick) / rate)
                k = self.tick
            while self.tick < k and (total is None or self.tick < total):   # missed ticks: physics catches up
                self._advance_tick()
            for data, sender in link.drain():
                for ans in self._answers(data, sender):
                    if newest is None or echo_age_us(newest.echo_us, ans) <= 0:
                        newest = ans
                    else:
                        c["late_answers"] += 1      # overtaken by a newer answer already applied
                    c["answers"] += 1
                    self._linked()
            fresh = newest is not None and newest is not applied
            self._motor_signal(newest if fresh else None, time.monotonic() - self.last_answer_wall)
            applied = newest
            self._check_peer()
            link.send(self._frame_datagram(frame_time_us(self.tick, rate)))
            self._advance_tick()
            self._flush()
        self.pace_resyncs = 0

    # --- end -----------------------------------------------------------------------------------------
    def summary(self) -> dict:
        wall = time.monotonic() - self.wall0
        out = {
            "process": "sim", "clock": self.args.clock, "speedup": self.args.speedup,
            "rate_hz": self.rates.controller_hz, "physics_substeps": self.rates.physics_substeps,
            "plant": self.args.plant, "system_id": self.codec.system_id,
            "sim_link": {"bind": format_addr(self.link.local), "fc": format_addr(self.fc_addr)},
            "ticks": self.tick, "sim_time_s": self.sim.t, "wall_time_s": wall,
            "real_time_factor": self.sim.t / wall if wall > 0 else None,
            **self.counts, "bad_data": self.codec.bad_data, "unknown_ids": self.codec.unknown,
            "datagrams_in": self.link.datagrams_in, "datagrams_out": self.link.datagrams_out,
            "send_errors": self.link.send_errors, "pace_resyncs": getattr(self, "pace_resyncs", 0),
            "exit": self.exit_reason,
        }
        b = self.sim.battery
        out["battery"] = {"voltage_v": b.voltage_v, "current_a": b.current_a, "consumed_mah": b.consumed_mah,
                          "energy_wh": b.energy_j / 3600.0, "state_of_charge": b.state_of_charge}
        self.rx_stats.rejected = (self.codec.rejected + self.counts["rejected_answers"]
                                  + self.counts["foreign_datagrams"])
        out["link_in"] = self.rx_stats.summary(wall)
        out["frame_to_pwm_ms"] = percentiles_ms(self.round_trip)
        if self.loop is not None:
            out["overruns"] = self.loop.overruns
            out["skipped_ticks"] = self.loop.skipped
            out["tick_lateness_ms"] = percentiles_ms(self.loop.lateness_s)
        if self.states:
            out["state_log"] = {"file": self.states.path.name, "rows": self.states.rows}
        return out

    def close(self) -> None:
        if self.tlog:
            self.tlog.close()
        if self.states:
            self.states.close()
        if self.log_dir:
            write_json(self.log_dir / "sim_summary.json", self.summary())
        self.link.close()


def main(argv: list[str] | None = None, prog: str = "python -m sim") -> int:
    return run(parse_options(SimOptions, build_parser(prog), argv))


def run(opts: SimOptions) -> int:
    """The simulator process with these options; returns its exit code."""
    process_logger("sim", opts.verbose, opts.quiet)
    if opts.protocol == "ardupilot-json":
        return run_json(opts)
    stop = StopFlag()
    try:
        proc = SimProcess(opts, stop)
    except (ConfigError, ValueError, LinkError, OSError) as exc:
        log.error("%s", exc)
        return 2
    if proc.open_warning:
        log.warning("%s", proc.open_warning)
    log.log(NOTICE, "ready: %s -> flight controller %s, %s, %g Hz x %d, plant %s", format_addr(proc.link.local),
            format_addr(proc.fc_addr), opts.clock, proc.rates.controller_hz, proc.rates.physics_substeps, opts.plant)
    rc = 0
    freeze_startup_objects()
    try:
        with loop_profile("sim"):
            (proc.run_lockstep if opts.clock == "lockstep" else proc.run_realtime)()
        proc.exit_reason = f"signal {stop.signal}" if stop.stop else "duration reached"
    except Stopped as exc:
        proc.exit_reason = f"stopped by {exc}"
    except PeerSilent as exc:
        proc.exit_reason = f"error: {exc}"
        log.error("%s", exc)
        rc = 3
    finally:
        proc.close()
    s = proc.summary()
    log.log(NOTICE, "done: %d ticks, %.3f s simulated in %.2f s, %d dropped, %d resent (%s)", s["ticks"],
            s["sim_time_s"], s["wall_time_s"], s["dropped_frames"], s["resends"], proc.exit_reason)
    return rc
