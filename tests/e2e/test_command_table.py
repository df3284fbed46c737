"""The command and message table of docs/security.md, walked over real MAVLink against the real pair: every
parameter rule of every command broken in every way it can be (not finite, not whole, not an accepted value,
below, above, a frame the command does not take), every message's refusal, commands for another system or
component, the sticks' messages refused or sent to another vehicle, and the vehicle unchanged afterwards; then
the accepted side of the messages that need a flight (position targets, the GCS heartbeat failsafe).
Instance 175; every wait bounded."""

from __future__ import annotations

import math
import statistics
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.gcs.commands import COMMANDS, DENIED, MESSAGES, Command, Param
from hexlink.gcs.client import Vehicle
from tests.e2e.conftest import gcs_udp

UNKNOWN_COMMAND = 31010                  # MAV_CMD_USER_1: nobody's command here


def _valid(rule: Param) -> float:
    if rule.choices:
        return rule.choices[0]
    return min(max(1.0, rule.lo), rule.hi)


def violations(rule: Param) -> list[tuple[float, int, str]]:
    """(value, expected MAV_RESULT, expected reason) for each way to break this rule."""
    out = [(math.nan, DENIED, "not finite"), (math.inf, DENIED, "not finite"), (-math.inf, DENIED, "not finite")]
    if rule.choices:
        out.append((max(rule.choices) + 1.0, rule.refusal, "not accepted"))
    else:
        if math.isfinite(rule.lo):                  # a step a float32 parameter still tells apart
            out.append((rule.lo - max(1.0, abs(rule.lo) * 1e-3), rule.refusal, "outside"))
        if math.isfinite(rule.hi):
            out.append((rule.hi + max(1.0, abs(rule.hi) * 1e-3), rule.refusal, "outside"))
    if rule.integer:
        out.append((rule.lo + 0.5, rule.refusal, "not whole"))
    return out


def _params(command: Command, index: int | None = None, value: float = 0.0) -> list[float]:
    p = [0.0] * 7
    for rule in command.params:
        p[rule.index - 1] = _valid(rule)
    if index is not None:
        p[index - 1] = value
    return p


def _said(v: Vehicle, text: str, timeout: float = 3.0) -> None:
    v.wait(lambda v: any(text in t for t in v.statustexts), timeout, repr(text))


def _ack(v: Vehicle, command: int, timeout: float = 3.0):
    return v.wait(lambda v: v.latest.get("COMMAND_ACK") if getattr(v.latest.get("COMMAND_ACK"), "command", None)
                  == command else None, timeout, f"COMMAND_ACK for {command}")


def _fresh(v: Vehicle) -> None:
    v.statustexts.clear()
    for kind in ("COMMAND_ACK", "PARAM_VALUE", "MISSION_ACK", "MISSION_COUNT", "FILE_TRANSFER_PROTOCOL", "TIMESYNC"):
        v.latest.pop(kind, None)


def _nothing_answers(v: Vehicle, kind: str, seconds: float = 1.0) -> None:
    v.latest.pop(kind, None)
    v.pump(seconds)
    assert kind not in v.latest, f"a {kind} came back"


# --- one walker per message of the table ---------------------------------------------------------------

def walk_command_long(v: Vehicle) -> int:
    sent = 0
    for command in COMMANDS.values():
        for rule in command.params:
            for value, result, why in violations(rule):
                _fresh(v)
                v.conn.mav.command_long_send(v.target_system, 1, command.id, 0, *_params(command, rule.index, value))
                ack = _ack(v, command.id)
                assert ack.result == result, (command.name, rule.index, value, ack.result)
                _said(v, f"{command.name} p{rule.index} {why}")
                sent += 1
    _fresh(v)
    v.conn.mav.command_long_send(v.target_system, 1, UNKNOWN_COMMAND, 0, 0, 0, 0, 0, 0, 0, 0)
    assert _ack(v, UNKNOWN_COMMAND).result == m.MAV_RESULT_UNSUPPORTED
    own = v.target_system
    for system, component in ((own + 1, 1), (own, 42)):      # for another vehicle, or another component
        v.conn.mav.command_long_send(system, component, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        _nothing_answers(v, "COMMAND_ACK")
    return sent


def walk_command_int(v: Vehicle) -> int:
    takeoff, own = COMMANDS[m.MAV_CMD_NAV_TAKEOFF], v.target_system
    _fresh(v)
    v.conn.mav.command_int_send(own, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, takeoff.id, 0, 0, 0, 0, 0, 0, 0, 0,
                                math.nan)
    assert _ack(v, takeoff.id).result == DENIED
    _said(v, "NAV_TAKEOFF p7 not finite")
    _fresh(v)
    v.conn.mav.command_int_send(own, 1, m.MAV_FRAME_GLOBAL, takeoff.id, 0, 0, 0, 0, 0, 0, 0, 0, 5.0)
    assert _ack(v, takeoff.id).result == DENIED
    _said(v, f"NAV_TAKEOFF frame {m.MAV_FRAME_GLOBAL} not accepted")
    _fresh(v)
    v.conn.mav.command_int_send(own + 1, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, takeoff.id, 0, 0, 0, 0, 0, 0, 0,
                                0, 5.0)
    _nothing_answers(v, "COMMAND_ACK")
    home = m.MAV_CMD_DO_SET_HOME                                       # x, y in degE7, checked as degrees
    for frame, x, why in ((m.MAV_FRAME_GLOBAL_INT, 910_000_000, "DO_SET_HOME p5 outside -90..90"),
                          (m.MAV_FRAME_LOCAL_NED, 10_000_000, "DO_SET_HOME frame 1 not accepted")):
        _fresh(v)
        v.conn.mav.command_int_send(own, 1, frame, home, 0, 0, 0, 0, 0, 0, x, 10_000_000, 500.0)
        assert _ack(v, home).result == DENIED
        _said(v, why)
    return 5


def walk_set_mode(v: Vehicle) -> int:
    _fresh(v)
    v.conn.mav.set_mode_send(v.target_system, 0, 4)
    assert _ack(v, m.MAVLINK_MSG_ID_SET_MODE).result == m.MAV_RESULT_UNSUPPORTED
    _said(v, "SET_MODE: only custom modes")
    _fresh(v)
    v.conn.mav.set_mode_send(v.target_system, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 7)     # CIRCLE: not flown here
    assert _ack(v, m.MAVLINK_MSG_ID_SET_MODE).result == m.MAV_RESULT_FAILED
    _said(v, "Mode change: unknown mode 7")
    _fresh(v)
    v.conn.mav.set_mode_send(v.target_system + 1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)
    _nothing_answers(v, "COMMAND_ACK")
    return 3


POSITION_ONLY = 0b110111111000


def _local_target(v: Vehicle, frame: int, x: float, y: float, z: float, mask: int = POSITION_ONLY,
                  system: int | None = None) -> None:
    system = v.target_system if system is None else system
    v.conn.mav.set_position_target_local_ned_send(0, system, 1, frame, mask, x, y, z, 0, 0, 0, 0, 0, 0, 0, 0)


def walk_local_target(v: Vehicle) -> int:
    cases = [(m.MAV_FRAME_BODY_NED, (1, 1, -3), POSITION_ONLY, "Guided: only LOCAL_NED position targets"),
             (m.MAV_FRAME_LOCAL_NED, (0, 0, 0), 0b111, "Guided: only position targets are supported"),
             (m.MAV_FRAME_LOCAL_NED, (math.nan, 0, -3), POSITION_ONLY, "Guided: target out of range"),
             (m.MAV_FRAME_LOCAL_NED, (2e5, 0, -3), POSITION_ONLY, "Guided: target out of range"),
             (m.MAV_FRAME_LOCAL_NED, (0, 0, -2000), POSITION_ONLY, "Guided: target out of range"),
             (m.MAV_FRAME_LOCAL_NED, (0, 0, 1), POSITION_ONLY, "Guided: target out of range"),       # underground
             (m.MAV_FRAME_LOCAL_NED, (1, 1, -3), POSITION_ONLY, "Guided: take off in GUIDED first")]
    for frame, (x, y, z), mask, why in cases:
        _fresh(v)
        _local_target(v, frame, x, y, z, mask)
        _said(v, why)
    return len(cases)


def _global_target(v: Vehicle, frame: int, lat: float, lon: float, alt: float) -> None:
    v.conn.mav.set_position_target_global_int_send(0, v.target_system, 1, frame, POSITION_ONLY, int(lat * 1e7),
                                                   int(lon * 1e7), alt, 0, 0, 0, 0, 0, 0, 0, 0)


def walk_global_target(v: Vehicle) -> int:
    home = v.latest["HOME_POSITION"]
    lat, lon = home.latitude / 1e7, home.longitude / 1e7
    cases = [(m.MAV_FRAME_LOCAL_NED, lat, lon, 3.0, "Guided: unsupported frame for a global target"),
             (m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 95.0, lon, 3.0, "Guided: latitude or longitude out of range"),
             (m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat, -190.0, 3.0, "Guided: latitude or longitude out of range"),
             (m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat, lon, math.nan, "Guided: target out of range"),
             (m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat + 5.0, lon, 3.0, "Guided: target out of range"),
             (m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat, lon, 3.0, "Guided: take off in GUIDED first")]
    for frame, la, lo, alt, why in cases:
        _fresh(v)
        _global_target(v, frame, la, lo, alt)
        _said(v, why)
    return len(cases)


def walk_param_set(v: Vehicle) -> int:
    before = v.param_get("LAND_SPEED")
    for value in (5.0, 500.0, math.nan, math.inf):
        _fresh(v)
        v.conn.mav.param_set_send(v.target_system, 1, b"LAND_SPEED", value, m.MAV_PARAM_TYPE_REAL32)
        echo = v.wait(lambda v: v.latest.get("PARAM_VALUE"), 3.0, "the PARAM_VALUE echo")
        assert echo.param_id == "LAND_SPEED" and echo.param_value == before
        _said(v, "Param refused")
    _fresh(v)
    v.conn.mav.param_set_send(v.target_system, 1, b"NO_SUCH_PARAM", 1.0, m.MAV_PARAM_TYPE_REAL32)
    _said(v, "Param: no parameter NO_SUCH_PARAM")
    assert "PARAM_VALUE" not in v.latest
    v.conn.mav.param_set_send(v.target_system + 1, 1, b"LAND_SPEED", 60.0, m.MAV_PARAM_TYPE_REAL32)
    _nothing_answers(v, "PARAM_VALUE")
    assert v.param_get("LAND_SPEED") == before
    return 6


def walk_param_list(v: Vehicle) -> int:
    params = v.param_list()
    assert len(params) > 40 and "LAND_SPEED" in params
    return 1


def walk_param_read(v: Vehicle) -> int:
    v.conn.mav.param_request_read_send(v.target_system, 1, b"", 9999)
    _nothing_answers(v, "PARAM_VALUE")
    v.conn.mav.param_request_read_send(v.target_system, 1, b"NO_SUCH_PARAM", -1)
    _nothing_answers(v, "PARAM_VALUE")
    return 2


def walk_data_stream(v: Vehicle) -> int:
    v.conn.mav.request_data_stream_send(v.target_system, 1, m.MAV_DATA_STREAM_EXTRA1, 1000, 1)    # asks for 1 kHz ...
    v.pump(0.5)
    arrivals, end = [], time.monotonic() + 2.0
    while time.monotonic() < end:
        msg = v.conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.1)
        if msg is not None:
            arrivals.append(time.monotonic())
    # ... gets 50 Hz: the median gap, which a stall of the machine (one long gap, then a burst) barely moves, is
    # 20 ms within 20% below (bursts) and 100% above (the 10 Hz default would be 100 ms, 1 kHz 1 ms)
    gap = statistics.median(b - a for a, b in zip(arrivals, arrivals[1:]))
    assert 0.016 <= gap <= 0.040, gap
    v.conn.mav.request_data_stream_send(v.target_system, 1, m.MAV_DATA_STREAM_EXTRA1, 10, 1)
    return 1


def _count(v: Vehicle, kind: str) -> int:
    return v.counts.get(kind, 0)


NO_MISSION_TYPE = 7                      # beyond MISSION, FENCE and RALLY


def _mission_ack(v: Vehicle, mission_type: int) -> int:
    return v.wait(lambda v: v.latest.get("MISSION_ACK") if getattr(v.latest.get("MISSION_ACK"), "mission_type", None)
                  == mission_type else None, 3.0, f"MISSION_ACK of type {mission_type}").type


def walk_mission_list(v: Vehicle) -> int:
    v.conn.mav.mission_request_list_send(v.target_system, 1, 0)
    assert v.wait(lambda v: v.latest.get("MISSION_COUNT"), 3.0, "MISSION_COUNT").count == 1      # home
    _fresh(v)
    v.conn.mav.mission_request_list_send(v.target_system, 1, NO_MISSION_TYPE)
    assert _mission_ack(v, NO_MISSION_TYPE) == m.MAV_MISSION_UNSUPPORTED
    return 2


def walk_mission_request_int(v: Vehicle) -> int:
    _fresh(v)
    v.conn.mav.mission_request_int_send(v.target_system, 1, 5, 0)
    assert _mission_ack(v, 0) == m.MAV_MISSION_INVALID_SEQUENCE
    assert v.latest["MISSION_COUNT"].count == 1                        # the size told again first
    return 1


def walk_mission_request(v: Vehicle) -> int:
    _fresh(v)
    v.conn.mav.mission_request_send(v.target_system, 1, 0, 2)          # no rally point 0
    assert _mission_ack(v, 2) == m.MAV_MISSION_INVALID_SEQUENCE
    return 1


def walk_mission_ack(v: Vehicle) -> int:
    v.conn.mav.mission_ack_send(v.target_system, 1, m.MAV_MISSION_ACCEPTED, 1)      # nothing to end
    _nothing_answers(v, "MISSION_ACK")
    return 1


def walk_mission_count(v: Vehicle) -> int:
    _fresh(v)
    v.conn.mav.mission_count_send(v.target_system, 1, 65535, 0)
    assert _mission_ack(v, 0) == m.MAV_MISSION_NO_SPACE
    _fresh(v)
    v.conn.mav.mission_count_send(v.target_system, 1, 3, NO_MISSION_TYPE)
    assert _mission_ack(v, NO_MISSION_TYPE) == m.MAV_MISSION_UNSUPPORTED
    return 2


def walk_mission_write_partial(v: Vehicle) -> int:
    _fresh(v)
    v.conn.mav.mission_write_partial_list_send(v.target_system, 1, 4, 6, 0)
    assert _mission_ack(v, 0) == m.MAV_MISSION_ERROR
    _said(v, "partial update 4..6 rejected")
    return 1


def walk_mission_item(v: Vehicle, int_item: bool = True) -> int:
    _fresh(v)
    send = v.conn.mav.mission_item_int_send if int_item else v.conn.mav.mission_item_send
    send(v.target_system, 1, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 0, 1, 0, 0, 0, 0, 0, 0, 5.0, 0)
    assert _mission_ack(v, 0) == m.MAV_MISSION_ERROR                   # no upload in progress
    _fresh(v)
    send(v.target_system, 1, 0, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 2, 1, 0, 0, 0, 0, 0, 0, 5.0, 0)
    assert _mission_ack(v, 0) == m.MAV_MISSION_ERROR                   # a GUIDED goto, not in GUIDED
    _said(v, "Guided: mission item needs GUIDED")
    _fresh(v)
    send(v.target_system, 1, 0, m.MAV_FRAME_LOCAL_NED, 16, 3, 1, 0, 0, 0, 0, 0, 0, 5.0, 0)
    assert _mission_ack(v, 0) == m.MAV_MISSION_UNSUPPORTED_FRAME       # an altitude change in a local frame
    return 3


def walk_mission_clear(v: Vehicle) -> int:
    _fresh(v)
    v.conn.mav.mission_clear_all_send(v.target_system, 1, NO_MISSION_TYPE)
    assert _mission_ack(v, NO_MISSION_TYPE) == m.MAV_MISSION_UNSUPPORTED
    _fresh(v)
    v.conn.mav.mission_clear_all_send(v.target_system, 1, m.MAV_MISSION_TYPE_ALL)
    assert _mission_ack(v, m.MAV_MISSION_TYPE_ALL) == m.MAV_MISSION_ACCEPTED
    return 2


def walk_mission_set_current(v: Vehicle) -> int:
    _fresh(v)
    v.conn.mav.mission_set_current_send(v.target_system, 1, 3)
    _said(v, "Mission: no mission")
    return 1


def walk_ftp(v: Vehicle) -> int:
    for opcode, reply, error in ((4, 129, 10), (1, 128, None)):        # OpenFileRO: NAK FileNotFound; Terminate
        _fresh(v)
        payload = [7, 0, 0, opcode] + [0] * 247
        v.conn.mav.file_transfer_protocol_send(0, v.target_system, 1, payload)
        got = bytes(v.wait(lambda v: v.latest.get("FILE_TRANSFER_PROTOCOL"), 3.0, "an FTP reply").payload)
        assert got[0] == 8 and got[3] == reply and got[5] == opcode
        if error is not None:
            assert got[12] == error
    return 2


def walk_timesync(v: Vehicle) -> int:
    v.conn.mav.timesync_send(0, 123456789)
    assert v.wait(lambda v: v.latest.get("TIMESYNC"), 3.0, "TIMESYNC").ts1 == 123456789
    return 1


def walk_setup_signing(v: Vehicle) -> int:
    _fresh(v)
    v.conn.mav.setup_signing_send(v.target_system, 1, bytes(32), 0)
    _said(v, "Signing: off here")
    return 1


def _no_pilot_input(v: Vehicle) -> None:
    """Nothing refused or sent elsewhere reached the sticks: RC_CHANNELS shows none, SYS_STATUS no RC receiver."""
    v.latest.pop("RC_CHANNELS", None)
    rc = v.wait(lambda v: v.latest.get("RC_CHANNELS"), 3.0, "RC_CHANNELS")
    assert rc.chancount == 0
    assert not v.latest["SYS_STATUS"].onboard_control_sensors_present & m.MAV_SYS_STATUS_SENSOR_RC_RECEIVER


def walk_rc_override(v: Vehicle) -> int:
    cases = [((1500, 1500, 2300, 1500), "RC override: chan3 2300 not 800..2200"),
             ((500, 1500, 1500, 1500), "RC override: chan1 500 not 800..2200"),
             ((1500, 1500, 1500, 65534), "RC override: chan4 65534 not 800..2200")]
    for chans, why in cases:
        _fresh(v)
        v.pump(1.1)                              # a refusal is told at most once a second
        v.conn.mav.rc_channels_override_send(v.target_system, 1, *chans, *([0] * 14))
        _said(v, why)
    v.conn.mav.rc_channels_override_send(v.target_system + 1, 1, 1500, 1500, 1000, 1500, *([0] * 14))   # another's
    _no_pilot_input(v)
    return len(cases) + 1


def walk_manual_control(v: Vehicle) -> int:
    cases = [((0, 0, -1, 0), "MANUAL_CONTROL: z -1 not 0..1000"), ((1001, 0, 500, 0), "MANUAL_CONTROL: x 1001"),
             ((0, 0, 500, -1001), "MANUAL_CONTROL: r -1001 not -1000..1000")]
    for (x, y, z, r), why in cases:
        _fresh(v)
        v.pump(1.1)
        v.conn.mav.manual_control_send(v.target_system, x, y, z, r, 0)
        _said(v, why)
    for target in (v.target_system + 1, 0):         # another vehicle's, or no vehicle's: ArduPilot wants its own id
        v.conn.mav.manual_control_send(target, 0, 0, 0, 0, 0)
    _no_pilot_input(v)
    return len(cases) + 2


def walk_heartbeat(v: Vehicle) -> int:
    """The accepted side, in flight: a position target flies the vehicle, then the ground station's heartbeat
    stops for longer than FS_GCS_TIMEOUT and the vehicle lands."""
    assert v.param_set("FS_GCS_TIMEOUT", 2) == 2 and v.param_set("FS_GCS_ENABLE", 5) == 5    # off by default
    assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(3.0) == 0
    v.wait(lambda v: v.altitude_m > 2.7, 30, "3 m")
    _local_target(v, m.MAV_FRAME_LOCAL_NED, 2.0, 0.0, -3.0)
    v.wait(lambda v: v.local_ned[0] > 1.7, 20, "the position target reached")
    v.send_heartbeats = False
    _said(v, "Failsafe: GCS heartbeat lost", timeout=10)
    v.wait(lambda v: v.mode == "LAND", 5, "LAND")
    v.send_heartbeats = True
    v.wait(lambda v: not v.armed, 40, "landed and disarmed")
    return 1


WALKERS = {"COMMAND_LONG": walk_command_long, "COMMAND_INT": walk_command_int, "SET_MODE": walk_set_mode,
           "SET_POSITION_TARGET_LOCAL_NED": walk_local_target, "SET_POSITION_TARGET_GLOBAL_INT": walk_global_target,
           "PARAM_SET": walk_param_set, "PARAM_REQUEST_LIST": walk_param_list, "PARAM_REQUEST_READ": walk_param_read,
           "REQUEST_DATA_STREAM": walk_data_stream, "MISSION_REQUEST_LIST": walk_mission_list,
           "MISSION_REQUEST_INT": walk_mission_request_int, "MISSION_REQUEST": walk_mission_request,
           "MISSION_ACK": walk_mission_ack, "MISSION_COUNT": walk_mission_count,
           "MISSION_WRITE_PARTIAL_LIST": walk_mission_write_partial, "MISSION_ITEM_INT": walk_mission_item,
           "MISSION_ITEM": lambda v: walk_mission_item(v, int_item=False), "MISSION_CLEAR_ALL": walk_mission_clear,
           "MISSION_SET_CURRENT": walk_mission_set_current,
           "FILE_TRANSFER_PROTOCOL": walk_ftp, "TIMESYNC": walk_timesync, "SETUP_SIGNING": walk_setup_signing,
           "RC_CHANNELS_OVERRIDE": walk_rc_override, "MANUAL_CONTROL": walk_manual_control,
           "HEARTBEAT": walk_heartbeat}


def test_every_message_of_the_table_has_a_walker():
    assert set(WALKERS) == {r.name for r in MESSAGES}
    assert list(WALKERS)[-1] == "HEARTBEAT"           # the one that flies (and lands) goes last


@pytest.mark.slow
def test_the_whole_command_table_over_real_mavlink(start_pair):
    pair = start_pair(speedup=2.0)
    v = Vehicle(gcs_udp(pair.opts.instance))
    try:
        v.wait(lambda v: v.prearm_ok and "HOME_POSITION" in v.latest, 20, "pre-arm ok and a home")
        mode, armed = v.mode, v.armed
        walked = {}
        for name, walker in WALKERS.items():
            if name == "HEARTBEAT":
                assert (v.mode, v.armed) == (mode, armed), "a refused command changed the vehicle"
                assert v.local_ned[2] > -0.2
            walked[name] = walker(v)
        assert walked["COMMAND_LONG"] >= 25
        print("walked:", walked)
    finally:
        v.close()
