#!/usr/bin/env python3
"""Take off, hold and land a copter with plain pymavlink: what a user's own ground-station script does.

Works against `hexlink sitl` (or `hexlink demo`'s pair) and against any ArduCopter: it asks for the streams it
needs, retries arming until the pre-arm checks pass, switches to GUIDED, sends NAV_TAKEOFF, waits for the
altitude, holds, switches to LAND and waits for the vehicle to disarm itself. It prints what it saw as one JSON
line (mode changes, the highest altitude, touchdown, the vehicle's messages) and exits 0 only if every step
succeeded. It imports nothing from hexlink, so it is also a template for your own scripts.

    hexlink sitl &                                   # or: hexlink sitl --speedup 5
    python tools/fly_pymavlink.py --alt 5 --hold 5   # udpin:127.0.0.1:14550; any URL with --connect
    python tools/fly_pymavlink.py --instance 2       # the pair of `hexlink sitl --instance 2`: UDP 14570
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from pymavlink import mavutil

GUIDED, LAND = 4, 9           # ArduCopter custom modes
STREAM_HZ = 10


class Flight:
    def __init__(self, url: str, timeout_s: float):
        self.conn = mavutil.mavlink_connection(url, source_system=251, source_component=190)
        self.timeout_s = timeout_s
        self.texts: list[str] = []
        self.alt_m = float("nan")
        self.max_alt_m = 0.0
        self.armed = False
        self.mode = -1
        self.modes_seen: list[int] = []
        self.ack = None
        self._next_hb = 0.0

    def pump(self, seconds: float, until=None) -> bool:
        """Read messages for up to ``seconds`` (sending our 1 Hz GCS heartbeat); True as soon as ``until()``."""
        end = time.monotonic() + seconds
        while True:
            if until is not None and until():
                return True
            now = time.monotonic()
            if now >= end:
                return False
            if now >= self._next_hb:
                self._next_hb = now + 1.0
                self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                             0, 0, 0)
            m = self.conn.recv_match(blocking=True, timeout=min(0.1, end - now))
            if m is None or m.get_type() == "BAD_DATA" or m.get_srcSystem() != self.conn.target_system:
                continue
            kind = m.get_type()
            if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.armed = bool(m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                if m.custom_mode != self.mode:
                    self.mode = m.custom_mode
                    self.modes_seen.append(self.mode)
            elif kind == "GLOBAL_POSITION_INT":
                self.alt_m = m.relative_alt / 1000.0
                self.max_alt_m = max(self.max_alt_m, self.alt_m)
            elif kind == "STATUSTEXT":
                self.texts.append(m.text)
            elif kind == "COMMAND_ACK":
                self.ack = m

    def wait(self, until, seconds: float, what: str) -> None:
        if not self.pump(seconds, until):
            raise RuntimeError(f"timed out after {seconds:g} s waiting for {what}"
                               + (f" (last message: {self.texts[-1]})" if self.texts else ""))

    def command(self, command: int, *params: float, retries: int = 5) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.ack = None
        for attempt in range(retries):
            self.conn.mav.command_long_send(self.conn.target_system, 1, command, attempt, *p)
            if self.pump(1.0, lambda: self.ack is not None and self.ack.command == command):
                return self.ack.result
        raise RuntimeError(f"no COMMAND_ACK for command {command}")

    def set_mode(self, mode: int) -> None:
        self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
        self.wait(lambda: self.mode == mode, 10, f"mode {mode}")


def fly(args) -> dict:
    f = Flight(args.connect, args.timeout)
    hb = f.conn.wait_heartbeat(timeout=args.timeout)
    if hb is None:
        raise RuntimeError(f"no heartbeat on {args.connect} within {args.timeout:g} s")
    f.conn.target_system = hb.get_srcSystem()
    for stream in (mavutil.mavlink.MAV_DATA_STREAM_ALL,):      # ArduPilot sends streams only when asked
        f.conn.mav.request_data_stream_send(f.conn.target_system, 1, stream, STREAM_HZ, 1)
    f.wait(lambda: f.alt_m == f.alt_m, 30, "a position")
    f.set_mode(GUIDED)
    end = time.monotonic() + args.timeout                       # pre-arm checks (an EKF settling) may take a while
    while True:
        if f.mode != GUIDED:        # an ArduCopter told early in its boot can fall back to its initial mode
            f.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
            f.pump(0.5)
        elif f.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
            break
        else:
            f.pump(1.0)
        if time.monotonic() > end:
            raise RuntimeError("GUIDED and armed refused: " + (f.texts[-1] if f.texts else "no reason given"))
    f.wait(lambda: f.armed, 10, "armed")
    if f.mode != GUIDED:
        raise RuntimeError(f"armed in mode {f.mode}, not GUIDED")
    if f.command(mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, args.alt) != 0:
        raise RuntimeError("takeoff refused: " + (f.texts[-1] if f.texts else "no reason given"))
    t0 = time.monotonic()
    f.wait(lambda: f.alt_m > args.alt - 0.3, args.timeout, f"{args.alt:g} m")
    reached_s = time.monotonic() - t0
    f.pump(args.hold)
    hold_alt = f.alt_m
    f.set_mode(LAND)
    f.wait(lambda: not f.armed, args.timeout, "the landing and the vehicle's own disarm")
    return {"ok": True, "system": f.conn.target_system, "reached_s": reached_s, "hold_altitude_m": hold_alt,
            "max_altitude_m": f.max_alt_m, "final_altitude_m": f.alt_m, "modes_seen": f.modes_seen,
            "messages": f.texts[-10:]}


def instance(text: str) -> int:
    """``--instance N``: hexlink's instance N has every port shifted by 10 N (GCS UDP 14550 + 10 N)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if not 0 <= n <= 254:
        raise argparse.ArgumentTypeError(f"must be in 0..254, got {n}")
    return n


def default_url(n: int) -> str:
    """Where the vehicle of instance ``n`` sends its ground-station telemetry: UDP 14550 + 10 n on 127.0.0.1."""
    return f"udpin:127.0.0.1:{14550 + 10 * n}"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, with ``connect`` filled in for the ``--instance`` when not given."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", metavar="URL", help="the vehicle's link (pymavlink URL; default "
                                                    "udpin:127.0.0.1:14550+10N, N the --instance)")
    p.add_argument("--instance", type=instance, default=0, metavar="N", help="the hexlink instance (default 0)")
    p.add_argument("--alt", type=float, default=5.0, help="takeoff altitude above home [m]")
    p.add_argument("--hold", type=float, default=5.0, help="seconds of wall clock to hold before landing")
    p.add_argument("--timeout", type=float, default=60.0, help="the most any one step may take [s of wall clock]")
    args = p.parse_args(argv)
    args.connect = args.connect or default_url(args.instance)
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        out = fly(args)
    except (RuntimeError, OSError) as exc:
        print(json.dumps({"ok": False, "error": str(exc)}))
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
