"""The mission protocol (firmware_model.gcs.mission) on the real GCS server, driven over a real UDP socket on
127.0.0.1 with pymavlink-encoded messages, against a fake flight software that records the plan calls. Time in
the transfers is an injected clock: no sleeps. Uploads and downloads of every type, the old protocol, retries and
timeouts, each refusal and its code, hostile traffic, the stored plans across a restart and a damaged file."""

from __future__ import annotations

import json
import math
import select
import socket
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.control.gains import load_preset
from firmware_model.gcs import telemetry as tm
from firmware_model.gcs.links import LinkSpec
from firmware_model.gcs.mission import MAX_TRIES, RETRY_S
from firmware_model.gcs.plan_items import plan_items, raw_from_int
from firmware_model.gcs.server import GcsServer
from firmware_model.geodesy import local_to_global
from firmware_model.interface import ACCEPTED, FenceState, Mode, Result
from firmware_model.mission import items as mi
from firmware_model.mission.store import checksum, load_plans, save_plans
from firmware_model.params import ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.link.airframe import Home
from hexlink.link.wire import TextAssembler
from tests.firmware_model.test_gcs_server import status

HOME = Home()
MISSION, FENCE, RALLY = 0, 1, 2
SYS = 1                                      # the vehicle's system id here


class FakeFlight:
    """The flight software as the server drives it, recording the plan calls."""

    def __init__(self):
        self.plans: list[tuple[int, tuple]] = []
        self.current: list[int] = []
        self.starts: list[tuple[int, int]] = []
        self.reached: list[int] = []
        self.messages: list[tuple[int, str]] = []
        self.mission_seq = 0
        self.fence: FenceState | None = None
        self.mode = Mode.STABILIZE
        self.changed = False
        self.start_result = Result("failed", "not in this fake")

    def status(self):
        return status(mission_seq=self.mission_seq, fence=self.fence, mode=self.mode)

    def set_plan(self, mission_type, items):
        self.plans.append((mission_type, tuple(items)))

    def set_mission_current(self, seq):
        self.current.append(seq)
        self.mission_seq = seq
        return ACCEPTED

    def start_mission(self, first=0, last=0):
        self.starts.append((first, last))
        return self.start_result

    def drain_reached(self):
        out, self.reached = self.reached, []
        return out

    def notify(self, severity, text):
        self.messages.append((severity, text))

    def drain_messages(self):
        out, self.messages = self.messages, []
        return out

    def take_changed(self):
        return False

    def rc_check(self):
        pass

    def gcs_lost(self):
        pass

    def gcs_back(self):
        pass


class Clock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


class Gcs:
    """A ground station on its own UDP socket: sends pymavlink-encoded messages to the server's link and reads
    the answers (after running the server's service), every wait bounded."""

    KINDS = ("MISSION", "STATUSTEXT", "FENCE", "COMMAND_ACK")     # the messages kept (the streams are left out)

    def __init__(self, server: GcsServer, system: int = 255, component: int = 190):
        self.server = server
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.addr = server.links[0].sock.getsockname()
        self.mav = m.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = m.MAVLink(None)
        self.parser.robust_parsing = True
        self.got: list = []                       # what has not been expected yet
        self.said: list[str] = []                 # every STATUSTEXT, chunks joined
        self._texts = TextAssembler()

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def pump(self, seconds: float = 0.05) -> list:
        """Run the server and collect what it sent here for ``seconds`` of wall clock; returns the mission
        messages and STATUSTEXTs (the streams are left out)."""
        end = time.monotonic() + seconds
        new = []
        while True:
            self.server.service(force=True)
            while select.select([self.sock], [], [], 0.005)[0]:
                data = self.sock.recv(65536)
                for msg in self.parser.parse_buffer(data) or []:
                    if msg.get_type().startswith(self.KINDS):
                        new.append(msg)
            if time.monotonic() >= end:
                break
        self.got += new
        for g in new:
            text = self._texts.feed(g) if g.get_type() == "STATUSTEXT" else None
            if text is not None:
                self.said.append(text)
        return new

    def expect(self, kind: str, seconds: float = 2.0, **fields):
        """The next message of ``kind`` (with those field values) within ``seconds``."""
        end = time.monotonic() + seconds
        while True:
            for i, msg in enumerate(self.got):
                if msg.get_type() == kind and all(getattr(msg, k) == v for k, v in fields.items()):
                    del self.got[:i + 1]
                    return msg
            if time.monotonic() >= end:
                raise AssertionError(f"no {kind} {fields} within {seconds:g} s; got {[str(g) for g in self.got]}")
            self.pump(0.02)

    def none_of(self, kind: str, seconds: float = 0.1) -> None:
        self.pump(seconds)
        assert not [g for g in self.got if g.get_type() == kind], [str(g) for g in self.got]

    def texts(self) -> list[str]:
        return self.said

    def close(self) -> None:
        self.sock.close()


def make(mission_file=None, flight=None):
    pre = load_preset()
    params = ParamStore(parameter_table(pre.smc, pre.pid, load_flight_settings(), "smc", 400.0, 1))
    flight = flight or FakeFlight()
    server = GcsServer([LinkSpec("udpin", ("127.0.0.1", 0))], flight, params, HOME, SYS, (1000, 2000),
                       mission_file=mission_file)
    clock = Clock()
    server.mission.clock = clock
    return server, flight, clock


@pytest.fixture
def rig():
    server, flight, clock = make()
    gcs = Gcs(server)
    yield server, flight, clock, gcs
    gcs.close()
    server.close()


def lat_lon(north: float, east: float) -> tuple[int, int]:
    lat, lon, _ = local_to_global(HOME, north, -east, 0.0)
    return round(lat * 1e7), round(lon * 1e7)


def item(seq, command=mi.NAV_WAYPOINT, frame=mi.GLOBAL_RELATIVE_ALT_INT, north=10.0, east=0.0, z=5.0,
         mission_type=MISSION, p=(0.0, 0.0, 0.0, 0.0), current=0, autocontinue=1, xy=None):
    x, y = xy if xy is not None else lat_lon(north, east)
    return m.MAVLink_mission_item_int_message(SYS, 1, seq, frame, command, current, autocontinue, *p, x, y, z,
                                              mission_type)


def plans():
    """One plan of each type, as a ground station uploads them."""
    home = m.MAVLink_mission_item_int_message(SYS, 1, 0, mi.GLOBAL, mi.NAV_WAYPOINT, 1, 1, 0, 0, 0, 0,
                                              *lat_lon(300, -200), 0.0)          # the station's idea of home
    mission = [home, item(1, mi.NAV_TAKEOFF, xy=(0, 0), z=5.0), item(2, north=30.0, east=40.0, z=12.0,
                                                                       p=(2.0, 0.0, 0.0, math.nan)),
               item(3, frame=mi.GLOBAL_INT, north=-5.0, east=3.0, z=HOME.altitude_amsl_m + 7.0),
               item(4, mi.CONDITION_DELAY, frame=mi.FRAME_MISSION, xy=(0, 0), z=0.0, p=(3.0, 0, 0, 0)),
               item(5, mi.NAV_RETURN_TO_LAUNCH, frame=mi.FRAME_MISSION, xy=(0, 0), z=0.0)]
    fence = [item(i, mi.FENCE_POLYGON_INCLUSION, frame=mi.GLOBAL_INT, north=n, east=e, z=0.0, mission_type=FENCE,
                  p=(4.0, 0, 0, 0)) for i, (n, e) in enumerate([(50, 50), (50, -50), (-50, -50), (-50, 50)])]
    fence.append(item(4, mi.FENCE_CIRCLE_EXCLUSION, frame=mi.GLOBAL_INT, north=20, east=20, z=0.0,
                      mission_type=FENCE, p=(5.0, 0, 0, 0)))
    fence.append(item(5, mi.FENCE_RETURN_POINT, north=-10, east=15, z=12.0, mission_type=FENCE))   # kept, not flown
    rally = [item(i, mi.RALLY_POINT, north=n, east=e, z=15.0, mission_type=RALLY)
             for i, (n, e) in enumerate([(25, 0), (0, -25)])]
    return {MISSION: mission, FENCE: fence, RALLY: rally}


def fields(msg) -> tuple:
    """An item's content, NaN made comparable."""
    return tuple("nan" if isinstance(v, float) and math.isnan(v) else v for v in
                 (msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                  msg.param3, msg.param4, msg.x, msg.y, msg.z, msg.mission_type))


def upload(gcs: Gcs, mission_type: int, items: list, result: int = mi.ACCEPTED) -> None:
    """The plain upload: MISSION_COUNT, then each item as the vehicle asks for it, then its MISSION_ACK."""
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, len(items), mission_type))
    for it in items:
        req = gcs.expect("MISSION_REQUEST_INT", mission_type=mission_type)
        assert req.seq == it.seq and req.target_system == 255 and req.target_component == 190
        gcs.send(it)
    assert gcs.expect("MISSION_ACK", mission_type=mission_type).type == result


def download(gcs: Gcs, mission_type: int) -> list:
    gcs.send(m.MAVLink_mission_request_list_message(SYS, 1, mission_type))
    count = gcs.expect("MISSION_COUNT", mission_type=mission_type).count
    out = []
    for seq in range(count):
        gcs.send(m.MAVLink_mission_request_int_message(SYS, 1, seq, mission_type))
        out.append(gcs.expect("MISSION_ITEM_INT", seq=seq, mission_type=mission_type))
    gcs.send(m.MAVLink_mission_ack_message(SYS, 1, mi.ACCEPTED, mission_type))
    gcs.pump()
    return out


# --- uploads and downloads -------------------------------------------------------------------------------

@pytest.mark.parametrize("mission_type", [MISSION, FENCE, RALLY])
def test_an_upload_downloads_identical_and_becomes_the_plan_in_use(rig, mission_type):
    server, flight, _, gcs = rig
    sent = plans()[mission_type]
    upload(gcs, mission_type, sent)
    assert [t for t, _ in flight.plans] == [mission_type]
    got = download(gcs, mission_type)
    assert len(got) == len(sent)
    first = 1 if mission_type == MISSION else 0
    assert [fields(g) for g in got[first:]] == [fields(s) for s in sent[first:]]
    if mission_type == MISSION:                   # item 0 is the vehicle's home, as ArduPilot sends it
        h = got[0]
        assert (h.frame, h.command, h.x, h.y, h.z) == (mi.GLOBAL, mi.NAV_WAYPOINT, *lat_lon(0, 0),
                                                       pytest.approx(HOME.altitude_amsl_m))
        assert "Flight plan received" in gcs.texts()
    assert server.counts["mission_uploads"] == 1 and server.counts["mission_downloads"] == 1
    assert server.counts["mission_refused"] == server.counts["mission_dropped"] == 0
    assert server.counts["mission_unlisted"] == 0


def test_the_flight_software_gets_the_plan_in_metres_from_home(rig):
    _, flight, _, gcs = rig
    upload(gcs, MISSION, plans()[MISSION])
    (_, items), = flight.plans
    assert [i.seq for i in items] == [0, 1, 2, 3, 4, 5]
    assert items[0] == mi.PlanItem(0, mi.NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, True)
    takeoff, wp, amsl, delay, rtl = items[1:]
    assert not takeoff.has_position and takeoff.z == 5.0 and takeoff.command == mi.NAV_TAKEOFF
    assert wp.has_position and (wp.x, wp.y, wp.z) == pytest.approx((30.0, -40.0, 12.0), abs=0.02)
    assert wp.params[0] == 2.0 and math.isnan(wp.params[3])          # a NaN yaw: "the vehicle's choice"
    assert (amsl.x, amsl.y, amsl.z) == pytest.approx((-5.0, -3.0, 7.0), abs=0.02)   # absolute frame: less home
    assert delay.params[0] == 3.0 and not delay.has_position and (delay.x, delay.y, delay.z) == (0, 0, 0)
    assert rtl.command == mi.NAV_RETURN_TO_LAUNCH and rtl.autocontinue


def test_the_old_protocol_is_answered_in_kind(rig):
    """A client sending MISSION_ITEM (degrees) is asked with MISSION_REQUEST from then on; MISSION_REQUEST is
    answered with MISSION_ITEM in degrees."""
    _, flight, _, gcs = rig
    sent = plans()[RALLY]
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, 2, RALLY))
    assert gcs.expect("MISSION_REQUEST_INT").seq == 0          # the vehicle cannot know yet
    legacy = [m.MAVLink_mission_item_message(SYS, 1, s.seq, s.frame, s.command, 0, 1, 0, 0, 0, 0, s.x / 1e7,
                                             s.y / 1e7, s.z, RALLY) for s in sent]
    gcs.send(legacy[0])
    assert gcs.expect("MISSION_REQUEST").seq == 1
    gcs.send(legacy[1])
    assert gcs.expect("MISSION_ACK").type == mi.ACCEPTED
    gcs.send(m.MAVLink_mission_request_message(SYS, 1, 1, RALLY))
    back = gcs.expect("MISSION_ITEM")
    # float32 degrees on the wire: 1.5e-5 degrees apart at longitude 149
    assert back.x == pytest.approx(sent[1].x / 1e7, abs=2e-5) and back.y == pytest.approx(sent[1].y / 1e7, abs=2e-5)
    (_, points), = flight.plans
    assert (points[1].x, points[1].y) == pytest.approx((0.0, 25.0), abs=2.0)
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, 1, RALLY))
    gcs.expect("MISSION_REQUEST_INT")
    bad = m.MAVLink_mission_item_message(SYS, 1, 0, mi.GLOBAL_RELATIVE_ALT, mi.RALLY_POINT, 0, 1, 0, 0, 0, 0,
                                         91.0, 0.0, 10.0, RALLY)
    gcs.send(bad)
    assert gcs.expect("MISSION_ACK").type == mi.INVALID_PARAM[5]
    assert len(flight.plans) == 1


# --- retries and timeouts ---------------------------------------------------------------------------------

def test_an_unanswered_request_is_repeated_then_the_upload_is_cancelled_and_the_old_plan_stays(rig):
    server, flight, clock, gcs = rig
    upload(gcs, RALLY, plans()[RALLY])
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, 3, RALLY))
    assert gcs.expect("MISSION_REQUEST_INT").seq == 0
    clock.t += RETRY_S * 0.9
    gcs.none_of("MISSION_REQUEST_INT")
    for _ in range(MAX_TRIES - 1):
        clock.t += RETRY_S
        assert gcs.expect("MISSION_REQUEST_INT").seq == 0
    gcs.none_of("MISSION_ACK")
    clock.t += RETRY_S
    assert gcs.expect("MISSION_ACK").type == mi.OPERATION_CANCELLED
    assert "Rally: upload timeout" in gcs.texts()
    assert server.counts["mission_timeouts"] == 1 and server.counts["mission_retries"] == MAX_TRIES - 1
    assert len(flight.plans) == 1                                  # only the first, complete upload
    assert [fields(g) for g in download(gcs, RALLY)] == [fields(s) for s in plans()[RALLY]]


def test_each_item_received_starts_its_tries_afresh(rig):
    _, flight, clock, gcs = rig
    sent = plans()[RALLY]
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, 2, RALLY))
    gcs.expect("MISSION_REQUEST_INT", seq=0)
    for _ in range(MAX_TRIES - 1):
        clock.t += RETRY_S
        gcs.expect("MISSION_REQUEST_INT", seq=0)
    gcs.send(sent[0])
    gcs.expect("MISSION_REQUEST_INT", seq=1)
    for _ in range(MAX_TRIES - 1):
        clock.t += RETRY_S
        gcs.expect("MISSION_REQUEST_INT", seq=1)
    gcs.send(sent[1])
    assert gcs.expect("MISSION_ACK").type == mi.ACCEPTED and len(flight.plans) == 1


def test_duplicates_are_ignored_and_an_item_ahead_is_answered_with_the_request_again(rig):
    server, flight, _, gcs = rig
    sent = plans()[FENCE]
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, len(sent), FENCE))
    gcs.expect("MISSION_REQUEST_INT", seq=0)
    gcs.send(sent[0])
    gcs.expect("MISSION_REQUEST_INT", seq=1)
    gcs.send(sent[0])                                            # a duplicate: nothing
    gcs.none_of("MISSION_REQUEST_INT")
    gcs.send(sent[3])                                            # ahead: item 1 asked for again, 3 not taken
    gcs.expect("MISSION_REQUEST_INT", seq=1)
    for it in sent[1:]:
        gcs.send(it)
        if it is not sent[-1]:
            gcs.expect("MISSION_REQUEST_INT", seq=it.seq + 1)
    assert gcs.expect("MISSION_ACK").type == mi.ACCEPTED
    assert server.counts["mission_dropped"] == 2
    assert [fields(g) for g in download(gcs, FENCE)] == [fields(s) for s in sent]
    assert len(flight.plans) == 1


def test_the_uploaders_second_count_restarts_it(rig):
    _, flight, _, gcs = rig
    sent = plans()[RALLY]
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, 5, RALLY))
    gcs.expect("MISSION_REQUEST_INT", seq=0)
    gcs.send(sent[0])
    gcs.expect("MISSION_REQUEST_INT", seq=1)
    upload(gcs, RALLY, sent)
    assert flight.plans == [(RALLY, flight.plans[0][1])] and len(flight.plans[0][1]) == 2


# --- refusals ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("bad, result, why", [
    (dict(command=999), mi.UNSUPPORTED, "command 999 unsupported"),
    (dict(command=mi.FENCE_POLYGON_INCLUSION), mi.UNSUPPORTED, "unsupported in a mission"),
    (dict(frame=mi.LOCAL_NED), mi.UNSUPPORTED_FRAME, "frame 1 unsupported"),
    (dict(p=(math.nan, 0, 0, 0)), mi.INVALID_PARAM[1], "param1 nan"),
    (dict(p=(0, 0, 0, math.inf)), mi.INVALID_PARAM[4], "param4 inf"),
    (dict(xy=(900_000_001, 0)), mi.INVALID_PARAM[5], "latitude"),
    (dict(xy=(0, -1_800_000_001)), mi.INVALID_PARAM[6], "longitude"),
    (dict(z=10_001.0), mi.INVALID_PARAM[7], "altitude"),
    (dict(z=math.nan), mi.INVALID_PARAM[7], "altitude"),
])
def test_a_bad_item_ends_the_upload_with_its_code_and_the_old_plan_stays(rig, bad, result, why):
    server, flight, _, gcs = rig
    good = plans()[MISSION]
    upload(gcs, MISSION, good)
    gcs.got.clear()
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, 4, MISSION))
    for seq in (0, 1):
        gcs.expect("MISSION_REQUEST_INT", seq=seq)
        gcs.send(good[seq])
    gcs.expect("MISSION_REQUEST_INT", seq=2)
    gcs.send(item(2, **bad))
    assert gcs.expect("MISSION_ACK").type == result
    assert any(t.startswith("Mission: item 2") and why in t for t in gcs.texts()), gcs.texts()
    gcs.none_of("MISSION_REQUEST_INT")
    assert len(flight.plans) == 1 and server.counts["mission_refused"] == 1
    assert [fields(g) for g in download(gcs, MISSION)][1:] == [fields(s) for s in good[1:]]


@pytest.mark.parametrize("vertices, why", [
    ([(4, 4), (4, 4), (4, 4)], "short"),                   # announces 4, sends 3
    ([(2, 4), (2, 4)], "3 or more vertices"),
    ([(4, 4), (4, 4), (4, 4), (4, 4), (0, 5003)], "radius 0 not positive"),
    ([(4, 4), (4, 4), (4, 5002), (4, 4)], "another polygon kind"),
    ([(0, 5000), (4, 4), (4, 4), (4, 4), (4, 4), (0, 5000)], "a second return point"),   # ArduPilot keeps one
])
def test_a_fence_of_broken_shapes_is_refused_whole(rig, vertices, why):
    _, flight, _, gcs = rig
    kinds = {4: mi.FENCE_POLYGON_INCLUSION, 5002: mi.FENCE_POLYGON_EXCLUSION, 5003: mi.FENCE_CIRCLE_INCLUSION,
             5000: mi.FENCE_RETURN_POINT}
    sent = [item(i, kinds[k], frame=mi.GLOBAL_INT, north=10 * i, east=i, z=0.0, mission_type=FENCE,
                 p=(float(n), 0, 0, 0)) for i, (n, k) in enumerate(vertices)]
    upload(gcs, FENCE, sent, result=mi.ERROR)
    assert any(why in t for t in gcs.texts()), gcs.texts()
    assert flight.plans == []
    gcs.send(m.MAVLink_mission_request_list_message(SYS, 1, FENCE))
    assert gcs.expect("MISSION_COUNT").count == 0


def test_too_many_items_is_no_space(rig):
    server, flight, _, gcs = rig
    for mission_type, most in mi.MAX_ITEMS.items():
        gcs.send(m.MAVLink_mission_count_message(SYS, 1, most + 1, mission_type))
        assert gcs.expect("MISSION_ACK", mission_type=mission_type).type == mi.NO_SPACE
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, 65535, MISSION))
    assert gcs.expect("MISSION_ACK").type == mi.NO_SPACE
    gcs.none_of("MISSION_REQUEST_INT")
    assert flight.plans == [] and not server.mission.uploads


@pytest.mark.parametrize("mission_type", [3, 4, 200, 254])
def test_a_mission_type_out_of_range_is_unsupported_everywhere(rig, mission_type):
    server, flight, _, gcs = rig
    for msg in (m.MAVLink_mission_count_message(SYS, 1, 2, mission_type),
                m.MAVLink_mission_request_list_message(SYS, 1, mission_type),
                m.MAVLink_mission_request_int_message(SYS, 1, 0, mission_type),
                m.MAVLink_mission_request_message(SYS, 1, 0, mission_type),
                m.MAVLink_mission_clear_all_message(SYS, 1, mission_type),
                m.MAVLink_mission_write_partial_list_message(SYS, 1, 0, 0, mission_type),
                item(0, mission_type=mission_type)):
        gcs.send(msg)
        assert gcs.expect("MISSION_ACK", mission_type=mission_type).type == mi.UNSUPPORTED, msg
    gcs.send(m.MAVLink_mission_request_list_message(SYS, 1, 255))       # ALL is for clearing only
    assert gcs.expect("MISSION_ACK", mission_type=255).type == mi.UNSUPPORTED
    gcs.none_of("MISSION_REQUEST_INT")
    assert flight.plans == [] and server.counts["mission_refused"] == 8


def test_another_station_is_denied_while_one_uploads_and_its_items_change_nothing(rig):
    server, flight, _, gcs = rig
    other = Gcs(server, system=254, component=190)
    try:
        sent = plans()[RALLY]
        gcs.send(m.MAVLink_mission_count_message(SYS, 1, 2, RALLY))
        gcs.expect("MISSION_REQUEST_INT", seq=0)
        other.send(m.MAVLink_mission_count_message(SYS, 1, 1, RALLY))
        assert other.expect("MISSION_ACK").type == mi.DENIED
        other.send(m.MAVLink_mission_request_list_message(SYS, 1, RALLY))      # no download either meanwhile
        assert other.expect("MISSION_ACK").type == mi.DENIED
        other.send(m.MAVLink_mission_clear_all_message(SYS, 1, RALLY))
        assert other.expect("MISSION_ACK").type == mi.ERROR
        other.send(m.MAVLink_mission_write_partial_list_message(SYS, 1, 0, 0, RALLY))
        assert other.expect("MISSION_ACK").type == mi.DENIED
        hostile = item(0, mi.RALLY_POINT, north=999.0, mission_type=RALLY)
        other.send(hostile)                                                # the stranger's item 0: dropped
        other.none_of("MISSION_ACK")
        gcs.send(sent[0])
        gcs.expect("MISSION_REQUEST_INT", seq=1)
        same_system = Gcs(server, system=255, component=190)               # same ids, another address
        same_system.send(item(1, mi.RALLY_POINT, north=999.0, mission_type=RALLY))
        same_system.close()
        gcs.none_of("MISSION_ACK")
        gcs.send(sent[1])
        assert gcs.expect("MISSION_ACK").type == mi.ACCEPTED
        assert [fields(g) for g in download(gcs, RALLY)] == [fields(s) for s in sent]
        assert server.counts["mission_dropped"] == 2 and len(flight.plans) == 1
        other.send(m.MAVLink_mission_count_message(SYS, 1, 1, RALLY))      # free again once it ended
        assert other.expect("MISSION_REQUEST_INT").seq == 0
    finally:
        other.close()


def test_requests_and_acks_with_nothing_in_progress(rig):
    server, flight, _, gcs = rig
    gcs.send(item(0, mi.RALLY_POINT, mission_type=RALLY))                # an item, no upload: ERROR
    assert gcs.expect("MISSION_ACK").type == mi.ERROR
    gcs.send(m.MAVLink_mission_ack_message(SYS, 1, mi.ACCEPTED, FENCE))   # an ack, nothing to end: dropped
    gcs.none_of("MISSION_ACK")
    assert server.counts["mission_dropped"] == 1
    gcs.send(m.MAVLink_mission_request_int_message(SYS, 1, 0, MISSION))  # no listing first: answered anyway
    assert gcs.expect("MISSION_ITEM_INT").seq == 0
    assert server.counts["mission_unlisted"] == 1
    gcs.send(m.MAVLink_mission_request_int_message(SYS, 1, 1, MISSION))  # beyond the plan
    assert gcs.expect("MISSION_COUNT").count == 1
    assert gcs.expect("MISSION_ACK").type == mi.INVALID_SEQUENCE
    gcs.send(m.MAVLink_mission_request_message(SYS, 1, 0, RALLY))
    assert gcs.expect("MISSION_ACK").type == mi.INVALID_SEQUENCE
    assert flight.plans == []


def test_an_item_of_another_type_during_an_upload_is_refused_and_the_upload_goes_on(rig):
    _, flight, _, gcs = rig
    sent = plans()[RALLY]
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, 2, RALLY))
    gcs.expect("MISSION_REQUEST_INT", seq=0)
    gcs.send(item(0, mi.FENCE_CIRCLE_INCLUSION, frame=mi.GLOBAL_INT, mission_type=FENCE, p=(5.0, 0, 0, 0)))
    assert gcs.expect("MISSION_ACK", mission_type=FENCE).type == mi.ERROR
    gcs.send(item(0, mi.FENCE_CIRCLE_INCLUSION, frame=mi.GLOBAL_INT, mission_type=RALLY, p=(5.0, 0, 0, 0)))
    assert gcs.expect("MISSION_ACK", mission_type=RALLY).type == mi.UNSUPPORTED   # a fence command as a rally point
    upload(gcs, RALLY, sent)
    assert [t for t, _ in flight.plans] == [RALLY]


def test_the_uploader_may_cancel_and_the_old_plan_stays(rig):
    server, flight, _, gcs = rig
    gcs.send(m.MAVLink_mission_count_message(SYS, 1, 2, RALLY))
    gcs.expect("MISSION_REQUEST_INT", seq=0)
    gcs.send(plans()[RALLY][0])
    gcs.expect("MISSION_REQUEST_INT", seq=1)
    gcs.send(m.MAVLink_mission_ack_message(SYS, 1, mi.OPERATION_CANCELLED, RALLY))
    gcs.pump()
    assert not server.mission.uploads and flight.plans == []
    gcs.send(plans()[RALLY][1])
    assert gcs.expect("MISSION_ACK").type == mi.ERROR                  # no upload any more


# --- clear, partial, current --------------------------------------------------------------------------------

def test_clear_empties_one_type_or_all_and_the_mission_keeps_home(rig):
    _, flight, _, gcs = rig
    for t, sent in plans().items():
        upload(gcs, t, sent)
    flight.plans.clear()
    gcs.send(m.MAVLink_mission_clear_all_message(SYS, 1, FENCE))
    assert gcs.expect("MISSION_ACK", mission_type=FENCE).type == mi.ACCEPTED
    assert flight.plans == [(FENCE, ())]
    assert download(gcs, FENCE) == [] and len(download(gcs, RALLY)) == 2
    gcs.send(m.MAVLink_mission_clear_all_message(SYS, 1, 255))
    assert gcs.expect("MISSION_ACK", mission_type=255).type == mi.ACCEPTED
    assert sorted(flight.plans[1:]) == [(MISSION, ()), (FENCE, ()), (RALLY, ())]
    home = download(gcs, MISSION)
    assert len(home) == 1 and (home[0].x, home[0].y) == lat_lon(0, 0)
    assert download(gcs, RALLY) == []
    upload(gcs, RALLY, [])                                             # an empty upload clears too
    assert flight.plans[-1] == (RALLY, ())


def test_a_partial_write_replaces_or_appends_items_in_the_plan(rig):
    _, flight, _, gcs = rig
    sent = plans()[MISSION]
    upload(gcs, MISSION, sent)
    new2 = item(2, north=1.0, east=2.0, z=3.0)
    gcs.send(m.MAVLink_mission_write_partial_list_message(SYS, 1, 2, 2, MISSION))
    assert gcs.expect("MISSION_REQUEST_INT").seq == 2
    gcs.send(new2)
    assert gcs.expect("MISSION_ACK").type == mi.ACCEPTED
    appended = item(6, mi.NAV_LAND, north=0.0, east=0.0, z=0.0)
    gcs.send(m.MAVLink_mission_write_partial_list_message(SYS, 1, 6, 6, MISSION))
    assert gcs.expect("MISSION_REQUEST_INT").seq == 6
    gcs.send(appended)
    assert gcs.expect("MISSION_ACK").type == mi.ACCEPTED
    expected = sent[1:2] + [new2] + sent[3:] + [appended]
    assert [fields(g) for g in download(gcs, MISSION)][1:] == [fields(s) for s in expected]
    assert [len(p) for _, p in flight.plans] == [6, 6, 7]
    for start, end in ((3, 2), (8, 8), (-1, 2), (0, 8)):
        gcs.send(m.MAVLink_mission_write_partial_list_message(SYS, 1, start, end, MISSION))
        assert gcs.expect("MISSION_ACK").type == mi.ERROR, (start, end)
    assert any("partial update 8..8 rejected" in t for t in gcs.texts())
    gcs.send(m.MAVLink_mission_write_partial_list_message(SYS, 1, 2, 2, MISSION))
    gcs.expect("MISSION_REQUEST_INT", seq=2)
    gcs.send(item(2, command=999))                                    # a bad replacement: nothing changes
    assert gcs.expect("MISSION_ACK").type == mi.UNSUPPORTED
    assert len(flight.plans) == 3


def test_set_current_reaches_the_flight_software_and_is_answered_with_mission_current(rig):
    server, flight, _, gcs = rig
    gcs.send(m.MAVLink_command_long_message(SYS, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                            m.MAVLINK_MSG_ID_MISSION_CURRENT, -1, 0, 0, 0, 0, 0))
    assert gcs.expect("COMMAND_ACK").result == m.MAV_RESULT_ACCEPTED      # the stream off: only answers come
    gcs.send(m.MAVLink_mission_set_current_message(SYS, 1, 1))         # no mission yet
    gcs.none_of("MISSION_CURRENT", 0.05)
    assert flight.current == [] and any("no mission" in t for t in gcs.texts())
    upload(gcs, MISSION, plans()[MISSION])
    gcs.send(m.MAVLink_mission_set_current_message(SYS, 1, 3))
    cur = gcs.expect("MISSION_CURRENT", seq=3)
    assert cur.total == 5 and flight.current == [3]
    gcs.send(m.MAVLink_mission_set_current_message(SYS, 1, 6))         # beyond the last item
    gcs.pump()
    assert flight.current == [3] and any("no item 6 (items 1..5)" in t for t in gcs.texts())
    result, follow = server.decide(m.MAV_CMD_DO_SET_MISSION_CURRENT, (2.0, 0.0, 0, 0, 0, 0, 0), None)
    assert result == m.MAV_RESULT_ACCEPTED and follow.get_type() == "MISSION_CURRENT" and follow.seq == 2
    assert flight.current == [3, 2]
    assert server.decide(m.MAV_CMD_DO_SET_MISSION_CURRENT, (9.0, 0.0, 0, 0, 0, 0, 0), None)[0] == \
        m.MAV_RESULT_FAILED
    assert server.decide(m.MAV_CMD_DO_SET_MISSION_CURRENT, (2.0, 1.0, 0, 0, 0, 0, 0), None)[0] == \
        m.MAV_RESULT_UNSUPPORTED
    assert server.decide(m.MAV_CMD_DO_SET_MISSION_CURRENT, (2.5, 0.0, 0, 0, 0, 0, 0), None)[0] == \
        m.MAV_RESULT_DENIED
    assert flight.current == [3, 2]


def test_mission_start_is_the_flight_softwares_answer(rig):
    server, flight, _, _ = rig
    assert server.decide(m.MAV_CMD_MISSION_START, (0.0,) * 7, None)[0] == m.MAV_RESULT_FAILED
    flight.start_result = ACCEPTED
    assert server.decide(m.MAV_CMD_MISSION_START, (2.0, 4.0, 0, 0, 0, 0, 0), None)[0] == m.MAV_RESULT_ACCEPTED
    assert flight.starts == [(0, 0), (2, 4)]
    assert server.decide(m.MAV_CMD_MISSION_START, (-1.0, 0, 0, 0, 0, 0, 0), None)[0] == m.MAV_RESULT_DENIED
    assert server.decide(m.MAV_CMD_MISSION_START, (math.nan, 0, 0, 0, 0, 0, 0), None)[0] == m.MAV_RESULT_DENIED
    assert flight.starts == [(0, 0), (2, 4)]


def test_streams_mission_current_fence_status_and_items_reached(rig):
    server, flight, _, gcs = rig
    upload(gcs, MISSION, plans()[MISSION])
    flight.mission_seq = 2
    gcs.pump(1.2)
    cur = [g for g in gcs.got if g.get_type() == "MISSION_CURRENT"]
    assert cur and (cur[-1].seq, cur[-1].total) == (2, 5)
    assert cur[-1].mission_state == m.MISSION_STATE_NOT_STARTED and cur[-1].mission_mode == 2
    assert not [g for g in gcs.got if g.get_type() == "FENCE_STATUS"]       # no fence enabled
    flight.fence = FenceState(True, 3, 3, 12.5)
    flight.reached = [1, 2]
    gcs.got.clear()
    gcs.pump(1.2)
    fs = [g for g in gcs.got if g.get_type() == "FENCE_STATUS"]
    assert fs and (fs[-1].breach_status, fs[-1].breach_count, fs[-1].breach_type, fs[-1].breach_time) == \
        (1, 3, 3, 12500)
    assert [g.seq for g in gcs.got if g.get_type() == "MISSION_ITEM_REACHED"] == [1, 2]
    st = flight.status()
    assert not tm.sys_status(st, 0.0, 0).onboard_control_sensors_health & m.MAV_SYS_STATUS_GEOFENCE
    assert tm.sys_status(st._replace(fence=None), 0.0, 0).onboard_control_sensors_health & m.MAV_SYS_STATUS_GEOFENCE


def test_mission_current_says_whether_a_mission_flies():
    empty = tm.mission_current(status(), 0)
    assert empty.mission_state == m.MISSION_STATE_NO_MISSION and empty.total == 0
    flying = tm.mission_current(status(mode=Mode["AUTO"], armed=True, mission_seq=4), 6)
    assert (flying.seq, flying.mission_state, flying.mission_mode) == (4, m.MISSION_STATE_ACTIVE, 1)
    ready = tm.mission_current(status(mode=Mode["AUTO"], armed=False, mission_seq=1), 6)
    assert (ready.mission_state, ready.mission_mode) == (m.MISSION_STATE_NOT_STARTED, 1)


def test_autopilot_version_announces_missions_fences_and_rally_points():
    caps = tm.autopilot_version(1).capabilities
    for cap in ("MISSION_INT", "MISSION_FLOAT", "MISSION_FENCE", "MISSION_RALLY"):
        assert caps & getattr(m, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap


# --- stored plans -------------------------------------------------------------------------------------------

def test_the_plans_survive_a_restart(tmp_path):
    path = tmp_path / "vehicle.plans.json"
    server, flight, _ = make(path)
    gcs = Gcs(server)
    try:
        for t, sent in plans().items():
            upload(gcs, t, sent)
        uploaded = dict(flight.plans)
    finally:
        gcs.close()
        server.close()
    assert not (tmp_path / "vehicle.plans.json.tmp").exists()
    assert json.loads(path.read_text())["format"] == "hexlink-plans"
    server, flight, _ = make(path)
    gcs = Gcs(server)
    try:
        assert not server.mission.warnings
        assert repr(dict(flight.plans)) == repr(uploaded) and len(flight.plans) == 3
        for t, sent in plans().items():
            got = download(gcs, t)
            first = 1 if t == MISSION else 0
            assert [fields(g) for g in got[first:]] == [fields(s) for s in sent[first:]]
        gcs.send(m.MAVLink_mission_clear_all_message(SYS, 1, FENCE))
        gcs.expect("MISSION_ACK")
    finally:
        gcs.close()
        server.close()
    assert load_plans(path)[FENCE] == () and len(load_plans(path)[RALLY]) == 2


def _stored(tmp_path):
    path = tmp_path / "p.json"
    server, _, _ = make(path)
    gcs = Gcs(server)
    try:
        upload(gcs, RALLY, plans()[RALLY])
        upload(gcs, FENCE, plans()[FENCE])
    finally:
        gcs.close()
        server.close()
    return path


def _retouched(path, change) -> None:
    """Change the file's content and give it a matching checksum: what a careful hand would do."""
    doc = json.loads(path.read_text())
    change(doc["plans"])
    doc["sha256"] = checksum(doc["plans"])
    path.write_text(json.dumps(doc))


@pytest.mark.parametrize("damage, why", [
    (lambda p: p.write_text(p.read_text()[:-40]), "not a plans file"),
    (lambda p: p.write_bytes(b"\xff\xfe junk"), "not a plans file"),
    (lambda p: p.write_text(p.read_text().replace('"z": 15.0', '"z": 16.0', 1)), "checksum mismatch"),
    (lambda p: p.write_text(p.read_text().replace('"version": 1', '"version": 2')), "version 1"),
    (lambda p: p.write_text("[]"), "not a hexlink-plans"),
    (lambda p: _retouched(p, lambda d: d["rally"][1].update(command=16)), "command 16 unsupported"),
    (lambda p: _retouched(p, lambda d: d["rally"][1].update(seq=5)), "seq 5 out of order"),
    (lambda p: _retouched(p, lambda d: d["rally"][0].update(x=1.5)), "x must be a whole number"),
    (lambda p: _retouched(p, lambda d: d["rally"][0].pop("z")), "exactly the fields"),
    (lambda p: _retouched(p, lambda d: d.update(fence=[dict(r, seq=i) for i, r in enumerate(d["fence"][1:])])),
     "fence: item 3: polygon of 4 vertices cut short"),
    (lambda p: _retouched(p, lambda d: d.update(rally=[d["rally"][0]] * 11)), "at most 10"),
    (lambda p: _retouched(p, lambda d: d.update(terrain=[])), "only mission, fence, rally"),
])
def test_a_damaged_or_tampered_file_is_refused_whole_with_a_warning(tmp_path, damage, why):
    path = _stored(tmp_path)
    damage(path)
    server, flight, _ = make(path)
    gcs = Gcs(server)
    try:
        (warning,) = server.mission.warnings
        assert "stored plans refused, none loaded" in warning and why in warning, warning
        assert flight.plans == []
        assert download(gcs, RALLY) == [] and download(gcs, FENCE) == []
        upload(gcs, RALLY, plans()[RALLY][:1])                        # the next upload writes a good file again
    finally:
        gcs.close()
        server.close()
    assert len(load_plans(path)[RALLY]) == 1


def test_a_plan_the_file_cannot_keep_is_refused_and_the_old_one_stays(tmp_path):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    server, flight, _ = make(blocker / "plans.json")
    gcs = Gcs(server)
    try:
        upload(gcs, RALLY, plans()[RALLY], result=mi.ERROR)
        assert any("plans not stored" in t for t in gcs.texts()) and flight.plans == []
        assert download(gcs, RALLY) == []
    finally:
        gcs.close()
        server.close()


def test_a_store_that_fails_midway_leaves_the_old_file_whole(tmp_path, monkeypatch):
    """The rename is the only moment the file changes: a failure before it leaves the old plans, readable."""
    path = _stored(tmp_path)
    before = path.read_text()
    server, flight, _ = make(path)
    gcs = Gcs(server)

    def no_rename(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("hexlink.link.logs.os.replace", no_rename)
    try:
        upload(gcs, RALLY, plans()[RALLY][:1], result=mi.ERROR)
        assert any("plans not stored (No space left on device)" in t for t in gcs.texts())
        assert len(download(gcs, RALLY)) == 2 and [t for t, _ in flight.plans] == [FENCE, RALLY]   # those loaded
    finally:
        gcs.close()
        server.close()
    assert path.read_text() == before and len(load_plans(path)[RALLY]) == 2


def test_save_and_load_give_the_items_back_exactly(tmp_path):
    raw = {t: tuple(raw_from_int(s, t) for s in sent) for t, sent in plans().items()}
    save_plans(tmp_path / "x.json", raw)
    assert repr(load_plans(tmp_path / "x.json")) == repr(raw)          # NaN and all
    assert load_plans(tmp_path / "missing.json") == {}


# --- hostile traffic ------------------------------------------------------------------------------------------

_types = st.sampled_from([0, 1, 2, 3, 255])
_seqs = st.integers(0, 12)
_hostile = st.one_of(
    st.builds(m.MAVLink_mission_count_message, st.just(SYS), st.just(1), st.integers(0, 12), _types),
    st.builds(m.MAVLink_mission_write_partial_list_message, st.just(SYS), st.just(1), st.integers(-2, 12),
              st.integers(-2, 12), _types),
    st.builds(lambda seq, t, cmd, frame, p1, z, lat: item(seq, cmd, frame=frame, mission_type=t, p=(p1, 0, 0, 0),
                                                          z=z, xy=(lat, 0)),
              _seqs, _types, st.sampled_from([16, 21, 22, 5001, 5003, 5100, 999]), st.sampled_from([0, 1, 3, 5, 6]),
              st.sampled_from([0.0, 4.0, 5.0, math.nan, math.inf, -1.0]),
              st.sampled_from([0.0, 10.0, math.nan, 1e9]), st.sampled_from([0, 473_977_000, 2_000_000_000])),
    st.builds(m.MAVLink_mission_request_int_message, st.just(SYS), st.just(1), _seqs, _types),
    st.builds(m.MAVLink_mission_request_list_message, st.just(SYS), st.just(1), _types),
    st.builds(m.MAVLink_mission_ack_message, st.just(SYS), st.just(1), st.integers(0, 15), _types),
    st.builds(m.MAVLink_mission_clear_all_message, st.just(SYS), st.just(1), _types),
    st.builds(m.MAVLink_mission_set_current_message, st.just(SYS), st.just(1), _seqs),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(messages=st.lists(st.tuples(st.booleans(), _hostile, st.booleans()), max_size=30))
def test_hostile_transfers_never_raise_and_never_leave_half_a_plan_in_use(rig, messages):
    """Any sequence of mission messages from two stations, with time passing: the server never raises, every plan
    in use is one the flight software was given whole, and each of its items passes the checks."""
    server, flight, clock, gcs = rig
    other = Gcs(server, system=254)
    try:
        for from_other, msg, later in messages:
            (other if from_other else gcs).send(msg)
            if later:
                clock.t += RETRY_S
            server.service(force=True)
        handed = dict(flight.plans)                   # the last plan of each type the flight software was given
        for t, items in server.mission.plans.items():
            assert repr(plan_items(HOME, items)) == repr(handed.get(t, ()))
            assert all(mi.check_item(it) is None for it in items)
    finally:
        gcs.pump(0.0)
        other.close()
        flight.plans.clear()
        server.mission.uploads.clear()
        server.mission.plans = {t: () for t in mi.TYPE_NAMES}
