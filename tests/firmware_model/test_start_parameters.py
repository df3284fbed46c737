"""The parameters the flight controller starts with (firmware_model.params.start_parameters) and the words its
ready line uses for what flies: the preset's name only when the flying law's gains are the preset's, a plug-in
by its class path, and how many gains a --params file, a --params-save file or --feedforward changed."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_model.control.gains import load_preset
from firmware_model.options import FcOptions
from firmware_model.params import ParamError, describe_controller, start_parameters

SPEC = "examples.my_controller:CascadedPD"


def _flies(**opts) -> str:
    o = FcOptions(**opts)
    return start_parameters(o, load_preset(o.preset), 400.0, 1)[2]


def _parm(tmp_path: Path, text: str, name: str = "tuned.parm") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_describe_controller_names_a_plug_in_a_preset_and_changed_gains():
    assert describe_controller(SPEC, "default", {}) == f"plug-in {SPEC}"
    assert describe_controller("smc", "paper", {}) == "smc (preset paper)"
    one = {"PID_Z_KP": "a.parm"}
    assert describe_controller("pid", "default", one) == "pid (preset default with 1 gain from a.parm)"
    three = {"SMC_Z_KD": "a.parm", "SMC_Z_LAMBDA": "b.parm", "SMC_Z_DELTA": "a.parm"}
    assert describe_controller("smc", "default", three) == "smc (preset default with 3 gains from a.parm, b.parm)"


def test_no_file_flies_the_preset_and_a_plug_in_says_so():
    assert _flies() == "smc (preset default)"
    assert _flies(controller="pid", preset="paper") == "pid (preset paper)"
    assert _flies(controller=SPEC) == f"plug-in {SPEC}"


def test_a_params_file_that_tunes_the_law_says_how_many_gains_and_from_where(tmp_path):
    parm = _parm(tmp_path, "# tuner output\nSMC_Z_LAMBDA 2.5\nSMC_Z_KD 9\nLAND_SPEED 60\nPID_Z_KP 3\n")
    assert _flies(params=parm) == f"smc (preset default with 2 gains from {parm})"      # PID_Z_KP: not smc's
    assert _flies(params=parm, controller="pid") == f"pid (preset default with 1 gain from {parm})"
    assert _flies(params=parm, controller=SPEC) == f"plug-in {SPEC}"


def test_settings_only_or_the_presets_own_values_are_still_the_preset(tmp_path):
    store, _, _ = start_parameters(FcOptions(), load_preset(), 400.0, 1)
    same = store.get("SMC_Z_LAMBDA")
    assert _flies(params=_parm(tmp_path, f"LAND_SPEED 60\nSMC_Z_LAMBDA {same!r}\n")) == "smc (preset default)"


def test_hx_ctrl_in_the_file_names_the_law_that_flies(tmp_path):
    assert _flies(params=_parm(tmp_path, "HX_CTRL 1\n")) == "pid (preset default)"


def test_feedforward_on_the_command_line_is_a_changed_gain():
    ff = load_preset().pid.hover_feedforward
    assert _flies(controller="pid", feedforward=not ff) == \
        f"pid (preset default with 1 gain from --feedforward {'off' if ff else 'on'})"
    assert _flies(controller="pid", feedforward=ff) == "pid (preset default)"


def test_params_save_is_loaded_after_params_and_named(tmp_path):
    given = _parm(tmp_path, "SMC_Z_LAMBDA 2.5\nSMC_Z_KD 9\n")
    saved = _parm(tmp_path, "SMC_Z_KD 8\nSMC_RLL_KD 3\n", "store.parm")
    store, _, flies = start_parameters(FcOptions(params=given, params_save=saved), load_preset(), 400.0, 1)
    assert store.get("SMC_Z_KD") == 8 and store.get("SMC_Z_LAMBDA") == 2.5
    assert flies == f"smc (preset default with 3 gains from {given}, {saved})"
    assert start_parameters(FcOptions(params_save=str(tmp_path / "new.parm")), load_preset(), 400.0, 1)[2] == \
        "smc (preset default)"                                           # not there yet: nothing to load
    assert not (tmp_path / "new.parm").exists()                           # and nothing written here


def test_a_missing_params_file_is_refused():
    with pytest.raises(ParamError, match="--params nosuch.parm: no such file"):
        _flies(params="nosuch.parm")
