"""ArduPilot's JSON physics backend (sim/ardupilot_json.py) without ArduPilot: the servo packet, the motor map (each of
ArduCopter's motors alone gives the torque signs its mixer expects), the JSON state, lockstep on frame_count
(resends, gaps, late copies, restarts), the peer, malformed and hostile datagrams, and the process on real loopback
UDP driven by a stand-in for ArduPilot. Instance 121."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexlink.link.airframe import Rotors
from hexlink.link.frames import quat_nwu_to_ned
from hexlink.link.kinematics import euler_to_quat, quat_to_euler
from hexlink.link.logs import load_states
from sim.ardupilot_json import (
    ARDUCOPTER_HEXA,
    MAGIC_16,
    MAGIC_32,
    PEER_RELEASE_S,
    JsonPhysics,
    MalformedPacket,
    encode_servo_packet,
    encode_state,
    motor_map,
    parse_servo_packet,
)
from sim.imu import ImuNoiseSpec
from sim.noise import NoiseSpec
from sim.params import load_vehicle
from sim.plants import RigidBodyPlant
from tests.states import moved

ROOT = Path(__file__).resolve().parents[2]
AP = ("127.0.0.1", 40000)
HOVER_PWM = 1602                      # the shipped vehicle's hover, whole microseconds
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")


def packet(count: int, pwm6=(1000,) * 6, rate: int = 800, channels: int = 16) -> bytes:
    return encode_servo_packet(rate, count, list(pwm6) + [0] * (channels - 6))


def state(answer: bytes) -> dict:
    assert answer.startswith(b"\n") and answer.endswith(b"\n") and answer.count(b"\n") == 2
    return json.loads(answer)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


# --- the servo packet ----------------------------------------------------------------------------------------

def test_16_and_32_channel_packets_parse():
    p = parse_servo_packet(struct.pack("<HHI16H", MAGIC_16, 1200, 7, *range(1000, 1016)))
    assert (p.frame_rate, p.frame_count, p.pwm) == (1200, 7, tuple(range(1000, 1016)))
    p = parse_servo_packet(struct.pack("<HHI32H", MAGIC_32, 400, 2**32 - 1, *range(1000, 1032)))
    assert (p.frame_rate, p.frame_count, len(p.pwm), p.pwm[31]) == (400, 2**32 - 1, 32, 1031)
    assert parse_servo_packet(encode_servo_packet(800, 3, [1500] * 32)).pwm == (1500,) * 32


@pytest.mark.parametrize("data, reason", [
    (b"", "short"), (b"\x1a\x48\x00", "short"),
    (struct.pack("<HHI16H", 12345, 1200, 0, *[1000] * 16), "magic"),
    (struct.pack("<HHI16H", MAGIC_16, 1200, 0, *[1000] * 16)[:-1], "length"),
    (struct.pack("<HHI16H", MAGIC_16, 1200, 0, *[1000] * 16) + b"\x00", "length"),
    (struct.pack("<HHI32H", MAGIC_16, 1200, 0, *[1000] * 32), "length"),
    (struct.pack("<HHI16H", MAGIC_32, 1200, 0, *[1000] * 16), "length"),
    (struct.pack("<HHI16H", MAGIC_16, 0, 0, *[1000] * 16), "frame_rate"),
    (struct.pack("<HHI16H", MAGIC_16, 65535, 0, *[1000] * 16), "frame_rate"),
    (b'{"timestamp": 1.0}\n' * 2, "magic"),
])
def test_malformed_packets_are_named(data, reason):
    with pytest.raises(MalformedPacket) as exc:
        parse_servo_packet(data)
    assert exc.value.reason == reason


# --- the motor map -------------------------------------------------------------------------------------------

def test_the_shipped_vehicle_is_arducopters_hexa_plus_rotor_for_rotor():
    m = motor_map(load_vehicle().rotors)
    assert (m.frame_type, m.name) == (0, "PLUS")
    # SERVO1 nose CW -> rotor 4 (0 deg), SERVO2 tail CCW -> rotor 1 (180), SERVO3 rear-left CW -> rotor 2 (120 deg
    # counter-clockwise), SERVO4 front-right CCW -> rotor 5 (-60), SERVO5 front-left CCW -> rotor 3 (60), SERVO6
    # rear-right CW -> rotor 6 (-120)
    assert m.rotor_of == (3, 0, 1, 4, 2, 5)
    assert m.rotor_pwm((1101, 1102, 1103, 1104, 1105, 1106, 0, 0)) == [1102, 1103, 1105, 1101, 1104, 1106]
    with pytest.raises(ValueError, match="no rotor"):
        motor_map(load_vehicle().rotors, frame_type=1)


def _x_rotors() -> Rotors:
    _, outputs = ARDUCOPTER_HEXA[1]
    order = [3, 0, 4, 1, 5, 2]                               # any rotor numbering of the simulator's own
    az, spin = [0.0] * 6, [0] * 6
    for k, (angle_cw, direction) in enumerate(outputs):
        az[order[k]], spin[order[k]] = -angle_cw, direction
    return Rotors(azimuth_deg=tuple(az), spin=tuple(spin))


def test_an_x_vehicle_maps_to_hexa_x_and_a_wrong_spin_to_nothing():
    m = motor_map(_x_rotors())
    assert (m.frame_type, m.rotor_of) == (1, (3, 0, 4, 1, 5, 2))
    flipped = Rotors(azimuth_deg=load_vehicle().rotors.azimuth_deg, spin=tuple(-s for s in load_vehicle().rotors.spin))
    with pytest.raises(ValueError, match="match no ArduCopter hexa layout"):
        motor_map(flipped)


def _expected_signs(frame_type: int, k: int) -> tuple[int, int, int]:
    """ArduCopter's mixer factors for output k: roll cos(a + 90), pitch cos(a), yaw +1 CCW / -1 CW (a clockwise from
    the nose): the sign of the FRD torque that motor alone must make."""
    angle, direction = ARDUCOPTER_HEXA[frame_type][1][k]
    a = math.radians(angle)
    sign = lambda v: 0 if abs(v) < 1e-9 else (1 if v > 0 else -1)   # noqa: E731
    return sign(math.cos(a + math.pi / 2)), sign(math.cos(a)), direction


@pytest.mark.parametrize("frame_type", [0, 1])
@pytest.mark.parametrize("k", range(6))
def test_each_motor_alone_makes_the_torque_signs_arducopter_expects(frame_type, k):
    """Through the plant's own allocation (rotor_wrench), not the map's tables: output k alone at 1500 us."""
    vehicle = load_vehicle()
    if frame_type == 1:
        vehicle = dataclasses.replace(vehicle, rotors=_x_rotors())
    phys = JsonPhysics(vehicle)
    pwm = [1000] * 6
    pwm[k] = 1500
    rotor_pwm = phys.map.rotor_pwm(tuple(pwm))
    omega = [phys.sim.esc.omega_from_pwm(p) for p in rotor_pwm]
    _, roll, pitch, yaw, _ = RigidBodyPlant(vehicle).rotor_wrench(omega)      # FLU
    frd = (roll, -pitch, -yaw)
    got = tuple(0 if abs(v) < 1e-9 else (1 if v > 0 else -1) for v in frd)
    assert got == _expected_signs(frame_type, k)


@pytest.mark.parametrize("k", range(6))
def test_through_the_json_link_each_motor_alone_turns_the_vehicle_the_way_arducopter_expects(k):
    """In the air at hover, output k 80 us above the others: the gyro ArduCopter reads turns the expected way (an axis
    the motor has no arm on moves only by the rotors' gyroscopic coupling, a few percent of the others)."""
    phys = JsonPhysics(load_vehicle())
    phys.sim.x = moved(phys.sim.x, 2, 20.0)                 # airborne, away from the ground
    pwm = [HOVER_PWM] * 6
    pwm[k] += 80
    for n in range(40):
        out = state(phys.handle(packet(n, pwm), AP))
    gyro = out["imu"]["gyro"]
    roll_s, pitch_s, yaw_s = _expected_signs(0, k)
    for axis, expect in zip(gyro, (roll_s, pitch_s, yaw_s)):
        if expect == 0:
            assert abs(axis) < 0.05 * max(map(abs, gyro))
        else:
            assert axis * expect > 1e-3


# --- the JSON state ------------------------------------------------------------------------------------------

def test_the_state_is_json_framed_by_newlines_with_every_number_a_float():
    b = encode_state(0.0, (0.0, -0.0, 1e-30), (0.0, 0.0, -9.8), (1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))
    s = state(b)
    assert set(s) == {"timestamp", "imu", "position", "velocity", "quaternion", "battery"}
    assert set(s["imu"]) == {"gyro", "accel_body"} and set(s["battery"]) == {"voltage", "current"}
    assert state(encode_state(0.0, *[(0.0,) * 3] * 4, (1.0, 0.0, 0.0, 0.0), (15.2, 13.4)))["battery"] == {
        "voltage": 15.2, "current": 13.4}
    for token in NUMBER.findall(b.decode()):
        assert "." in token or "e" in token.lower(), token       # ArduPilot refused integers
    with pytest.raises(ValueError):
        encode_state(math.nan, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        encode_state(0.0, (0.0,) * 3, (math.inf, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3, (1.0, 0.0, 0.0, 0.0))


def test_frames_position_velocity_attitude_and_imu_are_ned_frd():
    phys = JsonPhysics(load_vehicle())
    sim = phys.sim
    x = list(sim.x)
    x[0], x[1], x[2] = 1.0, 2.0, 3.0                         # NWU: 1 m north, 2 m west, 3 m up
    x[3], x[4], x[5] = 0.5, 0.25, -0.125
    x[6:10] = list(euler_to_quat(0.1, 0.2, 0.3))             # FLU/NWU roll, pitch, yaw
    x[10], x[11], x[12] = 0.01, 0.02, 0.03
    sim.x = tuple(x)
    s = state(phys.handle(packet(0, [HOVER_PWM] * 6), AP))
    assert s["timestamp"] == 1 / 800
    assert s["position"] == pytest.approx([1.0, -2.0, -3.0], abs=1e-3)
    assert s["velocity"] == pytest.approx([0.5, -0.25, 0.125], abs=0.02)
    roll, pitch, yaw = quat_to_euler(*s["quaternion"])
    assert (roll, pitch, yaw) == pytest.approx((0.1, -0.2, -0.3), abs=1e-3)    # NED: (roll, -pitch, -yaw)
    gx, gy, gz = s["imu"]["gyro"]
    assert (gx, gy, gz) == pytest.approx((0.01, -0.02, -0.03), abs=2e-3)
    assert quat_nwu_to_ned((1.0, 0.0, 0.0, 0.0)) == (1.0, 0.0, -0.0, -0.0)


def test_resting_on_the_ground_the_vehicle_reports_what_arducopter_expects():
    phys = JsonPhysics(load_vehicle())
    for n in range(50):
        s = state(phys.handle(packet(n), AP))
    assert s["imu"]["accel_body"] == pytest.approx([0.0, 0.0, -9.8])
    assert s["imu"]["gyro"] == [0.0, 0.0, 0.0] or max(map(abs, s["imu"]["gyro"])) < 1e-12
    assert s["position"] == pytest.approx([0.0, 0.0, 0.0]) and s["quaternion"] == pytest.approx([1.0, 0, 0, 0])


# --- lockstep on frame_count -----------------------------------------------------------------------------------

def test_each_new_frame_steps_exactly_one_over_the_frame_rate():
    phys = JsonPhysics(load_vehicle())
    stamps = [state(phys.handle(packet(n, rate=800), AP))["timestamp"] for n in range(1000)]
    assert stamps == [k * (1 / 800) for k in range(1, 1001)]
    assert phys.counts["frames"] == 1000 and phys.counts["duplicates"] == 0


def test_a_resend_is_answered_with_the_same_bytes_and_the_physics_does_not_move():
    phys = JsonPhysics(load_vehicle())
    for n in range(10):
        a = phys.handle(packet(n, [1700] * 6), AP)
    t, x = phys.sim.t, list(phys.sim.x)
    again = [phys.handle(packet(9, [1700] * 6), AP) for _ in range(3)]
    assert again == [a, a, a] and phys.sim.t == t and list(phys.sim.x) == x
    assert phys.counts["duplicates"] == 3 and phys.counts["frames"] == 10
    assert state(phys.handle(packet(10, [1700] * 6), AP))["timestamp"] == 11 / 800


def test_a_gap_is_counted_and_the_physics_still_steps_one_frame():
    phys = JsonPhysics(load_vehicle())
    phys.handle(packet(0), AP)
    s = state(phys.handle(packet(5), AP))
    assert s["timestamp"] == 2 / 800
    assert (phys.counts["gaps"], phys.counts["frames_missed"]) == (1, 4)


def test_a_late_copy_from_the_peer_is_ignored():
    phys = JsonPhysics(load_vehicle())
    for n in range(20):
        phys.handle(packet(n), AP)
    assert phys.handle(packet(7), AP) is None
    assert phys.counts["late"] == 1 and phys.sim.t == 20 / 800 and phys.counts["resets"] == 0


def test_arducopter_restarting_is_a_reset_to_a_fresh_vehicle(tmp_path):
    log = tmp_path / "sim_states.f64"
    phys = JsonPhysics(load_vehicle(), state_log=log)
    for n in range(400):
        phys.handle(packet(n, [1800] * 6), AP)               # climbing
    assert phys.sim.x[2] > 0.5
    s = state(phys.handle(packet(0), AP))                    # frame_count back to 0: a new ArduCopter
    assert s["timestamp"] == 1 / 800 and s["position"][2] == pytest.approx(0.0)
    assert phys.counts["resets"] == 1
    phys.close()
    before = load_states(tmp_path / "sim_states.reset1.f64")
    after = load_states(log)
    assert len(before) == 401 and before[-1, 0] == pytest.approx(400 / 800)
    assert len(after) == 2 and after[0, 0] == 0.0


def test_the_peer_holds_the_link_until_it_falls_silent():
    clock = Clock()
    phys = JsonPhysics(load_vehicle(), clock=clock)
    for n in range(5):
        phys.handle(packet(n), AP)
    other = ("127.0.0.1", 40001)
    assert phys.handle(packet(5), other) is None and phys.counts["foreign"] == 1
    clock.t += PEER_RELEASE_S + 0.1                          # the peer died; a restarted ArduCopter starts at 0
    s = state(phys.handle(packet(0), other))
    assert phys.counts["peer_changes"] == 1 and phys.counts["resets"] == 1 and s["timestamp"] == 1 / 800
    assert phys.handle(packet(1), AP) is None and phys.counts["foreign"] == 2


def test_a_change_of_frame_rate_keeps_time_exact_and_monotonic():
    phys = JsonPhysics(load_vehicle())
    stamps = [state(phys.handle(packet(n, rate=1200), AP))["timestamp"] for n in range(12)]
    stamps += [state(phys.handle(packet(12 + n, rate=800), AP))["timestamp"] for n in range(8)]
    assert stamps[11] == pytest.approx(12 / 1200)
    assert stamps[12:] == [stamps[11] + k / 800 for k in range(1, 9)]
    assert all(b > a for a, b in zip(stamps, stamps[1:])) and phys.counts["rate_changes"] == 1


def test_motor_pwms_outside_the_valid_range_are_rejected_but_other_channels_are_not_checked():
    phys = JsonPhysics(load_vehicle())
    assert phys.handle(packet(0, (1000, 1000, 3000, 1000, 1000, 1000)), AP) is None
    assert phys.handle(packet(0, (1000, 1000, 500, 1000, 1000, 1000)), AP) is None
    assert phys.counts["rejected"] == 2 and phys.counts["frames"] == 0
    odd = encode_servo_packet(800, 0, [1000] * 6 + [65535, 3, 0] + [0] * 7)
    assert phys.handle(odd, AP) is not None


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=120))
def test_any_datagram_is_answered_or_dropped_and_counted_never_a_crash(data):
    phys = JsonPhysics(load_vehicle())
    out = phys.handle(data, AP)
    c = phys.counts
    assert (out is None) == (c["frames"] == 0)
    assert c["frames"] + c["malformed"] + c["rejected"] == 1


# --- the process on loopback UDP -------------------------------------------------------------------------------

def test_the_sim_process_answers_a_stand_in_for_arducopter_and_counts_junk(tmp_path):
    """`python -m sim --protocol ardupilot-json` on 127.0.0.1:9002 + 10 N: frames, a resend, junk of every kind, a
    frame_count restart; its summary says what happened."""
    instance = 121
    proc = subprocess.Popen([sys.executable, "-m", "sim", "--protocol", "ardupilot-json", "--instance", str(instance),
                             "--log-dir", str(tmp_path), "--duration", "0.5", "--link-timeout", "20"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    port = 9002 + 10 * instance

    def exchange(data: bytes) -> bytes | None:
        sock.sendto(data, ("127.0.0.1", port))
        try:
            return sock.recv(65535)
        except TimeoutError:
            return None

    try:
        end = time.monotonic() + 20
        first = None
        while first is None and time.monotonic() < end:          # until the process has bound its port
            first = exchange(packet(0))
        assert first is not None, proc.stdout.read() if proc.poll() is not None else "no answer"
        assert exchange(packet(0)) == first                       # a resend: the same bytes
        for junk in (b"", b"junk", b"\x1a\x48" + b"\x00" * 38, packet(1)[:-2], b"\xff" * 72,
                     packet(1, (1000, 9999, 1000, 1000, 1000, 1000))):
            sock.sendto(junk, ("127.0.0.1", port))
        n = 1
        for n in range(1, 200):
            assert exchange(packet(n, [1650] * 6)) is not None
        assert state(exchange(packet(0)))["timestamp"] == 1 / 800   # restarted: reset
        for k in range(1, 400):
            if exchange(packet(k)) is None:
                break                                                # the duration ended the process
        assert proc.wait(20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        sock.close()
    summary = json.loads((tmp_path / "sim_summary.json").read_text())
    j = summary["json_link"]
    assert summary["protocol"] == "ardupilot-json" and summary["exit"] == "duration reached"
    assert j["duplicates"] == 1 and j["resets"] == 1 and j["malformed"] == 5 and j["rejected"] == 1
    assert j["malformed_reasons"] == {"short": 2, "magic": 1, "length": 1, "frame_rate": 1}
    assert summary["sim_time_s"] == pytest.approx(0.5)
    assert load_states(tmp_path / "sim_states.f64")[-1, 0] == pytest.approx(0.5)
    assert load_states(tmp_path / "sim_states.reset1.f64")[-1, 0] == pytest.approx(200 / 800)   # frames 0..199


def test_noise_is_seeded_drawn_once_per_frame_and_repeated_by_a_resend():

    def run(seed: int) -> list[bytes]:
        phys = JsonPhysics(load_vehicle(), noise=NoiseSpec(seed=seed), imu_noise=ImuNoiseSpec(seed=seed))
        out = [phys.handle(packet(n), AP) for n in range(50)]
        out.append(phys.handle(packet(49), AP))              # a resend
        return out

    a, b, c = run(3), run(3), run(4)
    assert a == b and a != c and a[-1] == a[-2]
    accel = [state(x)["imu"]["accel_body"][2] for x in a[:-1]]
    assert 0.02 < float(np.std(accel)) < 0.1 and abs(float(np.mean(accel)) + 9.8) < 0.03
