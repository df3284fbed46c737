"""Flying a plan with real clients against the real pair: a mission uploaded by a plain pymavlink station and
flown in AUTO to the end (MISSION_CURRENT, MISSION_ITEM_REACHED, each waypoint within WPNAV_RADIUS, disarmed
at home), MAVProxy's `wp load` and `mode AUTO`, MAVSDK's mission plugin with progress events, and the geofence:
an altitude breach returns the vehicle (FENCE_STATUS, the STATUSTEXT) and a GUIDED target outside a circle
fence is refused. Instances: free ones, from the fixtures; every wait bounded."""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.geodesy import local_to_global
from tests.e2e.conftest import gcs_tcp
from tests.e2e.test_mission_clients import HOME, MISSION, ROOT, Console, Station, int_items, wpl

CUSTOM = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
AUTO, GUIDED = 3, 4
WPNAV_RADIUS_M = 2.0


def _row(seq: int, frame: int, command: int, p1: float, north: float, east: float, up: float) -> tuple:
    lat, lon, _ = local_to_global(HOME, north, -east, up)
    return (seq, 0, frame, command, p1, 0, 0, 0, lat, lon, up, 1)


WAYPOINTS = ((12.0, 0.0, 5.0), (12.0, 8.0, 5.0))           # north, east, up [m] from home
PLAN = [_row(0, 0, 16, 0, 0, 0, 0), _row(1, 3, 22, 0, 0, 0, 5.0),
        _row(2, 3, 16, 0, *WAYPOINTS[0]), _row(3, 3, 16, 1.0, *WAYPOINTS[1]),     # a 1 s hold at the second
        (4, 0, 2, 20, 0, 0, 0, 0, 0.0, 0.0, 0.0, 1)]


def _command(st: Station, command: int, *p: float) -> int:
    p = list(p) + [0.0] * (7 - len(p))
    st.mav.command_long_send(st.vehicle, 1, command, 0, *p)
    return st.recv("COMMAND_ACK", 10, command=command).result


def _set_param(st: Station, name: str, value: float) -> None:
    st.mav.param_set_send(st.vehicle, 1, name.encode(), value, m.MAV_PARAM_TYPE_REAL32)
    assert st.recv("PARAM_VALUE", 10, param_id=name).param_value == value


def _north_east(msg) -> tuple[float, float]:
    north = math.radians(msg.lat / 1e7 - HOME.latitude_deg) * 6378137.0
    east = math.radians(msg.lon / 1e7 - HOME.longitude_deg) * 6378137.0 * math.cos(math.radians(HOME.latitude_deg))
    return north, east


def _fly_to_the_end(st: Station, wall_s: float) -> tuple[list[int], list[int], list[float], list[str]]:
    """Read until the vehicle disarms: the MISSION_ITEM_REACHED seqs, the MISSION_CURRENT seqs as they changed, the
    closest approach to each waypoint [m], the STATUSTEXTs."""
    reached, current, texts = [], [], []
    closest = [math.inf] * len(WAYPOINTS)
    armed_seen = False
    end = time.monotonic() + wall_s
    while time.monotonic() < end:
        msg = st.conn.recv_match(type=["MISSION_ITEM_REACHED", "MISSION_CURRENT", "GLOBAL_POSITION_INT",
                                       "HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.5)
        if msg is None or msg.get_srcSystem() != st.vehicle or msg.get_srcComponent() != 1:
            continue
        kind = msg.get_type()
        if kind == "MISSION_ITEM_REACHED":
            reached.append(msg.seq)
        elif kind == "MISSION_CURRENT" and (not current or current[-1] != msg.seq):
            current.append(msg.seq)
        elif kind == "GLOBAL_POSITION_INT":
            north, east = _north_east(msg)
            for i, (wn, we, wu) in enumerate(WAYPOINTS):
                closest[i] = min(closest[i], math.dist((north, east, msg.relative_alt / 1000), (wn, we, wu)))
        elif kind == "STATUSTEXT":
            texts.append(msg.text)
        elif kind == "HEARTBEAT":
            armed = bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
            armed_seen |= armed
            if armed_seen and not armed:
                return reached, current, closest, texts
    raise AssertionError(f"not disarmed within {wall_s:g} s: reached {reached}, current {current}, texts {texts}")


def _until_reached(st: Station, seq: int, wall_s: float) -> list[int]:
    """The MISSION_ITEM_REACHED seqs until ``seq`` is reached, within ``wall_s``."""
    reached: list[int] = []
    end = time.monotonic() + wall_s
    while seq not in reached:
        assert time.monotonic() < end, f"item {seq} not reached within {wall_s:g} s: {reached}"
        msg = st.conn.recv_match(type="MISSION_ITEM_REACHED", blocking=True, timeout=0.5)
        if msg is not None and msg.get_srcSystem() == st.vehicle:
            reached.append(msg.seq)
    return reached


def test_a_mission_uploaded_by_pymavlink_is_flown_in_auto_to_the_end(start_pair):
    n = start_pair(speedup=0).opts.instance
    st = Station(n)
    try:
        result, _ = st.upload(MISSION, int_items(PLAN, MISSION, (n + 1, 1)))
        assert result == m.MAV_MISSION_ACCEPTED
        _set_param(st, "RTL_ALT", 0)                               # return at the mission's altitude
        # MISSION_CURRENT at 20 Hz of wall clock, not 1 Hz: at several times real time an item can pass unseen
        assert _command(st, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_MISSION_CURRENT, 50_000) == \
            m.MAV_RESULT_ACCEPTED
        st.recv("SYS_STATUS", 30)
        assert _command(st, m.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED) == m.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 30
        while _command(st, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) != m.MAV_RESULT_ACCEPTED:
            assert time.monotonic() < end, "never armable"
            time.sleep(0.2)
        assert _command(st, m.MAV_CMD_DO_SET_MODE, CUSTOM, AUTO) == m.MAV_RESULT_ACCEPTED   # takes off: item 1
        reached, current, closest, texts = _fly_to_the_end(st, 120)
    finally:
        st.close()
    assert reached[:3] == [1, 2, 3] and reached == sorted(set(reached)), reached
    assert current[0] <= 2 and current == sorted(current) and current[-1] == 4, current
    assert all(d <= WPNAV_RADIUS_M for d in closest), closest


def test_mavproxy_wp_load_then_mode_auto_flies_the_mission(start_pair, tmp_path):
    """MAVProxy on TCP loads the plan and starts it (`mode guided`, `arm throttle`, `mode auto`); a pymavlink
    station on UDP sees the takeoff and the first waypoint reached (the whole plan is flown by the test above)."""
    n = start_pair(speedup=0).opts.instance
    mission = wpl(tmp_path / "mission.txt", PLAN)
    st = Station(n)
    with tempfile.TemporaryDirectory(prefix="mavproxy-") as cwd:
        con = Console(gcs_tcp(n), cwd)
        try:
            con.expect(rf"online system {n + 1}", 30)
            mark = con.send(f"wp load {mission}")
            con.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 30, mark)
            con.send("param set RTL_ALT 0")
            con.send("mode guided")
            con.expect(r"GUIDED>", 20)
            end = time.monotonic() + 30
            while True:
                mark = con.send("arm throttle")
                try:
                    con.expect(r"ARMED", 5, mark)
                    break
                except AssertionError:
                    assert time.monotonic() < end, "never armed"
            con.send("mode auto")
            reached = _until_reached(st, 2, 60)                # the takeoff and the first waypoint: it flies it
        finally:
            con.close()
            st.close()
    assert reached == [1, 2], reached


@pytest.mark.slow
def test_mavsdk_mission_upload_start_and_progress(start_pair, tmp_path):
    """MAVSDK-Python's mission plugin (its own process, tests/e2e/mavsdk_mission.py): upload_mission (home first,
    as ArduPilot needs), arm, take off, start_mission, mission_progress while it flies to the last point, return
    and land."""
    pytest.importorskip("mavsdk.asyncio")
    n = start_pair(speedup=4.0).opts.instance
    targets = [local_to_global(HOME, north, -east, up)[:2] for north, east, up in WAYPOINTS]
    proc = subprocess.run([sys.executable, "-m", "tests.e2e.mavsdk_mission", f"udpin://127.0.0.1:{14550 + 10 * n}",
                           *(f"{lat!r},{lon!r}" for lat, lon in targets)], capture_output=True, text=True,
                          timeout=240, cwd=ROOT)
    lines = proc.stdout.strip().splitlines()
    assert proc.returncode == 0 and lines and lines[-1] == "finished", proc.stdout[-3000:] + proc.stderr[-2000:]
    assert any(line.startswith("at ") for line in lines)
    progress = [tuple(map(int, line.split()[1].split("/"))) for line in lines if line.startswith("progress ")]
    assert progress and {total for _, total in progress} == {3}, progress        # home and the two points
    assert [c for c, _ in progress] == sorted(c for c, _ in progress) and progress[-1][0] >= 2, progress


def test_the_geofence_returns_the_vehicle_and_refuses_a_target_outside(start_pair):
    """FENCE_TYPE 3 (altitude and circle), FENCE_RADIUS 30 m, FENCE_ALT_MAX 20 m, FENCE_ACTION 1 (RTL): a GUIDED
    target 40 m out is refused; lowering the ceiling to 10 m, below the vehicle, breaches it, FENCE_STATUS says so,
    RTL."""
    n = start_pair(speedup=0).opts.instance
    st = Station(n)
    try:
        for name, value in (("FENCE_TYPE", 3), ("FENCE_RADIUS", 30), ("FENCE_ALT_MAX", 20), ("FENCE_ACTION", 1),
                            ("FENCE_ENABLE", 1), ("RTL_ALT", 0)):
            _set_param(st, name, value)
        assert st.recv("FENCE_STATUS", 10).breach_status == 0
        assert _command(st, m.MAV_CMD_DO_SET_MODE, CUSTOM, GUIDED) == m.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 30
        while _command(st, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) != m.MAV_RESULT_ACCEPTED:
            assert time.monotonic() < end, "never armable"
            time.sleep(0.2)
        assert _command(st, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 12.0) == m.MAV_RESULT_ACCEPTED
        end = time.monotonic() + 60
        while st.recv("GLOBAL_POSITION_INT", 10).relative_alt < 11800:
            assert time.monotonic() < end, "never climbed"
        st.mav.set_position_target_local_ned_send(0, st.vehicle, 1, m.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                  40.0, 0.0, -12.0, 0, 0, 0, 0, 0, 0, 0, 0)
        assert "outside the fence" in st.recv("STATUSTEXT", 10).text
        _set_param(st, "FENCE_ALT_MAX", 10)
        texts = []
        end = time.monotonic() + 30
        while not any("breach" in t.lower() for t in texts):
            assert time.monotonic() < end, texts
            texts.append(st.recv("STATUSTEXT", 30).text)
        end = time.monotonic() + 10          # FENCE_STATUS is 1 Hz of wall clock: the breach may have cleared by then
        while (status := st.recv("FENCE_STATUS", 10)).breach_count < 1:
            assert time.monotonic() < end, "no breach counted in FENCE_STATUS"
        assert status.breach_time > 0 and status.breach_type in (m.FENCE_BREACH_NONE, m.FENCE_BREACH_MAXALT)
        assert any("Max Alt fence breached" in t for t in texts), texts
        st.recv("HEARTBEAT", 10, custom_mode=6)                   # RTL
    finally:
        st.close()
