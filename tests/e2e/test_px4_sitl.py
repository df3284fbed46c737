"""`hexlink sitl --firmware px4` end to end: the launcher's PX4 pair (hexlink/sitl/px4.py) with a stand-in for the
px4 binary (a script in tmp that runs ``hexlink.testing.px4_peer`` with the arguments px4 gets, in a build-like tree:
``build/bin/px4`` and ``build/etc``), then a real PX4 if $HEXLINK_PX4 names one.

The stand-in checks what it can of how PX4 would be run: its arguments (``-d -i N -w RUN_DIR BUILD/etc``), the
airframe in its environment, the rotor geometry in ``px4-rc.params`` found on PATH as PX4's rcS finds it; the
simulator checks the rest (the link, lockstep). Every process on 127.0.0.1, every wait bounded.
"""

from __future__ import annotations

import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from hexlink.bench.ardupilot import PX4_ROW, format_rows, measure
from hexlink.sitl.px4 import AIRFRAME, HEXLINK_AIRFRAME, PARAMS_FILE, PX4_ENV, gcs_urls, px4_gcs_ports
from hexlink.testing.px4_peer import read_rc_params
from sim.links.px4 import PX4_ROTORS_FILE
from tests.e2e.conftest import ROOT, read_until, run_cli

WALL_S = 30.0


def stand_in(tmp_path: Path, *peer_args: str) -> Path:
    """``tmp/build/bin/px4``: runs the peer with px4's arguments (and ``peer_args`` first); ``tmp/build/etc``."""
    build = tmp_path / "build"
    (build / "bin").mkdir(parents=True, exist_ok=True)
    airframes = build / "etc" / "init.d-posix" / "airframes"
    airframes.mkdir(parents=True, exist_ok=True)
    (airframes / f"{AIRFRAME}_gazebo-classic_typhoon_h480").write_text("param set-default CA_ROTOR_COUNT 6\n")
    (airframes / f"{AIRFRAME}_gazebo-classic_typhoon_h480.post").write_text("\n")
    (build / "etc" / "init.d-posix" / "rcS").write_text("\n")
    fake = build / "bin" / "px4"
    fake.write_text(f"#!/bin/sh\nPYTHONPATH={shlex.quote(str(ROOT))} exec {shlex.quote(sys.executable)} "
                    f"-m hexlink.testing.px4_peer {' '.join(map(shlex.quote, peer_args))} \"$@\"\n")
    fake.chmod(0o755)
    return fake


def test_the_pair_runs_a_stand_in_px4_as_px4_is_run_in_lockstep_and_leaves_its_logs(start_pair, tmp_path):
    log_dir = tmp_path / "logs"
    pair = start_pair(firmware="px4", px4_bin=str(stand_in(tmp_path, "--hover", "1")), speedup=0.0,
                      log_dir=str(log_dir))
    n = pair.opts.instance
    line = pair.ready_line()
    mavsdk = px4_gcs_ports(n)["mavsdk"]
    assert f"instance {n} (system {n + 1})" in line and f"127.0.0.1:{4560 + n} (TCP) <-> PX4" in line, line
    assert f"airframe {HEXLINK_AIRFRAME}: {AIRFRAME} with the vehicle's rotors" in line, line
    assert f"MAVSDK udp 127.0.0.1:{mavsdk}" in line and ":14550" in line, line
    fc, sim = pair.children["fc"], pair.children["sim"]
    run_dir = (log_dir / "px4").resolve()
    argv = [a.decode() for a in Path(f"/proc/{fc.proc.pid}/cmdline").read_bytes().split(b"\0") if a]
    assert argv[-6:] == ["-d", "-i", str(n), "-w", str(run_dir), str(run_dir / "romfs")], argv
    env = dict(e.split("=", 1) for e in Path(f"/proc/{fc.proc.pid}/environ").read_text().split("\0") if "=" in e)
    assert env["PX4_SYS_AUTOSTART"] == str(HEXLINK_AIRFRAME) and env["PATH"].split(os.pathsep)[0] == str(run_dir)
    # the ROMFS PX4 runs is the build's, with hexlink's airframe beside PX4's: the base airframe, then the vehicle
    base = f"${{R}}etc/init.d-posix/airframes/{AIRFRAME}_gazebo-classic_typhoon_h480"
    assert fc.wait_for(f"airframe {HEXLINK_AIRFRAME}_hexlink_hexa: CA_ROTOR_COUNT 6, IMU_INTEG_RATE 400, sources "
                       f"{base}", WALL_S), list(fc.lines)
    romfs = run_dir / "romfs" / "init.d-posix"
    assert (romfs / "rcS").resolve() == (tmp_path / "build" / "etc" / "init.d-posix" / "rcS").resolve()
    assert (romfs / "airframes" / f"{HEXLINK_AIRFRAME}_hexlink_hexa.post").exists()
    assert fc.wait_for(f"{PARAMS_FILE} from PATH: CA_ROTOR_COUNT 6, MAV_TYPE 13, 6 motor outputs; airframe "
                       f"{HEXLINK_AIRFRAME}", WALL_S), list(fc.lines)
    assert fc.wait_for("px4_peer: 1 s", WALL_S), list(fc.lines)
    assert pair.poll_dead() is None
    pair.stop()
    assert fc.proc.returncode == 0 and sim.proc.returncode == 0, (fc.describe_exit(), sim.describe_exit())
    assert any("px4_peer done" in x and "(signal SIGINT)" in x for x in fc.lines)      # PX4's stop: SIGINT
    flight = pair.flight()
    s = flight.summary
    assert s["firmware"] == "px4" and s["fc"]["airframe"] == HEXLINK_AIRFRAME and s["fc"]["run_dir"] == str(run_dir)
    assert s["fc"]["motor_map"].startswith("HEXA PLUS") and "exited with code 0" in s["fc"]["exit"]
    link = s["sim"]
    assert link["protocol"] == "px4" and link["lockstep"] and link["connections"] == 1
    assert link["answers"] >= 400 and link["waits_timed_out"] == 0 and link["rejected_answers"] == 0
    assert flight.states is not None and flight.states[:, 3].max() > 0.2           # the stand-in's hover lifted it
    # the geometry PX4 is given is the simulator's own file, line for line, and the six motor outputs
    sim_lines = (log_dir / PX4_ROTORS_FILE).read_text().splitlines()
    given = (run_dir / PARAMS_FILE).read_text().splitlines()
    assert sim_lines and given[2:2 + len(sim_lines)] == sim_lines
    p = read_rc_params(run_dir / PARAMS_FILE)
    assert [p[f"PWM_MAIN_FUNC{k}"] for k in range(1, 7)] == [101, 102, 103, 104, 105, 106]
    assert (log_dir / "flight.json").exists() and (log_dir / "sim_summary.json").exists()


def test_hexlink_sitl_stops_the_simulator_and_says_why_when_px4_dies(tmp_path, free_instance):
    n = free_instance()
    proc = run_cli(["sitl", "--firmware", "px4", "--px4-bin", str(stand_in(tmp_path)), "--instance", str(n),
                    "--speedup", "0", "--quiet"])
    try:
        out = read_until(proc, "hexlink sitl ready", WALL_S)
        assert "hexlink sitl ready" in out, (out, proc.poll())
        words = out.split()
        pids = {"sim": int(words[words.index("sim", words.index("pids")) + 1]),
                "fc": int(words[words.index("fc", words.index("pids")) + 1].rstrip(";"))}
        os.kill(pids["fc"], signal.SIGKILL)
        rc = proc.wait(WALL_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    err = proc.stderr.read()
    assert rc == 1, err
    assert f"the PX4 (pid {pids['fc']}) was killed by SIGKILL" in err and "stopping the other process" in err, err
    assert _gone(pids["sim"]), "the simulator outlived the launcher"


def _gone(pid: int, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_the_bench_measures_px4_on_hexlink_with_the_stand_in_as_px4(tmp_path, free_instance):
    """The bench's PX4 row, the stand-in sending its clock to the MAVSDK port as PX4 does (``--telemetry``)."""
    rows = measure(None, seconds=0.5, instance=free_instance(), own=(), on=(), logs=False, pair=False,
                   warmup_s=0.2, px4_bin=str(stand_in(tmp_path, "--hover", "1", "--telemetry")))
    (row,) = rows
    assert row["what"] == PX4_ROW and row["speedup"] == 0.0 and set(row["cpu"]) == {"sim", "px4"}
    assert row["x_real_time"] > 0.1 and row["sim_s"] > 0.0, row
    assert PX4_ROW in format_rows(rows, 0.5)


# --- a real PX4 ---------------------------------------------------------------------------------------------------

@pytest.fixture(scope="session")
def px4_bin() -> Path:
    given = os.environ.get(PX4_ENV)
    path = Path(given).expanduser() if given else None
    if path is None or not (path.is_file() and os.access(path, os.X_OK)):
        pytest.skip(f"no PX4 SITL binary: set {PX4_ENV}=/path/to/build/px4_sitl_default/bin/px4 (PX4's \"Building "
                    f"PX4 Software\" guide, on docs.px4.io, says how to get one; docs/px4.md)")
    return path


@pytest.mark.slow
def test_a_real_px4_arms_takes_off_and_hovers_on_hexlink_physics(start_pair, px4_bin):
    """PX4 over pymavlink on its MAVSDK port: arm, NAV_TAKEOFF (MIS_TAKEOFF_ALT), then the true height from the
    simulator's state log. Runs only with $HEXLINK_PX4 (PX4 binds all interfaces: run it in a network namespace)."""
    pair = start_pair(firmware="px4", px4_bin=str(px4_bin), speedup=1.0)
    n = pair.opts.instance
    conn = mavutil.mavlink_connection(gcs_urls(n)["mavsdk"], source_system=245)
    try:
        hb = conn.wait_heartbeat(timeout=60)
        assert hb is not None and hb.get_srcSystem() == n + 1
        end = time.monotonic() + 120.0
        armed = False
        while not armed and time.monotonic() < end:          # PX4 refuses to arm until its EKF has a position
            conn.mav.command_long_send(n + 1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0,
                                       0, 0)
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
            armed = bool(m and m.get_srcSystem() == n + 1 and m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        assert armed, "PX4 did not arm within 120 s"
        conn.mav.command_long_send(n + 1, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, float("nan"),
                                   float("nan"), float("nan"), float("nan"))
        t0 = time.monotonic()
        while time.monotonic() - t0 < 30.0:
            conn.recv_match(blocking=True, timeout=0.5)
    finally:
        conn.close()
        pair.stop()
    flight = pair.flight()
    z = flight.states[:, 3]
    assert z.max() > 1.0, "PX4 did not lift the vehicle"
    assert abs(z[-len(z) // 10:].mean() - z.max()) < 0.5 * z.max(), "PX4 did not hold a height"


def test_the_stand_in_refuses_a_romfs_that_is_not_a_directory(tmp_path):
    r = subprocess.run([str(stand_in(tmp_path)), "-d", "-i", "0", str(tmp_path / "nowhere")], capture_output=True,
                       text=True, timeout=WALL_S)
    assert r.returncode == 1 and "no ROMFS directory" in r.stderr
