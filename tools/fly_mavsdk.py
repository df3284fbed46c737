#!/usr/bin/env python3
"""Take off, hold and land with MAVSDK-Python (4.x): arm, set_takeoff_altitude, takeoff, land, as a MAVSDK app does.

It connects as a ground station, asks for the telemetry it reads (ArduPilot streams only on request), waits for a
position, arms and takes off (retrying both while the autopilot's pre-arm checks or its position estimate refuse),
waits for the altitude, holds, lands and waits until the vehicle reports it is on the ground and disarmed. It
prints one JSON line with what MAVSDK reported at each step (armed, in air, the flight mode while flying, the
altitude reached, the landed state) and exits 0 only if every step succeeded. Nothing from hexlink is imported.

    hexlink sitl --speedup 2 &
    python tools/fly_mavsdk.py                       # udpin://127.0.0.1:14550; any URL with --connect
    python tools/fly_mavsdk.py --instance 2          # the pair of `hexlink sitl --instance 2`: UDP 14570
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time

import mavsdk.asyncio as mavsdk_async
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode, LandedState


async def until(get, check, timeout: float, what: str):
    """Poll ``get()`` until ``check`` holds (bounded by ``timeout`` seconds)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = await asyncio.wait_for(get(), 5)
        if check(v):
            return v
        await asyncio.sleep(0.2)
    raise RuntimeError(f"MAVSDK never reported {what} within {timeout:g} s")


async def fly(url: str, alt: float, hold: float, timeout: float) -> dict:
    sdk = mavsdk_async.Mavsdk(mavsdk_async.Configuration.create_with_component_type(
        mavsdk_async.ComponentType.GROUND_STATION))
    await sdk.add_any_connection(url)
    system = await sdk.first_autopilot(timeout_s=timeout)
    if system is None:
        raise RuntimeError(f"no autopilot on {url} within {timeout:g} s")
    action, tel = ActionAsync(system), TelemetryAsync(system)
    seen: dict = {}
    # ArduPilot streams only what it is asked for (its SRx_* rates are 0 in SITL): ask, as a MAVSDK app must. An
    # autopilot that streams anyway (hexlink) may refuse a rate; the telemetry comes all the same.
    for set_rate in (tel.set_rate_position, tel.set_rate_in_air, tel.set_rate_landed_state):
        try:
            await asyncio.wait_for(set_rate(10.0), 5)
        except Exception:                   # TelemetryError, or no answer: the default streams have to do
            pass
    await until(tel.position, lambda p: not math.isnan(p.relative_altitude_m), timeout, "a position")
    end = time.monotonic() + timeout
    while True:
        # Arm and take off, again until both are accepted: an ArduCopter may arm before its EKF has a position
        # (in STABILIZE) and then refuse the GUIDED takeoff ("requires position"), so one success is not enough.
        try:
            await asyncio.wait_for(action.arm(), 10)
            seen["armed"] = await until(tel.armed, bool, 10, "armed")
            await asyncio.wait_for(action.set_takeoff_altitude(alt), 10)
            await asyncio.wait_for(action.takeoff(), 10)
            break
        except Exception as exc:            # ActionError while the pre-arm checks fail (an EKF settling)
            # A takeoff whose acknowledgements were all lost on a lossy link still flew: the next attempt is
            # refused as "already flying", so the vehicle in the air ends the retries.
            if await asyncio.wait_for(tel.in_air(), 5):
                break
            if time.monotonic() > end:
                raise RuntimeError(f"arming or takeoff refused: {exc}") from None
            await asyncio.sleep(1.0)
    seen["in_air"] = await until(tel.in_air, bool, timeout, "in air")
    seen["mode_flying"] = FlightMode(int(await tel.flight_mode())).name
    pos = await until(tel.position, lambda p: p.relative_altitude_m > alt - 0.2, timeout, f"{alt:g} m")
    seen["altitude_m"] = pos.relative_altitude_m
    await asyncio.sleep(hold)
    await asyncio.wait_for(action.land(), 10)
    await until(tel.armed, lambda a: not a, timeout, "disarmed after the landing")
    await until(tel.in_air, lambda a: not a, 10, "on the ground")
    seen["landed_state"] = LandedState(int(await tel.landed_state())).name
    seen["ok"] = True
    return seen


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
    return f"udpin://127.0.0.1:{14550 + 10 * n}"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, with ``connect`` filled in for the ``--instance`` when not given."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--connect", metavar="URL", help="MAVSDK connection URL (default udpin://127.0.0.1:14550+10N, "
                                                    "N the --instance)")
    p.add_argument("--instance", type=instance, default=0, metavar="N", help="the hexlink instance (default 0)")
    p.add_argument("--alt", type=float, default=5.0, help="takeoff altitude above home [m]")
    p.add_argument("--hold", type=float, default=2.0, help="seconds of wall clock to hold before landing")
    p.add_argument("--timeout", type=float, default=60.0, help="the most any one step may take [s of wall clock]")
    args = p.parse_args(argv)
    args.connect = args.connect or default_url(args.instance)
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        out = asyncio.run(asyncio.wait_for(fly(args.connect, args.alt, args.hold, args.timeout),
                                           6 * args.timeout + args.hold))
    except (RuntimeError, TimeoutError, OSError) as exc:
        print(json.dumps({"ok": False, "error": str(exc) or type(exc).__name__}))
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
