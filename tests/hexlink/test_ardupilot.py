"""The ArduCopter side of the launcher without ArduCopter (hexlink/sitl/ardupilot.py): the shipped parameter files agree
with the simulator's vehicle, options that mean nothing to ArduCopter are refused, a missing binary says how to get
one, the GCS tap forwards and logs, and the side-by-side experiment's figures of merit. Instance 131."""

from __future__ import annotations

import dataclasses
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.cli import main
from hexlink.experiments.vs_ardupilot import ALT_M, EVENT_AT, Run, arducopter_params, figures
from hexlink.sitl.ardupilot import (
    GCS_TAP_PORT,
    PARM_DIR,
    ArduPilotPair,
    GcsTap,
    hover_throttle,
    isa_density_ratio,
    parm_files,
    read_parm,
    split_mavlink,
)
from hexlink.sitl.options import PairOptions
from hexlink.sitl.processes import LaunchError
from hexlink.sitl.report import read_tlog
from sim.ardupilot_json import motor_map
from sim.params import load_vehicle

ROOT = Path(__file__).resolve().parents[2]


def _parms() -> dict[str, float]:
    out: dict[str, float] = {}
    for p in parm_files():
        out.update(read_parm(p))
    return out


def test_the_shipped_parameters_are_the_simulated_vehicle_as_arducopter_knows_it():
    v, p = load_vehicle(), _parms()
    assert p["FRAME_CLASS"] == 2 and p["FRAME_TYPE"] == motor_map(v.rotors).frame_type == 0
    assert p["MOT_THST_EXPO"] == v.esc.thrust_expo
    assert (p["MOT_PWM_MIN"], p["MOT_PWM_MAX"]) == (v.esc.pwm_min_us, v.esc.pwm_max_us)
    assert (p["MOT_SPIN_MIN"], p["MOT_SPIN_MAX"], p["MOT_SPIN_ARM"]) == (0.0, 1.0, 0.0)   # the ESC's curve exactly
    assert p["MOT_BAT_VOLT_MAX"] == 0                                                     # no sag to compensate
    assert p["MOT_THST_HOVER"] == pytest.approx(hover_throttle(v, isa_density_ratio(v.home.altitude_amsl_m)),
                                                abs=5e-4)
    assert p["SIM_RATE_HZ"] == 800 and p["SERIAL0_PROTOCOL"] == p["SERIAL1_PROTOCOL"] == 2


def test_the_hover_throttle_is_weight_over_full_thrust_times_the_air_density_arducopter_assumes():
    v = load_vehicle()
    assert hover_throttle(v) == pytest.approx(1.83 * 9.8 / (6 * 2.98e-6 * 1500.0 ** 2))
    assert isa_density_ratio(0.0) == 1.0 and isa_density_ratio(584.0) == pytest.approx(0.9451, abs=1e-4)
    assert hover_throttle(v.with_body(mass_kg=2.2), 0.9451) == pytest.approx(0.5065, abs=1e-4)


def test_the_parameter_files_are_package_data():
    text = (ROOT / "pyproject.toml").read_text()
    assert '"data/ardupilot/*.parm"' in text
    assert sorted(p.name for p in PARM_DIR.glob("*.parm")) == ["copter-hexa.parm", "copter.parm"]


def test_read_parm_takes_both_separators_and_comments(tmp_path):
    f = tmp_path / "x.parm"
    f.write_text("# a comment\nA 1\nB,2.5   # trailing\n\nC\t-3e-1\n")
    assert read_parm(f) == {"A": 1.0, "B": 2.5, "C": -0.3}


@pytest.mark.parametrize("kw, refused", [
    ({"controller": "pid"}, "--controller"), ({"reference": "z=5"}, "--reference"),
    ({"clock": "realtime"}, "--clock realtime"), ({"rate": 200.0}, "--rate"),
    ({"faults": "loss=0.1"}, "--faults"), ({"airframe_set": ("body.mass_kg=2",)}, "--airframe-set"),
    ({"mission_file": "plans.json"}, "--mission-file"),           # ArduCopter keeps its plans in its eeprom
])
def test_options_that_mean_nothing_to_arducopter_are_refused_before_anything_starts(kw, refused):
    pair = ArduPilotPair(PairOptions.of(instance=131, firmware="ardupilot", ardupilot_bin="/bin/true", **kw))
    with pytest.raises(LaunchError, match=refused.replace("-", r"\-")):
        pair.start()
    assert pair.children == {}


def test_a_vehicle_whose_rotors_are_no_arducopter_hexa_is_refused(tmp_path):
    v = load_vehicle()
    spin = ",".join(str(-s) for s in v.rotors.spin)
    pair = ArduPilotPair(PairOptions.of(instance=131, firmware="ardupilot", ardupilot_bin="/bin/true",
                                        vehicle_set=(f"rotors.spin=[{spin}]",), log_dir=str(tmp_path)))
    with pytest.raises(LaunchError, match="match no ArduCopter hexa layout"):
        pair.start()


@pytest.mark.parametrize("args, says", [
    ([], "needs --ardupilot-bin"),
    (["--ardupilot-bin", "/nonexistent/arducopter"], "not an executable file"),
])
def test_hexlink_sitl_without_a_binary_says_how_to_get_one(args, says):
    r = subprocess.run([sys.executable, "-m", "hexlink", "sitl", "--firmware", "ardupilot", "--instance", "131",
                        *args], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 1
    assert says in r.stderr
    _sends_to_ardupilots_own_guides(r.stderr)


def _sends_to_ardupilots_own_guides(text: str) -> None:
    """The advice names ArduPilot's guides on ardupilot.org and gives no command that builds ArduPilot."""
    assert '"Building the code" guide and its SITL setup guide, on ardupilot.org' in text, text
    assert "waf" not in text and "git clone" not in text and "build_arducopter" not in text


def test_split_mavlink_finds_v1_v2_and_signed_frames_and_counts_junk():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = mavlink.MAVLink_heartbeat_message(2, 3, 81, 0, 3, 3).pack(mav)
    st = mavlink.MAVLink_statustext_message(6, b"hello").pack(mav)
    signed = bytearray(hb)
    signed[2] |= 0x01
    signed += b"S" * 13
    mav1 = bytes([0xFE, 3, 0, 1, 1, 0]) + b"abc" + b"cc"
    frames, junk = split_mavlink(b"xx" + hb + st + bytes(signed) + mav1 + b"\xfd\x20")
    assert frames == [hb, st, bytes(signed), mav1] and junk == 4


def _free_instance_ports_or_skip(instance: int) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", 14550 + 10 * instance))
    except OSError:
        pytest.skip("the instance's GCS port is taken")
    finally:
        s.close()


def test_the_gcs_tap_forwards_both_ways_and_logs_every_message(tmp_path):
    instance = 131
    _free_instance_ports_or_skip(instance)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 14550 + 10 * instance))
    gcs.settimeout(2.0)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(2.0)
    tap = GcsTap(("127.0.0.1", GCS_TAP_PORT + 10 * instance), ("127.0.0.1", 14550 + 10 * instance),
                 tmp_path / "gcs_udp.tlog")
    tap.start()
    mav_v = mavlink.MAVLink(None, srcSystem=132, srcComponent=1)
    mav_g = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    try:
        two = (mavlink.MAVLink_heartbeat_message(13, 3, 81, 0, 3, 3).pack(mav_v)
               + mavlink.MAVLink_system_time_message(0, 1234).pack(mav_v))
        vehicle.sendto(two, ("127.0.0.1", GCS_TAP_PORT + 10 * instance))
        data, tap_addr = gcs.recvfrom(65535)
        assert data == two                                        # forwarded as it came, one datagram
        back = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav_g)
        gcs.sendto(back, tap_addr)
        assert vehicle.recv(65535) == back
        time.sleep(0.1)
    finally:
        tap.stop()
        gcs.close()
        vehicle.close()
    msgs = read_tlog(tmp_path / "gcs_udp.tlog")
    assert [(m.get_type(), m.get_srcSystem()) for m in msgs] == [("HEARTBEAT", 132), ("SYSTEM_TIME", 132),
                                                                 ("HEARTBEAT", 250)]
    assert tap.summary()["to_gcs_datagrams"] == 1 and tap.summary()["to_vehicle_datagrams"] == 1


# --- the side-by-side experiment's arithmetic ----------------------------------------------------------------------

def test_arducopter_flies_hexlinks_flight_settings_in_the_experiment():
    p = arducopter_params()
    assert (p["WPNAV_SPEED_UP"], p["WPNAV_SPEED_DN"], p["LAND_SPEED"], p["WPNAV_SPEED"]) == (150, 100, 50, 300)
    assert (p["FS_GCS_ENABLE"], p["FS_GCS_TIMEOUT"], p["MAV_GCS_SYSID"]) == (5, 5.0, 250)


def _states(t, z, x=None, vz=None) -> np.ndarray:
    s = np.zeros((len(t), 13))
    s[:, 0], s[:, 3] = t, z
    if x is not None:
        s[:, 1] = x
    s[:, 6] = np.gradient(z, t) if vz is None else vz
    return s


def test_the_figures_of_merit_of_a_known_flight():
    """A first-order rise to 5 m (tau 1 s) from T = 2, a 0.5 m dip for 1 s at the event, a 0.5 m/s landing."""
    dt = 0.01
    t = np.arange(0.0, 80.0, dt)
    T, tau = 2.0, 1.0
    run = Run("loss", "smc", 0, Path("."))
    event = run.event_at
    assert event == EVENT_AT["hexlink"] and run.speedup == 0.0
    z = np.where(t < T, 0.0, ALT_M * (1 - np.exp(-(t - T) / tau)))
    z = z - 0.5 * ((t >= event) & (t < event + 1.0))
    land = event + 13.0
    z = np.where(t >= land, np.maximum(0.0, ALT_M - 0.5 * (t - land)), z)
    f = figures(_states(t, z), run, {"t_takeoff": T, "disarmed": True})
    assert f["iae_z"] == pytest.approx(ALT_M * tau, rel=0.01)                 # the rise's area
    assert f["settling_s"] == pytest.approx(tau * np.log(ALT_M / 0.1), abs=0.02)
    assert f["overshoot_pct"] == 0.0 and f["steady_before_event"]
    assert f["iae_z_event"] == pytest.approx(0.5, rel=0.02) and f["max_drop_m"] == pytest.approx(0.5, abs=1e-4)
    assert f["recovery_s"] == pytest.approx(1.0, abs=0.02)
    assert f["touchdown_mps"] == pytest.approx(0.5, abs=0.01)


def test_the_gust_figures_measure_the_excursion_from_the_hold_point():
    dt = 0.01
    t = np.arange(0.0, 110.0, dt)
    run = Run("gust", "arducopter", 0, Path("."))
    event = run.event_at
    x = 1.0 + 0.8 * np.clip(np.sin(np.pi * (t - event) / 4.0), 0, None) * ((t >= event) & (t < event + 4.0))
    f = figures(_states(t, np.full_like(t, ALT_M), x=x, vz=np.zeros_like(t)), run, {"t_takeoff": 60.0})
    assert f["max_excursion_m"] == pytest.approx(0.8, abs=1e-3)
    assert f["iae_xy_event"] == pytest.approx(0.8 * 8.0 / np.pi, rel=0.01)
    assert "touchdown_mps" not in f                                          # it did not land


def test_blackout_runs_pace_so_that_wall_clock_failsafes_compare():
    assert Run("blackout", "pid", 0, Path(".")).speedup == 1.0
    assert Run("blackout", "pid", 0, Path(".")).event_at == EVENT_AT["hexlink-realtime"]
    assert Run("blackout", "arducopter", 0, Path(".")).speedup == 4.0
    assert Run("step", "arducopter", 0, Path(".")).speedup == 0.0


def test_the_experiment_needs_a_binary_for_arducopter(monkeypatch, tmp_path, capsys):
    monkeypatch.delenv("HEXLINK_ARDUCOPTER", raising=False)
    assert main(["experiment", "vs-ardupilot", "--scenarios", "step", "--out", str(tmp_path)]) == 2
    _sends_to_ardupilots_own_guides(capsys.readouterr().err)
    assert main(["bench", "ardupilot"]) == 2
    _sends_to_ardupilots_own_guides(capsys.readouterr().err)
    with pytest.raises(SystemExit):
        main(["experiment", "vs-ardupilot", "--scenarios", "nonsense"])
    assert dataclasses.is_dataclass(Run)
