"""MAVLink 2 signing against the real pair: only signed commands are obeyed, telemetry reaches everyone, replays
and stale timestamps are refused, MAVLink 1 cannot go around it, and the timestamps stay valid in lockstep at
any speed-up. Instances: free ones, chosen by the fixtures; every wait bounded."""

from __future__ import annotations

import hashlib
import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.gcs.signing import signing_timestamp
from hexlink.gcs.client import Vehicle
from hexlink.link.endpoints import GCS_RELAY_PORT, Instance
from tests.conftest import readline_within
from tests.e2e.conftest import gcs_tcp, gcs_udp

ROOT = Path(__file__).resolve().parents[2]
PASS = "correct-horse-battery-staple"        # one word: MAVProxy's `signing setup` takes the first word only
KEY = hashlib.sha256(PASS.encode()).digest()
ARM = m.MAV_CMD_COMPONENT_ARM_DISARM


def _ready(v: Vehicle) -> Vehicle:
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 20, "pre-arm ok and a position")
    return v


def _signed_packet(msg, timestamp: int, link_id: int, system: int = 251) -> bytes:
    mav = m.MAVLink(None, system, 190)
    mav.signing.secret_key, mav.signing.sign_outgoing = KEY, True
    mav.signing.link_id, mav.signing.timestamp = link_id, timestamp
    return msg.pack(mav)


@pytest.mark.slow
def test_unsigned_commands_are_refused_while_signed_ones_fly(start_pair):
    """Two ground stations on one vehicle: the unsigned one gets telemetry and a DENIED for arming, with a
    STATUSTEXT saying why; the signed one (pymavlink's setup_signing) arms, takes off and lands it."""
    n = start_pair(speedup=4.0, signing_passphrase=PASS).opts.instance
    stranger = _ready(Vehicle(gcs_tcp(n)))
    owner = _ready(Vehicle(gcs_udp(n), signing_passphrase=PASS))
    try:
        stranger.wait(lambda v: "ATTITUDE" in v.latest, 20, "ATTITUDE")                # telemetry for everyone
        assert stranger.heartbeat is not None
        assert stranger.command(ARM, 1) == m.MAV_RESULT_DENIED
        stranger.pump(0.5)
        assert any("Signing: unsigned COMMAND_LONG refused" in t for t in stranger.statustexts)
        assert stranger.set_mode("GUIDED") == m.MAV_RESULT_DENIED and not stranger.armed
        assert stranger.param_set("LAND_SPEED", 111) == 50                             # a write refused ...
        assert stranger.param_get("LAND_SPEED") == 50                                  # ... reading still works
        assert owner.set_mode("GUIDED") == 0 and owner.arm() == 0 and owner.takeoff(3.0) == 0
        owner.wait(lambda v: v.altitude_m > 2.8, 20, "3 m")
        assert stranger.set_mode("LAND") == m.MAV_RESULT_DENIED and owner.mode == "GUIDED"
        assert owner.set_mode("LAND") == 0
        owner.wait(lambda v: not v.armed, 30, "landed and disarmed")
        assert owner.conn.mav.signing.goodsig_count > 100 and owner.conn.mav.signing.badsig_count == 0
    finally:
        stranger.close()
        owner.close()


@pytest.mark.slow
def test_replays_stale_timestamps_forgeries_and_mavlink1_are_refused(start_pair, tmp_path):
    """Forged or replayed frames never arm the vehicle: the arm command sent again with the same signed bytes,
    a new stream with a timestamp two minutes old, a wrong key, and an unsigned MAVLink 1 frame."""
    pair = start_pair(speedup=2.0, signing_passphrase=PASS, log_dir=str(tmp_path / "logs"))
    n = pair.opts.instance
    watcher = _ready(Vehicle(gcs_udp(n)))
    tcp = socket.create_connection(Instance(n).gcs_tcp_addr, timeout=5)
    try:
        now = signing_timestamp()
        system = Instance(n).system_id
        disarm = m.MAVLink_command_long_message(system, 1, ARM, 0, 0, 0, 0, 0, 0, 0, 0)
        arm = m.MAVLink_command_long_message(system, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
        fresh = _signed_packet(disarm, now, link_id=7)
        tcp.sendall(fresh)                                       # valid: a disarm (already disarmed) is accepted
        tcp.sendall(fresh)                                       # the same bytes again: a replay
        tcp.sendall(_signed_packet(arm, now - 120 * 100_000, link_id=8))       # a new stream, two minutes old
        bad = bytearray(_signed_packet(arm, now + 5, link_id=9))
        bad[-1] ^= 0xFF                                          # a signature that does not verify
        tcp.sendall(bytes(bad))
        tcp.sendall(arm.pack(m.MAVLink(None, 253, 190), force_mavlink1=True))   # MAVLink 1 cannot be signed
        watcher.pump(2.0)
        assert not watcher.armed
    finally:
        tcp.close()
        watcher.close()
    pair.stop()
    signing = pair.flight().summary["fc"]["gcs_links"]["signing"]
    assert signing["good"] >= 1 and signing["replayed"] >= 1 and signing["stale"] >= 1
    assert signing["bad_signature"] >= 1 and signing["unsigned"] >= 1


@pytest.mark.slow
def test_signed_timestamps_stay_valid_in_lockstep_as_fast_as_possible(start_pair):
    """Simulated time runs several times the wall clock; the signing timestamps follow the wall clock, so a
    signed ground station keeps accepting the vehicle's frames and the vehicle keeps obeying it a simulated
    minute later."""
    n = start_pair(speedup=0.0, signing_passphrase=PASS).opts.instance
    owner = _ready(Vehicle(gcs_udp(n), signing_passphrase=PASS))
    try:
        first = owner.latest["GLOBAL_POSITION_INT"].time_boot_ms
        owner.wait(lambda v: v.latest["GLOBAL_POSITION_INT"].time_boot_ms - first > 60_000, 40,
                   "a simulated minute")                       # as fast as possible: many times the wall clock
        got = owner.conn.mav.signing.goodsig_count
        owner.pump(1.0)
        assert owner.conn.mav.signing.goodsig_count > got and owner.conn.mav.signing.badsig_count == 0
        assert owner.set_mode("GUIDED") == 0 and owner.arm() == 0 and owner.disarm() == 0
    finally:
        owner.close()


@pytest.mark.slow
def test_mavproxy_signing_setup_drives_a_flight(start_pair):
    """MAVProxy's own `signing setup PASSPHRASE`, typed at its console, then a whole flight (tools/fly_mavproxy.py)."""
    n = start_pair(speedup=2.0, signing_passphrase=PASS).opts.instance
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "fly_mavproxy.py"), "--master", gcs_udp(n),
                           "--signing-passphrase", PASS, "--alt", "3"], capture_output=True, text=True, timeout=150,
                          cwd=ROOT)
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert proc.returncode == 0 and seen["ok"], seen
    assert seen["relative_alt_mm"] >= 2800 and seen["disarmed"]


def test_an_open_ground_station_link_without_signing_is_warned_about(free_instance):
    open_port = Instance(free_instance()).port(GCS_RELAY_PORT)      # the instance's, free: no relay here
    proc = subprocess.Popen([sys.executable, "-m", "firmware_model", "--instance", str(free_instance()), "--gcs",
                             f"udpin:0.0.0.0:{open_port}"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT)
    try:
        end = time.monotonic() + 30
        line = ""
        while time.monotonic() < end and "fc ready" not in line:
            line = readline_within(proc, max(0.1, end - time.monotonic()))
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=15)
    assert "fc ready" in line and "signing off" in line
    assert f"udpin:0.0.0.0:{open_port} is open beyond this machine without signing" in err


FIRST_CONNECTION = """
import hashlib, json, socket, sys, threading, time
from pymavlink.dialects.v20 import ardupilotmega as m
from hexlink.gcs.client import Vehicle
from hexlink.link.endpoints import GCS_RELAY_PORT, Instance
port, key = int(sys.argv[1]), hashlib.sha256(sys.argv[2].encode()).digest()
vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
vehicle.bind(("127.0.0.1", 0))
vehicle.settimeout(0.05)
mav = m.MAVLink(None, 7, 1)
mav.signing.secret_key, mav.signing.sign_outgoing = key, True
mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
heard = []
def run():
    end = time.monotonic() + 10
    while time.monotonic() < end and not heard:
        vehicle.sendto(m.MAVLink_heartbeat_message(2, 3, 0, 0, 0, 3).pack(mav), ("127.0.0.1", port))
        try:
            heard.append(vehicle.recv(300))
        except TimeoutError:
            pass
threading.Thread(target=run, daemon=True).start()
v = Vehicle(f"udpin:127.0.0.1:{port}", signing_passphrase=sys.argv[2], timeout_s=10)
v.pump(1.0, until=lambda v: heard)
s = v.conn.mav.signing
print(json.dumps({"good": s.goodsig_count, "bad": s.badsig_count, "key_kept": s.secret_key is not None,
                  "sent_signed": bool(heard) and heard[0][0] == 0xFD and bool(heard[0][2] & 1)}))
"""


def test_a_signing_ground_station_verifies_and_signs_even_as_the_first_connection_of_its_process(free_instance):
    """A fresh interpreter whose first connection is a signing ``Vehicle``: the vehicle's signed frames are checked
    (good signatures counted) and the ground station's own frames go out signed. pymavlink switches a connection
    to MAVLink 2 on its first MAVLink 2 frame by replacing its MAVLink object, which dropped the key: every frame
    was then taken unchecked and sent unsigned (the lockstep test above failed whenever it ran first in its
    process)."""
    port = Instance(free_instance()).gcs_udp_addr[1]
    r = subprocess.run([sys.executable, "-c", FIRST_CONNECTION, str(port), PASS], capture_output=True, text=True,
                       timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got == {"good": got["good"], "bad": 0, "key_kept": True, "sent_signed": True} and got["good"] > 0, got
