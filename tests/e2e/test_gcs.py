"""End-to-end with real ground-station clients: pymavlink (through hexlink.gcs.client), MAVProxy and MAVSDK
against the real pair on 127.0.0.1. Instances: chosen free; every wait is bounded."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from hexlink.demo import run_demo
from hexlink.gcs.client import Vehicle
from hexlink.link.endpoints import Instance
from hexlink.link.logs import load_states
from hexlink.sitl.options import PairOptions
from tests.e2e.conftest import gcs_tcp, gcs_udp

ROOT = Path(__file__).resolve().parents[2]
FAILED, DENIED, UNSUPPORTED, ACCEPTED = 4, 2, 3, 0


def _ready(v: Vehicle) -> None:
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 15, "pre-arm ok and a position")


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_pymavlink_arm_takeoff_hold_land(tmp_path, controller, start_pair):
    with start_pair(speedup=5.0, controller=controller) as run:
        v = Vehicle(gcs_udp(run.opts.instance))
        try:
            _ready(v)
            assert not v.armed and v.mode == "STABILIZE"
            assert v.set_mode("GUIDED") == ACCEPTED
            assert v.arm() == ACCEPTED
            assert v.takeoff(5.0) == ACCEPTED
            v.wait(lambda v: v.altitude_m > 4.85, 20, "5 m")
            v.wait(lambda v: v.landed_state == 2, 5, "IN_AIR")
            v.pump(2.0)                                           # about 10 s simulated
            assert abs(v.altitude_m - 5.0) < 0.2
            if controller == "smc":                               # switch to the PID in flight, by parameter
                assert v.param_set("HX_CTRL", 1) == 1
                v.pump(1.0)
                assert abs(v.altitude_m - 5.0) < 0.3
            v.goto_local(3.0, -2.0, 5.0)
            v.wait(lambda v: abs(v.local_ned[0] - 3) < 0.15 and abs(v.local_ned[1] + 2) < 0.15, 20, "the target")
            assert v.set_mode("LAND") == ACCEPTED
            v.wait(lambda v: not v.armed, 30, "disarm on touchdown")
            v.wait(lambda v: v.landed_state == 1, 5, "ON_GROUND")
            assert v.altitude_m < 0.05
            v.wait(lambda v: any("Land complete" in t for t in v.statustexts), 3, "the landing message")
        finally:
            v.close()
    states = load_states(Path(run.opts.log_dir) / "sim_states.f64")
    t, z = states[:, 0], states[:, 3]
    assert z.max() < (5.3 if controller == "smc" else 5.6)
    climb = np.diff(z) / np.diff(t)
    assert climb.max() < 1.5 * 1.3                                # WPNAV_SPEED_UP 150 cm/s, with margin
    airborne = np.nonzero(z > 0.3)[0]
    descent = -climb[airborne[-1] - 400:airborne[-1]]              # the last 0.5 s above 0.3 m
    assert 0.35 < descent.mean() < 0.65                           # LAND_SPEED 50 cm/s
    if controller == "smc":
        # the switch happened while hovering: no altitude excursion beyond 0.3 m in that stretch
        hover = (t > t[airborne[0]] + 6) & (np.abs(states[:, 1]) < 0.05)
        assert np.max(np.abs(z[hover] - 5.0)) < 0.3


def test_bad_commands_are_refused_and_change_nothing(tmp_path, start_pair):
    with start_pair(speedup=1.0) as run:
        v = Vehicle(gcs_udp(run.opts.instance))
        try:
            _ready(v)
            assert v.takeoff(5.0) == FAILED and "not armed" in v.statustexts[-1]
            assert v.arm() == ACCEPTED
            assert v.takeoff(5.0) == FAILED and "GUIDED" in v.statustexts[-1]       # armed, but in STABILIZE
            assert v.mode == "STABILIZE" and v.altitude_m < 0.05
            assert v.set_mode("GUIDED") == ACCEPTED
            for bad in (math.nan, math.inf, -5.0, 1e6):
                assert v.takeoff(bad) == DENIED, bad
            assert "NAV_TAKEOFF p7" in v.statustexts[-1]
            assert v.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 99) == FAILED
            assert v.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 5) == UNSUPPORTED     # no custom-mode flag
            assert v.command(999, 1, 2, 3) == UNSUPPORTED
            assert v.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 7) == DENIED  # neither arm nor disarm
            v.pump(0.5)
            assert v.mode == "GUIDED" and v.armed and v.altitude_m < 0.05 and v.landed_state == 1
            # a command addressed to another system gets no answer and does nothing
            v.conn.mav.command_long_send(77, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)
            assert v.pump(0.5, lambda v: v.latest.get("COMMAND_ACK")) is None and v.armed
            # a retransmission (confirmation 1, same parameters) gets the same answer and acts once
            acks = []
            for confirmation in (0, 1):
                v.conn.mav.command_long_send(v.target_system, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, confirmation,
                                             0, 0, 0, 0, 0, 0, 4.0)
                acks.append(v.pump(2.0, lambda v: v.latest.pop("COMMAND_ACK", None)))
            assert [a.result for a in acks] == [ACCEPTED, ACCEPTED]
            assert all(a.target_system == 250 and a.target_component == 190 for a in acks)
            assert sum("Takeoff to 4 m" in t for t in v.statustexts) == 1
            assert v.disarm() == FAILED and "flying" in v.statustexts[-1]     # in the air: refused
            assert v.disarm(force=True) == ACCEPTED
        finally:
            v.close()


def test_arm_is_refused_with_the_simulator_stopped(free_instance):
    n = free_instance()
    fc = subprocess.Popen([sys.executable, "-m", "firmware_model", "--instance", str(n)], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        v = Vehicle(gcs_udp(n))
        try:
            v.wait(lambda v: "SYS_STATUS" in v.latest, 5, "SYS_STATUS")
            assert not v.prearm_ok
            assert v.arm() == FAILED
            assert "no sensor frames" in v.statustexts[-1]
            v.pump(0.3)
            assert not v.armed
            hb = v.heartbeat
            assert hb.type == 13 and hb.autopilot == 3 and hb.system_status == mavutil.mavlink.MAV_STATE_STANDBY
        finally:
            v.close()
    finally:
        fc.terminate()
        fc.wait(20)


def test_parameters_round_trip_across_clients_and_restarts(tmp_path, start_pair):
    parm = tmp_path / "vehicle.parm"
    with start_pair(speedup=1.0, params_save=str(parm)) as run:
        a = Vehicle(gcs_udp(run.opts.instance))
        b = Vehicle(gcs_tcp(run.opts.instance))
        try:
            everything = b.param_list()
            assert len(everything) > 40 and {"SMC_Z_LAMBDA", "PID_PIT_KD", "HX_CTRL", "LAND_SPEED"} <= set(everything)
            assert a.param_set("SMC_Z_LAMBDA", 2.25) == 2.25
            assert b.param_get("SMC_Z_LAMBDA") == 2.25
            for bad in (math.nan, math.inf, 1e9, -1.0):
                assert a.param_set("SMC_Z_LAMBDA", bad) == 2.25, bad          # refused: the old value echoed
            assert "refused" in a.statustexts[-1].lower()
            assert a.param_set("SYSID_THISMAV", 9) == run.opts.instance + 1    # read-only
            assert a.param_set("LAND_SPEED", 70) == 70
        finally:
            a.close()
            b.close()
    text = parm.read_text()
    assert re.search(r"^SMC_Z_LAMBDA\s+2\.25$", text, re.M) and re.search(r"^LAND_SPEED\s+70$", text, re.M)
    assert not (tmp_path / "vehicle.parm.tmp").exists()
    with start_pair(speedup=1.0, params_save=str(parm)) as run:
        c = Vehicle(gcs_udp(run.opts.instance))
        try:
            assert c.param_get("SMC_Z_LAMBDA") == 2.25 and c.param_get("LAND_SPEED") == 70
        finally:
            c.close()


def _tool(name: str, *args: str, timeout: float = 150.0) -> dict:
    """Run one of the tools/ flights; its last output line is its JSON report."""
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / name), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert proc.returncode == 0 and report["ok"], (report, proc.stderr[-2000:])
    return report


@pytest.mark.slow
def test_mavproxy_flies_it_and_reads_our_parm_file(tmp_path, start_pair):
    """MAVProxy typed at through its console (tools/fly_mavproxy.py): online, the parameter list, GUIDED, arm,
    takeoff to 5 m, a .parm file in our format loaded by MAVProxy reaching the vehicle, LAND, disarmed."""
    parm = tmp_path / "tuned.parm"
    parm.write_text("SMC_Z_LAMBDA 1.75\nLAND_SPEED 60\n")
    with start_pair(speedup=2.0) as run:
        seen = _tool("fly_mavproxy.py", "--master", gcs_udp(run.opts.instance), "--param-file", str(parm))
    assert seen["online_system"] == run.opts.instance + 1 and seen["parameters"] > 50
    assert 4800 <= seen["relative_alt_mm"] <= 5500
    assert seen["params_shown"] == {"SMC_Z_LAMBDA": 1.75, "LAND_SPEED": 60.0}
    assert seen["disarmed"]


@pytest.mark.slow
def test_mavsdk_arm_takeoff_land(start_pair):
    """MAVSDK-Python (tools/fly_mavsdk.py): arm, takeoff to 5 m, land, on the ground and disarmed."""
    pytest.importorskip("mavsdk.asyncio")
    with start_pair(speedup=2.0) as run:
        seen = _tool("fly_mavsdk.py", "--connect", f"udpin://127.0.0.1:{Instance(run.opts.instance).gcs_udp_addr[1]}")
    assert seen["armed"] and seen["in_air"] and 4.8 < seen["altitude_m"] < 5.6
    assert seen["mode_flying"] == "OFFBOARD"                    # MAVSDK's name for ArduCopter's GUIDED
    assert seen["landed_state"] == "ON_GROUND"


@pytest.mark.slow
def test_plain_pymavlink_script_flies_it(start_pair):
    """The raw pymavlink script (tools/fly_pymavlink.py), written as a user would, with no hexlink imports."""
    with start_pair(speedup=4.0) as run:
        seen = _tool("fly_pymavlink.py", "--connect", gcs_udp(run.opts.instance), "--hold", "1")
    assert seen["system"] == run.opts.instance + 1
    assert abs(seen["hold_altitude_m"] - 5.0) < 0.2 and seen["max_altitude_m"] < 5.5
    assert seen["modes_seen"][-2:] == [4, 9] and seen["final_altitude_m"] < 0.1
    assert "Land complete: disarming" in seen["messages"]


@pytest.mark.slow
def test_demo_command_flies_and_reports(tmp_path, free_instance):
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "hexlink", "demo", "--speedup", "8", "--instance",
                           str(free_instance()), "--out", str(out)], capture_output=True, text=True, timeout=180,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((out / "demo.json").read_text())
    assert summary["result"] == "ok"
    assert abs(summary["final_position_m"]["north"] - 5.0) < 0.3 and summary["final_position_m"]["up"] < 0.05
    assert summary["touchdown_speed_mps"] < 0.8 and summary["link"]["sim_frames_lost"] == 0
    assert (out / "demo_flight.png").stat().st_size > 10_000
    assert "settle time" in proc.stdout and "touchdown speed" in proc.stdout


@pytest.mark.slow
def test_the_demo_waits_in_simulated_time_for_a_pair_slower_than_its_speedup(tmp_path, free_instance, monkeypatch):
    """A busy machine holds the pair below --speedup. The demo believes 8x here while the pair is paced at 1x: its
    landing takes about 10 s of wall clock, beyond a wall-clock bound for 30 simulated s at 8x (8.75 s)."""
    of = PairOptions.of
    monkeypatch.setattr(PairOptions, "of", staticmethod(lambda **kw: of(**{**kw, "speedup": 1.0})))
    assert run_demo(str(tmp_path / "demo"), speedup=8.0, instance=free_instance(), plots=False) == 0
    summary = json.loads((tmp_path / "demo" / "demo.json").read_text())
    assert summary["result"] == "ok" and summary["final_position_m"]["up"] < 0.05


@pytest.mark.slow
def test_hexlink_client_commands(tmp_path, start_pair, free_instance):
    pair = start_pair(speedup=4.0)

    def hexlink(*args, timeout=60, instance=pair.opts.instance):
        return subprocess.run([sys.executable, "-m", "hexlink", *args, "--instance", str(instance)],
                              capture_output=True, text=True, timeout=timeout, cwd=ROOT)

    with pair:
        time.sleep(1.0)                              # the pre-arm checks need a few frames
        # Armed on the ground the vehicle disarms itself after DISARM_DELAY (10 s of its time: 2.5 s at x4, less
        # than two of these commands take to start on a loaded machine): off, so the commands are what is tested.
        assert hexlink("param", "set", "DISARM_DELAY", "0").stdout.strip() == "DISARM_DELAY 0"
        assert "ACCEPTED" in hexlink("mode", "guided").stdout
        r = hexlink("arm")
        assert r.returncode == 0 and "arm: ACCEPTED" in r.stdout
        assert "ACCEPTED" in hexlink("takeoff", "3").stdout
        r = hexlink("param", "get", "smc_z_lambda")
        assert r.returncode == 0 and r.stdout.strip() == "SMC_Z_LAMBDA 1.5"
        assert hexlink("param", "set", "LAND_SPEED", "80").stdout.strip() == "LAND_SPEED 80"
        r = hexlink("param", "set", "LAND_SPEED", "5000")
        assert r.returncode == 1 and "refused" in r.stdout
        r = hexlink("param", "list", "SMC_")
        assert r.returncode == 0 and len(r.stdout.splitlines()) == 12
        r = hexlink("watch", "--seconds", "1.5")
        assert r.returncode == 0 and "mode GUIDED" in r.stdout and "ARMED" in r.stdout
        r = hexlink("mode", "NOSUCH")
        assert r.returncode == 1 and "unknown mode" in r.stderr
        assert "ACCEPTED" in hexlink("land").stdout
    r = subprocess.run([sys.executable, "-m", "hexlink", "arm", "--instance", str(free_instance()), "--timeout", "1"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 1 and "nothing answers on TCP" in r.stderr and "is hexlink sitl running" in r.stderr


@pytest.mark.slow
def test_qgroundcontrol_connect_sequence_gets_prompt_answers(tmp_path, start_pair):
    """QGroundControl cannot run here (no display): replay what it sends on connect (client-requirements.md
    section 5) and check each answer it waits for."""
    m = mavutil.mavlink
    with start_pair(speedup=2.0) as run:
        v = Vehicle(gcs_udp(run.opts.instance))
        try:
            mav, sysid = v.conn.mav, v.target_system

            def reply(kind, pred=lambda x: True, timeout=3.0):
                v.latest.pop(kind, None)
                return v.wait(lambda v: (x := v.latest.get(kind)) is not None and pred(x) and x, timeout, kind)

            mav.command_long_send(sysid, 1, m.MAV_CMD_REQUEST_MESSAGE, 0, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                  0, 0, 0, 0, 0, 0)
            av = reply("AUTOPILOT_VERSION")
            assert av.capabilities & m.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and av.flight_sw_version >> 24 == 4
            assert v.command(m.MAV_CMD_REQUEST_MESSAGE, 435) == DENIED          # AVAILABLE_MODES
            assert v.command(m.MAV_CMD_REQUEST_MESSAGE, 397) == DENIED          # COMPONENT_METADATA
            # MAVLink FTP: OpenFileRO @PARAM/param.pck -> NAK FileNotFound, so it falls back to PARAM_*
            path = b"@PARAM/param.pck?withdefaults=1"
            payload = bytearray(251)
            payload[0:2] = (7).to_bytes(2, "little")
            payload[3], payload[4] = 4, len(path)                                   # OpenFileRO, size
            payload[12:12 + len(path)] = path
            mav.file_transfer_protocol_send(0, sysid, 1, list(payload))
            nak = bytes(reply("FILE_TRANSFER_PROTOCOL").payload)
            assert nak[3] == 129 and nak[5] == 4 and nak[12] == 10 and int.from_bytes(nak[0:2], "little") == 8
            for mission_type in (0, 1, 2):
                mav.mission_request_list_send(sysid, 1, mission_type)
                mc = reply("MISSION_COUNT", lambda x, t=mission_type: x.mission_type == t)
                assert mc.count == (1 if mission_type == 0 else 0) and mc.target_system == 250   # MISSION: home
            assert v.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_HOME_POSITION, 1e6) == ACCEPTED
            assert v.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, 12345, 1e6) == DENIED
            mav.request_data_stream_send(sysid, 1, m.MAV_DATA_STREAM_ALL, 4, 1)
            mav.timesync_send(0, 123456789)
            ts = reply("TIMESYNC")
            assert ts.ts1 == 123456789 and ts.tc1 > 0
            # SET_MODE (the legacy message) is acked as command 11, and the heartbeat shows the mode
            mav.set_mode_send(sysid, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
            ack = reply("COMMAND_ACK", lambda a: a.command == 11)
            assert ack.result == ACCEPTED
            v.wait(lambda v: v.mode == "GUIDED", 3, "GUIDED")
            assert v.arm() == ACCEPTED
            # QGC's APM takeoff: COMMAND_INT NAV_TAKEOFF in a relative-altitude frame; any other frame is denied
            v.latest.pop("COMMAND_ACK", None)
            mav.command_int_send(sysid, 1, m.MAV_FRAME_GLOBAL, m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0, 4.0)
            assert reply("COMMAND_ACK", lambda a: a.command == m.MAV_CMD_NAV_TAKEOFF).result == DENIED
            mav.command_int_send(sysid, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_NAV_TAKEOFF, 0, 0,
                                 0, 0, 0, 0, 0, 0, 4.0)
            assert reply("COMMAND_ACK", lambda a: a.command == m.MAV_CMD_NAV_TAKEOFF).result == ACCEPTED
            v.wait(lambda v: v.altitude_m > 3.8, 15, "4 m")
            # a move by SET_POSITION_TARGET_GLOBAL_INT, 10 m north of home
            home = reply("HOME_POSITION")
            lat = home.latitude + int(round(10.0 / 6378137.0 * 180 / math.pi * 1e7))
            position_only = 0b0000_1111_1111_1000
            mav.set_position_target_global_int_send(0, sysid, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, position_only,
                                                    lat, home.longitude, 4.0, 0, 0, 0, 0, 0, 0, 0, 0)
            v.wait(lambda v: abs(v.local_ned[0] - 10.0) < 0.3, 20, "10 m north")
            g = v.latest["GLOBAL_POSITION_INT"]
            assert abs(g.lat - lat) < 30 and abs(g.relative_alt - 4000) < 300
        finally:
            v.close()
