"""hexlink's parameters with ArduCopter's names default to ArduCopter's values as a real ArduCopter SITL has them
(ArduCopter 4.5's firmware defaults and its SITL parameter files: FRAME_CLASS 2 for the hexa, BATT_MONITOR 4,
FS_THR_ENABLE 1), except those docs/autopilot.md lists, each with its reason, under "Where the defaults differ
from ArduCopter's"."""

from __future__ import annotations

import re
from pathlib import Path

from firmware_model.control.gains import load_preset
from firmware_model.params import parameter_table
from firmware_model.settings import load_flight_settings

DOC = Path(__file__).resolve().parents[2] / "docs" / "autopilot.md"
ARDUCOPTER = {
    "SYSID_THISMAV": 1, "FRAME_CLASS": 2, "FRAME_TYPE": 1, "ARMING_CHECK": 1,
    "WPNAV_SPEED_UP": 250, "WPNAV_SPEED_DN": 150, "LAND_SPEED": 50, "PILOT_ACCEL_Z": 250, "WPNAV_SPEED": 1000,
    "RTL_ALT": 1500, "PILOT_TKOFF_ALT": 0, "DISARM_DELAY": 10, "ANGLE_MAX": 3000, "MOT_SPIN_ARM": 0.1,
    "FS_GCS_ENABLE": 0, "FS_GCS_TIMEOUT": 5, "FS_CRASH_CHECK": 1, "FS_THR_ENABLE": 1, "RC_OVERRIDE_TIME": 3,
    "RC_FS_TIMEOUT": 1, "PILOT_SPEED_UP": 250, "PILOT_SPEED_DN": 0, "THR_DZ": 100, "LOIT_SPEED": 1250,
    "PILOT_Y_RATE": 202.5,
    "BATT_MONITOR": 4, "BATT_CAPACITY": 3300, "BATT_LOW_VOLT": 10.5, "BATT_LOW_MAH": 0, "BATT_CRT_VOLT": 0,
    "BATT_CRT_MAH": 0, "BATT_FS_LOW_ACT": 0, "BATT_FS_CRT_ACT": 0, "BATT_LOW_TIMER": 10,
    "WPNAV_RADIUS": 200, "CIRCLE_RADIUS": 1000, "CIRCLE_RATE": 20, "AUTO_OPTIONS": 0, "MIS_RESTART": 0,
    "FENCE_ENABLE": 0, "FENCE_TYPE": 7, "FENCE_ACTION": 1, "FENCE_ALT_MAX": 100, "FENCE_RADIUS": 300,
    "FENCE_MARGIN": 2, "FENCE_ALT_MIN": -10, "RALLY_LIMIT_KM": 0.3, "RALLY_INCL_HOME": 1, "WP_YAW_BEHAVIOR": 2,
    # the estimator's: EKF3's Copter defaults and the EKF failsafe's
    "FS_EKF_ACTION": 1, "FS_EKF_THRESH": 0.8, "EK3_GYRO_P_NSE": 0.015, "EK3_ACC_P_NSE": 0.35,
    "EK3_GBIAS_P_NSE": 0.001, "EK3_ABIAS_P_NSE": 0.02, "EK3_VELNE_M_NSE": 0.3, "EK3_VELD_M_NSE": 0.5,
    "EK3_POSNE_M_NSE": 0.5, "EK3_ALT_M_NSE": 2.0, "EK3_MAG_M_NSE": 0.05, "EK3_VEL_I_GATE": 500,
    "EK3_POS_I_GATE": 500, "EK3_HGT_I_GATE": 500, "EK3_MAG_I_GATE": 300, "EK3_GLITCH_RAD": 25,
    "EK3_CHECK_SCALE": 100, "COMPASS_DEC": 0,
}


def _defaults() -> dict[str, float]:
    preset = load_preset("default")
    return {d.name: d.default for d in parameter_table(preset.smc, preset.pid, load_flight_settings(), "smc", 400.0, 1)}


def _documented() -> dict[str, tuple[str, str]]:
    """The doc's table: name -> (hexlink's default, ArduCopter's default) as written."""
    text = DOC.read_text()
    block = text[text.index("<!-- arducopter-defaults:begin -->"):text.index("<!-- arducopter-defaults:end -->")]
    return {m[1]: (m[2], m[3]) for m in re.finditer(r"^\| `(\w+)` \| ([^|]+?) \| ([^|]+?) \|", block, re.M)}


def test_every_arducopter_named_parameter_is_known_here():
    own = {name for name in _defaults() if not name.startswith(("HX_", "SMC_", "PID_"))}
    assert own == set(ARDUCOPTER), own ^ set(ARDUCOPTER)


def test_the_defaults_are_arducopters_except_the_documented_differences():
    ours = _defaults()
    differ = {name for name, value in ARDUCOPTER.items() if ours[name] != value}
    documented = _documented()
    assert differ == set(documented), f"undocumented: {differ - set(documented)}; " \
                                      f"documented but equal: {set(documented) - differ}"
    for name, (here, there) in documented.items():
        assert float(here) == ours[name] and float(there) == ARDUCOPTER[name], name
