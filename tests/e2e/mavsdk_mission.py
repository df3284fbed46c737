"""MAVSDK-Python's mission plugin flying a vehicle, run as its own process by tests/e2e/test_auto_flight.py:

    python -m tests.e2e.mavsdk_mission udpin://127.0.0.1:14550 LAT,LON [LAT,LON ...]

Uploads the points as a mission (5 m above home, 3 m/s) with the mission plugin, after a first item at home: an
ArduPilot vehicle takes item 0 of a mission as its home and replaces it (MAVSDK's plugin does not add one, so its
users put one in, as here). Then arms, takes off (action plugin), starts the mission, prints "progress
CURRENT/TOTAL" for each mission_progress event and "at LAT,LON" once within 2 m of the last point, returns to
launch, waits for the landing, and prints "finished"; any failure is printed and exits 1.
"""

from __future__ import annotations

import asyncio
import math
import sys

from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.mission import MissionItem, MissionPlan

from tests.e2e.mavsdk_plans import autopilot

STEP_S = 60.0
ALT_M = 5.0


def _item(lat: float, lon: float) -> MissionItem:
    nan = float("nan")
    return MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=ALT_M, speed_m_s=3.0,
                       is_fly_through=True, gimbal_pitch_deg=nan, gimbal_yaw_deg=nan,
                       camera_action=MissionItem.CameraAction.NONE, loiter_time_s=nan, camera_photo_interval_s=nan,
                       acceptance_radius_m=nan, yaw_deg=nan, camera_photo_distance_m=nan,
                       vehicle_action=MissionItem.VehicleAction.NONE)


async def _first(stream, predicate, timeout_s: float):
    async def wait():
        async for value in stream:
            if predicate(value):
                return value
    return await asyncio.wait_for(wait(), timeout_s)


async def fly(url: str, points: list[tuple[float, float]]) -> None:
    _sdk, system = await autopilot(url, STEP_S)
    mission, action, telemetry = MissionAsync(system), ActionAsync(system), TelemetryAsync(system)
    home = await _first(telemetry.subscribe_home(), lambda h: True, STEP_S)
    plan = [_item(home.latitude_deg, home.longitude_deg)] + [_item(*p) for p in points]
    await asyncio.wait_for(mission.upload_mission(MissionPlan(plan)), STEP_S)
    await _first(telemetry.subscribe_health_all_ok(), bool, STEP_S)
    await asyncio.wait_for(action.set_takeoff_altitude(ALT_M), STEP_S)
    await asyncio.wait_for(action.arm(), STEP_S)
    await asyncio.wait_for(action.takeoff(), STEP_S)
    await _first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > ALT_M - 0.5, STEP_S)

    async def progress() -> None:
        async for event in mission.subscribe_mission_progress():
            print(f"progress {event.current}/{event.total}", flush=True)

    reporter = asyncio.ensure_future(progress())
    await asyncio.wait_for(mission.start_mission(), STEP_S)
    last = points[-1]
    await _first(telemetry.subscribe_position(), lambda p: _metres(p, last) < 2.0, 2 * STEP_S)
    print(f"at {last[0]},{last[1]}", flush=True)
    await asyncio.sleep(1.0)                     # a last progress event
    reporter.cancel()
    await asyncio.wait_for(action.return_to_launch(), STEP_S)
    await _first(telemetry.subscribe_armed(), lambda armed: not armed, 2 * STEP_S)


def _metres(position, point: tuple[float, float]) -> float:
    north = math.radians(position.latitude_deg - point[0]) * 6378137.0
    east = math.radians(position.longitude_deg - point[1]) * 6378137.0 * math.cos(math.radians(point[0]))
    return math.hypot(north, east)


def main(argv: list[str]) -> int:
    url, *points = argv
    try:
        asyncio.run(fly(url, [tuple(map(float, p.split(","))) for p in points]))
    except Exception as exc:               # a plugin error or a timeout: reported, exit 1
        print(f"failed: {type(exc).__name__}: {exc}", flush=True)
        return 1
    print("finished", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
