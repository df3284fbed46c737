"""`hexlink arm | disarm | takeoff | land | mode | param | watch`: a small ground station on the command line."""

from __future__ import annotations

import math
import sys
import time

from firmware_model.modes import Mode
from hexlink.gcs.client import RESULT_NAMES, ClientError, Vehicle, default_url

WATCH_PERIOD_S = 0.5
PARAM_MESSAGES_S = 0.5      # after a PARAM_SET's echo: how long the vehicle's warnings about it may trail
MAV_SEVERITY_WARNING = 4
MAV_CMD_RUN_PREARM_CHECKS = 401
PREARM_ASK_S = 5.0          # hexlink watch: how often it asks a vehicle failing its pre-arm checks why


def add_client_commands(sub, url_help: str, func) -> None:
    def common(p):
        p.add_argument("--connect", metavar="URL", help=url_help)
        p.add_argument("--instance", type=int, default=0, help="the pair's --instance (default 0)")
        p.add_argument("--timeout", type=float, default=20.0, help="seconds to wait for the vehicle")
        p.add_argument("--signing-passphrase", metavar="TEXT", help="sign (MAVLink 2) with SHA-256 of TEXT, for a "
                                                                    "vehicle started with --signing-passphrase")
        p.set_defaults(func=func)

    p = sub.add_parser("arm", help="arm the motors")
    p.add_argument("--force", action="store_true", help="skip the pre-arm checks (param2 = 2989)")
    common(p)
    p = sub.add_parser("disarm", help="disarm the motors")
    p.add_argument("--force", action="store_true", help="even in flight (param2 = 21196)")
    common(p)
    p = sub.add_parser("takeoff", help="take off to ALT metres above home (armed, in GUIDED)")
    p.add_argument("alt", type=float)
    common(p)
    common(sub.add_parser("land", help="switch to LAND: descend, touch down, disarm"))
    p = sub.add_parser("mode", help=f"change flight mode by ArduCopter's name (hexlink's own vehicle flies "
                                    f"{', '.join(m.name for m in Mode)})")
    p.add_argument("name")
    common(p)
    p = sub.add_parser("param", help="parameters: get NAME | set NAME VALUE | list [PATTERN]")
    p.add_argument("action", choices=("get", "set", "list"))
    p.add_argument("name", nargs="?")
    p.add_argument("value", nargs="?", type=float)
    common(p)
    p = sub.add_parser("watch", help="a live one-screen status of the vehicle")
    p.add_argument("--seconds", type=float, default=None, help="stop after this long (default: until Ctrl-C)")
    common(p)


def _connect(args) -> Vehicle:
    # only `watch` stays connected: the others would trip the GCS failsafe when they exit
    return Vehicle(args.connect or default_url(args.instance), timeout_s=args.timeout,
                   send_heartbeats=args.command == "watch", signing_passphrase=args.signing_passphrase)


def _result(name: str, code: int, v: Vehicle) -> int:
    text = RESULT_NAMES.get(code, str(code))
    why = f" ({v.statustexts[-1]})" if code != 0 and v.statustexts else ""
    print(f"{name}: {text}{why}")
    return 0 if code == 0 else 1


def run_client_command(args) -> int:
    try:
        v = _connect(args)
    except ClientError as exc:
        print(f"hexlink {args.command}: {exc}", file=sys.stderr)
        return 1
    try:
        c = args.command
        if c == "arm":
            return _result("arm", v.arm(force=args.force), v)
        if c == "disarm":
            return _result("disarm", v.disarm(force=args.force), v)
        if c == "takeoff":
            return _result(f"takeoff {args.alt:g}", v.takeoff(args.alt), v)
        if c == "land":
            return _result("mode LAND", v.set_mode("LAND"), v)
        if c == "mode":
            return _result(f"mode {args.name.upper()}", v.set_mode(args.name), v)
        if c == "param":
            return _param(args, v)
        if c == "watch":
            return watch(v, args.seconds)
        return 2
    except ClientError as exc:
        print(f"hexlink {args.command}: {exc}", file=sys.stderr)
        return 1
    finally:
        v.close()


def _param(args, v: Vehicle) -> int:
    if args.action == "list":
        params = v.param_list()
        for name in sorted(params):
            if args.name is None or args.name.upper() in name:
                print(f"{name:<16} {params[name]:g}")
        return 0
    if not args.name:
        print("hexlink param: a parameter NAME is needed", file=sys.stderr)
        return 2
    name = args.name.upper()
    if args.action == "get":
        print(f"{name} {v.param_get(name):g}")
        return 0
    if args.value is None or not math.isfinite(args.value):
        print("hexlink param set: a finite VALUE is needed", file=sys.stderr)
        return 2
    said = _vehicle_warnings(v)
    echoed = v.param_set(name, args.value)
    ok = math.isclose(echoed, args.value, rel_tol=1e-6, abs_tol=1e-9)
    print(f"{name} {echoed:g}" + ("" if ok else f" (refused: {v.statustexts[-1] if v.statustexts else 'kept'})"))
    if ok:
        # an accepted value may still come with a warning (gains beyond the sampled-control limit,
        # docs/autopilot.md): the vehicle sends it with the echo; a late one is waited for, briefly
        v.pump(PARAM_MESSAGES_S)
        for text in said:
            print(f"warning: {text}")
    return 0 if ok else 1


def _vehicle_warnings(v: Vehicle) -> list[str]:
    """The vehicle's STATUSTEXTs of severity WARNING or worse from now on, collected as they arrive."""
    said: list[str] = []

    def hook(_conn, m) -> None:
        if m.get_type() == "STATUSTEXT" and m.get_srcSystem() == v.target_system \
                and m.severity <= MAV_SEVERITY_WARNING:
            said.append(m.text)

    v.conn.message_hooks.append(hook)
    return said


def status_lines(v: Vehicle, prearm_why: str | None = None) -> list[str]:
    hb = v.heartbeat
    att = v.latest.get("ATTITUDE")
    sys_st = v.latest.get("SYS_STATUS")
    n, e, d = v.local_ned
    landed = {0: "?", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}.get(v.landed_state, "?")
    hb_age = time.monotonic() - v._hb_wall if getattr(v, "_hb_wall", None) else math.nan
    lines = [f"vehicle system {v.target_system} on {v.url}",
             f"mode {v.mode:<10} {'ARMED' if v.armed else 'disarmed':<9} {landed:<11} "
             f"pre-arm {'ok' if v.prearm_ok else 'FAIL: ' + (prearm_why or 'asking the vehicle why')}",
             f"altitude {v.altitude_m:7.2f} m   north {n:7.2f} m   east {e:7.2f} m"]
    if att:
        lines.append(f"attitude roll {math.degrees(att.roll):6.1f}  pitch {math.degrees(att.pitch):6.1f}  "
                     f"yaw {math.degrees(att.yaw):6.1f} deg")
    if sys_st:
        lines.append(f"link: sim-link drop {sys_st.drop_rate_comm / 100:.2f} %, errors {sys_st.errors_comm}; "
                     f"heartbeat age {hb_age:.1f} s; {v.received} messages received")
    named = {k[6:]: m.value for k, m in v.latest.items() if k.startswith("NAMED:")}
    if named:
        lines.append("loop p99: period error {:.2f} ms, compute {:.2f} ms, sensor age {:.2f} ms; late ticks {:.0f}; "
                     "sim-link loss {:.2f} %".format(named.get("LOOP_ERR", math.nan), named.get("LOOP_CPU", math.nan),
                                                     named.get("SENS_AGE", math.nan), named.get("LOOP_OVR", math.nan),
                                                     named.get("SIM_LOSS", math.nan)))
    if v.statustexts:
        lines.append(f"last message: {v.statustexts[-1]}")
    if hb is None:
        lines.append("no heartbeat")
    return lines


class PrearmReason:
    """Why the vehicle's pre-arm checks fail, as a ground station learns it: while SYS_STATUS says they fail and
    the vehicle is disarmed, ask with RUN_PREARM_CHECKS every ``PREARM_ASK_S`` (ArduCopter and hexlink then say
    each failure in a "PreArm: ..." STATUSTEXT) and keep the latest such text."""

    def __init__(self, v: Vehicle):
        self.v = v
        self.why: str | None = None
        self.next_ask = 0.0
        self.seen = v.texts_received

    def update(self) -> str | None:
        v = self.v
        new = min(v.texts_received - self.seen, len(v.statustexts))
        self.seen = v.texts_received
        for text in list(v.statustexts)[len(v.statustexts) - new:]:
            if text.startswith("PreArm:"):
                self.why = text[len("PreArm:"):].strip()
        if v.prearm_ok or v.armed or "SYS_STATUS" not in v.latest:
            self.why = None
            return None
        now = time.monotonic()
        if now >= self.next_ask:
            self.next_ask = now + PREARM_ASK_S
            v.conn.mav.command_long_send(v.target_system, 1, MAV_CMD_RUN_PREARM_CHECKS, 0, 0, 0, 0, 0, 0, 0, 0)
        return self.why


def watch(v: Vehicle, seconds: float | None) -> int:
    end = None if seconds is None else time.monotonic() + seconds
    tty = sys.stdout.isatty()
    prearm = PrearmReason(v)
    try:
        while end is None or time.monotonic() < end:
            before = v.heartbeat
            v.pump(WATCH_PERIOD_S)
            if v.heartbeat is not before:
                v._hb_wall = time.monotonic()
            text = "\n".join(status_lines(v, prearm.update()))
            print(("\x1b[H\x1b[J" if tty else "") + text + ("" if tty else "\n---"), flush=True)
    except KeyboardInterrupt:
        pass
    return 0
