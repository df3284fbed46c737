"""Dead, frozen and restarted peers, mid-flight, with a ground station connected, in both clocks: kill -9 and
restart the simulator, kill -9 the controller, SIGSTOP either for 2 s, kill and restart the ground station.
Instances 160-179; every wait bounded."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from hexlink.gcs.client import Vehicle
from hexlink.link.logs import load_states
from tests.e2e.conftest import gcs_udp, read_until, run_cli

ROOT = Path(__file__).resolve().parents[2]
CLOCKS = ("lockstep", "realtime")


def _airborne(v: Vehicle, alt: float = 3.0) -> None:
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 20, "pre-arm ok")
    assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(alt) == 0
    v.wait(lambda v: v.altitude_m > alt - 0.2, 30, f"{alt} m")


def _said(v: Vehicle, text: str, timeout: float) -> None:
    v.wait(lambda v: any(text in t for t in v.statustexts), timeout, repr(text))


def _pair(process, instance: int, clock: str, log_dir: Path, **sim_extra: str):
    common = ["--instance", str(instance), "--clock", clock, "--log-dir", str(log_dir)]
    fc = process("fc", *common)
    assert fc.wait_for("fc ready", 30), fc.last_error()
    sim = process("sim", *common, "--speedup", "1", *(a for kv in sim_extra.items() for a in kv))
    assert sim.wait_for("sim linked", 30), sim.last_error()
    return fc, sim


@pytest.mark.slow
@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_killed_simulator_is_reported_failsafed_and_a_new_one_resynchronises(process, tmp_path, clock, free_instance):
    instance = free_instance()
    fc, sim = _pair(process, instance, clock, tmp_path)
    v = Vehicle(gcs_udp(instance))
    try:
        _airborne(v)
        os.kill(sim.proc.pid, signal.SIGKILL)
        t0 = time.monotonic()
        _said(v, "Sim link: no sensor frames", 5)
        reported = time.monotonic() - t0
        # the vehicle's own measure of the silence when it told: HX_SIM_TIMEOUT 0.5 s, plus the 20 ms between its
        # checks, with 0.5 s for the machine's stalls
        age = float(re.search(r"no sensor frames for ([0-9.]+) s", "".join(v.statustexts)).group(1))
        assert 0.5 <= age < 1.0, age
        v.wait(lambda v: v.heartbeat.system_status == 5, 5, "MAV_STATE_CRITICAL")
        v.wait(lambda v: v.mode == "LAND", 5, "the sensor failsafe's LAND")
        again = process("sim", "--instance", str(instance), "--clock", clock, "--speedup", "1")
        assert again.wait_for("sim linked", 30), again.last_error()
        t1 = time.monotonic()
        _said(v, "Simulator reset: disarmed", 10)              # its time starts again at 0: a reset
        _said(v, "Sim link: sensor frames back", 10)
        print(f"{clock}: simulator killed -> reported to the GCS in {reported:.2f} s; new simulator linked -> "
              f"frames back at the GCS in {time.monotonic() - t1:.2f} s")
        v.wait(lambda v: not v.armed and v.heartbeat.system_status == 3, 10, "disarmed and STANDBY")
        assert fc.proc.poll() is None
    finally:
        v.close()
    fc.stop()
    fc.join(10)
    summary = json.loads((tmp_path / "fc_summary.json").read_text())
    assert summary["resets"] == 1


@pytest.mark.slow
@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_killed_controller_stops_the_motors_and_the_vehicle_falls(process, tmp_path, clock, free_instance):
    """Without its controller the simulator's ESCs stop the motors after --pwm-timeout; the vehicle falls to
    the ground as physics says; the simulator gives up after --peer-timeout with its logs whole."""
    instance = free_instance()
    fc, sim = _pair(process, instance, clock, tmp_path, **{"--peer-timeout": "4"})
    v = Vehicle(gcs_udp(instance))
    try:
        _airborne(v)
        os.kill(fc.proc.pid, signal.SIGKILL)
    finally:
        v.close()
    sim.proc.wait(timeout=30)
    assert sim.proc.returncode == 3 and "has not answered" in sim.last_error()
    assert any("motors stopped (ESC signal loss)" in line for line in sim.lines)
    states = load_states(tmp_path / "sim_states.f64")
    t, z = states[:, 0], states[:, 3]
    top = int(np.argmax(z))
    assert z[top] > 2.5 and z[-1] < 0.05                     # it came down from the climb to the ground
    summary = json.loads((tmp_path / "sim_summary.json").read_text())
    assert summary["pwm_timeouts"] >= 1 and abs(summary["sim_time_s"] - t[-1]) < 0.01


@pytest.mark.slow
def test_the_launcher_names_a_controller_killed_mid_flight_and_flushes_the_logs(tmp_path):
    log_dir = tmp_path / "logs"
    proc = run_cli(["sitl", "--instance", "auto", "--reference", "z=3", "--quiet", "--log-dir", str(log_dir)])
    try:
        line = read_until(proc, "ready", 30).splitlines()[-1]
        fc_pid = int(line.split("fc ")[-1].split(";")[0].split()[0])
        time.sleep(3.0)                                            # mid-flight: climbing to 3 m
        os.kill(fc_pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    assert f"the flight controller (pid {fc_pid}) was killed by SIGKILL" in err
    states = load_states(log_dir / "sim_states.f64")
    assert states[-1, 0] > 2.5 and states[:, 3].max() > 1.0
    conn = mavutil.mavlink_connection(str(log_dir / "sim_link.tlog"))
    n = 0
    while conn.recv_match() is not None:
        n += 1
    assert n > 1000 and json.loads((log_dir / "sim_summary.json").read_text())["ticks"] > 1000


@pytest.mark.slow
@pytest.mark.parametrize("clock, victim", [("lockstep", "sim"), ("lockstep", "fc"), ("realtime", "sim"),
                                           ("realtime", "fc")])
def test_a_process_frozen_for_2_s_recovers_without_a_crash_a_reset_or_a_runaway(process, tmp_path, clock, victim,
                                                                                 free_instance):
    instance = free_instance()
    fc, sim = _pair(process, instance, clock, tmp_path)
    v = Vehicle(gcs_udp(instance))
    try:
        _airborne(v)
        frozen = {"sim": sim, "fc": fc}[victim]
        os.kill(frozen.proc.pid, signal.SIGSTOP)
        time.sleep(2.0)
        os.kill(frozen.proc.pid, signal.SIGCONT)
        t0 = time.monotonic()
        if victim == "sim":
            _said(v, "Sim link: no sensor frames", 5)             # the controller saw it, and failed safe
            v.wait(lambda v: v.mode == "LAND", 5, "LAND")
            _said(v, "Sim link: sensor frames back", 10)
        else:
            _said(v, "ESC: motor signal back", 15)                   # the ESCs' failsafe, reported and over
            assert v.set_mode("LAND") == 0                             # and the controller obeys again
        print(f"{clock}: {victim} frozen 2 s -> recovered {time.monotonic() - t0:.2f} s after SIGCONT")
        v.wait(lambda v: not v.armed, 60, "the vehicle on the ground, disarmed")
        assert fc.proc.poll() is None and sim.proc.poll() is None        # no crash
        heard = v.received
        v.pump(1.0)
        assert v.received > heard and v.heartbeat is not None          # still talking
    finally:
        v.close()
    sim.stop()
    sim.join(10)
    fc.stop()
    fc.join(10)
    fcs = json.loads((tmp_path / "fc_summary.json").read_text())
    sims = json.loads((tmp_path / "sim_summary.json").read_text())
    assert fcs["resets"] == 0 and fcs["sim_peer_changes"] == 0         # no reset loop
    if clock == "realtime":
        # 2 s (800 ticks) caught up once, plus what a loaded machine's stalls add; a runaway skips without end
        assert sims["stalls"] == 0 and sims["skipped_ticks"] < 2400
        assert sims["wall_time_s"] - sims["sim_time_s"] < 1.0
    if victim == "fc":
        assert sims["pwm_timeouts"] >= 1                               # the ESCs stopped the motors meanwhile


@pytest.mark.slow
def test_a_ground_station_killed_and_restarted_within_fs_gcs_timeout_is_harmless(start_pair):
    n = start_pair(speedup=1.0).opts.instance
    owner = Vehicle(gcs_udp(n))
    try:
        assert owner.param_set("FS_GCS_ENABLE", 5) == 5            # the failsafe on (ArduCopter's default: off)
        _airborne(owner)
    finally:
        owner.close()
    code = ("from hexlink.gcs.client import Vehicle; import time; "
            f"v = Vehicle('{gcs_udp(n)}'); v.pump(30)")
    gcs = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT)
    time.sleep(3.0)
    gcs.kill()                                                 # the ground station dies mid-flight ...
    gcs.wait(10)
    back = Vehicle(gcs_udp(n))                                 # ... and is back within FS_GCS_TIMEOUT (5 s)
    try:
        back.pump(6.0)
        assert back.mode == "GUIDED" and back.armed               # no failsafe: it came back in time
        assert not any("GCS heartbeat lost" in t for t in back.statustexts)
        assert back.set_mode("LAND") == 0
        back.wait(lambda v: not v.armed, 30, "landed")
    finally:
        back.close()


@pytest.mark.slow
def test_a_short_run_then_a_new_simulator_after_a_silence_is_a_reset_not_a_late_frame(process, tmp_path,
                                                                                        free_instance):
    """A simulator that ran for less than the 1 s a late copy may lag, then a new one after the peer's release
    (2 s of silence), from the same port: its frames start at 0 again and must be answered, as a reset."""
    instance = free_instance()
    fc = process("fc", "--instance", str(instance), "--log-dir", str(tmp_path))
    assert fc.wait_for("fc ready", 30), fc.last_error()
    for run in range(2):
        sim = process("sim", "--instance", str(instance), "--duration", "0.3", "--speedup", "0")
        sim.join(30)
        assert sim.proc.returncode == 0, f"run {run}: {sim.last_error()}"
        time.sleep(2.3)                                        # beyond the controller's 2 s peer release
    fc.stop()
    fc.join(10)
    summary = json.loads((tmp_path / "fc_summary.json").read_text())
    assert summary["resets"] == 1 and summary["late_frames"] == 0
