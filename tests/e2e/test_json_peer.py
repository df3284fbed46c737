"""The simulator's ArduPilot JSON backend end to end without ArduPilot: the real simulator process (``python -m sim
--protocol ardupilot-json``) on 127.0.0.1, driven over UDP by ``hexlink.testing.ardupilot_peer``, which plays
ArduPilot's side of the link as docs/ardupilot.md describes it. 16- and 32-channel frames, time exact to the frame,
the JSON ArduPilot reads, a resend, a gap, a late copy, a restart, a change of frame rate, foreign senders, malformed
packets counted by reason in ``sim_summary.json``, the motors; and the launcher's ArduCopter pair with the peer
standing in for the arducopter binary.

Instances: free ones, claimed from 230 up (``claim_free_instance``, the launcher's ``instance=None``); none fixed.
"""

from __future__ import annotations

import json
import math
import re
import shlex
import socket
import struct
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from hexlink.link.endpoints import claim_free_instance
from hexlink.link.logs import load_states
from hexlink.sitl.ardupilot import parm_files, read_parm
from hexlink.sitl.processes import INSTANCE_START_ENV, Child
from hexlink.testing.ardupilot_peer import (
    RESEND_S,
    ArduPilotPeer,
    BadState,
    NoAnswer,
    State,
    main,
    parse_state,
    servo_packet,
)
from hexlink.testing.pytest_plugin import DEFAULT_INSTANCE_START

ROOT = Path(__file__).resolve().parents[2]
RATE = 800                     # the shipped SIM_RATE_HZ
DT = 1.0 / RATE
PEER_RELEASE_S = 1.5           # docs/ardupilot.md: another sender takes over after this long without the peer
HEARD_S = 0.2                  # well within it
FULL, NONE = [2000] * 6, [0] * 6
START_S = 30.0                 # bounds on the processes' start-up (a loaded machine)


# --- the peer itself: what it sends and what it refuses ---------------------------------------------------------

def test_the_peer_sends_the_servo_packet_byte_for_byte_as_documented():
    assert servo_packet(800, 1, [1000]) == (b"\x1a\x48" + b"\x20\x03" + b"\x01\x00\x00\x00" + b"\xe8\x03"
                                            + b"\x00\x00" * 15)                    # 18458, 800 Hz, frame 1
    p32 = servo_packet(1200, 70000, [1500] * 6, channels=32)
    assert len(p32) == 72 and struct.unpack_from("<HHI6H", p32) == (29569, 1200, 70000, *[1500] * 6)
    assert p32[20:] == bytes(52)


GOOD = (b'\n{"timestamp":0.5,"imu":{"gyro":[0.0,0.0,0.0],"accel_body":[0.0,0.0,-9.8]},"position":[0.0,0.0,0.0],'
        b'"velocity":[0.0,0.0,0.0],"quaternion":[1.0,0.0,0.0,0.0]}\n')


@pytest.mark.parametrize("answer, says", [
    (GOOD.replace(b'"timestamp":0.5', b'"timestamp":1'), "integer"),
    (GOOD.replace(b"[1.0,0.0,0.0,0.0]", b"[1.0,0.0,0.0,0]"), "integer"),
    (GOOD.replace(b"-9.8", b"NaN"), "finite"),
    (GOOD.replace(b',"quaternion":[1.0,0.0,0.0,0.0]', b""), "quaternion"),
    (GOOD.replace(b'"gyro":[0.0,0.0,0.0],', b""), "gyro"),
    (GOOD[1:], "framed"),
    (GOOD[:-1], "framed"),
    (b"\n[0.5]\n", "object"),
])
def test_the_peer_refuses_an_answer_arducopter_would_not_take(answer, says):
    assert parse_state(GOOD).timestamp == 0.5
    with pytest.raises(BadState, match=says):
        parse_state(answer)


# --- the real simulator process ---------------------------------------------------------------------------------

class JsonSim:
    """The simulator process on the JSON link of ``instance`` (its logs in ``log_dir``, if any) and the peers talking
    to it."""

    def __init__(self, child: Child, instance: int, log_dir: Path | None):
        self.child, self.instance, self.log_dir = child, instance, log_dir
        self.peers: list[ArduPilotPeer] = []

    def peer(self, **kw) -> ArduPilotPeer:
        kw.setdefault("frame_rate", RATE)
        p = ArduPilotPeer.for_instance(self.instance, **kw)
        self.peers.append(p)
        return p

    def summary(self) -> dict | None:
        """Stopped (SIGTERM) as the launcher stops it: its exit code 0, its ``sim_summary.json`` (None without logs)."""
        self.child.stop()
        self.child.join(20)
        assert self.child.proc.returncode == 0, self.child.describe_exit()
        return json.loads((self.log_dir / "sim_summary.json").read_text()) if self.log_dir else None


@pytest.fixture
def json_sims(process, tmp_path) -> Iterator[Callable[..., JsonSim]]:
    """``json_sims(logs=True)``: the simulator on the JSON link of a free instance (claimed until the test ends),
    ready; with ``logs``, its log directory in tmp_path."""
    claims, sims = [], []

    def start(logs: bool = True) -> JsonSim:
        claim = claim_free_instance(DEFAULT_INSTANCE_START)
        claims.append(claim)
        log_dir = tmp_path / f"logs{claim.number}" if logs else None
        child = process("sim", "--protocol", "ardupilot-json", "--instance", str(claim.number), "--link-timeout",
                        "60", "--peer-timeout", "60", *(["--log-dir", str(log_dir)] if logs else []))
        assert child.wait_for("sim ready", START_S), child.describe_exit() if child.proc.poll() is not None else \
            list(child.lines)
        sims.append(JsonSim(child, claim.number, log_dir))
        return sims[-1]

    yield start
    for sim in sims:
        sim.child.stop()
        sim.child.join(10)
        for p in sim.peers:
            p.close()
    for claim in claims:                               # held until the processes let the ports go
        claim.release()


@pytest.fixture
def json_sim(json_sims) -> JsonSim:
    return json_sims()


def fly(peer: ArduPilotPeer, frames: int, pwm=()) -> list[State]:
    return [peer.step(pwm) for _ in range(frames)]


def _times(states: list[State]) -> list[float]:
    return [s.timestamp for s in states]


@pytest.mark.parametrize("logs", [True, False], ids=["logged", "unlogged"])
def test_16_and_32_channel_frames_each_step_exactly_one_over_the_frame_rate(json_sims, logs):
    json_sim = json_sims(logs)                         # the state log is a code path of its own in the step
    peer = json_sim.peer()
    states = fly(peer, 100)
    peer.channels = 32
    states += fly(peer, 100)
    assert _times(states) == [j * DT for j in range(1, 201)]           # exact multiples: ArduPilot measures its rate
    for s in states:                                                   # every one read as ArduPilot reads it
        assert math.isclose(math.fsum(q * q for q in s.quaternion), 1.0, abs_tol=1e-12)
        assert s.position == (0.0, 0.0, 0.0) and s.velocity == (0.0, 0.0, 0.0)   # the motors idle on the ground
        assert s.accel_body == pytest.approx((0.0, 0.0, -9.8))                     # the ground's push, FRD
        assert set(s.battery) == {"voltage", "current"}
    summary = json_sim.summary()
    if summary is None:
        return
    j = summary["json_link"]
    assert (j["frames"], j["duplicates"], j["gaps"], j["malformed"], j["rejected"]) == (200, 0, 0, 0, 0)
    assert j["frame_rate_hz"] == RATE and j["peer"] == f"127.0.0.1:{peer.address[1]}"


def test_a_resend_after_a_second_gets_the_same_bytes_and_the_physics_does_not_move(json_sim):
    peer = json_sim.peer()
    last = fly(peer, 400, FULL)[-1]                    # climbing: every frame's state differs from the last
    time.sleep(RESEND_S)                               # as ArduPilot, after a second without an answer
    assert peer.resend() == last.raw
    after = peer.step(FULL)
    assert after.timestamp == 401 * DT                 # one frame on from the answered one: no step in between
    assert after.position[2] < last.position[2] < 0.0
    j = json_sim.summary()["json_link"]
    assert (j["frames"], j["duplicates"]) == (401, 1)


def test_a_gap_steps_one_frame_and_a_late_copy_is_ignored(json_sim):
    peer = json_sim.peer()
    fly(peer, 10)
    peer.frame_count = 15                              # frames 10..14 lost
    assert _times(fly(peer, 2)) == [11 * DT, 12 * DT]  # ArduPilot's clock follows the timestamps, not the count
    peer.send(peer.packet(frame_count=12))             # a late copy: no answer, no step
    assert peer.step().timestamp == 13 * DT            # the next datagram back is frame 17's answer
    j = json_sim.summary()["json_link"]
    assert (j["frames"], j["gaps"], j["frames_missed"], j["late"], j["resets"]) == (13, 1, 5, 1, 0)


def test_a_restart_from_frame_zero_is_a_fresh_vehicle_at_t_zero(json_sim):
    peer = json_sim.peer()
    climbed = fly(peer, 400, FULL)[-1]
    assert climbed.position[2] < -0.5                  # up (NED)
    peer.restart()
    fresh = peer.step()
    assert fresh.timestamp == DT                       # t = 0 again, and one frame stepped
    assert fresh.position == (0.0, 0.0, 0.0) and fresh.velocity == (0.0, 0.0, 0.0)
    assert _times(fly(peer, 3)) == [2 * DT, 3 * DT, 4 * DT]
    j = json_sim.summary()["json_link"]
    assert (j["resets"], j["frames"], j["late"]) == (1, 404, 0)
    before = load_states(json_sim.log_dir / "sim_states.reset1.f64")
    assert before[0, 0] == 0.0 and before[-1, 0] == 400 * DT and before[-1, 3] > 0.5
    assert load_states(json_sim.log_dir / "sim_states.f64")[:, 0].tolist() == [j * DT for j in range(5)]


def test_a_new_frame_rate_is_followed_with_time_exact_and_monotonic(json_sim):
    peer = json_sim.peer()
    states = fly(peer, 100)
    t0 = states[-1].timestamp
    peer.frame_rate = 400
    slower = fly(peer, 100)
    assert _times(slower) == [t0 + j * (1.0 / 400) for j in range(1, 101)]
    t1 = slower[-1].timestamp
    peer.frame_rate = 1200
    faster = fly(peer, 30)
    assert _times(faster) == [t1 + j * (1.0 / 1200) for j in range(1, 31)]
    times = _times(states + slower + faster)
    assert all(b > a for a, b in zip(times, times[1:]))
    j = json_sim.summary()["json_link"]
    assert (j["rate_changes"], j["frame_rate_hz"], j["frames"]) == (2, 1200, 230)


def test_a_foreign_sender_is_dropped_while_the_peer_is_heard_and_takes_over_after_its_silence(json_sim):
    a, b, c = json_sim.peer(), json_sim.peer(), json_sim.peer()
    fly(a, 20)
    b.frame_count = 20
    b.send(b.packet())                                 # while a is heard: dropped, not stepped
    assert a.step().timestamp == 21 * DT               # a's frame 20 is the next one stepped
    assert b.receive(0.1) is None                      # (an answer to b would have been sent before a's)
    time.sleep(PEER_RELEASE_S + 0.5)                   # a falls silent
    b.frame_count = 21
    assert b.step().timestamp == 22 * DT               # b is the peer now, on the same vehicle
    a.send(a.packet())                                 # and a is the foreign one
    assert b.step().timestamp == 23 * DT and a.receive(0.1) is None
    time.sleep(PEER_RELEASE_S + 0.5)                   # b falls silent; c comes with a lower count: a restart
    c.frame_count = 5
    assert c.step().timestamp == DT
    s = json_sim.summary()
    j = s["json_link"]
    assert (j["foreign"], j["peer_changes"], j["resets"], j["late"]) == (2, 2, 1, 0)
    assert j["peer"] == f"127.0.0.1:{c.address[1]}" and s["sim_link"]["peer"] == j["peer"]


def test_malformed_and_rejected_packets_are_counted_by_reason_and_never_step_the_physics(json_sim):
    peer = json_sim.peer()
    fly(peer, 10)
    nxt = peer.packet()                                # every bad one below claims to be frame 10
    header16 = struct.pack("<HHI", 18458, RATE, 10)
    for bad in (b"",                                              # short
                nxt[:7],                                          # short: not even a header
                struct.pack("<HHI", 18459, RATE, 10) + bytes(32),  # magic
                nxt + b"\x00",                                    # length: 41 bytes for 16 channels
                header16 + bytes(64),                             # length: 72 bytes under the 16-channel magic
                peer.packet(frame_rate=9),                        # frame_rate below 10 Hz
                peer.packet(frame_rate=20001),                    # frame_rate above 20000 Hz
                peer.packet([1000, 1000, 2201, 1000, 1000, 1000]),  # a motor above 2200 us: rejected
                peer.packet([1000, 1000, 1000, 1000, 1000, 799])):  # a motor below 800 us: rejected
        peer.send(bad)
    assert peer.step().timestamp == 11 * DT            # the first answer back is frame 10's, stepped once
    out_of_range_aux = [1000] * 6 + [65535] * 10       # channels 7 and up are not looked at
    assert peer.step(out_of_range_aux).timestamp == 12 * DT
    j = json_sim.summary()["json_link"]
    assert j["malformed_reasons"] == {"frame_rate": 2, "length": 2, "magic": 1, "short": 2}
    assert (j["malformed"], j["rejected"], j["frames"], j["duplicates"], j["resets"]) == (7, 2, 12, 0, 0)


@pytest.mark.parametrize("pwm, channels, climbs", [
    (FULL, 16, True),
    (FULL, 32, True),
    (NONE, 16, False),
    (NONE + FULL, 16, False),                          # full on SERVO7..12, which drive nothing
    (NONE + [0] * 10 + FULL, 32, False),               # full on SERVO17..22
], ids=["full-16", "full-32", "none", "full-on-7-12", "full-on-17-22"])
def test_full_throttle_on_the_motor_outputs_climbs_and_no_pulse_stays_on_the_ground(json_sim, pwm, channels, climbs):
    peer = json_sim.peer(channels=channels)
    end = fly(peer, RATE, pwm)[-1]                     # one simulated second
    assert end.timestamp == 1.0
    if climbs:                                         # 40 N of thrust on 18 N of weight: metres in a second
        assert end.position[2] < -2.0 and end.velocity[2] < -5.0
        assert end.accel_body[2] < -15.0               # the thrust's specific force, well above 1 g
    else:
        assert end.position == (0.0, 0.0, 0.0) and end.velocity == (0.0, 0.0, 0.0)
        assert end.accel_body == pytest.approx((0.0, 0.0, -9.8))
    assert json_sim.summary()["json_link"]["frames"] == RATE


# --- the launcher's ArduCopter pair, the peer standing in for the binary ----------------------------------------

def _stand_in(tmp_path: Path) -> Path:
    """An executable that runs the peer with the arguments the launcher gives arducopter."""
    fake = tmp_path / "arducopter"
    fake.write_text(f"#!/bin/sh\nPYTHONPATH={shlex.quote(str(ROOT))} exec {shlex.quote(sys.executable)} "
                    f"-m hexlink.testing.ardupilot_peer \"$@\"\n")
    fake.chmod(0o755)
    return fake


def test_the_launchers_arducopter_pair_starts_a_stand_in_binary_links_and_stops_cleanly(start_pair, monkeypatch,
                                                                                         tmp_path):
    monkeypatch.setenv(INSTANCE_START_ENV, str(DEFAULT_INSTANCE_START))
    log_dir = tmp_path / "logs"
    pair = start_pair(instance=None, firmware="ardupilot", ardupilot_bin=str(_stand_in(tmp_path)), speedup=5.0,
                      log_dir=str(log_dir))
    n = pair.opts.instance
    assert n is not None and pair.claim is not None and pair.claim.held
    line = pair.ready_line()
    assert f"instance {n} " in line and "ArduCopter (JSON physics backend, HEXA PLUS)" in line
    fc, sim = pair.children["fc"], pair.children["sim"]
    cmdline = Path(f"/proc/{fc.proc.pid}/cmdline").read_bytes().split(b"\0")
    assert b"hexlink.testing.ardupilot_peer" in cmdline and cmdline[cmdline.index(b"-I") + 1] == str(n).encode()
    assert fc.wait_for("ardupilot_peer: 1 s simulated", 60), list(fc.lines)
    assert pair.poll_dead() is None
    pair.stop()
    assert fc.proc.returncode == 0 and sim.proc.returncode == 0, (fc.describe_exit(), sim.describe_exit())
    assert any("ardupilot_peer done" in x and "(signal SIGINT)" in x for x in fc.lines)   # ArduCopter's stop
    flight = pair.flight()
    s = flight.summary
    assert "exited with code 0" in s["fc"]["exit"] and s["sim"]["exit"] == "stopped by SIGTERM"
    j = s["sim"]["json_link"]
    rate = read_parm(parm_files()[0])["SIM_RATE_HZ"]
    assert j["frame_rate_hz"] == rate == RATE and j["rate_changes"] == 1200 - RATE     # ArduCopter's walk, 1 Hz a frame
    assert j["frames"] >= RATE and (j["malformed"], j["rejected"], j["resets"], j["foreign"]) == (0, 0, 0, 0)
    assert (log_dir / "ardupilot").is_dir() and (log_dir / "flight.json").exists()


def test_an_unanswered_frame_is_resent_with_its_frame_count_until_the_peer_gives_up():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        silent.settimeout(0.5)
        with ArduPilotPeer(silent.getsockname(), frame_rate=RATE, resend_s=0.1) as peer:
            with pytest.raises(NoAnswer, match="frame 0"):
                peer.step(FULL, timeout=0.35)
            got = [silent.recv(100) for _ in range(peer.sent)]
    assert peer.sent == peer.resent + 1 >= 2 and peer.frame_count == 0
    assert got == [servo_packet(RATE, 0, FULL)] * peer.sent


def test_the_peer_program_gives_up_when_no_simulator_answers():
    """As the arducopter stand-in with the launcher's kind of arguments: exit 3 after --give-up without an answer,
    having resent the frame meanwhile."""
    with claim_free_instance(DEFAULT_INSTANCE_START) as claim:
        child = Child("fc", [sys.executable, "-m", "hexlink.testing.ardupilot_peer", "--model", "JSON", "-I",
                             str(claim.number), "--give-up", "2.5", "--wipe", "--home", "-35.36,149.16,584.0,0",
                             "--serial0", "tcp:0"], echo=False)
        child.join(30)
    assert child.proc.returncode == 3, list(child.lines)
    said = re.search(r"no answer from 127\.0\.0\.1:(\d+) to frame 0 \((\d+) resends", child.last_error())
    assert said and int(said[1]) == 9002 + 10 * claim.number and int(said[2]) >= 1, child.last_error()


def test_the_peer_program_plays_only_the_json_backend():
    assert main(["--model", "quad"]) == 2
