"""Plan files on the ground-station side: QGC WPL 110 (through pymavlink's mavwp) and QGroundControl .plan files
read into items, hostile and malformed files refused naming the file and the line or key, and items carried by
MISSION_ITEM_INT exactly."""

from __future__ import annotations

import copy
import json
import math
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from hexlink.gcs import plans
from hexlink.gcs.client import Vehicle
from hexlink.gcs.plans import FENCE, MISSION, RALLY, Item, PlanError
from hexlink.link.airframe import Home

HOME = Home()
WPL = ("QGC WPL 110\n"
       "0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584.000000\t1\n"
       "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1\n"
       "# a comment line, as mavwp allows\n"
       "2\t0\t3\t16\t2.5\t0\t0\t0\t-35.3625\t149.1651\t20\t1\n"
       "3  0  2  177  2  3  0  0  0  0  0  1\n"          # DO_JUMP to 2, three times; spaces work too
       "4\t0\t2\t20\t0\t0\t0\t0\t0\t0\t0\t1\n")
PLAN = {
    "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
    "mission": {"version": 2, "firmwareType": 3, "vehicleType": 2, "plannedHomePosition": [-35.363261, 149.16523, 584],
                "items": [
                    {"type": "SimpleItem", "command": 22, "frame": 3, "doJumpId": 1, "autoContinue": True,
                     "params": [0, 0, 0, None, 0, 0, 10]},
                    {"type": "SimpleItem", "command": 16, "frame": 3, "doJumpId": 2, "autoContinue": True,
                     "params": [0, 0, 0, None, -35.3625, 149.1651, 20]},
                    {"type": "SimpleItem", "command": 177, "frame": 2, "doJumpId": 3, "autoContinue": True,
                     "params": [2, 1, 0, 0, 0, 0, 0]},
                ]},
    "geoFence": {"version": 2,
                 "polygons": [{"inclusion": True, "version": 1,
                               "polygon": [[-35.362, 149.164], [-35.362, 149.1665], [-35.3645, 149.1665]]},
                              {"inclusion": False, "version": 1,
                               "polygon": [[-35.3632, 149.1652], [-35.3632, 149.1654], [-35.3634, 149.1654],
                                           [-35.3634, 149.1652]]}],
                 "circles": [{"circle": {"center": [-35.363, 149.165], "radius": 15.5}, "inclusion": False,
                              "version": 1}],
                 "breachReturn": [-35.3631, 149.1651, 12]},
    "rallyPoints": {"version": 2, "points": [[-35.3625, 149.1648, 30], [-35.364, 149.166, 35]]},
}


def _write(tmp_path, name: str, text: str | bytes):
    p = tmp_path / name
    (p.write_bytes if isinstance(text, bytes) else p.write_text)(text)
    return p


def test_a_wpl_file_is_read_by_mavwp_into_items(tmp_path):
    items = plans.load_wpl(_write(tmp_path, "m.waypoints", WPL))
    assert [it.command for it in items] == [16, 22, 16, 177, 20]
    home, takeoff, wp, jump, rtl = items
    assert (home.frame, home.x, home.y, home.z) == (0, -35.363261, 149.16523, 584.0)
    assert (takeoff.frame, takeoff.z) == (3, 10.0)
    assert wp.params == (2.5, 0.0, 0.0, 0.0) and (wp.x, wp.y, wp.z) == (-35.3625, 149.1651, 20.0)
    assert (jump.frame, jump.params[:2]) == (2, (2.0, 3.0))
    assert all(it.autocontinue for it in items)
    assert plans.load(tmp_path / "m.waypoints").mission == items


def test_a_wpl_file_of_fence_or_rally_items_is_that_plan(tmp_path):
    fence = _write(tmp_path, "f.txt", "QGC WPL 110\n" + "".join(
        f"{i}\t0\t0\t5001\t3\t0\t0\t0\t{lat}\t{lon}\t0\t1\n" for i, (lat, lon) in
        enumerate([(-35.362, 149.164), (-35.362, 149.1665), (-35.3645, 149.1665)])))
    rally = _write(tmp_path, "r.txt", "QGC WPL 110\n0\t0\t3\t5100\t0\t0\t0\t0\t-35.3625\t149.1648\t30\t1\n")
    plan = plans.load(fence)
    assert len(plan.fence) == 3 and not plan.mission and not plan.rally
    plan = plans.load(rally)
    assert [it.command for it in plan.rally] == [5100] and not plan.mission


@pytest.mark.parametrize("text, says", [
    ("QGC WPL 100\n0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n", "not a QGC WPL 110 file"),
    ("", "not a QGC WPL 110 file"),
    (WPL + "5\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\n", "line 8: invalid waypoint line with 11 values"),
    (WPL.replace("2\t0\t3\t16\t2.5", "2\t0\t3\tsixteen\t2.5"), "line 5:"),
    (WPL.replace("-35.3625\t149.1651\t20", "nan\t149.1651\t20"), "item 2: x nan is not a finite number"),
    (WPL.replace("-35.3625\t149.1651\t20", "95.0\t149.1651\t20"), "item 2: latitude 95.0"),
    (WPL.replace("2.5\t0\t0\t0", "inf\t0\t0\t0"), "item 2: params"),
    (WPL.replace("1\t0\t3\t22", "1\t0\t3\t70000"), "command 70000"),
    (WPL.replace("1\t0\t3\t22", "1\t300\t3\t22"), "item 1: current 300 out of range"),
    (WPL.replace("1\t0\t3\t22\t0", "1\t0\t3\t22\t1e39"), "item 1: params"),
    (WPL.replace("584.000000", "1e999"), "item 0: z inf is not a finite number"),
])
def test_a_malformed_wpl_file_is_refused_naming_the_file_and_what(tmp_path, text, says):
    p = _write(tmp_path, "bad.waypoints", text)
    with pytest.raises(PlanError) as err:
        plans.load(p)
    assert says in str(err.value) and str(p) in str(err.value)


def test_a_hostile_file_is_refused_before_it_is_parsed(tmp_path):
    with pytest.raises(PlanError, match="not a text file"):
        plans.load(_write(tmp_path, "bin.waypoints", b"QGC WPL 110\n\xff\xfe\x00\x80"))
    with pytest.raises(PlanError, match="cannot read it"):
        plans.load(tmp_path / "missing.plan")
    big = tmp_path / "big.plan"
    with big.open("wb") as f:
        f.truncate(plans.MAX_FILE_BYTES + 1)              # sparse: nothing is written
    with pytest.raises(PlanError, match="more than a plan file's"):
        plans.load(big)


def test_a_qgc_plan_file_gives_its_mission_fence_and_rally(tmp_path):
    plan = plans.load(_write(tmp_path, "x.plan", json.dumps(PLAN)))
    home, takeoff, wp, jump = plan.mission
    assert (home.command, home.frame, home.x, home.y, home.z) == (16, 0, -35.363261, 149.16523, 584.0)
    assert takeoff.command == 22 and math.isnan(takeoff.params[3]) and takeoff.z == 10.0
    assert (wp.x, wp.y, wp.z) == (-35.3625, 149.1651, 20.0)
    assert jump.params[:2] == (2.0, 1.0)                     # doJumpId 2 is item 2 (home is 0)
    assert [it.command for it in plan.fence] == [5001] * 3 + [5002] * 4 + [5004, 5000]
    assert {it.params[0] for it in plan.fence[:3]} == {3.0} and {it.params[0] for it in plan.fence[3:7]} == {4.0}
    assert plan.fence[7].params[0] == 15.5 and (plan.fence[7].x, plan.fence[7].y) == (-35.363, 149.165)
    assert (plan.fence[8].x, plan.fence[8].z) == (-35.3631, 12.0)
    assert [(it.command, it.frame, it.z) for it in plan.rally] == [(5100, 3, 30.0), (5100, 3, 35.0)]


def test_a_dojump_id_that_is_not_the_sequence_number_is_made_one(tmp_path):
    doc = copy.deepcopy(PLAN)
    for i, it in enumerate(doc["mission"]["items"]):
        it["doJumpId"] = 10 + i
    doc["mission"]["items"][2]["params"][0] = 11
    assert plans.load_plan_text(json.dumps(doc)).mission[3].params[0] == 2.0


def _broken(change) -> str:
    doc = copy.deepcopy(PLAN)
    change(doc)
    return json.dumps(doc)


@pytest.mark.parametrize("text, says", [
    ("{not json", "not JSON"),
    ("[" * 100_000, "nested too deep"),
    (json.dumps({"fileType": "Mission"}), "not a QGroundControl plan"),
    (json.dumps([1, 2]), "not a QGroundControl plan"),
    (_broken(lambda d: d["mission"]["items"].append({"type": "ComplexItem", "complexItemType": "survey"})),
     "mission.items[3]: a 'survey' item: only simple items"),
    (_broken(lambda d: d["mission"]["items"][1].update(params=[0, 0, 0])),
     "mission.items[1].params: expected a list of 7"),
    (_broken(lambda d: d["mission"]["items"][1].update(params=[0, 0, 0, 0, "north", 0, 0])),
     "mission.items[1].params[4]: expected a finite number, got 'north'"),
    (_broken(lambda d: d["mission"]["items"][1].update(command=16.5)), "mission.items[1].command: expected an integer"),
    (_broken(lambda d: d["mission"]["items"][2]["params"].__setitem__(0, 9)), "jumps to doJumpId 9, which no item"),
    (_broken(lambda d: d["mission"].update(plannedHomePosition=[1, 2])), "plannedHomePosition: expected a list of 3"),
    (_broken(lambda d: d["mission"]["items"][1]["params"].__setitem__(4, 123.0)), "latitude 123.0"),
    (_broken(lambda d: d["geoFence"]["polygons"][0]["polygon"].pop()), "a polygon needs at least 3 vertices"),
    (_broken(lambda d: d["geoFence"]["circles"][0]["circle"].update(radius=0)), "the radius must be above 0 m"),
    (_broken(lambda d: d["geoFence"]["circles"].append({"center": [0, 0]})), "geoFence.circles[1]: expected"),
    (_broken(lambda d: d["geoFence"]["polygons"][0]["polygon"].__setitem__(0, [-35.0, 200.0])),
     "longitude 200.0 out of range"),
    (_broken(lambda d: d["rallyPoints"]["points"].append([-35.0, 149.0])),
     "rallyPoints.points[2]: expected a list of 3"),
    (_broken(lambda d: d["rallyPoints"]["points"].__setitem__(0, [-35.0, 149.0, True])), "expected a finite number"),
    (_broken(lambda d: d["rallyPoints"].update(points=[[-35.0, 149.0, 10.0]] * (plans.MAX_ITEMS + 1))),
     f"more than {plans.MAX_ITEMS}"),
])
def test_a_malformed_plan_file_is_refused_naming_the_key(tmp_path, text, says):
    p = _write(tmp_path, "bad.plan", text)
    with pytest.raises(PlanError) as err:
        plans.load(p)
    assert says in str(err.value) and str(p) in str(err.value)


def test_mission_item_int_carries_an_item_exactly():
    target = (7, 1)
    for frame, x, y in ((m.MAV_FRAME_GLOBAL_RELATIVE_ALT, -35.3625, 149.1651), (m.MAV_FRAME_MISSION, 3.0, 4.0),
                        (m.MAV_FRAME_LOCAL_NED, 1.2345, -6.5)):
        item = Item(16, frame, (1.0, math.nan, 0.5, 0.0), x, y, 12.5)
        msg = m.MAVLink_mission_item_int_message(*item.fields(3, target), MISSION)
        wire = m.MAVLink(None).decode(bytearray(msg.pack(m.MAVLink(None, srcSystem=1))))
        back = Item.of_message(wire)
        assert back.same_as(item) and wire.seq == 3 and (wire.target_system, wire.target_component) == target
        assert back.x == pytest.approx(x, abs=1e-7) and back.y == pytest.approx(y, abs=1e-7)
    lat = Item(16, m.MAV_FRAME_GLOBAL, x=-35.3625, y=149.1651).fields(0, target)
    assert lat[11:13] == (-353625000, 1491651000)
    assert not Item(16, x=1.0).same_as(Item(16, x=1.0000002))


def test_positions_from_home_and_back():
    lat, lon = plans.at_local(HOME, 12.0, -5.0)
    north, east, up = plans.local_of(HOME, Item(16, x=lat, y=lon, z=7.0))
    assert (north, east, up) == (pytest.approx(12.0), pytest.approx(-5.0), 7.0)
    assert plans.local_of(HOME, Item(16, m.MAV_FRAME_GLOBAL, x=lat, y=lon, z=HOME.altitude_amsl_m + 3))[2] == \
        pytest.approx(3.0)
    assert plans.local_of(HOME, Item(22, z=5.0)) is None                  # lat, lon 0: where the vehicle is
    assert plans.local_of(HOME, Item(177, m.MAV_FRAME_MISSION, x=1.0, y=2.0)) is None


def test_item_lists_are_checked_before_they_are_sent():
    with pytest.raises(PlanError, match="item 1: z nan"):
        plans.check_items([Item(16), Item(16, z=math.nan)], "here")
    with pytest.raises(PlanError, match="unknown mission type 'geofence'"):
        plans._type("geofence")
    assert plans._type("RALLY") == RALLY and plans._type(FENCE) == FENCE


# --- the protocol against a vehicle played over loopback UDP ---------------------------------------------------

class Peer(threading.Thread):
    """A vehicle on 127.0.0.1 in plain pymavlink: a heartbeat every 50 ms, and ``handle(msg)``'s messages sent back
    for each message it receives from the ground station."""

    def __init__(self, port: int, handle):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.addr, self.handle = ("127.0.0.1", port), handle
        self.mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
        self.got: list = []
        self.done = threading.Event()

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def run(self) -> None:
        next_beat = 0.0
        while not self.done.is_set():
            if time.monotonic() >= next_beat:
                next_beat = time.monotonic() + 0.05
                self.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_HEXAROTOR, m.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4, 3))
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() != "HEARTBEAT":
                    self.got.append(msg)
                    for out in self.handle(msg):
                        self.send(out)


@pytest.fixture
def peer():
    started: list = []

    def start(handle):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        p = Peer(port, handle)
        p.start()
        v = Vehicle(f"udpin:127.0.0.1:{port}", timeout_s=5)
        started.append((p, v))
        return p, v

    yield start
    for p, v in started:
        p.done.set()
        p.join(2)
        v.close()
        p.sock.close()


ITEMS = [Item(16, m.MAV_FRAME_GLOBAL, x=HOME.latitude_deg, y=HOME.longitude_deg, z=584.0), Item(22, z=5.0),
         Item(16, x=-35.3625, y=149.1651, z=20.0)]


def _uploads(drop_acks: int = 0, old_requests: bool = False):
    """A vehicle's side of uploads: each item asked for in turn; the first ``drop_acks`` MISSION_ACKs lost."""
    state = {"count": 0, "acks": 0}

    def request(seq, msg):
        cls = m.MAVLink_mission_request_message if old_requests else m.MAVLink_mission_request_int_message
        return cls(msg.get_srcSystem(), msg.get_srcComponent(), seq, msg.mission_type)

    def handle(msg):
        if msg.get_type() == "MISSION_COUNT":
            state["count"] = msg.count
            return [request(0, msg)]
        if msg.get_type() == "MISSION_ITEM_INT":
            if msg.seq + 1 < state["count"]:
                return [request(msg.seq + 1, msg)]
            state["acks"] += 1
            if state["acks"] <= drop_acks:
                return []
            return [m.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)]
        return []
    return handle


def test_an_upload_whose_ack_is_lost_starts_over_and_is_acknowledged(peer):
    p, v = peer(_uploads(drop_acks=1))
    t0 = time.monotonic()
    assert v.upload_mission(ITEMS) == 0
    assert time.monotonic() - t0 < 2.5                       # one RETRY_S after the last item, not tries of them
    assert [msg.get_type() for msg in p.got].count("MISSION_COUNT") == 2
    sent = [msg for msg in p.got if msg.get_type() == "MISSION_ITEM_INT"]
    assert [msg.seq for msg in sent] == [0, 1, 2, 0, 1, 2]
    assert all(Item.of_message(msg).same_as(ITEMS[msg.seq]) and msg.mission_type == MISSION for msg in sent)


def test_restarts_the_vehicle_answers_do_not_use_up_the_tries(peer):
    """Through a lossy link the MISSION_ACK can be lost again and again: each restart is answered, so the upload
    goes on (within its timeout) rather than failing after ``tries`` counts."""
    p, v = peer(_uploads(drop_acks=3))
    assert plans.upload(v, ITEMS, MISSION, retry_s=0.2, tries=3) == 0
    assert [msg.get_type() for msg in p.got].count("MISSION_COUNT") == 4


def test_the_old_mission_request_is_answered_with_mission_item_int_and_types_are_kept(peer):
    p, v = peer(_uploads(old_requests=True))
    assert v.upload_rally([Item(5100, x=-35.3625, y=149.1648, z=30.0)]) == 0
    sent = [msg for msg in p.got if msg.get_type().startswith("MISSION_ITEM")]
    assert [(msg.get_type(), msg.mission_type, msg.command) for msg in sent] == [("MISSION_ITEM_INT", RALLY, 5100)]
    assert v.plans[RALLY][0].z == 30.0


def test_a_silent_vehicle_fails_the_upload_in_bounded_time(peer):
    p, v = peer(lambda msg: [])
    t0 = time.monotonic()
    with pytest.raises(plans.TransferError, match="no MISSION_ACK, and 3 MISSION_COUNTs in a row not answered"):
        plans.upload(v, ITEMS, MISSION, retry_s=0.2, tries=3)
    assert time.monotonic() - t0 < 2.0
    with pytest.raises(plans.TransferError, match="no MISSION_COUNT after 2 requests"):
        plans.download(v, FENCE, retry_s=0.2, tries=2)


def test_a_download_asks_again_for_an_item_that_does_not_come_and_acknowledges_the_end(peer):
    asked: list[int] = []

    def handle(msg):
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.get_type() == "MISSION_REQUEST_LIST":
            return [m.MAVLink_mission_count_message(*src, len(ITEMS), msg.mission_type)]
        if msg.get_type() == "MISSION_REQUEST_INT":
            asked.append(msg.seq)
            if asked.count(1) == 1 and msg.seq == 1:
                return []                                                     # the first answer for item 1 lost
            return [m.MAVLink_mission_item_int_message(*src, *ITEMS[msg.seq].fields(msg.seq, src)[2:],
                                                       msg.mission_type)]
        return []
    p, v = peer(handle)
    got = plans.download(v, MISSION, retry_s=0.3)
    assert len(got) == 3 and all(g.same_as(s) for g, s in zip(got, ITEMS)) and asked == [0, 1, 1, 2]
    deadline = time.monotonic() + 2
    while not any(msg.get_type() == "MISSION_ACK" for msg in p.got) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert [msg.type for msg in p.got if msg.get_type() == "MISSION_ACK"] == [0]


@pytest.mark.parametrize("bad", ["Infinity", "NaN", "1e999"])
def test_a_plan_with_a_number_json_allows_but_no_integer_is_refused_not_fatal(tmp_path, bad):
    p = tmp_path / "bad.plan"
    p.write_text('{"fileType": "Plan", "version": 1, "mission": {"version": 2, "plannedHomePosition": [0, 0, 0], '
                 '"items": [{"type": "SimpleItem", "command": ' + bad + ', "frame": 3, "params": [0, 0, 0, 0, 0, 0, 5],'
                 ' "autoContinue": true, "doJumpId": 1}]}}')
    with pytest.raises(PlanError):
        plans.load_plan(p)
