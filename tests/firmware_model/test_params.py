"""The flight controller's MAVLink parameters (firmware_model.params) and flight settings (firmware_model.settings):
the table, validated sets, .parm files and the way back to typed gains and settings."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model.control.gains import PidGains, SmcGains, load_preset
from firmware_model.params import (
    AXIS_CODES,
    CONTROLLERS,
    FLIGHT_PARAMS,
    ParamDef,
    ParamError,
    ParamStore,
    controller_kind,
    gains_from,
    parameter_table,
    settings_from,
)
from firmware_model.settings import FlightSettings, flight_settings_path, load_flight_settings
from hexlink.link.config import ConfigError

PRESET = load_preset("default")
SETTINGS = load_flight_settings()


def make_store(controller: str = "smc", preset: str = "default", system_id: int = 1, path=None) -> ParamStore:
    pre = load_preset(preset)
    return ParamStore(parameter_table(pre.smc, pre.pid, SETTINGS, controller, 400.0, system_id), path)


def writable_names(store: ParamStore) -> list[str]:
    return [n for n in store.names if not store.defs[n].read_only]


# --- the table -------------------------------------------------------------------------------------------

def test_names_are_unique_and_fit_mavlink():
    store = make_store()
    assert len(store.names) == len(set(store.names)) == len(store) == len(store.defs)
    assert all(0 < len(n) <= 16 for n in store.names)
    assert all(n == n.upper() and n.isascii() for n in store.names)


def test_name_longer_than_16_characters_is_refused():
    with pytest.raises(ValueError, match="16"):
        ParamDef("A" * 17, 0.0, 0.0, 1.0, "", "too long")
    ParamDef("A" * 16, 0.0, 0.0, 1.0, "", "just fits")


def test_index_follows_table_order():
    store = make_store()
    assert [store.index(n) for n in store.names] == list(range(len(store)))
    assert store.names[0] == "SYSID_THISMAV"


@pytest.mark.parametrize("preset", ["default", "paper"])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_default_is_in_range_and_passes_its_own_check(preset, controller):
    store = make_store(controller, preset)
    for name, d in store.defs.items():
        assert d.lo <= d.default <= d.hi, name
        assert store.check(name, d.default) == store.get(name), name
        if d.integer:
            assert store.get(name) == round(store.get(name)), name


@pytest.mark.parametrize("preset", ["default", "paper"])
def test_gain_defaults_mirror_the_preset(preset):
    pre = load_preset(preset)
    store = make_store("smc", preset)
    for axis, code in AXIS_CODES:
        s, p = pre.smc.axis(axis), pre.pid.axis(axis)
        assert store.get(f"SMC_{code}_LAMBDA") == s.lam
        assert store.get(f"SMC_{code}_KD") == s.k_d
        assert store.get(f"SMC_{code}_DELTA") == s.delta
        assert store.get(f"PID_{code}_KP") == p.kp
        assert store.get(f"PID_{code}_KI") == p.ki
        assert store.get(f"PID_{code}_KD") == p.kd
        assert store.get(f"PID_{code}_N") == p.n
    assert store.get("HX_PID_FF") == float(pre.pid.hover_feedforward)
    assert store.get("HX_PID_AW") == float(pre.pid.anti_windup)


def test_flight_defaults_mirror_the_settings_in_ardupilot_units():
    store = make_store()
    for name, field_name, scale, units, *_ in FLIGHT_PARAMS:
        assert store.get(name) == pytest.approx(getattr(SETTINGS, field_name) * scale, rel=1e-12), name
        assert store.defs[name].units == units
    # the shipped flight.toml, spelled out in cm, cm/s and centidegrees
    assert store.get("WPNAV_SPEED_UP") == 150          # 1.5 m/s
    assert store.get("WPNAV_SPEED_DN") == 100
    assert store.get("LAND_SPEED") == 50                # 0.5 m/s
    assert store.get("WPNAV_SPEED") == 300
    assert store.get("RTL_ALT") == 1500                 # 15 m
    assert store.get("ANGLE_MAX") == 2000               # 20 deg
    assert store.get("DISARM_DELAY") == 10
    assert store.get("HX_SIM_TIMEOUT") == 0.5
    assert store.get("HX_BLEND_S") == 0.5
    assert store.defs["RTL_ALT"].units == "cm"
    assert store.defs["LAND_SPEED"].units == "cm/s"
    assert store.defs["ANGLE_MAX"].units == "cdeg"


def test_identity_parameters():
    store = make_store("pid", system_id=7)
    assert store.get("SYSID_THISMAV") == 7
    assert store.get("FRAME_CLASS") == 2 and store.get("FRAME_TYPE") == 1
    assert store.get("HX_RATE_HZ") == 400
    assert store.get("HX_CTRL") == 1
    assert store.get("ARMING_CHECK") == 1
    for name in ("SYSID_THISMAV", "FRAME_CLASS", "FRAME_TYPE"):
        assert store.defs[name].read_only and store.defs[name].integer


# --- set -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name, value", [
    ("SMC_Z_LAMBDA", math.nan),
    ("SMC_Z_LAMBDA", math.inf),
    ("SMC_Z_LAMBDA", -math.inf),
    ("SMC_Z_LAMBDA", 0.0),              # below 0.01
    ("SMC_Z_LAMBDA", -1.0),
    ("SMC_Z_LAMBDA", 1000.5),           # above 1000
    ("LAND_SPEED", 5),                  # below 10 cm/s
    ("LAND_SPEED", 201),
    ("MOT_SPIN_ARM", 0.31),
    ("HX_CTRL", 2),
    ("HX_CTRL", 1.6),                   # rounds to 2
    ("HX_CTRL", -0.6),                  # rounds to -1
    ("ARMING_CHECK", math.nan),
    ("SYSID_THISMAV", 2),               # read-only
    ("FRAME_CLASS", 3),
    ("NO_SUCH_PARAM", 1.0),
    ("SMC_Z_LAMBDA", "2.0"),            # not a number
    ("SMC_Z_LAMBDA", None),
])
def test_set_refuses_and_keeps_the_old_value(name, value):
    store = make_store()
    before = dict(store.values)
    calls = []
    store.listeners.append(lambda n, v: calls.append((n, v)))
    with pytest.raises(ParamError):
        store.set(name, value)
    with pytest.raises(ParamError):
        store.check(name, value)
    assert store.values == before
    assert calls == []


def test_refusal_messages_say_why():
    store = make_store()
    with pytest.raises(ParamError, match="not a finite number"):
        store.set("RTL_ALT", math.nan)
    with pytest.raises(ParamError, match=r"out of range \[10, 200\] cm/s"):
        store.set("LAND_SPEED", 500)
    with pytest.raises(ParamError, match="read-only"):
        store.set("SYSID_THISMAV", 9)
    with pytest.raises(ParamError, match="no parameter"):
        store.set("BOGUS", 1)


def test_read_only_accepts_its_own_value():
    store = make_store(system_id=3)
    assert store.set("SYSID_THISMAV", 3) == 3.0


def test_set_stores_a_float_and_tells_the_listeners():
    store = make_store()
    calls = []
    store.listeners.append(lambda n, v: calls.append((n, v)))
    assert store.set("RTL_ALT", 800) == 800.0
    assert store.get("RTL_ALT") == 800.0 and isinstance(store.get("RTL_ALT"), float)
    assert store.set("SMC_Z_KD", 12.25) == 12.25
    assert calls == [("RTL_ALT", 800.0), ("SMC_Z_KD", 12.25)]
    assert store.set("HX_BLEND_S", 0) == 0.0          # the bounds are inclusive
    assert store.set("HX_BLEND_S", 5) == 5.0


@pytest.mark.parametrize("value, stored", [(0.4, 0.0), (0.6, 1.0), (1.4, 1.0), (True, 1.0), (-0.4, 0.0)])
def test_integer_parameters_are_rounded(value, stored):
    store = make_store()
    assert store.set("HX_CTRL", value) == stored
    assert store.get("HX_CTRL") == stored
    assert isinstance(store.get("HX_CTRL"), float)


def test_a_listener_refusal_restores_the_old_value():
    store = make_store()

    def refuse(name, value):
        raise ValueError("the controller refuses")

    store.listeners.append(refuse)
    with pytest.raises(ValueError, match="refuses"):
        store.set("SMC_Z_KD", 30.0)
    assert store.get("SMC_Z_KD") == PRESET.smc.z.k_d


def test_set_saves_when_the_store_has_a_file(tmp_path):
    path = tmp_path / "sub" / "fc.parm"
    store = make_store(path=path)
    store.set("RTL_ALT", 900, save=False)
    assert not path.exists()
    store.set("LAND_SPEED", 75)
    text = path.read_text()
    assert "LAND_SPEED       75\n" in text and "RTL_ALT          900\n" in text
    with pytest.raises(ParamError):
        store.set("LAND_SPEED", 1e6)
    assert "LAND_SPEED       75\n" in path.read_text()


# --- files -----------------------------------------------------------------------------------------------

def test_save_writes_name_value_lines_in_order_atomically(tmp_path):
    store = make_store()
    store.set("SMC_Z_DELTA", 0.1234567890123)
    path = tmp_path / "deep" / "dir" / "fc.parm"
    path.parent.mkdir(parents=True)
    path.write_text("old contents\n")
    store.save(path)
    lines = path.read_text().splitlines()
    assert len(lines) == len(store)
    for line, name in zip(lines, store.names):
        parts = line.split()
        assert parts[0] == name and len(parts) == 2
        assert float(parts[1]) == store.get(name)
    assert "SMC_Z_DELTA      0.1234567890123" in lines
    assert "HX_CTRL          0" in lines                    # whole numbers without ".0"
    assert sorted(p.name for p in path.parent.iterdir()) == ["fc.parm"]   # no .tmp left


def test_save_creates_missing_directories(tmp_path):
    path = tmp_path / "a" / "b" / "fc.parm"
    make_store().save(path)
    assert path.is_file()
    assert not list(path.parent.glob("*.tmp"))


def test_load_reads_comments_blank_lines_commas_and_warns_on_unknown(tmp_path):
    path = tmp_path / "in.parm"
    path.write_text(
        "# a MAVProxy-style file\n"
        "\n"
        "RTL_ALT 800   # trailing comment\n"
        "LAND_SPEED,120\n"
        "   SMC_Z_KD\t25.5\n"
        "NOT_A_PARAM 3\n"
        "HX_CTRL 1.0 9   # extra columns are ignored\n"
        "SYSID_THISMAV 42\n"                           # read-only: skipped, not an error
    )
    store = make_store()
    warnings = store.load(path)
    assert warnings == [f"{path}:6: unknown parameter NOT_A_PARAM skipped"]
    assert store.get("RTL_ALT") == 800
    assert store.get("LAND_SPEED") == 120
    assert store.get("SMC_Z_KD") == 25.5
    assert store.get("HX_CTRL") == 1
    assert store.get("SYSID_THISMAV") == 1
    assert controller_kind(store) == "pid"


@pytest.mark.parametrize("line, why", [
    ("LAND_SPEED abc", "is not a number"),
    ("LAND_SPEED 5000", "out of range"),
    ("LAND_SPEED nan", "not a finite number"),
    ("LAND_SPEED inf", "not a finite number"),
    ("LAND_SPEED", "expected NAME VALUE"),
])
def test_load_names_the_file_and_line_of_a_bad_value(tmp_path, line, why):
    path = tmp_path / "bad.parm"
    path.write_text(f"# header\nRTL_ALT 700\n{line}\n")
    store = make_store()
    with pytest.raises(ParamError, match=why) as info:
        store.load(path)
    assert str(info.value).startswith(f"{path}:3:")
    assert store.get("LAND_SPEED") == 50                # the bad line changed nothing


def test_load_of_empty_file_changes_nothing(tmp_path):
    path = tmp_path / "empty.parm"
    path.write_text("\n# nothing\n\n")
    store = make_store()
    before = dict(store.values)
    assert store.load(path) == []
    assert store.values == before


def test_load_does_not_write_the_store_file(tmp_path):
    own = tmp_path / "own.parm"
    src = tmp_path / "src.parm"
    src.write_text("RTL_ALT 1234\n")
    store = make_store(path=own)
    store.load(src)
    assert store.get("RTL_ALT") == 1234
    assert not own.exists()


def _changed_store() -> ParamStore:
    store = make_store()
    store.set("SMC_Z_LAMBDA", 1.0 / 3.0)
    store.set("SMC_RLL_DELTA", 1e-4)
    store.set("PID_PIT_KP", 2.35)
    store.set("PID_YAW_N", 123.456789012345)
    store.set("HX_CTRL", 1)
    store.set("HX_PID_FF", 0)
    store.set("RTL_ALT", 812.5)
    store.set("MOT_SPIN_ARM", 0.123456789)
    store.set("HX_SIM_TIMEOUT", 0.05)
    store.set("ARMING_CHECK", 0)
    store.set("PILOT_TKOFF_ALT", 99999.99)
    return store


def test_save_then_load_into_a_fresh_store_reproduces_every_value(tmp_path):
    store = _changed_store()
    path = tmp_path / "rt.parm"
    store.save(path)
    fresh = make_store()
    assert fresh.values != store.values
    assert fresh.load(path) == []
    assert fresh.values == store.values
    for name in store.names:                              # exactly, bit for bit
        assert fresh.get(name).hex() == store.get(name).hex(), name
    assert gains_from(fresh, PRESET.smc, PRESET.pid) == gains_from(store, PRESET.smc, PRESET.pid)
    assert settings_from(fresh) == settings_from(store)


@settings(derandomize=True, max_examples=60, deadline=None)
@given(data=st.data())
def test_save_load_round_trip_property(data, tmp_path_factory):
    store = make_store()
    names = writable_names(store)
    chosen = data.draw(st.lists(st.sampled_from(names), min_size=1, max_size=8, unique=True))
    for name in chosen:
        d = store.defs[name]
        value = data.draw(st.floats(min_value=d.lo, max_value=d.hi, allow_nan=False, allow_infinity=False))
        store.set(name, value, save=False)
    path = tmp_path_factory.mktemp("rt") / "p.parm"
    store.save(path)
    fresh = make_store()
    fresh.load(path)
    assert fresh.values == store.values


# --- back to typed configuration -------------------------------------------------------------------------

@pytest.mark.parametrize("preset", ["default", "paper"])
def test_gains_from_defaults_is_the_preset(preset):
    pre = load_preset(preset)
    smc, pid = gains_from(make_store("smc", preset), pre.smc, pre.pid)
    assert isinstance(smc, SmcGains) and isinstance(pid, PidGains)
    assert smc == pre.smc
    assert pid == pre.pid


def test_gains_from_follows_the_store_and_keeps_the_output_limits():
    store = make_store()
    store.set("SMC_RLL_KD", 7.5)
    store.set("SMC_YAW_LAMBDA", 4.0)
    store.set("PID_Z_KI", 3.25)
    store.set("PID_PIT_N", 50)
    store.set("HX_PID_FF", 0)
    store.set("HX_PID_AW", 0)
    smc, pid = gains_from(store, PRESET.smc, PRESET.pid)
    assert smc.roll.k_d == 7.5 and smc.yaw.lam == 4.0
    assert smc.z == PRESET.smc.z and smc.pitch == PRESET.smc.pitch
    assert pid.z.ki == 3.25 and pid.pitch.n == 50
    assert pid.z.output_min == PRESET.pid.z.output_min and pid.z.output_max == PRESET.pid.z.output_max
    assert pid.roll == PRESET.pid.roll
    assert pid.hover_feedforward is False and pid.anti_windup is False


def test_settings_from_defaults_is_the_settings_file():
    assert settings_from(make_store()) == SETTINGS


def test_settings_from_converts_units_back():
    store = make_store()
    store.set("LAND_SPEED", 120)        # cm/s
    store.set("RTL_ALT", 800)           # cm
    store.set("ANGLE_MAX", 3000)        # cdeg
    store.set("DISARM_DELAY", 2)        # s
    store.set("HX_BLEND_S", 0)
    s = settings_from(store)
    assert s.land_speed_mps == pytest.approx(1.2)
    assert s.rtl_alt_m == pytest.approx(8.0)
    assert s.angle_max_deg == pytest.approx(30.0)
    assert s.disarm_delay_s == 2.0
    assert s.blend_s == 0.0
    assert s.takeoff_speed_mps == SETTINGS.takeoff_speed_mps


def test_every_flight_setting_has_a_parameter():
    assert {f for _, f, *_ in FLIGHT_PARAMS} == {f.name for f in dataclasses.fields(FlightSettings)}


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_controller_kind_round_trip(controller):
    store = make_store(controller)
    assert controller_kind(store) == controller
    other = "pid" if controller == "smc" else "smc"
    store.set("HX_CTRL", CONTROLLERS.index(other))
    assert controller_kind(store) == other


def test_gains_and_settings_survive_a_file(tmp_path):
    store = _changed_store()
    path = tmp_path / "g.parm"
    store.save(path)
    fresh = make_store()
    fresh.load(path)
    assert gains_from(fresh, PRESET.smc, PRESET.pid)[0].z.lam == 1.0 / 3.0
    assert settings_from(fresh).rtl_alt_m == pytest.approx(8.125)
    assert controller_kind(fresh) == "pid"


# --- flight settings -------------------------------------------------------------------------------------

def test_shipped_flight_settings_are_the_dataclass_defaults():
    assert flight_settings_path().is_file()
    assert load_flight_settings() == FlightSettings()
    assert load_flight_settings(flight_settings_path()) == FlightSettings()


def test_flight_settings_file_may_set_a_subset(tmp_path: Path):
    path = tmp_path / "f.toml"
    path.write_text("land_speed_mps = 0.8\nrtl_alt_m = 20\n")
    s = load_flight_settings(path)
    assert s.land_speed_mps == 0.8 and s.rtl_alt_m == 20.0
    assert s.takeoff_speed_mps == FlightSettings().takeoff_speed_mps


@pytest.mark.parametrize("text", [
    "land_speed_mps = -0.5\n",
    "no_such_setting = 1\n",
    "rtl_alt_m = nan\n",
    "rtl_alt_m = inf\n",
    'rtl_alt_m = "high"\n',
])
def test_bad_flight_settings_file_is_refused(tmp_path: Path, text):
    path = tmp_path / "f.toml"
    path.write_text(text)
    with pytest.raises(ConfigError):
        load_flight_settings(path)


@pytest.mark.parametrize("value", [-1.0, math.nan, math.inf, -math.inf])
def test_flight_settings_refuse_negative_and_non_finite(value):
    with pytest.raises(ConfigError):
        FlightSettings(land_speed_mps=value)
