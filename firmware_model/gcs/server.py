"""The flight controller towards ground stations: streams, commands, parameters, over the links of
``firmware_model.gcs.links``.

The vehicle presents as ArduCopter (docs/autopilot.md): HEARTBEAT, COMMAND_ACK to the sender for every command
(the same answer for a retry, UNSUPPORTED at once for an unknown one), streams with SET_MESSAGE_INTERVAL /
REQUEST_DATA_STREAM, the parameter protocol, the mission protocol for missions, fences and rally points
(``firmware_model.gcs.mission``), TIMESYNC, and a FileNotFound NAK to MAVLink FTP so clients fall back to the
parameter protocol. Streams run on the wall clock, so a ground station sees real time whatever the lockstep
speed-up.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_model.gcs import telemetry as tm
from firmware_model.gcs.commands import (
    COMMANDS,
    DEFAULT_STREAMS_S,
    FORCE_ARM,
    FORCE_DISARM,
    LOCATION_COMMANDS,
    MESSAGES,
    RELATIVE_ALT_FRAMES,
    manual_control_refusal,
    rc_override_refusal,
)
from firmware_model.gcs.links import GcsLink, LinkSpec, Peer
from firmware_model.gcs.mission import MissionService
from firmware_model.gcs.signing import SigningKey, Verifier
from firmware_model.geodesy import global_to_local
from firmware_model.interface import FlightSoftware, Mode
from firmware_model.params import ParamError, ParamStore
from firmware_model.pilot import manual_control_pwm
from hexlink.link.airframe import Home
from hexlink.link.udp import LinkError
from hexlink.link.wire import FC_COMPONENT_ID, statustexts

SERVICE_PERIOD_S = 0.005
MAX_OUTBOX = 4096                 # messages waiting to be packed and sent, over all links
RETRY_WINDOW_S = 2.0

M = mavlink
DATA_STREAMS = {      # REQUEST_DATA_STREAM groups, as ArduPilot groups them
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                                        M.MAVLINK_MSG_ID_MISSION_CURRENT, M.MAVLINK_MSG_ID_FENCE_STATUS),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_RC_CHANNELS),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
                               M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_HOME_POSITION,
                               M.MAVLINK_MSG_ID_EKF_STATUS_REPORT),
}
RESULTS = {"accepted": M.MAV_RESULT_ACCEPTED, "failed": M.MAV_RESULT_FAILED, "denied": M.MAV_RESULT_DENIED,
           "unsupported": M.MAV_RESULT_UNSUPPORTED, "temporarily_rejected": M.MAV_RESULT_TEMPORARILY_REJECTED}
# What changes the vehicle needs a valid signature once signing is on; reading (parameters, streams, time,
# mission count) does not, and telemetry goes to everyone.
GUARDED = frozenset(rule.name for rule in MESSAGES if rule.guarded)
FTP_ACK, FTP_NAK = 128, 129
FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS = 1, 2
FTP_ERR_FILE_NOT_FOUND = 10


class GcsServer:
    """Answers ground stations on behalf of the flight software (``firmware_model.interface.FlightSoftware``:
    the autopilot, or a scripted flight) and its parameters."""

    def __init__(self, specs: list[LinkSpec], flight: FlightSoftware, params: ParamStore, home: Home, system_id: int,
                 pwm_range: tuple[int, int], log_dir: Path | None = None,
                 link_stats: Callable[[], tuple[float, int]] = lambda: (0.0, 0),
                 live_values: Callable[[], dict[str, float]] = dict, signing: SigningKey | None = None,
                 mission_file: Path | None = None):
        """``mission_file``: where the plans are kept across restarts (``firmware_model.mission.store``), loaded
        now (a file refused is in ``mission.warnings``); None keeps them in memory only."""
        self.flight = flight
        self.signing = signing
        self.verifier = Verifier(signing) if signing else None
        self.params = params
        self.home = home
        self.system_id = system_id
        self.pwm_range = pwm_range
        self.link_stats = link_stats
        self.live_values = live_values
        self._next_named = 0.0
        self.links: list[GcsLink] = []
        try:
            signer = (signing.secret, self.verifier.now) if signing else None
            for i, spec in enumerate(specs):
                log = log_dir / f"gcs_{spec.kind}_{spec.addr[1]}.tlog" if log_dir else None
                self.links.append(GcsLink(spec, system_id, log, DEFAULT_STREAMS_S, link_id=i, signer=signer))
        except LinkError:
            self.close()
            raise
        self._next_service = 0.0
        self._next_heartbeat = 0.0
        self._home_sent = (0.0, 0.0, 0.0)           # the home ground stations were last told of (Status.home)
        self._recent: dict[tuple, tuple[float, int]] = {}
        self._text_id = 0                          # the last chunked STATUSTEXT's id
        self._outbox: deque[tuple[GcsLink, Peer, object]] = deque()
        self.counts = {"commands": 0, "refused": 0, "unsupported": 0, "ignored": 0, "not_for_us": 0,
                       "unsigned_refused": 0, "param_sets": 0, "param_refused": 0, "targets_refused": 0,
                       "outbox_dropped": 0, "rc_inputs": 0, "rc_refused": 0}
        self.mission = MissionService(flight, home, self._send, self._say, self.counts, mission_file,
                                      flush=self._flush_messages)
        self.last_gcs_heartbeat: float | None = None
        self.gcs_lost = False
        self.handlers = self._handlers()

    def service(self, force: bool = False, until: float | None = None) -> None:
        """Ground-station work: every ``SERVICE_PERIOD_S`` (or at once when ``force``d or the flight changed)
        read the links, answer, and queue heartbeats and streams; on every call send what is queued. With
        ``until`` (a ``time.monotonic()`` instant: the realtime loop passes its next tick's deadline less a
        margin) nothing is read or sent after it, and the rest waits for the next call: ground-station work
        never delays a tick."""
        now = time.monotonic()
        if (now < self._next_service and not force and not self.flight.changed) or (
                until is not None and now >= until):
            self._drain_outbox(until)
            return
        self._next_service = now + SERVICE_PERIOD_S
        for link in self.links:
            for peer, msg in link.receive():
                self._handle(link, peer, msg)
        self.mission.update()
        self._check_gcs_heartbeat(now)
        self.flight.rc_check()
        self._flush_messages()                       # the why (STATUSTEXT) before the what (HEARTBEAT)
        for seq in self.flight.drain_reached():
            self._broadcast(M.MAVLink_mission_item_reached_message(seq))
        st = self.flight.status()
        if st.home != self._home_sent:               # DO_SET_HOME: ArduPilot sends HOME_POSITION at once
            self._home_sent = st.home
            self._broadcast(tm.home_position(self.home, st.home))
        if self.flight.changed or now >= self._next_heartbeat:
            if self.flight.take_changed():            # armed, mode or landed state changed: say so at once
                self._broadcast(tm.extended_sys_state(st))
            self._next_heartbeat = now + 1.0
            self._broadcast(tm.heartbeat(st))
        if now >= self._next_named:                  # loop timing and link loss, 1 Hz, as NAMED_VALUE_FLOAT
            self._next_named = now + 1.0
            for name, value in self.live_values().items():
                self._broadcast(M.MAVLink_named_value_float_message(int(st.t_s * 1000) & 0xFFFFFFFF,
                                                                    name.encode()[:10], float(value)))
        behind = len(self._outbox) > MAX_OUTBOX // 2      # the budget cannot keep up: skip a round of streams
        for link in self.links:
            for peer in link.all_peers():
                for msg_id, interval in peer.intervals.items():
                    if interval is None or interval <= 0:
                        continue
                    if now >= peer.due.get(msg_id, 0.0):
                        peer.due[msg_id] = now + interval
                        msg = None if behind else self._stream(msg_id, st)
                        if msg is not None:
                            self._send(link, peer, msg)
            if link.tlog:
                link.tlog.maybe_flush()
        self._drain_outbox(until)

    def _check_gcs_heartbeat(self, now: float) -> None:
        """GCS failsafe: once a ground station has sent heartbeats, their loss (FS_GCS_TIMEOUT) is reported
        to the autopilot once; heartbeats coming back re-arm the check."""
        last = self.last_gcs_heartbeat
        if last is None:
            return
        lost = now - last > self.params.get("FS_GCS_TIMEOUT")
        if lost and not self.gcs_lost:
            self.gcs_lost = True
            self.flight.gcs_lost()
        elif not lost and self.gcs_lost:
            self.gcs_lost = False
            self.flight.gcs_back()

    def _flush_messages(self) -> None:
        """STATUSTEXTs now: a refusal's reason reaches the client before the COMMAND_ACK, as ArduPilot does."""
        for severity, text in self.flight.drain_messages():
            for msg in self._texts(severity, text):
                self._broadcast(msg)

    def _texts(self, severity: int, text: str) -> list:
        """``text`` whole: one STATUSTEXT, or chunks under a new id (1..65535) when longer than 50 bytes."""
        self._text_id = self._text_id % 65535 + 1
        return statustexts(severity, text, self._text_id)

    def _say(self, link: GcsLink, peer: Peer, severity: int, text: str) -> None:
        """A STATUSTEXT to one ground station (a refusal to its sender; the mission protocol's, to the station
        uploading)."""
        for msg in self._texts(severity, text):
            self._send(link, peer, msg)

    def _broadcast(self, msg) -> None:
        for link in self.links:
            for peer in link.all_peers():
                self._send(link, peer, msg)

    def _send(self, link: GcsLink, peer: Peer, msg) -> None:
        """Queue a message; ``service`` packs and sends the queue within its time budget. Beyond
        ``MAX_OUTBOX`` waiting (a ground station asking faster than the budget allows) the message is
        dropped and counted."""
        if len(self._outbox) >= MAX_OUTBOX:
            self.counts["outbox_dropped"] += 1
            return
        self._outbox.append((link, peer, msg))

    def _drain_outbox(self, until: float | None) -> None:
        box = self._outbox
        clock = time.monotonic
        while box and (until is None or clock() < until):
            link, peer, msg = box.popleft()
            link.send(peer, msg)

    def _stream(self, msg_id: int, st):
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            drop, errors = self.link_stats()
            return tm.sys_status(st, drop, errors)
        if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            return tm.gps_raw_int(st, self.home)
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return tm.global_position_int(st, self.home)
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return tm.local_position_ned(st)
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            return tm.attitude(st)
        if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            return tm.vfr_hud(st, self.home, *self.pwm_range)
        if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return tm.extended_sys_state(st)
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            return tm.home_position(self.home, st.home)
        if msg_id == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            return tm.battery_status(st)
        if msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return tm.system_time(st)
        if msg_id == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            return tm.servo_output_raw(st)
        if msg_id == M.MAVLINK_MSG_ID_RC_CHANNELS:
            return tm.rc_channels(st)
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return tm.autopilot_version(self.system_id)
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return tm.heartbeat(st)
        if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return tm.mission_current(st, self.mission.mission_total())
        if msg_id == M.MAVLINK_MSG_ID_FENCE_STATUS:
            return tm.fence_status(st)
        if msg_id == M.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            return tm.ekf_status_report(st)
        return None

    # --- incoming ------------------------------------------------------------------------------------
    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.system_id) and tc in (0, FC_COMPONENT_ID)

    def _handle(self, link: GcsLink, peer: Peer, msg) -> None:
        kind = msg.get_type()
        if msg.get_srcSystem() == self.system_id and msg.get_srcComponent() == FC_COMPONENT_ID:
            return                                   # our own echo on a shared port
        if kind == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS and (self.verifier is None or self._signed(msg)):
                self.last_gcs_heartbeat = time.monotonic()     # with signing, only a signed GCS counts
            return
        handler = self.handlers.get(kind)
        if handler is None:
            self.counts["ignored"] += 1
            return
        if not self._for_us(msg):
            self.counts["not_for_us"] += 1
            return
        if self.verifier is not None and kind in GUARDED:
            verdict = self.verifier.check(msg.get_msgbuf())
            if verdict != "ok":
                self._refuse_unsigned(link, peer, msg, verdict)
                return
        handler(link, peer, msg)

    def _signed(self, msg) -> bool:
        return self.verifier.check(msg.get_msgbuf()) == "ok"

    def _refuse_unsigned(self, link: GcsLink, peer: Peer, msg, verdict: str) -> None:
        """A state-changing message without a valid signature: refused; a command is acked DENIED; the sender
        is told why at most once a second (it is not broadcast: a stranger must not spam the real GCS)."""
        self.counts["unsigned_refused"] += 1
        now = time.monotonic()
        if now >= peer.next_refusal_text:
            peer.next_refusal_text = now + 1.0
            self._say(link, peer, 4, f"Signing: {verdict} {msg.get_type()} refused")
        if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            self._ack(link, peer, msg, msg.command, M.MAV_RESULT_DENIED)
        elif msg.get_type() == "PARAM_SET" and _param_name(msg.param_id) in self.params.defs:
            self._send(link, peer, self._param_msg(_param_name(msg.param_id)))      # the value stands, as ever

    def _handlers(self) -> dict:
        return {
            "COMMAND_LONG": self._command_long, "COMMAND_INT": self._command_int, "SET_MODE": self._set_mode_msg,
            "PARAM_REQUEST_LIST": self._param_list, "PARAM_REQUEST_READ": self._param_read,
            "PARAM_SET": self._param_set, "MISSION_REQUEST_LIST": self.mission.on_request_list,
            "MISSION_COUNT": self.mission.on_count, "MISSION_CLEAR_ALL": self.mission.on_clear,
            "MISSION_ITEM_INT": self.mission.on_item, "MISSION_ITEM": self.mission.on_item,
            "MISSION_REQUEST_INT": self.mission.on_request, "MISSION_REQUEST": self.mission.on_request,
            "MISSION_ACK": self.mission.on_ack, "MISSION_WRITE_PARTIAL_LIST": self.mission.on_write_partial,
            "MISSION_SET_CURRENT": self._mission_set_current,
            "FILE_TRANSFER_PROTOCOL": self._ftp, "TIMESYNC": self._timesync,
            "REQUEST_DATA_STREAM": self._data_stream, "SET_POSITION_TARGET_LOCAL_NED": self._target_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self._target_global, "SETUP_SIGNING": self._setup_signing,
            "RC_CHANNELS_OVERRIDE": self._rc_override, "MANUAL_CONTROL": self._manual_control,
        }

    def _ack(self, link: GcsLink, peer: Peer, msg, command: int, result: int) -> None:
        self._send(link, peer, M.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                      msg.get_srcComponent()))

    def _command_long(self, link, peer, msg) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(link, peer, msg, msg.command, p, frame=None, retry=msg.confirmation > 0)

    def _command_int(self, link, peer, msg) -> None:
        x, y = float(msg.x), float(msg.y)
        if msg.command in LOCATION_COMMANDS:                 # x, y are degE7: checked and used as degrees
            x, y = x / 1e7, y / 1e7
        p = (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)
        self._command(link, peer, msg, msg.command, p, frame=msg.frame, retry=False)

    def _command(self, link, peer, msg, command: int, p: tuple, frame: int | None, retry: bool) -> None:
        """Check, execute and ack. A retransmission (COMMAND_LONG confirmation > 0) of a command answered in the
        last two seconds gets that answer again without acting twice."""
        self.counts["commands"] += 1
        now = time.monotonic()
        key = (msg.get_srcSystem(), msg.get_srcComponent(), command, tuple(0.0 if v != v else v for v in p), frame)
        for k, (t, _) in list(self._recent.items()):
            if now - t > RETRY_WINDOW_S:
                del self._recent[k]
        if retry and key in self._recent:
            self._ack(link, peer, msg, command, self._recent[key][1])
            return
        result, follow_up = self.decide(command, p, frame, peer)
        self._recent[key] = (now, result)
        self._flush_messages()
        self._ack(link, peer, msg, command, result)
        if follow_up is not None:
            self._send(link, peer, follow_up)

    def decide(self, command: int, p: tuple, frame: int | None, peer: Peer | None = None):
        """(MAV_RESULT, a message to send after the ack or None) for a command: refused if a value breaks its
        rule (``firmware_model.gcs.commands``, with a STATUSTEXT saying which), else the flight software's
        answer."""
        rule = COMMANDS.get(command)
        if rule is None:
            self.counts["unsupported"] += 1
            return M.MAV_RESULT_UNSUPPORTED, None
        refusal = rule.check(p, frame)
        if refusal is not None:
            result, why = refusal
            self.counts["refused"] += 1
            self.flight.notify(4, why)
            return result, None
        return self._execute(peer, command, p, frame)

    def _execute(self, peer: Peer | None, command: int, p: tuple, frame: int | None = None):
        fs = self.flight
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1:
                return RESULTS[fs.arm(force=p[1] == FORCE_ARM).result], None
            return RESULTS[fs.disarm(force=p[1] == FORCE_DISARM).result], None
        if command == M.MAV_CMD_RUN_PREARM_CHECKS:
            return RESULTS[fs.run_prearm_checks().result], None
        if command == M.MAV_CMD_NAV_TAKEOFF:
            return RESULTS[fs.takeoff(p[6]).result], None
        if command == M.MAV_CMD_NAV_LAND:
            return RESULTS[fs.land().result], None
        if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return RESULTS[fs.rtl().result], None
        if command == M.MAV_CMD_NAV_LOITER_UNLIM:
            return RESULTS[fs.set_mode(int(Mode.LOITER)).result], None
        if command == M.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                fs.notify(4, "DO_SET_MODE: only custom modes (p1 bit 0)")
                return M.MAV_RESULT_UNSUPPORTED, None
            return RESULTS[fs.set_mode(int(p[1])).result], None
        if command == M.MAV_CMD_DO_SET_HOME:
            return RESULTS[self._set_home(p, frame).result], None
        if command == M.MAV_CMD_DO_FENCE_ENABLE:
            return RESULTS[fs.fence_enable(int(p[0])).result], None
        if command == M.MAV_CMD_MISSION_START:
            return RESULTS[fs.start_mission(int(p[0]), int(p[1])).result], None
        if command == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            result = RESULTS[self.mission.set_current(int(p[0])).result]
            if result != M.MAV_RESULT_ACCEPTED:
                return result, None
            return result, self._stream(M.MAVLINK_MSG_ID_MISSION_CURRENT, fs.status())     # ArduPilot's answer
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            for target in [peer] if peer is not None else [q for link in self.links for q in link.all_peers()]:
                self._set_interval(target, int(p[0]), p[1])
            return M.MAV_RESULT_ACCEPTED, None
        msg_id = {M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                  M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION}.get(command, p[0])
        return M.MAV_RESULT_ACCEPTED, self._stream(int(msg_id), fs.status())      # the request commands

    def _set_home(self, p: tuple, frame: int | None):
        """MAV_CMD_DO_SET_HOME as ArduPilot takes it: p1 1, or latitude and longitude both 0, is where the vehicle
        is; else p5, p6 the latitude and longitude and p7 the altitude, above mean sea level (COMMAND_LONG, and
        COMMAND_INT's frames 0 and 5) or above the current home (frames 3 and 6)."""
        fs = self.flight
        if p[0] == 1 or (p[4] == 0 and p[5] == 0):
            return fs.set_home_here()
        x, y = global_to_local(self.home, p[4], p[5])
        if frame in RELATIVE_ALT_FRAMES:
            z = fs.status().home[2] + p[6]
        else:
            z = p[6] - self.home.altitude_amsl_m
        return fs.set_home(x, y, z)

    def _set_interval(self, peer: Peer, msg_id: int, interval_us: float) -> None:
        """For the ground station that asked (MAVLink's SET_MESSAGE_INTERVAL is per link)."""
        if interval_us == 0:
            peer.intervals[msg_id] = DEFAULT_STREAMS_S[msg_id]
        elif interval_us < 0:
            peer.intervals[msg_id] = None
        else:
            peer.intervals[msg_id] = max(0.01, interval_us / 1e6)
        peer.due[msg_id] = 0.0

    def _data_stream(self, link, peer, msg) -> None:
        ids = [i for s, group in DATA_STREAMS.items() if msg.req_stream_id in (s, M.MAV_DATA_STREAM_ALL)
               for i in group]
        for mid in ids:
            if msg.start_stop == 0 or msg.req_message_rate == 0:
                peer.intervals[mid] = None
            else:
                peer.intervals[mid] = 1.0 / min(50, msg.req_message_rate)

    def _set_mode_msg(self, link, peer, msg) -> None:
        if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.flight.notify(4, "SET_MODE: only custom modes (base_mode bit 0)")
            result = M.MAV_RESULT_UNSUPPORTED
        else:
            result = RESULTS[self.flight.set_mode(msg.custom_mode).result]
        self._flush_messages()
        self._ack(link, peer, msg, M.MAVLINK_MSG_ID_SET_MODE, result)   # ArduPilot acks SET_MODE as command 11

    # --- pilot input -------------------------------------------------------------------------------
    def _rc_override(self, link, peer, msg) -> None:
        pwm = (msg.chan1_raw, msg.chan2_raw, msg.chan3_raw, msg.chan4_raw)
        self._pilot_input(link, peer, pwm, rc_override_refusal(pwm))

    def _manual_control(self, link, peer, msg) -> None:
        if msg.target != self.system_id:               # ArduPilot's rule: MANUAL_CONTROL names its vehicle
            self.counts["not_for_us"] += 1
            return
        why = manual_control_refusal(msg.x, msg.y, msg.z, msg.r)
        self._pilot_input(link, peer, None if why else manual_control_pwm(msg.x, msg.y, msg.z, msg.r), why)

    def _pilot_input(self, link, peer, pwm, why: str | None) -> None:
        """Sticks at 10-50 Hz: a refusal is counted and told to the sender at most once a second (a flood of bad
        ones must not flood every ground station with STATUSTEXTs)."""
        if why is not None:
            self.counts["rc_refused"] += 1
            now = time.monotonic()
            if now >= peer.next_refusal_text:
                peer.next_refusal_text = now + 1.0
                self._say(link, peer, 4, why)
            return
        self.counts["rc_inputs"] += 1
        self.flight.rc_input(pwm)

    # --- parameters ----------------------------------------------------------------------------------
    def _param_msg(self, name: str):
        store = self.params
        return tm.param_value(name, store.get(name), store.defs[name].integer, len(store), store.index(name))

    def _param_list(self, link, peer, msg) -> None:
        for name in self.params.names:
            self._send(link, peer, self._param_msg(name))

    def _param_read(self, link, peer, msg) -> None:
        names = self.params.names
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self._send(link, peer, self._param_msg(names[msg.param_index]))
            return
        name = _param_name(msg.param_id)
        if name in self.params.defs:
            self._send(link, peer, self._param_msg(name))

    def _param_set(self, link, peer, msg) -> None:
        name = _param_name(msg.param_id)
        if name not in self.params.defs:
            self.flight.notify(4, f"Param: no parameter {name}")
            return
        try:
            self.params.set(name, msg.param_value)
            self.counts["param_sets"] += 1
        except (ParamError, ValueError) as exc:
            self.counts["param_refused"] += 1
            self.flight.notify(4, f"Param refused: {exc}")
        self._flush_messages()
        self._broadcast(self._param_msg(name))      # the echo: the new value, or the old one kept

    # --- missions, FTP, time -------------------------------------------------------------------------
    def _mission_set_current(self, link, peer, msg) -> None:
        """MISSION_SET_CURRENT has no acknowledgement: ArduPilot answers a success with MISSION_CURRENT, a refusal
        with nothing (here: the reason as a STATUSTEXT)."""
        result = self.mission.set_current(msg.seq)
        self._flush_messages()
        if result.result == "accepted":
            self._send(link, peer, self._stream(M.MAVLINK_MSG_ID_MISSION_CURRENT, self.flight.status()))

    def _ftp(self, link, peer, msg) -> None:
        if msg.target_system not in (0, self.system_id):
            return
        req = bytes(msg.payload)
        seq = req[0] | (req[1] << 8)
        session, opcode = req[2], req[3]
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        reply[2] = session
        reply[5] = opcode
        if opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS):
            reply[3] = FTP_ACK
        else:
            reply[3], reply[4], reply[12] = FTP_NAK, 1, FTP_ERR_FILE_NOT_FOUND
        self._send(link, peer, M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                                  list(reply)))

    def _timesync(self, link, peer, msg) -> None:
        if msg.tc1 == 0:
            self._send(link, peer, M.MAVLink_timesync_message(time.monotonic_ns(), msg.ts1))

    def _setup_signing(self, link, peer, msg) -> None:
        """MAVProxy's `signing setup` sends the key it will use. The key is this vehicle's start-up setting and
        is never changed over MAVLink (whoever could change it could lock the real ground station out)."""
        offered = bytes(msg.secret_key)
        if self.signing is not None and offered == self.signing.secret:
            self.flight.notify(6, "Signing: key confirmed")
        elif self.signing is None:
            self.flight.notify(4, "Signing: off here; start with --signing-passphrase")
        else:
            self.flight.notify(4, "Signing: key is set at start-up, not over MAVLink")

    # --- GUIDED targets ------------------------------------------------------------------------------
    def _refuse_target(self, why: str) -> None:
        self.counts["targets_refused"] += 1
        self.flight.notify(4, why)

    def _target_local(self, link, peer, msg) -> None:
        if msg.coordinate_frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED):
            self._refuse_target("Guided: only LOCAL_NED position targets")
            return
        x, y, z = _masked(msg.type_mask, msg.x, msg.y, msg.z)
        if x is None and y is None and z is None:
            self._refuse_target("Guided: only position targets are supported")
            return
        st = self.flight.status()
        if msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
            if st.frame is None:
                self._refuse_target("Guided: no position yet for an offset target")
                return
            f = st.frame
            x = None if x is None else f.x + x
            y = None if y is None else -f.y + y
            z = None if z is None else -f.z + z
        self._target(x, None if y is None else -y, None if z is None else -z)

    def _target_global(self, link, peer, msg) -> None:
        lat, lon, alt = _masked(msg.type_mask, msg.lat_int / 1e7, msg.lon_int / 1e7, msg.alt)
        if msg.coordinate_frame in (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL) and alt is not None:
            alt = alt - self.home.altitude_amsl_m
        elif msg.coordinate_frame not in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                          M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL):
            self._refuse_target("Guided: unsupported frame for a global target")
            return
        if (lat is not None and not -90 <= lat <= 90) or (lon is not None and not -180 <= lon <= 180):
            self._refuse_target("Guided: latitude or longitude out of range")
            return
        x = y = None
        if lat is not None and lon is not None:
            x, y = global_to_local(self.home, lat, lon)
        self._target(x, y, alt)

    def _target(self, x: float | None, y: float | None, z: float | None) -> None:
        """A position target has no acknowledgement in MAVLink: a refusal is a STATUSTEXT (the flight software
        says why) and the count."""
        if self.flight.set_position_target(x, y, z).result != "accepted":
            self.counts["targets_refused"] += 1

    def link_summary(self, seconds: float) -> dict:
        """Per GCS link: what arrived from ground stations (sequence-gap loss per sender, rejected, rates) and
        what the vehicle sent."""
        out = {}
        for link in self.links:
            peers = link.all_peers()
            link.stats.rejected = link.rejected()
            out[link.spec.label] = {"received": link.stats.summary(seconds), "peers": len(peers), **link.counts}
        if self.verifier is not None:
            out["signing"] = dict(self.verifier.counts)
        return out

    def close(self) -> None:
        self._drain_outbox(None)                     # the last answers and the final heartbeat go out
        for link in self.links:
            link.close()

    def describe(self) -> str:
        return ", ".join(link.spec.label for link in self.links) or "none"


def _masked(type_mask: int, a: float, b: float, c: float):
    """Position fields not ignored by a SET_POSITION_TARGET type_mask (bits 0-2 ignore x, y, z)."""
    return (None if type_mask & 1 else a, None if type_mask & 2 else b, None if type_mask & 4 else c)


def _param_name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()
