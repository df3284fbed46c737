"""A small ground-station client over pymavlink: what `hexlink arm|takeoff|land|mode|param|watch` and
`hexlink demo` use, and what a user's script can use. It talks to the vehicle exactly as an outside
client would (commands with acks and retries, mode changes checked on the heartbeat).

Every wait here is bounded by a timeout. Two kinds (docs/testing.md): ``wait``, ``pump`` and the commands'
``timeout_s`` are wall-clock seconds; the ``wait_*`` methods below ``sim_time_s`` (``wait_sim``,
``wait_altitude``, ``wait_mode``, ...) take ``timeout`` in simulated seconds, the vehicle's own clock as its
telemetry stamps it, so they mean the same at any ``--speedup``, with a wall-clock backstop so none is unbounded.
"""

from __future__ import annotations

import hashlib
import math
import socket
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path

from pymavlink import mavutil

from hexlink.gcs import plans
from hexlink.gcs.plans import MISSION, Item, Plan
from hexlink.link.airframe import Home
from hexlink.link.endpoints import GCS_UDP_PORT, Instance, format_addr, parse_addr, port_held
from hexlink.link.wire import TextAssembler

# ArduCopter's modes as pymavlink knows them, not only hexlink's: this client flies a real ArduCopter too, and a
# vehicle refuses a mode it does not fly itself (hexlink's: DO_SET_MODE FAILED, with a STATUSTEXT)
MODE_NAMES: dict[int, str] = dict(sorted(mavutil.mode_mapping_acm.items()))
MODES: dict[str, int] = {name: number for number, name in MODE_NAMES.items()}
RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
                5: "IN_PROGRESS", 6: "CANCELLED"}
CLIENT_SYSTEM_ID = 250          # not 255 (QGC) or 245 (MAVSDK), so it can run beside them
CLIENT_COMPONENT_ID = 190       # MAV_COMP_ID_MISSIONPLANNER
# The autopilot's messages whose time_boot_ms is its simulation time (firmware_model.gcs.telemetry: the time of
# the sensor frame last used; SYSTEM_TIME's time_unix_usec is the wall clock and is not used).
SIM_TIME_MESSAGES = frozenset({"ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "SYSTEM_TIME",
                               "NAMED_VALUE_FLOAT"})
SIM_RESET_BACK_MS = 1000        # time going back further than this is a simulator reset, not a reordered datagram
WALL_BACKSTOP_S = (60.0, 10.0)  # a sim-time wait of T simulated seconds gives up after 60 + 10 T wall seconds


class ClientError(RuntimeError):
    """What went wrong talking to the vehicle (no heartbeat, no ack, a wait that timed out), said in words."""


def default_url(instance: int = 0) -> str:
    """Where hexlink's own commands connect: the vehicle's TCP server (5760 + 10 N), which serves several clients,
    never the ground stations' UDP port (14550 + 10 N), where a second socket would take the telemetry of a
    MAVProxy or QGroundControl already listening there."""
    host, port = Instance(instance).gcs_tcp_addr
    return f"tcp:{host}:{port}"


def udp_url(instance: int = 0) -> str:
    """The ground stations' UDP port of an instance, as a listening URL (``udpin:127.0.0.1:14550 + 10 N``)."""
    return f"udpin:127.0.0.1:{Instance(instance).port(GCS_UDP_PORT)}"


def _open(url: str, timeout_s: float):
    """The pymavlink connection of ``url``, refusing what would hurt another ground station or hang: a ``udpin``
    port another program holds (a second socket there takes its datagrams), a TCP server that does not answer
    within ``timeout_s`` (pymavlink would retry, printing to stdout)."""
    scheme, _, rest = url.replace("://", ":").partition(":")
    scheme = scheme.lower()
    if scheme in ("udpin", "udp"):
        host, port = parse_addr(rest, default_host="0.0.0.0")
        if port_held("udp", host, port):
            raise ClientError(f"UDP {host}:{port} is held by another program (a ground station such as MAVProxy or "
                              f"QGroundControl?): listening there too would take its telemetry. Connect over TCP "
                              f"(tcp:127.0.0.1:5760 + 10 N, the default) or give the vehicle another output "
                              f"(hexlink sitl --gcs udpout:127.0.0.1:PORT) and listen on that")
    elif scheme == "tcp":
        addr = parse_addr(rest)
        end = time.monotonic() + timeout_s
        while True:
            try:
                socket.create_connection(addr, timeout=max(0.1, min(1.0, end - time.monotonic()))).close()
                break
            except OSError as exc:
                if time.monotonic() >= end:
                    raise ClientError(f"nothing answers on TCP {format_addr(addr)} within {timeout_s:g} s ({exc}): "
                                      f"is hexlink sitl running, on this --instance?") from None
                time.sleep(0.2)
    return mavutil.mavlink_connection(url, source_system=CLIENT_SYSTEM_ID, source_component=CLIENT_COMPONENT_ID,
                                      autoreconnect=True, retries=1)


class Vehicle:
    """One vehicle, as a ground station sees it: connects to ``url`` (pymavlink's URL: ``tcp:HOST:PORT``,
    ``udpin:HOST:PORT``, ...) and waits up to ``timeout_s`` for the autopilot's heartbeat (ClientError
    otherwise); ``send_heartbeats`` sends a GCS heartbeat at 1 Hz while pumping; ``signing_passphrase`` signs
    with SHA-256 of it (MAVLink 2). Attributes: ``latest`` (the last message of each type, by name; the last
    NAMED_VALUE_FLOAT of each name as ``"NAMED:" + name``), ``counts`` (messages by type), ``statustexts`` (the
    last 50 whole texts), ``received``, ``target_system``, ``url``, ``conn`` (the pymavlink connection),
    ``reached`` (every MISSION_ITEM_REACHED: seq, simulated time, GLOBAL_POSITION_INT then), ``plans`` (the items
    last uploaded or downloaded, by mission type)."""

    def __init__(self, url: str = "tcp:127.0.0.1:5760", timeout_s: float = 20.0, send_heartbeats: bool = True,
                 signing_passphrase: str | None = None, signing_link_id: int = 0):
        self.conn = _open(url, timeout_s)
        if signing_passphrase:
            # Signing is MAVLink 2's: switch the connection to it first. pymavlink switches on the first MAVLink 2
            # frame by replacing its MAVLink object, which drops the signing state (then unsigned frames are taken
            # and sent), unless an earlier connection in this process already switched it.
            self.conn.auto_mavlink_version(b"\xfd")
            # MAVLink 2 signing with SHA-256 of the passphrase, as MAVProxy's `signing setup` derives the key; an
            # unsigned frame from the vehicle is then refused too (RADIO_STATUS excepted, as MAVProxy does)
            self.conn.setup_signing(hashlib.sha256(signing_passphrase.encode("utf-8")).digest(), sign_outgoing=True,
                                    link_id=signing_link_id,
                                    allow_unsigned_callback=lambda mav, msg_id: msg_id == 109)
        self.url = url
        self.latest: dict[str, object] = {}
        self.counts: dict[str, int] = {}                 # messages received, by type
        self.statustexts: deque[str] = deque(maxlen=50)
        self.texts_received = 0                          # whole STATUSTEXTs so far (statustexts keeps the last 50)
        self._texts = TextAssembler()
        self.received = 0
        self.first_rx: float | None = None
        self._sim_ms: int | None = None
        self.target_system = 0
        self.reached: list[tuple[int, float, object]] = []      # (seq, simulated time, GLOBAL_POSITION_INT then)
        self.plans: dict[int, list[Item]] = {}
        self._reached_from = 0                                   # wait_waypoint counts from here (start_mission)
        self._currents: list[int] = []                           # MISSION_CURRENT's seq as it changed, from there
        # A ground station's 1 Hz heartbeat: the vehicle's GCS failsafe (FS_GCS_*) watches for it. One-shot
        # command-line clients leave it off, so their exit does not look like a lost ground station.
        self.send_heartbeats = send_heartbeats
        self.heartbeat_every_s = 1.0
        self._next_heartbeat = 0.0
        # The pilot's sticks, re-sent while pumping as a ground station's joystick does (``sticks_rc``,
        # ``sticks_manual``; ``release_sticks`` stops sending, which the vehicle sees as a lost pilot)
        self.sticks: tuple[str, tuple[int, ...]] | None = None
        self.sticks_every_s = 0.05
        self._next_sticks = 0.0
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if m is not None and m.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID \
                    and m.get_srcComponent() == 1:
                self.target_system = m.get_srcSystem()
                self._store(m)
                break
        else:
            self.conn.close()
            hint = "is hexlink sitl running, on this --instance?"
            if url.lower().startswith("tcp"):
                hint += (" A real ArduCopter's SERIAL0 (TCP 5760 + 10 N) serves one client at a time: with another "
                         "on it, connect to its SERIAL2, tcp:127.0.0.1:5763 + 10 N")
            raise ClientError(f"no vehicle heartbeat on {url} within {timeout_s:g} s ({hint})")
        self.conn.target_system, self.conn.target_component = self.target_system, 1

    # --- receiving -----------------------------------------------------------------------------------
    def _store(self, m) -> None:
        if m.get_srcSystem() != self.target_system and self.target_system:
            return
        kind = m.get_type()
        self.latest[kind] = m
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self.received += 1
        if self.first_rx is None:
            self.first_rx = time.monotonic()
        if kind in SIM_TIME_MESSAGES and m.get_srcComponent() == 1:
            t = m.time_boot_ms
            if self._sim_ms is None or t >= self._sim_ms or t < self._sim_ms - SIM_RESET_BACK_MS:
                self._sim_ms = t
        if kind == "STATUSTEXT":
            text = self._texts.feed(m)             # a long text comes in chunks: kept once whole
            if text is not None:
                self.statustexts.append(text)
                self.texts_received += 1
        elif kind == "NAMED_VALUE_FLOAT":
            self.latest["NAMED:" + m.name] = m
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append((int(m.seq), self.sim_time_s, self.latest.get("GLOBAL_POSITION_INT")))
        elif kind == "MISSION_CURRENT" and (not self._currents or self._currents[-1] != m.seq):
            self._currents.append(int(m.seq))

    def pump(self, duration_s: float = 0.0, until=None):
        """Read for up to ``duration_s`` of wall clock, storing every message (``latest``, ``counts``,
        ``statustexts``) and sending the heartbeat and sticks when due; stop early when ``until(self)`` is true
        (returns its value; None otherwise)."""
        end = time.monotonic() + duration_s
        while True:
            if until is not None:
                v = until(self)
                if v:
                    return v
            now = time.monotonic()
            if self.send_heartbeats and now >= self._next_heartbeat:
                self._next_heartbeat = now + self.heartbeat_every_s
                self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                             0, 0, 0)
            if self.sticks is not None and now >= self._next_sticks:
                self._next_sticks = now + self.sticks_every_s
                self._send_sticks()
            left = end - now
            if left <= 0:
                return None
            m = self.conn.recv_match(blocking=True, timeout=min(left, 0.1))
            if m is not None and m.get_type() != "BAD_DATA":
                self._store(m)

    def wait(self, predicate, timeout_s: float, what: str):
        """``predicate(self)``'s first true value within ``timeout_s`` of wall clock (ClientError otherwise)."""
        v = self.pump(timeout_s, predicate)
        if not v:
            raise ClientError(f"timed out after {timeout_s:g} s waiting for {what}"
                              + (f"; last vehicle message: {self.statustexts[-1]}" if self.statustexts else ""))
        return v

    # --- waits in simulated time ------------------------------------------------------------------------
    @property
    def sim_time_s(self) -> float:
        """The vehicle's simulated time [s] as its telemetry last stamped it (time_boot_ms, whole milliseconds, never
        ahead of the simulator; NaN before any). In lockstep it is the simulator's clock; it advances only as
        telemetry arrives (10 Hz of wall clock by default, so at speed-up F in steps of about F / 10 simulated
        seconds: ``set_message_rate`` refines it)."""
        return math.nan if self._sim_ms is None else self._sim_ms / 1000.0

    def wait_sim_until(self, predicate, timeout: float | None, what: str, wall_timeout_s: float | None = None):
        """``predicate(self)``'s first true value within ``timeout`` SIMULATED seconds from now (None: no simulated
        limit), checked at every message received. ClientError when simulated time passes the limit first, or
        after ``wall_timeout_s`` of wall clock (default ``60 + 10 x timeout``; for ``timeout`` None, 60 s), the
        backstop for a vehicle whose time stopped (a dead simulator, a link that went silent)."""
        if wall_timeout_s is None:
            wall_timeout_s = WALL_BACKSTOP_S[0] + WALL_BACKSTOP_S[1] * (timeout or 0.0)
        wall_end = time.monotonic() + wall_timeout_s
        if self._sim_ms is None:
            self.pump(wall_timeout_s, lambda v: v._sim_ms is not None)
            if self._sim_ms is None:
                raise ClientError(f"no telemetry stamped with the vehicle's time within {wall_timeout_s:g} s "
                                  f"waiting for {what}")
        start = self.sim_time_s
        deadline = math.inf if timeout is None else start + timeout
        outcome: list = []

        def until(v):
            if v.sim_time_s > deadline:
                outcome.append(None)
                return True
            value = predicate(v)
            if value:
                outcome.append(value)
            return value

        while not outcome:
            left = wall_end - time.monotonic()
            if left <= 0:
                raise ClientError(f"gave up on the wall-clock backstop ({wall_timeout_s:g} s) waiting for {what}: "
                                  f"simulated time went from {start:.3f} to {self.sim_time_s:.3f} s"
                                  + self._last_text())
            self.pump(min(left, 0.5), until)
        if outcome[0] is None:
            raise ClientError(f"timed out after {timeout:g} simulated s (at t = {self.sim_time_s:.3f} s) waiting "
                              f"for {what}" + self._last_text())
        return outcome[0]

    def wait_sim(self, seconds: float, wall_timeout_s: float | None = None) -> float:
        """Let ``seconds`` of simulated time pass (reading telemetry, sending heartbeats); returns the time."""
        if not (seconds >= 0 and math.isfinite(seconds)):
            raise ValueError(f"wait_sim: seconds must be >= 0, got {seconds!r}")
        if wall_timeout_s is None:
            wall_timeout_s = WALL_BACKSTOP_S[0] + WALL_BACKSTOP_S[1] * seconds
        if self._sim_ms is None:
            self.wait_sim_until(lambda v: True, None, "the vehicle's time", wall_timeout_s)
        target = self.sim_time_s + seconds
        self.wait_sim_until(lambda v: v.sim_time_s >= target, None, f"simulated time {target:.3f} s",
                            wall_timeout_s)
        return self.sim_time_s

    def wait_altitude(self, alt_m: float, within: float = 0.1, timeout: float = 20.0,
                      wall_timeout_s: float | None = None) -> float:
        """The altitude above home [m] once it is within ``within`` m of ``alt_m``, within ``timeout`` simulated
        seconds; returns it."""
        got = self.wait_sim_until(lambda v: abs(v.altitude_m - alt_m) <= within and (v.altitude_m,),
                                  timeout, f"altitude {alt_m:g} +- {within:g} m (last {self.altitude_m:.2f} m)",
                                  wall_timeout_s)
        return got[0]

    def wait_mode(self, name: str, timeout: float = 10.0, wall_timeout_s: float | None = None) -> str:
        """Wait for the heartbeat to report mode ``name``, within ``timeout`` simulated seconds."""
        number = MODES.get(name.upper())
        if number is None:
            raise ClientError(f"unknown mode {name!r}; known: {', '.join(MODES)}")
        self.wait_sim_until(lambda v: v.heartbeat is not None and v.heartbeat.custom_mode == number, timeout,
                            f"mode {name.upper()} in the heartbeat", wall_timeout_s)
        return name.upper()

    def wait_armed(self, timeout: float = 10.0, wall_timeout_s: float | None = None) -> None:
        """Wait for the heartbeat to report armed, within ``timeout`` simulated seconds."""
        self.wait_sim_until(lambda v: v.armed, timeout, "armed in the heartbeat", wall_timeout_s)

    def wait_disarmed(self, timeout: float = 60.0, wall_timeout_s: float | None = None) -> None:
        """Wait for the heartbeat to report disarmed (the vehicle's own disarm after LAND, say), within ``timeout``
        simulated seconds."""
        self.wait_sim_until(lambda v: not v.armed, timeout, "disarmed in the heartbeat", wall_timeout_s)

    def wait_landed(self, timeout: float = 60.0, wall_timeout_s: float | None = None) -> None:
        """Wait for EXTENDED_SYS_STATE to report MAV_LANDED_STATE_ON_GROUND, within ``timeout`` simulated
        seconds."""
        on_ground = mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND
        self.wait_sim_until(lambda v: "EXTENDED_SYS_STATE" in v.latest and v.landed_state == on_ground, timeout,
                            "landed (EXTENDED_SYS_STATE on the ground)", wall_timeout_s)

    def set_message_rate(self, message: str, hz: float) -> int:
        """Ask for ``message`` (a name, e.g. "GLOBAL_POSITION_INT") at ``hz`` of wall clock (MAV_CMD_SET_MESSAGE_
        INTERVAL); the COMMAND_ACK's result."""
        msg_id = getattr(mavutil.mavlink, f"MAVLINK_MSG_ID_{message.upper()}", None)
        if msg_id is None:
            raise ClientError(f"unknown message {message!r}")
        if not hz > 0:
            raise ValueError(f"set_message_rate: hz must be > 0, got {hz!r}")
        return self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def _last_text(self) -> str:
        return f"; last vehicle message: {self.statustexts[-1]}" if self.statustexts else ""

    # --- state ---------------------------------------------------------------------------------------
    @property
    def heartbeat(self):
        """The vehicle's last HEARTBEAT (a pymavlink message), or None before any."""
        return self.latest.get("HEARTBEAT")

    @property
    def armed(self) -> bool:
        """Armed, as the last heartbeat says (MAV_MODE_FLAG_SAFETY_ARMED)."""
        hb = self.heartbeat
        return bool(hb and hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        """The flight mode's ArduCopter name from the last heartbeat (\"GUIDED\"); \"?\" before any."""
        hb = self.heartbeat
        return MODE_NAMES.get(hb.custom_mode, str(hb.custom_mode)) if hb else "?"

    @property
    def altitude_m(self) -> float:
        """Height above home [m] from GLOBAL_POSITION_INT's relative_alt; NaN before any."""
        g = self.latest.get("GLOBAL_POSITION_INT")
        return g.relative_alt / 1000.0 if g else math.nan

    @property
    def local_ned(self) -> tuple[float, float, float]:
        """(north, east, down) [m] from home, from LOCAL_POSITION_NED; NaNs before any."""
        p = self.latest.get("LOCAL_POSITION_NED")
        return (p.x, p.y, p.z) if p else (math.nan,) * 3

    @property
    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE's MAV_LANDED_STATE (1 on the ground, 2 in the air, 3 taking off, 4 landing; 0
        unknown)."""
        e = self.latest.get("EXTENDED_SYS_STATE")
        return e.landed_state if e else 0

    @property
    def prearm_ok(self) -> bool:
        """The pre-arm checks pass, as SYS_STATUS's MAV_SYS_STATUS_PREARM_CHECK health bit says."""
        s = self.latest.get("SYS_STATUS")
        return bool(s and s.onboard_control_sensors_health & mavutil.mavlink.MAV_SYS_STATUS_PREARM_CHECK)

    # --- commands ------------------------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout_s: float = 1.0, retries: int = 3) -> int:
        """Send COMMAND_LONG ``command`` with up to seven ``params`` (the confirmation field counts the retries) and
        return the COMMAND_ACK's MAV_RESULT (0 ACCEPTED; ``RESULT_NAMES``); ClientError if no ack comes."""
        p = list(params) + [0.0] * (7 - len(params))
        self.latest.pop("COMMAND_ACK", None)         # an old ack must not answer this command
        for attempt in range(retries + 1):
            self.conn.mav.command_long_send(self.target_system, 1, command, attempt, *p)
            ack = self.pump(timeout_s, lambda v: _ack_for(v, command))
            if ack is not None:
                self.latest.pop("COMMAND_ACK", None)
                return ack.result
        raise ClientError(f"no COMMAND_ACK for command {command} after {retries + 1} tries")

    def set_mode(self, name: str, timeout_s: float = 5.0) -> int:
        """Change mode by ArduCopter's name (DO_SET_MODE); once accepted, wait for the heartbeat to show it. The
        MAV_RESULT."""
        number = MODES.get(name.upper())
        if number is None:
            raise ClientError(f"unknown mode {name!r}; known: {', '.join(MODES)}")
        result = self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, number)
        if result == 0:
            self.wait(lambda v: v.heartbeat.custom_mode == number, timeout_s, f"mode {name.upper()} in the heartbeat")
        return result

    def arm(self, force: bool = False, timeout_s: float = 5.0) -> int:
        """Arm (``force``: past the pre-arm checks, p2 = 2989); once accepted, wait for the heartbeat. The MAV_RESULT
        (FAILED with a \"PreArm: ...\" text in ``statustexts`` when a check fails)."""
        result = self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989 if force else 0)
        if result == 0:
            self.wait(lambda v: v.armed, timeout_s, "armed in the heartbeat")
        return result

    def disarm(self, force: bool = False, timeout_s: float = 5.0) -> int:
        """Disarm (``force``: even in the air, p2 = 21196); once accepted, wait for the heartbeat. The MAV_RESULT."""
        result = self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)
        if result == 0:
            self.wait(lambda v: not v.armed, timeout_s, "disarmed in the heartbeat")
        return result

    def takeoff(self, alt_m: float) -> int:
        """NAV_TAKEOFF to ``alt_m`` above home (armed, in GUIDED, on the ground). The MAV_RESULT; the climb is not
        waited for (``wait_altitude``)."""
        return self.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)

    def goto_local(self, north_m: float, east_m: float, up_m: float) -> None:
        """Send a GUIDED position target (SET_POSITION_TARGET_LOCAL_NED, position only): ``north_m``, ``east_m``
        from home and ``up_m`` above it. Not acknowledged: watch ``local_ned`` and ``altitude_m``."""
        ignore_all_but_position = 0b0000_1111_1111_1000
        self.conn.mav.set_position_target_local_ned_send(0, self.target_system, 1,
                                                         mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                                                         ignore_all_but_position, north_m, east_m, -up_m,
                                                         0, 0, 0, 0, 0, 0, 0, 0)

    # --- the pilot's sticks -----------------------------------------------------------------------------
    def sticks_rc(self, roll: int = 1500, pitch: int = 1500, throttle: int = 1500, yaw: int = 1500) -> None:
        """Fly by hand with RC_CHANNELS_OVERRIDE (channels 1-4 as ArduCopter maps them, [us]), re-sent every
        ``sticks_every_s`` while the client pumps; the first one goes now."""
        self.sticks = ("rc", (roll, pitch, throttle, yaw))
        self._send_sticks()

    def sticks_manual(self, x: int = 0, y: int = 0, z: int = 500, r: int = 0) -> None:
        """Fly by hand with MANUAL_CONTROL, QGroundControl's joystick: x pitch (forward +), y roll (right +),
        r yaw -1000..1000, z throttle 0..1000 (500 mid stick), re-sent while the client pumps."""
        self.sticks = ("manual", (x, y, z, r))
        self._send_sticks()

    def release_sticks(self) -> None:
        """Stop sending the sticks (to the vehicle: the pilot's input is lost)."""
        self.sticks = None

    def _send_sticks(self) -> None:
        kind, v = self.sticks
        if kind == "rc":
            self.conn.mav.rc_channels_override_send(self.target_system, 1, *v, *([0] * 14))
        else:
            self.conn.mav.manual_control_send(self.target_system, *v, 0)

    # --- missions, fences, rally points (MAVLink's mission protocol: hexlink.gcs.plans) ---------------------------
    def upload_mission(self, items_or_path: Sequence[Item] | str | Path, mission_type: int | str = MISSION,
                       timeout_s: float = 30.0) -> int:
        """Upload a plan of ``mission_type`` (MISSION 0, FENCE 1, RALLY 2, or "mission", "fence", "rally"): a list of
        ``hexlink.gcs.plans.Item`` (a MISSION's item 0 is home) or a QGC WPL 110 or ``.plan`` file (that type's
        part). The MISSION_ACK's MAV_MISSION_RESULT (0 ACCEPTED; ``plans.RESULT_NAMES``); ClientError if the
        exchange stalls; ``plans.PlanError`` for a file or item that cannot be sent. Accepted, the items are kept in
        ``plans`` (``wait_waypoint(within_m=...)`` measures against them)."""
        t = plans._type(mission_type)
        items = plans.load(items_or_path).of_type(t) if isinstance(items_or_path, str | Path) else list(items_or_path)
        result = _transfer(plans.upload, self, items, t, timeout_s)
        if result == 0:
            self.plans[t] = list(items)
            if t == MISSION:
                self._mark_mission()
        return result

    def upload_fence(self, items_or_path: Sequence[Item] | str | Path, timeout_s: float = 30.0) -> int:
        """``upload_mission`` of a FENCE plan (polygon and circle items, inclusion or exclusion, a return point)."""
        return self.upload_mission(items_or_path, plans.FENCE, timeout_s)

    def upload_rally(self, items_or_path: Sequence[Item] | str | Path, timeout_s: float = 30.0) -> int:
        """``upload_mission`` of a RALLY plan (NAV_RALLY_POINT items)."""
        return self.upload_mission(items_or_path, plans.RALLY, timeout_s)

    def upload_plan(self, path_or_plan: str | Path | Plan, timeout_s: float = 30.0) -> dict[str, int]:
        """Each non-empty part of a plan file (or ``Plan``): mission, fence, rally; their MAV_MISSION_RESULTs by
        name."""
        plan = path_or_plan if isinstance(path_or_plan, Plan) else plans.load(path_or_plan)
        return {plans.TYPE_NAMES[t]: self.upload_mission(plan.of_type(t), t, timeout_s)
                for t in plans.TYPE_NAMES if plan.of_type(t)}

    def download_mission(self, mission_type: int | str = MISSION) -> list[Item]:
        """The vehicle's plan of ``mission_type`` as items (kept in ``plans``); ClientError if it stalls."""
        t = plans._type(mission_type)
        items = _transfer(plans.download, self, t)
        self.plans[t] = items
        return items

    def clear_mission(self, mission_type: int | str = MISSION) -> int:
        """MISSION_CLEAR_ALL of ``mission_type``: the MAV_MISSION_RESULT."""
        t = plans._type(mission_type)
        result = _transfer(plans.clear, self, t)
        if result == 0:
            self.plans.pop(t, None)
        return result

    def start_mission(self, timeout_s: float = 5.0) -> int:
        """MAV_CMD_MISSION_START: AUTO, flying the mission from its start (or resuming it, as ArduCopter's
        MIS_RESTART says; armed first, in GUIDED say). Once accepted, waits for the heartbeat to show AUTO; the
        MAV_RESULT. ``wait_waypoint`` counts the items reached from here."""
        self._mark_mission()
        result = self.command(mavutil.mavlink.MAV_CMD_MISSION_START, 0, 0)
        if result == 0:
            auto = MODES["AUTO"]
            self.wait(lambda v: v.heartbeat.custom_mode == auto, timeout_s, "mode AUTO in the heartbeat")
        return result

    def _mark_mission(self) -> None:
        self._reached_from = len(self.reached)
        self._currents = self._currents[-1:]

    @property
    def mission_seq(self) -> int | None:
        """The item AUTO flies, as MISSION_CURRENT last said (None before any)."""
        m = self.latest.get("MISSION_CURRENT")
        return int(m.seq) if m is not None else None

    @property
    def home(self) -> Home | None:
        """Home as HOME_POSITION last said (None before any)."""
        h = self.latest.get("HOME_POSITION")
        return None if h is None else Home(h.latitude / 1e7, h.longitude / 1e7, h.altitude / 1000.0)

    def wait_home(self, timeout_s: float = 5.0) -> Home:
        """Home (HOME_POSITION, asked for with MAV_CMD_GET_HOME_POSITION if none came yet), within ``timeout_s``
        of wall clock."""
        if self.home is None:
            self.command(mavutil.mavlink.MAV_CMD_GET_HOME_POSITION)
            self.wait(lambda v: v.home is not None, timeout_s, "HOME_POSITION")
        return self.home

    def wait_waypoint(self, seq: int, timeout: float = 60.0, within_m: float | None = None, times: int = 1,
                      wall_timeout_s: float | None = None) -> float:
        """Wait for mission item ``seq`` to be reached ``times`` times since the last ``start_mission`` (or mission
        upload), within ``timeout`` simulated seconds; returns the simulated time of that reach. Reached is the
        vehicle's MISSION_ITEM_REACHED; for ``times`` 1 also MISSION_CURRENT moving on from ``seq`` to a later item
        (a lost MISSION_ITEM_REACHED). ``within_m``: the vehicle then (its GLOBAL_POSITION_INT) must be within that
        distance of the item's position in ``plans`` (an item without latitude and longitude, a takeoff where the
        vehicle is: its altitude only), else ClientError (also when where it was is not known)."""
        if times < 1:
            raise ValueError(f"wait_waypoint: times must be at least 1, got {times!r}")
        item = None
        if within_m is not None:
            mission = self.plans.get(MISSION, [])
            if not 0 <= seq < len(mission):
                raise ClientError(f"wait_waypoint: within_m needs item {seq}'s position: upload or download the "
                                  f"mission with this Vehicle first ({len(mission)} items known)")
            item = mission[seq]

        def done(v):
            hits = [r for r in v.reached[v._reached_from:] if r[0] == seq]
            if len(hits) >= times:
                return hits[times - 1]
            c = v._currents
            if times == 1 and seq in c and any(later > seq for later in c[c.index(seq) + 1:]):
                return (seq, v.sim_time_s, None)              # where it was then is not known
            return None
        _, t, pos = self.wait_sim_until(done, timeout, f"mission item {seq} reached"
                                        + (f" {times} times" if times > 1 else ""), wall_timeout_s)
        if item is not None:
            off = _distance_m(item, pos)
            if off is None or off > within_m:
                raise ClientError(f"mission item {seq} reached at t = {t:.2f} s, "
                                  + (f"{off:.2f} m from it, more than {within_m:g} m" if off is not None
                                     else "where is not known (its MISSION_ITEM_REACHED was lost, MISSION_CURRENT "
                                          "moved on, or no position had come)"))
        return t

    # --- parameters ----------------------------------------------------------------------------------
    def param_get(self, name: str, timeout_s: float = 3.0) -> float:
        """The value of parameter ``name`` (PARAM_REQUEST_READ, up to three tries); ClientError if none comes."""
        for _ in range(3):
            self.conn.mav.param_request_read_send(self.target_system, 1, name.encode(), -1)
            m = self.pump(timeout_s / 3, lambda v: _param_named(v, name))
            if m is not None:
                return m.param_value
        raise ClientError(f"no PARAM_VALUE for {name}")

    def param_set(self, name: str, value: float, timeout_s: float = 3.0) -> float:
        """Set and return the echoed value (the old one if the vehicle refused the new one)."""
        self.latest.pop("PARAM_VALUE", None)
        for _ in range(3):
            self.conn.mav.param_set_send(self.target_system, 1, name.encode(), float(value),
                                         mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            m = self.pump(timeout_s / 3, lambda v: _param_named(v, name))
            if m is not None:
                return m.param_value
        raise ClientError(f"no PARAM_VALUE echo for {name}")

    def param_list(self, timeout_s: float = 10.0) -> dict[str, float]:
        """Every parameter, by name (PARAM_REQUEST_LIST); ClientError if the list is incomplete after ``timeout_s``."""
        got: dict[str, float] = {}
        count = [None]

        def collect(v):
            m = v.latest.pop("PARAM_VALUE", None)
            if m is not None:
                got[m.param_id] = m.param_value
                count[0] = m.param_count
            return count[0] is not None and len(got) >= count[0]

        self.conn.mav.param_request_list_send(self.target_system, 1)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and not collect(self):
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is not None:
                self._store(m)
        if count[0] is None or len(got) < count[0]:
            raise ClientError(f"parameter list incomplete: {len(got)} of {count[0]}")
        return got

    def close(self) -> None:
        """Close the connection (the vehicle sees a TCP client leave; a UDP one just falls silent)."""
        self.conn.close()


def _transfer(step, *args):
    """A mission-protocol step; its stall as ClientError, like every other step of this client."""
    try:
        return step(*args)
    except plans.TransferError as exc:
        raise ClientError(str(exc)) from None


def _distance_m(item: Item, pos) -> float | None:
    """How far a GLOBAL_POSITION_INT is from an item's position [m] (its altitude only without latitude and
    longitude); None without a position."""
    if pos is None:
        return None
    up = pos.alt / 1000.0 if item.frame in plans.ABSOLUTE_FRAMES else pos.relative_alt / 1000.0
    dz = up - item.z
    if item.frame not in plans.GLOBAL_FRAMES or (item.x, item.y) == (0.0, 0.0):
        return abs(dz)
    north, east, _ = plans.local_of(Home(pos.lat / 1e7, pos.lon / 1e7, 0.0), item)
    return math.sqrt(north * north + east * east + dz * dz)


def _ack_for(v: Vehicle, command: int):
    a = v.latest.get("COMMAND_ACK")
    return a if a is not None and a.command == command else None


def _param_named(v: Vehicle, name: str):
    m = v.latest.get("PARAM_VALUE")
    return m if m is not None and m.param_id == name else None
