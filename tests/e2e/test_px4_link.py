"""The simulator's PX4 link end to end without PX4: the real simulator process (``python -m sim --protocol px4``) on
127.0.0.1, its TCP server driven by ``hexlink.testing.px4_peer``, which plays PX4's ``simulator_mavlink`` side as
docs/px4.md describes it. Connect with retries, the clock from HIL_SENSOR, lockstep on the answers, the sensors'
rates, the motors and the armed bit, a restart, a second PX4 refused, hostile bytes counted.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.raw_sensors import ACCEL, BARO, GYRO, MAG
from hexlink.sitl.processes import Child
from hexlink.testing.px4_peer import BaroHover, NoSensors, Px4Peer
from sim.params import load_vehicle

START_S = 30.0
VEHICLE = load_vehicle()
IMU_US = round(1e6 / VEHICLE.sensors.imu.rate_hz)
HOME_ALT = VEHICLE.home.altitude_amsl_m


@dataclass
class Px4Sim:
    child: Child
    instance: int
    log_dir: Path

    def peer(self, **kw) -> Px4Peer:
        return Px4Peer.for_instance(self.instance, **kw)

    def summary(self) -> dict:
        self.child.stop()
        self.child.join(20)
        return json.loads((self.log_dir / "sim_summary.json").read_text())


@pytest.fixture
def px4_sim(process, free_instance, tmp_path) -> Iterator[Callable[..., Px4Sim]]:
    """``px4_sim(*options)``: the simulator on the PX4 link of a free instance, ready, logging to tmp_path."""
    def start(*options: str) -> Px4Sim:
        n = free_instance()
        log_dir = tmp_path / f"logs{n}"
        child = process("sim", "--protocol", "px4", "--instance", str(n), "--speedup", "0", "--link-timeout", "60",
                        "--peer-timeout", "60", "--log-dir", str(log_dir), *options)
        assert child.wait_for("sim ready", START_S), list(child.lines)
        return Px4Sim(child, n, log_dir)

    yield start


def test_the_clock_runs_free_until_px4_answers_then_waits_for_each_answer(px4_sim):
    sim = px4_sim("--answer-timeout", "5")
    with sim.peer() as peer:
        first = [peer.next_step() for _ in range(20)]          # booting: the sensors come without answers
        assert [s.imu.t_us for s in first] == [k * IMU_US for k in range(20)]
        peer.answer()                                           # lockstep from here
        for _ in range(100_000):                                # what ran ahead before the answer came, then a wait
            try:
                peer.next_step(timeout_s=0.5)
            except NoSensors:
                break
        else:
            pytest.fail("the simulator never waited for an answer")
        for _ in range(50):                                     # one answer, one step, one IMU period on
            before = peer.clock_us
            peer.answer()
            assert peer.next_step().imu.t_us == before + IMU_US
        with pytest.raises(NoSensors):                          # unanswered: the simulator waits
            peer.next_step(timeout_s=0.5)
        before = peer.clock_us
        peer.answer()
        assert peer.next_step().imu.t_us == before + IMU_US


def test_each_sensor_at_its_rate_in_whole_groups(px4_sim):
    sim = px4_sim()
    p = VEHICLE.sensors
    with sim.peer() as peer:
        steps = []
        for _ in range(round(2.0 * p.imu.rate_hz)):
            steps.append(peer.next_step())
            peer.answer()
    imu = [s.imu for s in steps]
    assert all(i.updated & (ACCEL | GYRO) == ACCEL | GYRO and i.sensor_id == 0 for i in imu)
    assert sum(1 for i in imu if i.updated & MAG) == pytest.approx(2.0 * p.mag.rate_hz, abs=1)
    assert sum(1 for i in imu if i.updated & BARO) == pytest.approx(2.0 * p.baro.rate_hz, abs=1)
    fixes = [g for s in steps for g in s.gps]
    assert len(fixes) == pytest.approx((2.0 - p.gps.latency_s) * p.gps.rate_hz, abs=1)
    assert all(g.fix_type >= 3 and abs(g.alt_m - HOME_ALT) < 5 for g in fixes)
    assert all(s.truth is not None and s.truth.t_us == s.imu.t_us for s in steps)
    assert abs(imu[-1].accel[2] + VEHICLE.body.gravity_mps2) < 0.5          # on the ground: the ground's push, FRD
    assert all(s.other.count("HEARTBEAT") <= 1 for s in steps)
    assert sum(s.other.count("HEARTBEAT") for s in steps) == 2              # one a simulated second


def test_the_motors_follow_the_controls_only_while_armed(px4_sim):
    sim = px4_sim()
    with sim.peer() as peer:
        for _ in range(400):                                    # full throttle, disarmed: nothing moves
            peer.next_step()
            peer.answer((1.0,) * 6, armed=False)
        assert peer.next_step().truth.alt_m == pytest.approx(HOME_ALT, abs=0.01)
        peer.answer()
        hover = BaroHover(5.0)
        for _ in range(round(20.0 * VEHICLE.sensors.imu.rate_hz)):
            step = peer.next_step()
            peer.answer((hover(step.imu),) * 6, armed=True)
        assert step.truth.alt_m - HOME_ALT == pytest.approx(5.0, abs=0.6)
        q = step.truth.quat                                     # six motors alike: level
        assert math.degrees(2 * math.asin(min(1.0, math.hypot(q[1], q[2])))) < 2.0
    s = sim.summary()
    assert s["lockstep"] and s["answers"] >= s["sensor_steps"] - 2 and s["waits_timed_out"] == 0


def test_one_px4_at_a_time_and_a_restarted_one_gets_a_fresh_vehicle(px4_sim):
    sim = px4_sim()
    peer = sim.peer()
    for _ in range(100):
        peer.next_step()
        peer.answer()
    again = sim.peer()                                          # PX4 restarted before its old connection's end
    with pytest.raises(NoSensors):
        again.next_step(timeout_s=0.3)                          # not served while the first is there
    peer.next_step()
    peer.answer()
    peer.close()
    assert again.next_step().imu.t_us == 0                      # then served, from t = 0
    again.answer()
    again.next_step()
    again.close()
    s = sim.summary()
    assert s["connections"] == 2 and s["resets"] == 1


def test_hostile_bytes_and_bad_controls_are_counted_and_change_nothing(px4_sim):
    sim = px4_sim()
    with sim.peer() as peer:
        peer.next_step()
        peer.answer()
        peer.send_raw(b"\xfd\x09junk that is not MAVLink\x00\xff" * 20)
        peer.next_step()
        peer.answer((math.nan,) * 6, armed=True)                 # not finite: dropped, the motors stay off
        peer.send(mavlink.MAVLink_hil_actuator_controls_message(2 ** 62, [1.0] * 16, 128, 1))   # a clock ahead
        peer.answer((1.0,) * 6, armed=False)
        for _ in range(200):
            peer.next_step()
            peer.answer((1.0,) * 6, armed=False)
        assert peer.next_step().truth.alt_m == pytest.approx(HOME_ALT, abs=0.01)
        peer.answer()
    s = sim.summary()
    assert s["bad_data"] > 0 and s["rejected_answers"] == 2 and s["waits_timed_out"] == 0


def test_the_peer_as_a_program_hovers_on_the_barometer(px4_sim):
    sim = px4_sim("--duration", "12")
    r = subprocess.run([sys.executable, "-m", "hexlink.testing.px4_peer", "-i", str(sim.instance), "--hover", "3",
                        "--seconds", "10"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "px4_peer done: 4001 steps, 10.000 s simulated" in r.stdout, r.stdout     # t = 0 .. 10 s
    last = [line for line in r.stdout.splitlines() if "truth altitude" in line][-1]
    assert float(last.split("altitude ")[1].split(" m")[0]) - HOME_ALT == pytest.approx(3.0, abs=0.8)
