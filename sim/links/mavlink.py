"""hexlink's own sim link (``--protocol mavlink``, the default): MAVLink 2 over UDP to hexlink's flight controller.

Lockstep (``--clock lockstep``, the default): the simulator owns time. Per controller tick it sends one datagram
holding the sensor frame, waits for the SERVO_OUTPUT_RAW (or HIL_ACTUATOR_CONTROLS) that answers that frame,
applies its PWMs, integrates ``substeps`` RK4 steps, then paces to ``--speedup`` x wall clock. A missing answer
is resent (same bytes), then counted as a dropped frame with the last PWMs held. An answer to another frame
(older: late, newer: future) is counted and never applied.

Every 40th frame's datagram (10 Hz at 400 Hz) also carries the pack's BATTERY_STATUS; the pack (``sim.battery``)
is drawn on once per tick.

What does not decide the next frame (the receive statistics, the .tlog, the round-trip times, the battery's draw)
is done after that frame has gone out, while the controller computes its answer (``_settle``): in lockstep the two
processes wait on each other, so only the work between an answer's arrival and the next frame's send sets the
tick rate.

Realtime (``--clock realtime``): ticks on absolute wall-clock deadlines; at each it applies the newest answer
received, sends the frame and integrates one tick. A tick later than a whole period is an overrun: the physics
catches up without frames for the ticks missed.

docs/sitl.md has the whole contract.
"""

from __future__ import annotations

import logging
import time

from hexlink.link.clock import DeadlineLoop, Pacer
from hexlink.link.endpoints import Instance, format_addr, parse_addr, resolve_addr
from hexlink.link.linkstats import LinkStats
from hexlink.link.logs import StateLog, TlogWriter
from hexlink.link.resend import ResendTimer
from hexlink.link.stats import Histogram, percentiles_ms
from hexlink.link.udp import PeerLock, UdpLink
from hexlink.link.wire import (
    ANSWER_KINDS,
    SIM_COMPONENT_ID,
    Codec,
    MotorAnswer,
    decode_motor_answer,
    echo_age_us,
    encode_battery_status,
    encode_sensor_frame,
    frame_time_us,
    statustext,
)
from sim.links.raw_sensors import RawSensors
from sim.serve import Session, SummaryParts, tick_rates

BATTERY_REPORT_HZ = 10.0      # BATTERY_STATUS on the sim link this often (ArduPilot reads its monitor at 10 Hz)
MAX_CATCHUP_S = 5.0           # realtime: physics catches up a stall up to this long; beyond, simulated time pauses
SENT = -1                     # in _unsettled: a frame's buffers that went out (else a datagram's length in)
log = logging.getLogger("hexlink.sim")
link_log = logging.getLogger("hexlink.sim.link")


class MavlinkLink:
    """The vehicle on hexlink's sim link, in either clock (``sim.serve.PhysicsLink``)."""

    flush_every = 1

    def __init__(self, session: Session):
        self.session = session
        self.args = args = session.opts
        self.stop = session.stop
        inst = Instance(args.instance)
        self.rates = rates = tick_rates(args)
        self.sim = session.vehicle.simulator(rates.physics_dt)
        vehicle = session.vehicle.params
        self.codec = Codec(inst.system_id, SIM_COMPONENT_ID, mavlink2_only=True)
        self.fc_addr = resolve_addr(parse_addr(args.fc) if args.fc else inst.fc_sim_addr)
        bind = parse_addr(args.bind) if args.bind else inst.sim_addr
        self.link = UdpLink(bind, self.fc_addr, what="sim link")
        self.link.spin = args.spin_wait()
        self.peer = PeerLock(0.0, fixed=self.fc_addr)     # only the controller it sends to is ever read
        esc = vehicle.esc
        self.pwm_range = (esc.pwm_min_us, esc.pwm_max_us)
        tlog = session.log_path("sim_link.tlog")
        self.tlog = TlogWriter(tlog) if tlog else None
        self.states = StateLog(session.state_log_path) if session.state_log_path else None
        if self.states:
            self.states.append(self.sim.t, self.sim.euler_state())
        self.raw = RawSensors(vehicle, session.vehicle.sensor_faults) if args.sensors == "raw" else None
        if self.raw is not None:
            self.raw.observe(self.sim, self.sim.velocity(), rates.physics_dt)     # the sensors at t = 0
        self.counts = dict(frames_sent=0, answers=0, resends=0, link_attempts=0, dropped_frames=0, late_answers=0,
                           future_answers=0, rejected_answers=0, foreign_messages=0, foreign_datagrams=0,
                           other_messages=0, pwm_timeouts=0, stalls=0)
        self.ticks_paused = 0                 # realtime: ticks not simulated because the process was frozen
        self.last_answer_t = 0.0              # simulation time of the last applied answer
        self.esc_report = None                # (STATUSTEXT, frames left or None) for the flight controller
        self.motors_cut = False
        self.rx_stats = LinkStats("fc->sim")
        self._unsettled: list = []            # (messages, bytes) received and (buffers, SENT) sent: for _settle
        self._unlogged: list = []             # (t, state) of the physics steps the state log has yet to take
        self._round_trip_start: float | None = None
        self.sent_wall: dict[int, float] = {}
        self.round_trip = Histogram()
        self.peer_lost = False                # lockstep: the controller stopped answering; frames go out unwaited
        self.resend = ResendTimer(args.answer_timeout, args.answer_timeout_min, args.retries)
        self.ticks = 0
        self.rate = rates.controller_hz
        self.battery_every = max(1, int(round(rates.controller_hz / BATTERY_REPORT_HZ)))   # ticks
        self.tick_s = 1.0 / rates.controller_hz
        self.max_catchup = int(MAX_CATCHUP_S * rates.controller_hz)
        d = args.duration
        self.total = None if d is None else int(round(d * rates.controller_hz))
        self.lockstep = args.clock == "lockstep"
        self.pacer = Pacer(args.speedup)
        self.loop: DeadlineLoop | None = None
        self.newest: MotorAnswer | None = None        # realtime: the newest answer received, and the one applied
        self.applied: MotorAnswer | None = None
        if not bind[0].startswith("127."):
            log.warning("the sim link listens on %s: only %s is read, but the link is not authenticated",
                        format_addr(bind), format_addr(self.fc_addr))

    # --- what the serve loop asks ----------------------------------------------------------------------------
    def ready(self) -> str:
        return (f"{format_addr(self.link.local)} -> flight controller {format_addr(self.fc_addr)}, "
                f"{self.args.clock}, {self.rates.controller_hz:g} Hz x {self.rates.physics_substeps}, "
                f"plant {self.args.plant}"
                + (f" ({self._step_kind()} step)" if self.args.plant == "rigid_body" else ""))

    def _step_kind(self) -> str:
        return "compiled" if self.session.vehicle.compiled else "plain"

    def start(self) -> None:
        if not self.lockstep:
            self.loop = DeadlineLoop(1.0 / self.rate)

    def step(self) -> bool:
        return self._step_lockstep() if self.lockstep else self._step_realtime()

    def finished(self) -> bool:
        return self.total is not None and self.ticks >= self.total

    def linked(self, after_s: float) -> str:
        return (f"flight controller answering at {format_addr(self.fc_addr)} (system {self.codec.system_id}) "
                f"after {after_s:.2f} s")

    def never_heard(self, timeout_s: float) -> str:
        return (f"no answer from the flight controller at {format_addr(self.fc_addr)} within {timeout_s:g} s "
                "(is it running, on the same --instance/--rate?)")

    def fell_silent(self, silent_s: float) -> str:
        return f"the flight controller at {format_addr(self.fc_addr)} has not answered for {silent_s:.1f} s"

    def done(self) -> str:
        return f"{self.counts['dropped_frames']} dropped, {self.counts['resends']} resent"

    # --- helpers -------------------------------------------------------------------------------------------
    def _frame_datagram(self, t_us: int) -> bytes:
        self.sent_wall[t_us & 0xFFFFFFFF] = time.monotonic()
        if self.raw is None:
            bufs = encode_sensor_frame(self.codec, t_us, self.sim.sensor_frame())
        else:
            bufs = self.raw.frame(self.codec, t_us)
        if self.ticks % self.battery_every == 0:
            bufs.append(self._battery_message())
        if self.esc_report is not None:
            msg, left = self.esc_report
            bufs = [self.codec.pack(msg)] + bufs
            if left is not None:
                self.esc_report = (msg, left - 1) if left > 1 else None
        if self.tlog:
            self._unsettled.append((bufs, SENT))
        self.counts["frames_sent"] += 1
        return b"".join(bufs)

    def _settle(self) -> None:
        """The bookkeeping of what came in and went out since the last call, in the order it happened: the receive
        statistics, the .tlog, the state log, the battery's draw, the round-trip times, the send times kept (after
        a frame has gone out)."""
        for item, nbytes in self._unsettled:
            if nbytes != SENT:
                self.rx_stats.observe(item, nbytes)
                if self.tlog:
                    self.tlog.write_many([m.get_msgbuf() for m in item])
            else:
                self.tlog.write_many(item)
        self._unsettled.clear()
        if self._unlogged:
            states, euler_state = self.states, self.sim.plant.euler_state
            for t, x in self._unlogged:
                states.append(t, euler_state(x))
            self._unlogged.clear()
        self.sim.draw_pending()
        if self._round_trip_start is not None:
            self.round_trip.add(self._round_trip_end - self._round_trip_start)
            self._round_trip_start = None
        if len(self.sent_wall) > 4096:
            self.sent_wall.pop(next(iter(self.sent_wall)))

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
        self._unsettled.append((msgs, len(data)))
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

    def _motor_signal(self, ans, silent_for_s: float) -> None:
        """Apply an answer; with none for --pwm-timeout, stop the motors as an ESC does on signal loss."""
        if ans is not None:
            self.sim.set_pwm(ans.pwm_us)
            sent = self.sent_wall.get(ans.echo_us & 0xFFFFFFFF)
            if sent is not None:                 # sensor frame out -> the PWMs answering it in force
                self._round_trip_start, self._round_trip_end = sent, time.monotonic()
            if self.motors_cut:
                self.motors_cut = False
                self._tell_fc(5, "ESC: motor signal back", repeats=20)
                link_log.info("motor answers back at t=%.3f s", self.sim.t)
            return
        if not self.motors_cut and self.session.linked_at is not None and silent_for_s >= self.args.pwm_timeout:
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
        sim, states, raw = self.sim, self.states, self.raw
        if states is None and raw is None:
            sim.advance(self.rates.physics_substeps)
        else:
            for _ in range(self.rates.physics_substeps):
                v0 = sim.velocity() if raw is not None else None
                sim.advance(1)
                if raw is not None:
                    raw.observe(sim, v0, sim.dt)
                if states is not None:
                    self._unlogged.append((sim.t, sim.x))     # logged by _settle, after the frame has gone
        sim.discharge(self.tick_s)
        self.ticks += 1

    # --- lockstep ------------------------------------------------------------------------------------------
    def _exchange(self, t_us: int, datagram: bytes):
        link, args, c, session = self.link, self.args, self.counts, self.session
        sent = time.monotonic()
        link.send(datagram)
        self._settle()
        attempts = 0
        # The controller silent for --pwm-timeout of wall clock (dead or frozen): stop waiting for it. Each frame
        # then goes out once and waits a single period, so simulated time runs on about the wall clock, the ESC
        # timeout stops the motors and the vehicle falls as physics says, until answers return.
        linked = session.linked_at is not None          # until an answer to this frame comes, which returns
        lost = linked and time.monotonic() - session.last_heard > args.pwm_timeout
        if lost and not self.peer_lost:
            self.peer_lost = True
            link_log.warning("the flight controller has not answered for %.2f s: frames go out without waiting "
                             "(t=%.3f s)", time.monotonic() - session.last_heard, self.sim.t)
        retries = 0 if lost else args.retries
        deadline = sent + (self.tick_s if lost else self.resend.wait_s(0, linked))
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
                        now = time.monotonic()
                        session.heard(now)
                        if attempts == 0:
                            self.resend.observe(now - sent)
                        if self.peer_lost:
                            self.peer_lost = False
                            link_log.info("the flight controller answers again at t=%.3f s", self.sim.t)
                        return ans
                    c["late_answers" if age > 0 else "future_answers"] += 1
                if time.monotonic() < deadline:
                    continue
            if self.stop.stop:
                return None
            session.check_peer()
            attempts += 1
            if linked and attempts > retries:
                c["dropped_frames"] += 1
                return None
            # before the controller first answers, a resend is the wait for it to come up, not a lost frame
            c["resends" if linked else "link_attempts"] += 1
            link.send(datagram)
            self._settle()
            deadline = time.monotonic() + (self.tick_s if lost else self.resend.wait_s(attempts, linked))

    def _step_lockstep(self) -> bool:
        sim = self.sim
        t_us = frame_time_us(self.ticks, self.rate)
        ans = self._exchange(t_us, self._frame_datagram(t_us))
        if ans is None and self.stop.stop:
            return True        # an answered frame completes its tick, so the logs end on a whole tick
        if ans is not None:
            self.last_answer_t = sim.t
        self._motor_signal(ans, sim.t - self.last_answer_t)
        if self.ticks == 0:
            self.pacer.start(sim.t)
        self._advance_tick()
        self.pacer.wait(sim.t)
        return True

    # --- realtime ------------------------------------------------------------------------------------------
    def _step_realtime(self) -> bool:
        total, rate, link, c = self.total, self.rate, self.link, self.counts
        k = self.loop.wait() - self.ticks_paused
        if k - self.ticks > self.max_catchup:     # frozen longer than the world may run unobserved: pause
            self.ticks_paused += k - self.ticks
            c["stalls"] += 1
            link_log.warning("the simulator was held up for %.1f s: simulated time paused with it",
                             (k - self.ticks) / rate)
            k = self.ticks
        while self.ticks < k and (total is None or self.ticks < total):   # missed ticks: physics catches up
            self._advance_tick()
        newest = self.newest
        for data, sender in link.drain():
            for ans in self._answers(data, sender):
                if newest is None or echo_age_us(newest.echo_us, ans) <= 0:
                    newest = ans
                else:
                    c["late_answers"] += 1      # overtaken by a newer answer already applied
                c["answers"] += 1
                self.session.heard(time.monotonic())
        fresh = newest is not None and newest is not self.applied
        self._motor_signal(newest if fresh else None, time.monotonic() - self.session.last_heard)
        self.newest = self.applied = newest
        self.session.check_peer()
        link.send(self._frame_datagram(frame_time_us(self.ticks, rate)))
        self._settle()
        self._advance_tick()
        return True

    # --- end -----------------------------------------------------------------------------------------------
    def summary(self, wall_s: float) -> SummaryParts:
        self._settle()
        args, c = self.args, self.counts
        head = {"clock": args.clock, "speedup": args.speedup, "rate_hz": self.rates.controller_hz,
                "physics_substeps": self.rates.physics_substeps, "plant": args.plant,
                "physics_step": self._step_kind() if args.plant == "rigid_body" else None,
                "system_id": self.codec.system_id,
                "sim_link": {"bind": format_addr(self.link.local), "fc": format_addr(self.fc_addr)}}
        if self.raw is not None:
            head["sensors"] = "raw"
            c = {**c, **self.raw.sent}
        counts = {**c, "bad_data": self.codec.bad_data, "unknown_ids": self.codec.unknown,
                  "datagrams_in": self.link.datagrams_in, "datagrams_out": self.link.datagrams_out,
                  "send_errors": self.link.send_errors, "pace_resyncs": self.pacer.resyncs}
        b = self.sim.battery
        tail = {"battery": {"voltage_v": b.voltage_v, "current_a": b.current_a, "consumed_mah": b.consumed_mah,
                            "energy_wh": b.energy_j / 3600.0, "state_of_charge": b.state_of_charge}}
        self.rx_stats.rejected = self.codec.rejected + c["rejected_answers"] + c["foreign_datagrams"]
        tail["link_in"] = self.rx_stats.summary(wall_s)
        tail["frame_to_pwm_ms"] = percentiles_ms(self.round_trip)
        if self.lockstep:
            tail["resend_wait"] = self.resend.summary()
            tail["spin_wait"] = self.link.spin.summary()
        if self.loop is not None:
            tail["overruns"] = self.loop.overruns
            tail["skipped_ticks"] = self.loop.skipped
            tail["tick_lateness_ms"] = percentiles_ms(self.loop.lateness_s)
        return SummaryParts(head, counts, tail)

    def flush(self) -> None:
        if self.tlog:
            self.tlog.maybe_flush()

    def close(self) -> None:
        self._settle()
        if self.tlog:
            self.tlog.close()
        if self.states:
            self.states.close()
        self.link.close()
