"""The PX4 side of the launcher without PX4 (hexlink/sitl/px4.py): a missing, non-executable or build-less binary is
refused and says where to learn how to build one, options that mean nothing to PX4 are refused before anything
starts, ``--px4-bin`` only goes with ``--firmware px4``, the parameter script PX4's rcS sources, PX4's ports."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hexlink.cli import main
from hexlink.sitl.firmwares import firmware_pair
from hexlink.sitl.launcher import make_pair
from hexlink.sitl.options import PairOptions
from hexlink.sitl.processes import LaunchError
from hexlink.sitl.px4 import Px4Pair, px4_gcs_ports, px4_params_script
from hexlink.testing.px4_peer import rc_params_on_path, read_rc_params
from sim.links.px4 import px4_rotor_params
from sim.params import load_vehicle

ROOT = Path(__file__).resolve().parents[2]


def _build(tmp_path: Path, etc: bool = True) -> Path:
    """A build-like tree whose bin/px4 is executable (never run here)."""
    (tmp_path / "build" / "bin").mkdir(parents=True)
    if etc:
        (tmp_path / "build" / "etc").mkdir()
    px4 = tmp_path / "build" / "bin" / "px4"
    px4.write_text("#!/bin/sh\nexit 9\n")
    px4.chmod(0o755)
    return px4


def _says_where_to_learn_to_build(text: str) -> None:
    assert "\"Building PX4 Software\" guide, on docs.px4.io" in text and "px4_sitl_default" in text, text
    assert "git clone" not in text and "make px4" not in text


def _refused(opts: PairOptions, match: str) -> str:
    """The pair of ``opts`` (on a free instance) refuses to start, having started nothing; the message."""
    pair = make_pair(opts)
    try:
        with pytest.raises(LaunchError, match=match) as got:
            pair.start()
        assert pair.children == {}
    finally:
        pair.stop()
    return str(got.value)


@pytest.mark.parametrize("kw, refused", [
    ({"controller": "pid"}, "--controller"), ({"reference": "z=5"}, "--reference"),
    ({"clock": "realtime"}, "--clock realtime"), ({"rate": 200.0}, "--rate"),
    ({"faults": "loss=0.1"}, "--faults"), ({"gcs_faults": "loss=0.1"}, "--gcs-faults"),
    ({"mission_file": "plans.json"}, "--mission-file"),
])
def test_options_that_mean_nothing_to_px4_are_refused_before_anything_starts(kw, refused, tmp_path):
    _refused(PairOptions.of(instance=None, firmware="px4", px4_bin=str(_build(tmp_path)), **kw),
             "not with --firmware px4: .*" + refused.replace("-", r"\-"))


@pytest.mark.parametrize("px4_bin, says", [
    (None, "needs --px4-bin"),
    ("/nonexistent/px4", "not an executable file"),
    (str(ROOT / "pyproject.toml"), "not an executable file"),          # a file, not executable
    ("no-etc", "the etc/ directory a PX4 SITL build has"),              # a binary with no build around it
])
def test_a_missing_or_unusable_px4_binary_is_refused_and_says_how_to_get_one(px4_bin, says, tmp_path):
    if px4_bin == "no-etc":
        px4_bin = str(_build(tmp_path, etc=False))
    _says_where_to_learn_to_build(_refused(PairOptions.of(instance=None, firmware="px4", px4_bin=px4_bin), says))


def test_hexlink_sitl_without_a_px4_binary_exits_1_and_says_how_to_get_one():
    r = subprocess.run([sys.executable, "-m", "hexlink", "sitl", "--firmware", "px4", "--instance", "auto"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 1 and "needs --px4-bin" in r.stderr, r.stderr
    _says_where_to_learn_to_build(r.stderr)


@pytest.mark.parametrize("firmware", ["hexlink", "ardupilot"])
def test_px4_bin_goes_only_with_firmware_px4(firmware):
    with pytest.raises(ValueError, match="--px4-bin is for --firmware px4"):
        PairOptions.of(firmware=firmware, px4_bin="/bin/true")
    with pytest.raises(ValueError, match="--ardupilot-bin is for --firmware ardupilot"):
        PairOptions.of(instance=None, firmware="px4", ardupilot_bin="/bin/true")


def test_the_command_line_refuses_px4_bin_without_firmware_px4(capsys):
    with pytest.raises(SystemExit) as got:
        main(["sitl", "--px4-bin", "/bin/true", "--instance", "auto"])
    assert got.value.code == 2 and "--px4-bin is for --firmware px4" in capsys.readouterr().err


def test_the_parameter_script_is_the_simulators_geometry_the_six_motors_then_the_users_file(tmp_path):
    vehicle = load_vehicle()
    rotors = vehicle.rotors
    user = tmp_path / "mine.params"
    user.write_text("param set-default MPC_THR_HOVER 0.42\nparam set CA_ROTOR0_KM -0.05\n")
    script = tmp_path / "px4-rc.params"
    script.write_text(px4_params_script(vehicle, user))
    lines = script.read_text().splitlines()
    assert lines[0] == "#!/bin/sh" and lines[2:2 + 21] == px4_rotor_params(rotors)
    p = read_rc_params(script)
    assert p["CA_ROTOR_COUNT"] == 6 and p["MAV_TYPE"] == 13 and p["MPC_THR_HOVER"] == 0.42
    assert p["CA_ROTOR0_KM"] == -0.05                                   # the user's file comes last: it wins
    assert [p[f"PWM_MAIN_FUNC{k}"] for k in range(1, 7)] == [101, 102, 103, 104, 105, 106]
    # the ESC curve, the yaw authority (KM 1: a twentieth of PX4's yaw-rate gains), the IMU rate and the GPS delay
    assert p["THR_MDL_FAC"] == vehicle.esc.thrust_expo and (p["MC_YAWRATE_P"], p["MC_YAWRATE_I"]) == (0.01, 0.005)
    assert (p["IMU_INTEG_RATE"], p["EKF2_GPS_DELAY"], p["EKF2_HGT_REF"]) == (400, 150, 0)
    assert "param set IMU_INTEG_RATE 400" in lines        # set, not set-default: PX4's simulator scripts run later
    later = tmp_path / "later"
    later.mkdir()
    (later / "px4-rc.params").write_text("param set-default CA_ROTOR_COUNT 4\n")
    assert rc_params_on_path(f"{tmp_path / 'none'}:{tmp_path}:{later}") == script          # the first on PATH
    assert rc_params_on_path(f"{later}:{tmp_path}") == later / "px4-rc.params"


def test_px4s_ground_station_ports_are_its_own():
    assert px4_gcs_ports(0) == {"qgc": 14550, "mavsdk": 14540}
    assert px4_gcs_ports(9)["mavsdk"] == 14549 and px4_gcs_ports(40)["mavsdk"] == 14549


def test_a_missing_params_file_is_refused(tmp_path):
    _refused(PairOptions.of(instance=None, firmware="px4", px4_bin=str(_build(tmp_path)),
                            params=str(tmp_path / "nothing.params"), log_dir=str(tmp_path / "logs")),
             "--params .*: no such file")


def test_the_registry_names_the_px4_pair():
    assert firmware_pair("px4") is Px4Pair
