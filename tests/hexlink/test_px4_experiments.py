"""PX4 in `hexlink experiment vs-ardupilot` and `hexlink bench ardupilot` without PX4: the options, the "not given"
path that leaves the output as it was, PX4's flight settings and modes, a scenario PX4 sits out."""

from __future__ import annotations

from pathlib import Path

import pytest

from hexlink.cli import build_parser, main
from hexlink.experiments.vs_ardupilot import (
    CONTROLLERS,
    DEFAULT_CONTROLLERS,
    EVENT_AT,
    Run,
    fly_run,
    format_vs_ardupilot,
    px4_mode,
    px4_params,
)


@pytest.fixture
def no_binaries(monkeypatch):
    monkeypatch.delenv("HEXLINK_PX4", raising=False)
    monkeypatch.delenv("HEXLINK_ARDUCOPTER", raising=False)


def test_both_commands_take_px4_bin():
    p = build_parser()
    assert p.parse_args(["bench", "ardupilot", "--px4-bin", "/x/px4"]).px4_bin == "/x/px4"
    args = p.parse_args(["experiment", "vs-ardupilot", "--px4-bin", "/x/px4"])
    assert args.px4_bin == "/x/px4" and args.controllers is None


def test_without_px4_the_experiment_says_so_and_flies_what_it_did(no_binaries, tmp_path, capsys):
    assert DEFAULT_CONTROLLERS == ("arducopter", "smc", "pid") and "px4" in CONTROLLERS
    assert main(["experiment", "vs-ardupilot", "--scenarios", "step", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "PX4 was not given (--px4-bin PATH or $HEXLINK_PX4): no PX4 flights" in err
    assert "the arducopter runs need --ardupilot-bin" in err and "px4 runs" not in err     # the default: no px4


def test_px4_in_the_controllers_without_a_binary_is_refused(no_binaries, tmp_path, capsys):
    assert main(["experiment", "vs-ardupilot", "--controllers", "smc,px4", "--scenarios", "step",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "the px4 runs need --px4-bin PATH" in err and '"Building PX4 Software" guide' in err


def test_without_binaries_the_bench_says_what_it_needs(no_binaries, capsys):
    assert main(["bench", "ardupilot", "--px4-bin", "/x/px4"]) == 2         # ArduCopter's rows are the bench
    assert "needs --ardupilot-bin" in capsys.readouterr().err


def test_px4_flies_hexlinks_flight_settings_in_its_own_parameter_names():
    p = px4_params()
    assert (p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"], p["MPC_LAND_SPEED"]) == (1.5, 1.0, 0.5)
    assert (p["MIS_TAKEOFF_ALT"], p["NAV_DLL_ACT"], p["COM_DL_LOSS_T"]) == (5.0, 3, 5.0)
    assert Run("loss", "px4", 0, Path(".")).kind == "px4" and Run("loss", "px4", 0, Path(".")).event_at == \
        EVENT_AT["px4"]


def test_px4s_modes_are_read_from_its_custom_mode():
    assert px4_mode((4 << 16) | (6 << 24)) == "AUTO.LAND" and px4_mode((4 << 16) | (3 << 24)) == "AUTO.LOITER"
    assert px4_mode(3 << 16) == "3.0"


def test_px4_sits_out_the_gcs_faults_scenario_and_the_table_says_why(tmp_path):
    res = fly_run(Run("gcs-faults", "px4", 0, tmp_path / "run"), None, px4_bin="/never/run")
    assert res["skipped"].startswith("PX4 opens its own ground-station ports") and not res.get("error")
    assert not (tmp_path / "run").exists()                                    # nothing was started
    text = format_vs_ardupilot({"scenarios": {"gcs-faults": {"px4": res, "smc": {"iae_z": 1.0}}}})
    assert "PX4        skipped: PX4 opens its own" in text and "SMC" in text
