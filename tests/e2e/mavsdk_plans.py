"""MAVSDK-Python's plan transfers against a vehicle, run as its own process by tests/e2e/test_mission_clients.py
(the C library's threads stay out of pytest, and a hang is ended by the test's timeout):

    python -m tests.e2e.mavsdk_plans udpin://127.0.0.1:14550 MISSION.json

MISSION.json holds the raw mission items to upload (MISSION_ITEM_INT fields). It uploads them with
``mission_raw.upload_mission`` and downloads them with ``download_mission``, uploads a geofence (a square and a
circle) with ``geofence.upload_geofence`` and downloads it with ``mission_raw.download_geofence``, and prints one
JSON line: both downloads, as lists of field dictionaries, and ``ok``.
"""

from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path

import mavsdk.asyncio as mavsdk_async
from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon
from mavsdk.plugins.mission_raw import MissionItem

FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4", "x", "y", "z",
          "mission_type")
STEP_S = 30.0
SQUARE = [(-35.3628, 149.1647), (-35.3628, 149.1658), (-35.3637, 149.1658), (-35.3637, 149.1647)]
CIRCLE = ((-35.3632, 149.1652), 12.0)


def _dicts(items) -> list[dict]:
    return [{f: getattr(i, f) for f in FIELDS} for i in items]


async def autopilot(url: str, timeout_s: float = STEP_S):
    """MAVSDK as a ground station on ``url`` and the first autopilot it finds there (RuntimeError if none within the
    time). The caller keeps the first: the system lives only as long as it."""
    sdk = mavsdk_async.Mavsdk(mavsdk_async.Configuration.create_with_component_type(
        mavsdk_async.ComponentType.GROUND_STATION))
    await sdk.add_any_connection(url)
    system = await sdk.first_autopilot(timeout_s=timeout_s)
    if system is None:
        raise RuntimeError(f"no autopilot on {url}")
    return sdk, system


async def transfer(url: str, mission: list[dict]) -> dict:
    _sdk, system = await autopilot(url)
    raw, fence = MissionRawAsync(system), GeofenceAsync(system)
    await asyncio.wait_for(raw.upload_mission([MissionItem(**d) for d in mission]), STEP_S)
    downloaded = await asyncio.wait_for(raw.download_mission(), STEP_S)
    square = Polygon([Point(lat, lon) for lat, lon in SQUARE], FenceType.INCLUSION)
    circle = Circle(Point(*CIRCLE[0]), CIRCLE[1], FenceType.EXCLUSION)
    await asyncio.wait_for(fence.upload_geofence(GeofenceData([square], [circle])), STEP_S)
    fence_items = await asyncio.wait_for(raw.download_geofence(), STEP_S)
    return {"mission": _dicts(downloaded), "fence": _dicts(fence_items), "ok": True}


def main(argv: list[str]) -> int:
    url, mission_file = argv
    try:
        out = asyncio.run(transfer(url, json.loads(Path(mission_file).read_text())))
    except Exception as exc:               # MissionRawError, GeofenceError, a timeout: reported, exit 1
        print(json.dumps({"ok": False, "error": f"{type(exc).__name__}: {exc}"}))
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
