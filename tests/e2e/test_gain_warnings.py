"""Gain sanity over real MAVLink against the real lockstep pair: a PARAM_SET that makes the roll SMC break its
sampled-control limit at 400 Hz is accepted with a STATUSTEXT WARNING; MAV_CMD_RUN_PREARM_CHECKS and arming
repeat it as a pre-arm warning and arming still succeeds; `hexlink param set` (the command line, in a
subprocess) prints the same warning; with the paper preset the warnings are there from the start. Instances 82
and 83; every wait bounded."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.gains import SmcAxis, load_preset
from firmware_model.control.sampling_limits import smc_limit
from hexlink.gcs.client import Vehicle
from tests.e2e.conftest import ROOT

pytestmark = pytest.mark.slow

AIRFRAME = load_fc_airframe()
ROLL = load_preset("default").smc.roll


def _expected(delta: float) -> str:
    """The vehicle's warning for SMC_RLL_DELTA = delta (sent as a float32, as PARAM_SET carries it)."""
    gains = SmcAxis(ROLL.lam, ROLL.k_d, float(np.float32(delta)))
    return smc_limit("roll", gains, AIRFRAME, 400.0).message()


def _collect_statustexts(v: Vehicle) -> list[tuple[int, str]]:
    got: list[tuple[int, str]] = []

    def hook(_conn, msg) -> None:
        if msg.get_type() == "STATUSTEXT":
            got.append((msg.severity, msg.text))

    v.conn.message_hooks.append(hook)
    return got


def _said(v: Vehicle, got: list, text: str, timeout: float = 5.0) -> int:
    """The severity of the first STATUSTEXT containing ``text`` (waited for, bounded)."""
    return v.wait(lambda v: next((sev for sev, t in got if text in t), None), timeout, repr(text))


def _hexlink(*args: str, instance: int) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hexlink", *args, "--instance", str(instance)], capture_output=True,
                          text=True, timeout=60, cwd=ROOT)


def test_a_gain_beyond_the_limit_warns_on_write_and_before_arming_and_arming_succeeds(start_pair, ground_station):
    n = start_pair(speedup=2.0).opts.instance
    v = ground_station(n)
    got = _collect_statustexts(v)
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 20, "pre-arm ok")
    system = v.target_system

    # the write: accepted (the echo carries the new value) with a WARNING saying which limit and by how much
    warning = _expected(0.01)
    assert warning == "SMC roll (a/delta)h=20.8>=2 @400Hz, needs 4167Hz"
    v.latest.pop("PARAM_VALUE", None)
    v.conn.mav.param_set_send(system, 1, b"SMC_RLL_DELTA", 0.01, m.MAV_PARAM_TYPE_REAL32)
    echo = v.wait(lambda v: v.latest.get("PARAM_VALUE"), 5.0, "the PARAM_VALUE echo")
    assert echo.param_id == "SMC_RLL_DELTA" and echo.param_value == pytest.approx(0.01)
    assert _said(v, got, warning) == m.MAV_SEVERITY_WARNING
    v.pump(0.3)
    assert not any("refused" in t for _, t in got)

    # a ground station asks for the pre-arm checks: the warning, ACCEPTED, still disarmed
    prearm = "PreArm warn: SMC roll (a/delta)h=20.8>=2 @400Hz"
    got.clear()
    assert v.command(m.MAV_CMD_RUN_PREARM_CHECKS) == m.MAV_RESULT_ACCEPTED
    assert _said(v, got, prearm) == m.MAV_SEVERITY_WARNING
    assert not v.armed and v.prearm_ok                    # a warning is not a failed check

    # arming: the same warning, and the vehicle arms
    got.clear()
    assert v.arm() == m.MAV_RESULT_ACCEPTED and v.armed
    _said(v, got, "Arming motors")
    texts = [t for _, t in got]
    assert prearm in texts and texts.index(prearm) < texts.index("Arming motors")
    assert v.command(m.MAV_CMD_RUN_PREARM_CHECKS) == m.MAV_RESULT_TEMPORARILY_REJECTED
    assert v.disarm() == m.MAV_RESULT_ACCEPTED
    v.close()

    # `hexlink param set` prints the vehicle's warning; a value within the limit prints none
    r = _hexlink("param", "set", "SMC_RLL_DELTA", "0.02", instance=n)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["SMC_RLL_DELTA 0.02", f"warning: {_expected(0.02)}"]
    r = _hexlink("param", "set", "SMC_RLL_DELTA", "1", instance=n)
    assert r.returncode == 0 and r.stdout.splitlines() == ["SMC_RLL_DELTA 1"], r.stdout


def test_the_paper_gains_warn_before_arming_at_400hz(start_pair, ground_station):
    pair = start_pair(speedup=2.0, preset="paper")
    v = ground_station(pair.opts.instance)
    got = _collect_statustexts(v)
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 20, "pre-arm ok")
    assert v.arm() == m.MAV_RESULT_ACCEPTED and v.armed
    for axis in ("roll", "pitch"):
        assert _said(v, got, f"PreArm warn: SMC {axis} (a/delta)h=5.21>=2 @400Hz") == m.MAV_SEVERITY_WARNING
    assert not any("SMC yaw" in t or "SMC z" in t for _, t in got)     # (a/delta)h 1.45 and 0.33: within
    assert v.disarm() == m.MAV_RESULT_ACCEPTED
