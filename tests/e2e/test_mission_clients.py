"""Missions, fences and rally points with real ground-station clients against the real pair on 127.0.0.1:
pymavlink's mavwp with a plain script (the old MISSION_ITEM protocol), MAVProxy's `wp`, `fence` and `rally`
commands typed at its console, MAVSDK-Python's mission_raw and geofence plugins, QGroundControl's plan upload
and download replayed message by message, and the plans kept across a restart with --mission-file. Nothing here
flies AUTO. Instances: free ones, chosen by the fixtures; every wait bounded."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil, mavwp
from pymavlink.dialects.v20 import ardupilotmega as m

from hexlink.link.airframe import Home
from tests.e2e.conftest import gcs_tcp, gcs_udp

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
from fly_mavproxy import Console  # noqa: E402  (the tool's MAVProxy-on-a-pipe, with bounded waits)

HOME = Home()
MISSION, FENCE, RALLY = 0, 1, 2
QGC = (255, 190)                     # QGroundControl's (and MAVProxy's) system and component ids
WPL = "QGC WPL 110\n"
# A mission as a QGC WPL 110 file: home (where the planner thought it was: the vehicle's own replaces it), a
# takeoff, two waypoints (one with a hold), a delay, RTL
MISSION_ROWS = [
    (0, 1, 0, 16, 0, 0, 0, 0, -35.360000, 149.160000, 600.0, 1),
    (1, 0, 3, 22, 0, 0, 0, 0, 0.0, 0.0, 10.0, 1),
    (2, 0, 3, 16, 2.0, 0, 0, 0, -35.362500, 149.165100, 20.0, 1),
    (3, 0, 3, 16, 0, 0, 0, 0, -35.362100, 149.166000, 25.0, 1),
    (4, 0, 2, 112, 5.0, 0, 0, 0, 0.0, 0.0, 0.0, 1),
    (5, 0, 2, 20, 0, 0, 0, 0, 0.0, 0.0, 0.0, 1),
]
FENCE_ROWS = [(i, 0, 0, 5001, 4.0, 0, 0, 0, lat, lon, 0.0, 1) for i, (lat, lon) in enumerate(
    [(-35.3620, 149.1640), (-35.3620, 149.1665), (-35.3645, 149.1665), (-35.3645, 149.1640)])] + [
    (4, 0, 0, 5004, 15.0, 0, 0, 0, -35.3630, 149.1650, 0.0, 1)]
RALLY_ROWS = [(0, 0, 3, 5100, 0, 0, 0, 0, -35.3625, 149.1648, 30.0, 1),
              (1, 0, 3, 5100, 0, 0, 0, 0, -35.3640, 149.1660, 35.0, 1)]


def wpl(path: Path, rows) -> Path:
    path.write_text(WPL + "".join("\t".join(f"{v:.8f}" if isinstance(v, float) else str(v) for v in row) + "\n"
                                  for row in rows))
    return path


def read_wpl(path: Path) -> list[list[float]]:
    lines = path.read_text().splitlines()
    assert lines[0] == WPL.strip()
    return [[float(v) for v in line.split()] for line in lines[1:] if line.strip()]


def f32_close(a: float, b: float, ulps: int = 2) -> bool:
    """Equal as float32 values are, within ``ulps`` steps (MISSION_ITEM carries degrees as float32)."""
    return abs(a - b) <= ulps * float(np.spacing(np.float32(abs(b))))


class Station:
    """A plain pymavlink ground station on the vehicle's UDP port, with QGroundControl's ids."""

    def __init__(self, instance: int):
        self.conn = mavutil.mavlink_connection(gcs_udp(instance), source_system=QGC[0], source_component=QGC[1])
        self.vehicle = instance + 1
        self.recv("HEARTBEAT", 30)                  # the vehicle's MAVLink 2 frame switches pymavlink to MAVLink 2
        self.mav = self.conn.mav                    # ... with a new encoder: taken after it, not before
        assert self.conn.mavlink20()

    def recv(self, kinds, timeout: float = 5.0, **fields):
        """The next message of ``kinds`` from the vehicle with those field values, within ``timeout``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            msg = self.conn.recv_match(type=kinds, blocking=True, timeout=min(0.5, max(0.01, end - time.monotonic())))
            if msg is not None and msg.get_srcSystem() == self.vehicle and \
                    all(getattr(msg, k) == v for k, v in fields.items()):
                return msg
        raise AssertionError(f"no {kinds} {fields} from the vehicle within {timeout:g} s")

    def upload(self, mission_type: int, items: list) -> tuple[int, list[str]]:
        """QGroundControl's write: MISSION_COUNT, each item as it is asked for, until the MISSION_ACK; returns its
        result and the kinds of the requests."""
        self.mav.mission_count_send(self.vehicle, 1, len(items), mission_type)
        kinds = []
        while True:
            msg = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 10, mission_type=mission_type)
            if msg.get_type() == "MISSION_ACK":
                assert (msg.target_system, msg.target_component) == QGC
                return msg.type, kinds
            assert (msg.target_system, msg.target_component) == QGC and msg.seq < len(items)
            kinds.append(msg.get_type())
            self.mav.send(items[msg.seq])

    def download(self, mission_type: int, as_int: bool = True) -> list:
        """QGroundControl's read: MISSION_REQUEST_LIST, each item by MISSION_REQUEST_INT, the final MISSION_ACK."""
        self.mav.mission_request_list_send(self.vehicle, 1, mission_type)
        count = self.recv("MISSION_COUNT", 5, mission_type=mission_type).count
        out = []
        for seq in range(count):
            request = self.mav.mission_request_int_send if as_int else self.mav.mission_request_send
            request(self.vehicle, 1, seq, mission_type)
            out.append(self.recv("MISSION_ITEM_INT" if as_int else "MISSION_ITEM", 5, seq=seq,
                                 mission_type=mission_type))
        self.mav.mission_ack_send(self.vehicle, 1, m.MAV_MISSION_ACCEPTED, mission_type)
        return out

    def close(self) -> None:
        self.conn.close()


def int_items(rows, mission_type: int, target: tuple[int, int]) -> list:
    """QGC WPL rows as the MISSION_ITEM_INT a ground station sends (degrees x 1e7, rounded)."""
    return [m.MAVLink_mission_item_int_message(*target, int(r[0]), int(r[2]), int(r[3]), int(r[1]), int(r[11]),
                                               *map(float, r[4:8]), round(r[8] * 1e7), round(r[9] * 1e7),
                                               float(r[10]), mission_type) for r in rows]


def same_items(got: list, sent: list) -> None:
    for g, s in zip(got, sent, strict=True):
        assert (g.seq, g.frame, g.command, g.param1, g.param2, g.param3, g.param4, g.x, g.y, g.z,
                g.mission_type) == (s.seq, s.frame, s.command, s.param1, s.param2, s.param3, s.param4, s.x, s.y,
                                    s.z, s.mission_type)


def is_home(item) -> None:
    assert (item.seq, item.frame, item.command) == (0, m.MAV_FRAME_GLOBAL, m.MAV_CMD_NAV_WAYPOINT)
    assert (item.x, item.y) == (round(HOME.latitude_deg * 1e7), round(HOME.longitude_deg * 1e7))
    assert item.z == pytest.approx(HOME.altitude_amsl_m)


def three_plans(st: Station) -> dict[int, list]:
    """The mission, the fence and the rally points above, as MISSION_ITEM_INT for this station's vehicle."""
    return {t: int_items(rows, t, (st.vehicle, 1)) for t, rows in
            ((MISSION, MISSION_ROWS), (FENCE, FENCE_ROWS), (RALLY, RALLY_ROWS))}


def downloads_match(st: Station, plan: dict[int, list]) -> None:
    """Each plan downloads as it was sent, the mission's item 0 being the vehicle's home."""
    for mission_type, items in plan.items():
        got = st.download(mission_type)
        if mission_type == MISSION:
            is_home(got[0])
            got, items = got[1:], items[1:]
        same_items(got, items)


# --- (a) pymavlink ---------------------------------------------------------------------------------------------

def test_pymavlink_mavwp_file_uploaded_by_a_plain_script_downloads_the_same(start_pair, tmp_path):
    """A QGC WPL 110 file read by mavwp.MAVWPLoader and uploaded as a plain script does (MISSION_ITEM, degrees):
    the vehicle asks with MISSION_REQUEST once it sees the old protocol; the download gives every item back
    (degrees as float32 carries them) and item 0 is the vehicle's home."""
    n = start_pair(speedup=1.0).opts.instance
    st = Station(n)
    try:
        loader = mavwp.MAVWPLoader(target_system=st.vehicle, target_component=1)
        assert loader.load(str(wpl(tmp_path / "mission.txt", MISSION_ROWS))) == len(MISSION_ROWS)
        sent = [loader.wp(i) for i in range(loader.count())]
        assert all(w.get_type() == "MISSION_ITEM" and w.mission_type == MISSION for w in sent)
        result, kinds = st.upload(MISSION, sent)
        assert result == m.MAV_MISSION_ACCEPTED
        assert kinds == ["MISSION_REQUEST_INT"] + ["MISSION_REQUEST"] * (len(sent) - 1)
        for as_int in (False, True):
            got = st.download(MISSION, as_int=as_int)
            assert len(got) == len(sent)
            if as_int:
                is_home(got[0])
            for g, s in zip(got[1:], sent[1:], strict=True):
                assert (g.frame, g.command, g.param1, g.param2, g.param3, g.param4, g.z, g.autocontinue) == \
                    (s.frame, s.command, s.param1, s.param2, s.param3, s.param4, s.z, s.autocontinue)
                x, y = (g.x / 1e7, g.y / 1e7) if as_int else (g.x, g.y)
                assert f32_close(x, s.x) and f32_close(y, s.y), (g, s)
    finally:
        st.close()


# --- (b) MAVProxy ----------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_mavproxy_wp_fence_and_rally_commands(start_pair, tmp_path):
    """MAVProxy (on TCP) typed at: `wp load`, `wp list`, `wp save` gives the file back; `fence load` and `rally
    load` are accepted, and a pymavlink station on UDP downloads what MAVProxy sent."""
    n = start_pair(speedup=1.0).opts.instance
    mission = wpl(tmp_path / "mission.txt", MISSION_ROWS)
    fence = wpl(tmp_path / "fence.txt", FENCE_ROWS)
    rally = wpl(tmp_path / "rally.txt", RALLY_ROWS)
    saved = tmp_path / "saved.txt"
    with tempfile.TemporaryDirectory(prefix="mavproxy-") as cwd:
        con = Console(gcs_tcp(n), cwd)
        try:
            con.expect(rf"online system {n + 1}", 30)
            mark = con.send(f"wp load {mission}")
            con.expect(rf"Loaded {len(MISSION_ROWS)} waypoints from", 10, mark)
            con.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 30, mark)
            mark = con.send("wp list")
            con.expect(rf"Requesting {len(MISSION_ROWS)} waypoints", 10, mark)
            con.expect(r"16 3 -35\.3621000000 149\.1660000000 25\.000000 p1=0\.0", 20, mark)   # item 3, as listed
            con.expect(r"20 2 0\.0+ 0\.0+ 0\.0+ p1=0\.0", 5, mark)                       # the RTL, last
            mark = con.send(f"wp save {saved}")
            con.expect(rf"Saved {len(MISSION_ROWS)} waypoints to {saved}", 20, mark)
            mark = con.send(f"fence load {fence}")
            con.expect(r"Got MISSION_ACK: TYPE_FENCE: ACCEPTED", 30, mark)
            mark = con.send(f"rally load {rally}")
            con.expect(r"Got MISSION_ACK: TYPE_RALLY: ACCEPTED", 30, mark)
        finally:
            con.close()
    back = read_wpl(saved)
    assert len(back) == len(MISSION_ROWS)
    assert back[0][8:10] == pytest.approx([HOME.latitude_deg, HOME.longitude_deg], abs=1e-6)    # home
    for got, row in zip(back[1:], MISSION_ROWS[1:], strict=True):
        assert got[:8] == pytest.approx([float(v) for v in row[:8]]) and got[10:] == pytest.approx(row[10:])
        assert got[8:10] == pytest.approx(row[8:10], abs=2e-7)                 # MAVProxy truncates degE7, prints 1e-6
    st = Station(n)
    try:
        for mission_type, rows in ((FENCE, FENCE_ROWS), (RALLY, RALLY_ROWS)):
            got = st.download(mission_type)
            assert [(g.seq, g.frame, g.command, g.param1, g.z) for g in got] == \
                [(r[0], r[2], r[3], r[4], r[10]) for r in rows]
            for g, r in zip(got, rows, strict=True):
                assert abs(g.x - r[8] * 1e7) <= 1 and abs(g.y - r[9] * 1e7) <= 1
    finally:
        st.close()


# --- (c) MAVSDK ------------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_mavsdk_mission_raw_and_geofence(start_pair, tmp_path):
    """MAVSDK-Python (its own process, tests/e2e/mavsdk_plans.py): mission_raw.upload_mission, then
    download_mission gives the same items; geofence.upload_geofence of a square and a circle, read back with
    mission_raw.download_geofence."""
    pytest.importorskip("mavsdk.asyncio")
    n = start_pair(speedup=1.0).opts.instance
    sent = int_items(MISSION_ROWS, MISSION, (n + 1, 1))
    mission = tmp_path / "mission.json"
    names = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4", "x", "y",
             "z", "mission_type")
    mission.write_text(json.dumps([{k: getattr(s, k) for k in names} for s in sent]))
    proc = subprocess.run([sys.executable, "-m", "tests.e2e.mavsdk_plans", f"udpin://127.0.0.1:{14550 + 10 * n}",
                           str(mission)], capture_output=True, text=True, timeout=180, cwd=ROOT)
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert proc.returncode == 0 and report["ok"], (report, proc.stderr[-2000:])
    got = report["mission"]
    assert len(got) == len(sent)
    assert (got[0]["x"], got[0]["y"]) == (round(HOME.latitude_deg * 1e7), round(HOME.longitude_deg * 1e7))
    for g, s in zip(got[1:], sent[1:], strict=True):
        assert {k: g[k] for k in names if k != "current"} == {k: getattr(s, k) for k in names if k != "current"}
    fence = report["fence"]
    assert [f["command"] for f in fence] == [m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION] * 4 + \
        [m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION]
    assert [f["param1"] for f in fence] == [4.0] * 4 + [12.0]
    assert (fence[4]["x"], fence[4]["y"]) == (-353632000, 1491652000)
    assert all(f["mission_type"] == FENCE for f in fence)


# --- (d) QGroundControl ----------------------------------------------------------------------------------------

def test_qgroundcontrol_plan_upload_and_download_replayed(start_pair):
    """QGroundControl cannot run here (no display): replay its PlanManager's write and read of a plan, for the
    mission (item 0 its planned home), the fence (polygon vertices and a circle, frame GLOBAL) and the rally points,
    and check each answer it waits for: MISSION_REQUEST_INT of the right seq and type, addressed to it, the
    MISSION_ACK ACCEPTED of that type, then the same items read back."""
    n = start_pair(speedup=1.0).opts.instance
    st = Station(n)
    try:
        for mission_type in (MISSION, FENCE, RALLY):          # what QGC reads on connect: home only, nothing
            st.mav.mission_request_list_send(st.vehicle, 1, mission_type)
            assert st.recv("MISSION_COUNT", 5, mission_type=mission_type).count == (1 if mission_type == 0 else 0)
        plan = three_plans(st)
        for mission_type, items in plan.items():
            result, kinds = st.upload(mission_type, items)
            assert result == m.MAV_MISSION_ACCEPTED and kinds == ["MISSION_REQUEST_INT"] * len(items)
        downloads_match(st, plan)
        # a second upload of a plan QGC edited, then a clear of the rally points (QGC's "remove all")
        edited = int_items(MISSION_ROWS[:3] + [(3,) + MISSION_ROWS[5][1:]], MISSION, (st.vehicle, 1))
        assert st.upload(MISSION, edited)[0] == m.MAV_MISSION_ACCEPTED
        same_items(st.download(MISSION)[1:], edited[1:])
        st.mav.mission_clear_all_send(st.vehicle, 1, RALLY)
        assert st.recv("MISSION_ACK", 5, mission_type=RALLY).type == m.MAV_MISSION_ACCEPTED
        assert st.download(RALLY) == []
        cur = st.recv("MISSION_CURRENT", 3)
        assert cur.total == len(edited) - 1 and cur.mission_state == m.MISSION_STATE_NOT_STARTED
    finally:
        st.close()


# --- (e) stored across a restart -------------------------------------------------------------------------------

def test_the_plans_are_kept_across_a_restart_with_mission_file(start_pair, tmp_path):
    """Upload the three plans, stop the pair, start it again on the same --mission-file: the downloads give the
    same plans; the file is whole JSON and no temporary file is left."""
    store = tmp_path / "vehicle.plans.json"
    pair = start_pair(speedup=1.0, mission_file=str(store))
    st = Station(pair.opts.instance)
    plan = three_plans(st)
    try:
        for mission_type, items in plan.items():
            assert st.upload(mission_type, items)[0] == m.MAV_MISSION_ACCEPTED
    finally:
        st.close()
    pair.stop()
    assert json.loads(store.read_text())["format"] == "hexlink-plans"
    assert not store.with_name(store.name + ".tmp").exists()
    pair = start_pair(speedup=1.0, mission_file=str(store))
    st = Station(pair.opts.instance)
    try:
        downloads_match(st, plan)
    finally:
        st.close()


def test_a_damaged_store_beside_params_save_is_refused_with_a_warning_then_rewritten(process, free_instance,
                                                                                    tmp_path):
    """The flight controller alone with --params-save FILE.parm: its plans live in FILE.plans.json beside it. A
    damaged one is refused at start with a warning naming the file (and no plan); the next upload writes it
    whole again."""
    parm = tmp_path / "vehicle.parm"
    store = tmp_path / "vehicle.plans.json"
    store.write_text('{"format": "hexlink-plans", "version": 1, "plans": {"rally": [')        # cut short
    n = free_instance()
    fc = process("fc", "--instance", str(n), "--params-save", str(parm))
    assert fc.wait_for("ready", 30), list(fc.lines)
    assert fc.wait_for(f"stored plans refused, none loaded: {store}: not a plans file", 5), list(fc.lines)
    st = Station(n)
    try:
        assert st.download(RALLY) == []
        items = int_items(RALLY_ROWS, RALLY, (st.vehicle, 1))
        assert st.upload(RALLY, items)[0] == m.MAV_MISSION_ACCEPTED
    finally:
        st.close()
    doc = json.loads(store.read_text())
    assert [r["x"] for r in doc["plans"]["rally"]] == [i.x for i in items]
