"""A real ArduCopter SITL flying hexlink's physics (`hexlink sitl --firmware ardupilot`), end to end: pymavlink
(through hexlink's client), the repository's pymavlink, MAVSDK and MAVProxy tools, the command line's ready line and
its naming of a dead process, a restart of ArduCopter seen by the simulator as a reset, the side-by-side experiment and
the bench. Each flight waits out
ArduCopter's EKF/GPS pre-arm checks (about 45 s of simulated time) and asks for its streams, as ground stations must.

Needs the user's own arducopter binary (``arducopter_bin`` in tests/conftest.py: $HEXLINK_ARDUCOPTER); without it
every test here skips and names ArduPilot's guides that say how to get one. tests/e2e/test_json_peer.py runs the same
link and the launcher's ArduCopter pair without it, against a stand-in for ArduPilot. Instances 120-130.
"""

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

from hexlink.bench.ardupilot import format_rows, measure
from hexlink.experiments.vs_ardupilot import format_vs_ardupilot, run_vs_ardupilot
from hexlink.gcs.client import ClientError, Vehicle
from hexlink.link.logs import load_states
from hexlink.sitl.ardupilot import ArduPilotPair, hover_throttle, isa_density_ratio, parm_files
from hexlink.sitl.report import build_report
from sim.params import load_vehicle
from tests.e2e.conftest import gcs_tcp, gcs_udp, read_until, run_cli

ROOT = Path(__file__).resolve().parents[2]
SPEEDUP = 50.0                 # ArduCopter's pacing; the lockstep link itself runs at about 10x here
WALL_S = 90.0                  # the most any one wait may take (an EKF on a loaded machine)

pytestmark = pytest.mark.slow


@pytest.fixture
def ardupilot_pair(start_pair, arducopter_bin):
    """``ardupilot_pair(instance, **options)``: ``start_pair`` with ArduCopter as the flight software."""

    def start(instance: int, **options) -> ArduPilotPair:
        options.setdefault("speedup", SPEEDUP)
        return start_pair(instance=instance, firmware="ardupilot", ardupilot_bin=str(arducopter_bin), **options)

    return start


def _sim_t(v: Vehicle) -> float:
    g = v.latest.get("GLOBAL_POSITION_INT")
    return g.time_boot_ms / 1000.0 if g else 0.0


def _until_sim(v: Vehicle, t_sim: float, every=None) -> None:
    """Pump until the vehicle's own clock reads ``t_sim`` (calling ``every(v)`` about once a second of wall)."""
    end = time.monotonic() + WALL_S
    while _sim_t(v) < t_sim:
        if time.monotonic() > end:
            raise ClientError(f"the vehicle's clock did not reach {t_sim:.1f} s")
        if every is not None:
            every(v)
        v.pump(0.2)


def _arm_in_guided(v: Vehicle) -> None:
    """ArduCopter refuses GUIDED and arming in GUIDED until its EKF has a position, and a GUIDED set early in its boot
    can fall back to its initial mode: set the mode again whenever it is not GUIDED, arm when it is; bounded."""
    end = time.monotonic() + WALL_S
    while True:
        if v.mode != "GUIDED":
            v.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 4)
            v.pump(0.5)
        elif v.arm() == 0:
            assert v.mode == "GUIDED"
            return
        else:
            v.pump(1.0)
        if time.monotonic() > end:
            raise ClientError(f"GUIDED and armed refused: {list(v.statustexts)[-3:]}")


def _hold_velocity_zero(v: Vehicle) -> None:
    ignore_all_but_velocity = 0b0000_1111_1100_0111
    v.conn.mav.set_position_target_local_ned_send(0, v.target_system, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                                                  ignore_all_but_velocity, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


def test_arducopter_takes_off_holds_moves_and_lands_on_hexlink_physics_and_learns_its_hover_throttle(
        ardupilot_pair, tmp_path):
    """The paper's vehicle flown by ArduCopter over pymavlink: takeoff to 5 m, hold, 5 m north, a hover in which
    ArduCopter learns MOT_THST_HOVER from a wrong start, LAND and its own disarm. Judged on the true physics (the
    simulator's state log), not on ArduCopter's telemetry."""
    wrong = tmp_path / "wrong-hover.parm"
    wrong.write_text("MOT_THST_HOVER 0.36\n")
    pair = ardupilot_pair(120, params=str(wrong))
    v = Vehicle(gcs_udp(120), timeout_s=30)
    marks: dict[str, float] = {}
    try:
        assert v.target_system == 121                                          # system N + 1, as hexlink's
        v.conn.mav.request_data_stream_send(v.target_system, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, 20, 1)
        v.wait(lambda v: "GLOBAL_POSITION_INT" in v.latest, WALL_S, "a position stream")
        _arm_in_guided(v)
        assert v.takeoff(5.0) == 0, list(v.statustexts)
        marks["takeoff"] = _sim_t(v)
        v.wait(lambda v: v.altitude_m > 4.8, WALL_S, "5 m")
        marks["reached"] = _sim_t(v)
        _until_sim(v, marks["reached"] + 6.0)
        marks["move"] = _sim_t(v)
        v.goto_local(5.0, 0.0, 5.0)
        v.wait(lambda v: abs(v.local_ned[0] - 5.0) < 0.15 and abs(v.local_ned[1]) < 0.15, WALL_S, "5 m north")
        _until_sim(v, _sim_t(v) + 4.0)
        marks["learn"] = _sim_t(v)
        _until_sim(v, marks["learn"] + 35.0, every=_hold_velocity_zero)      # learning wants a zero climb demand
        learned = v.param_get("MOT_THST_HOVER")
        marks["land"] = _sim_t(v)
        assert v.set_mode("LAND") == 0
        v.wait(lambda v: not v.armed, WALL_S, "the landing and ArduCopter's own disarm")
    finally:
        v.close()
        pair.stop()
    flight = pair.flight()
    s = flight.states
    t, x, y, z, vz = s[:, 0], s[:, 1], s[:, 2], s[:, 3], s[:, 6]
    climb = (t >= marks["takeoff"]) & (t < marks["move"])
    assert 4.9 < z[climb].max() < 5.3                                          # little overshoot
    hold = (t >= marks["reached"] + 2.0) & (t < marks["move"])
    assert np.abs(z[hold] - 5.0).max() < 0.15 and np.hypot(x[hold], y[hold]).max() < 0.3     # from a wrong hover
    before_land = t < marks["land"]
    assert abs(x[before_land][-1] - 5.0) < 0.3 and abs(y[before_land][-1]) < 0.3
    assert z[-1] == 0.0                                                        # on the ground
    final_descent = (t > marks["land"]) & (z < 0.3) & (z > 0.0)
    assert 0.05 < np.max(-vz[final_descent]) < 1.0                             # LAND_SPEED 50 cm/s
    expected = hover_throttle(load_vehicle(), isa_density_ratio(584.0))
    assert abs(learned - expected) < 0.006 and learned - 0.36 > 0.04, (learned, expected)
    j = flight.summary["sim"]["json_link"]
    assert j["frames"] > 50_000 and j["malformed"] == 0 and j["resets"] == 0 and j["frame_rate_hz"] == 800
    assert flight.summary["fc"]["motor_map"].startswith("HEXA PLUS")
    rep = build_report(flight.log_dir)
    (name, gcs), = rep["gcs_links"].items()
    assert name == "gcs_udp_15750.tlog" and gcs["vehicle_system"] == 121 and gcs["sent"]["received"] > 1000


def _fly_tool(name: str, *args: str) -> dict:
    r = subprocess.run([sys.executable, str(ROOT / "tools" / name), *args], capture_output=True, text=True,
                       timeout=240, cwd=ROOT)
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert r.returncode == 0 and out["ok"], r.stdout + r.stderr[-2000:]
    return out


def test_the_pymavlink_mavsdk_and_mavproxy_tools_fly_arducopter_one_after_the_other(ardupilot_pair):
    """The repository's three ground-station tools, unchanged for hexlink, against one ArduCopter (one EKF wait):
    MAVSDK and pymavlink over UDP, MAVProxy over TCP as sim_vehicle.py connects it. Each takes off, holds, lands and
    sees ArduCopter disarm; the physics shows three flights to 5 m. MAVSDK goes first: its arm() cannot arm an
    ArduCopter left in LAND by an earlier flight (it asks for BRAKE, which ArduCopter does not arm in)."""
    pair = ardupilot_pair(122)
    out = _fly_tool("fly_mavsdk.py", "--connect", f"udpin://127.0.0.1:{14550 + 10 * 122}", "--hold", "1",
                    "--timeout", "90")
    assert out["armed"] and out["in_air"] and out["mode_flying"] == "OFFBOARD" and out["landed_state"] == "ON_GROUND"
    out = _fly_tool("fly_pymavlink.py", "--connect", gcs_udp(122), "--alt", "5", "--hold", "1", "--timeout", "90")
    assert out["system"] == 123 and out["modes_seen"][-2:] == [4, 9] and "Disarming motors" in out["messages"]
    out = _fly_tool("fly_mavproxy.py", "--master", gcs_tcp(122), "--hold", "1", "--timeout", "90")
    assert out["online_system"] == 123 and out["parameters"] > 1000 and out["relative_alt_mm"] > 4800
    pair.stop()
    z = load_states(Path(pair.opts.log_dir) / "sim_states.f64")[:, 3]
    climbs = np.count_nonzero((z[1:] > 4.5) & (z[:-1] <= 4.5))
    landings = np.count_nonzero((z[1:] == 0.0) & (z[:-1] > 0.0))
    assert climbs == 3 and landings == 3 and 4.8 < z.max() < 5.4 and z[-1] == 0.0


def test_hexlink_sitl_prints_ready_and_names_arducopter_when_it_dies(arducopter_bin, tmp_path):
    proc = run_cli(["sitl", "--firmware", "ardupilot", "--ardupilot-bin", str(arducopter_bin), "--instance", "125",
                    "--speedup", "5", "--quiet", "--log-dir", str(tmp_path)])
    try:
        line = read_until(proc, "hexlink sitl ready", WALL_S).splitlines()[-1]
        assert "hexlink sitl ready" in line and "tcp 127.0.0.1:7010" in line and "udp 127.0.0.1:15800" in line
        assert "system 126" in line and "HEXA PLUS" in line
        pids = dict(re.findall(r"(sim|fc) (\d+)", line.split("pids", 1)[1]))
        cmdline = Path(f"/proc/{pids['fc']}/cmdline").read_bytes().split(b"\0")
        assert cmdline[0].endswith(b"arducopter") and b"JSON" in cmdline       # the pid is ArduCopter's own
        os.kill(int(pids["fc"]), signal.SIGKILL)
        assert proc.wait(30) == 1
        err = proc.stderr.read()
        assert f"the ArduCopter (pid {pids['fc']}) was killed by SIGKILL" in err, err
        assert not Path(f"/proc/{pids['sim']}").exists()                    # the simulator was stopped too
        assert json.loads((tmp_path / "flight.json").read_text())["sim"]["ticks"] > 0
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(20)


def test_a_restarted_arducopter_resets_the_physics(arducopter_bin, tmp_path):
    """The simulator alone on the JSON link; one ArduCopter killed, another started: the second starts again at
    frame_count 0 from a new port, and the simulator resets its vehicle to t = 0 for it."""
    instance = 126
    sim = subprocess.Popen([sys.executable, "-m", "sim", "--protocol", "ardupilot-json", "--instance", str(instance),
                            "--log-dir", str(tmp_path / "logs")], cwd=ROOT, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)

    def said(text: str, timeout: float) -> None:
        out = read_until(sim, text, timeout)
        assert text in out, f"the simulator never said {text!r}: {out[-500:]}"

    def arducopter(run: str) -> subprocess.Popen:
        d = tmp_path / run
        d.mkdir()
        return subprocess.Popen([str(arducopter_bin), "--model", "JSON", "--speedup", "10", "-I", str(instance), "-w",
                                 "--defaults", ",".join(str(p) for p in parm_files()), "--serial0", "tcp:0"],
                                cwd=d, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    aps = []
    try:
        said("sim ready", 30)
        aps.append(arducopter("first"))
        said("sim linked", 30)
        flown_s, deadline = 0.0, time.monotonic() + 30      # fly past 1.5 s of simulated time, however loaded
        states = tmp_path / "logs" / "sim_states.f64"
        while flown_s <= 1.5 and time.monotonic() < deadline:
            time.sleep(0.2)
            if states.exists() and states.stat().st_size:
                rows = load_states(states)
                flown_s = float(rows[-1, 0]) if len(rows) else 0.0
        aps[0].kill()
        aps[0].wait(5)
        aps.append(arducopter("second"))
        said("ArduPilot restarted", 30)
        time.sleep(1.0)
    finally:
        for ap in aps:
            if ap.poll() is None:
                ap.send_signal(signal.SIGINT)
                ap.wait(10)
        sim.send_signal(signal.SIGTERM)
        sim.wait(20)
    summary = json.loads((tmp_path / "logs" / "sim_summary.json").read_text())
    j = summary["json_link"]
    assert j["resets"] == 1 and j["peer_changes"] == 1 and j["malformed"] == 0
    first = load_states(tmp_path / "logs" / "sim_states.reset1.f64")
    second = load_states(tmp_path / "logs" / "sim_states.f64")
    assert first[-1, 0] > 1.0 and second[0, 0] == 0.0 and 0 < second[-1, 0] < first[-1, 0] + 60


def test_the_side_by_side_experiment_flies_the_step_with_arducopter_and_the_smc(arducopter_bin, tmp_path):
    out = run_vs_ardupilot(str(arducopter_bin), scenarios=("step",), controllers=("arducopter", "smc"),
                           instance=127, out_dir=str(tmp_path))
    row = out["scenarios"]["step"]
    for controller in ("arducopter", "smc"):
        r = row[controller]
        assert r["error"] is None and r["disarmed"]
        assert 0 < r["iae_z"] < 40 and r["settling_s"] < 11 and r["overshoot_pct"] < 10 and r["touchdown_mps"] < 1
    assert row["arducopter"]["t_takeoff"] > 40 > row["smc"]["t_takeoff"]        # the EKF's wait, only for ArduCopter
    assert row["arducopter"]["liftoff_s"] > row["smc"]["liftoff_s"]              # ArduCopter's spool and slew
    table = format_vs_ardupilot(out)
    assert "ArduCopter" in table and "SMC" in table and Path(out["plots"][0]).exists()


def test_the_bench_measures_arducopter_on_hexlink_next_to_its_own_physics_and_hexlinks_pair(arducopter_bin):
    rows = measure(str(arducopter_bin), seconds=1.0, instance=130, own=((50.0, None),), on=(50.0,), logs=False,
                   pair=True, warmup_s=0.5)
    assert [r["what"].split(" (")[0] for r in rows] == ["ArduCopter on its own physics", "ArduCopter on hexlink",
                                                        "hexlink's pair"]
    for r in rows:
        assert 1.0 < r["x_real_time"] < 60.0 and all(0.0 < c < 1.5 for c in r["cpu"].values())
    assert set(rows[1]["cpu"]) == {"sim", "arducopter"}
    assert "x real time" in format_rows(rows, 1.0)
