"""Vehicle parameters: the shipped TOML is the paper's Table 1, and bad files are rejected."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from hexlink.link.airframe import Body
from hexlink.link.config import ConfigError
from sim.params import Drag, VehicleParams, default_vehicle_path, load_vehicle


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "vehicle.toml"
    path.write_text(text)
    return path


def test_shipped_toml_is_table_1():
    v = load_vehicle()
    assert v.body.mass_kg == pytest.approx(1.83, rel=1e-12)
    assert v.body.gravity_mps2 == pytest.approx(9.8, rel=1e-12)
    assert v.body.ixx_kgm2 == pytest.approx(0.0216, rel=1e-12)
    assert v.body.iyy_kgm2 == pytest.approx(0.0216, rel=1e-12)
    assert v.body.izz_kgm2 == pytest.approx(0.0432, rel=1e-12)
    assert v.rotors.thrust_coeff == pytest.approx(2.98e-6, rel=1e-12)
    assert v.rotors.arm_length_m == pytest.approx(0.30, rel=1e-12)
    assert v.rotors.rotor_inertia_kgm2 == pytest.approx(3.357e-5, rel=1e-12)
    # docs/paper.md, correction 7: d = b numerically keeps the paper's M.
    assert v.rotors.yaw_drag_coeff == pytest.approx(v.rotors.thrust_coeff, rel=1e-12)
    # The geometry and spin pattern implied by M (docs/paper.md, section 1).
    assert v.rotors.azimuth_deg == (180.0, 120.0, 60.0, 0.0, -60.0, -120.0)
    assert v.rotors.spin == (1, -1, 1, -1, 1, -1)


def test_explicit_path_equals_default_load():
    assert load_vehicle(default_vehicle_path()) == load_vehicle()


def test_shipped_toml_matches_dataclass_defaults_for_table_1():
    """The dataclass defaults (used when a table is omitted) are Table 1 as well."""
    v = load_vehicle()
    assert v.body == Body()


def test_hover_omega():
    v = load_vehicle()
    expected = math.sqrt(1.83 * 9.8 / (6 * 2.98e-6))
    assert v.hover_omega_radps == pytest.approx(expected, rel=1e-12)


def test_partial_file_uses_defaults(tmp_path):
    v = load_vehicle(_write(tmp_path, "[body]\nmass_kg = 2\n"))
    assert v.body.mass_kg == 2.0 and isinstance(v.body.mass_kg, float)
    assert v.body.ixx_kgm2 == pytest.approx(0.0216)
    assert v.rotors.thrust_coeff == pytest.approx(2.98e-6)


@pytest.mark.parametrize(
    "text, word",
    [
        ("[body]\nmass_kg = 1.83\nwingspan_m = 2.0\n", "wingspan_m"),      # unknown key in a table
        ("[propeller]\npitch_in = 4.5\n", "propeller"),                     # unknown table
        ('[body]\nmass_kg = "heavy"\n', "mass_kg"),                         # string for a float
        ("[body]\nmass_kg = true\n", "mass_kg"),                            # bool for a float
        ("body = 3.0\n", "body"),                                           # scalar for a table
        ("[esc]\npwm_min_us = 1000.5\n", "pwm_min_us"),                     # float for an int
        ("[rotors]\nspin = [1.0, -1.0, 1.0, -1.0, 1.0, -1.0]\n", "spin"),   # floats for ints
        ("[rotors]\nazimuth_deg = 180.0\n", "azimuth_deg"),                 # scalar for a list
        ("[body]\nmass_kg = -1.83\n", "mass_kg"),                           # negative mass
        ("[body]\nmass_kg = 0.0\n", "mass_kg"),                             # zero mass
        ("[body]\nizz_kgm2 = nan\n", "izz_kgm2"),                           # NaN inertia
        ("[rotors]\nspin = [1, -1, 1, -1, 1, 2]\n", "spin"),                # spin not +-1
        ("[rotors]\nazimuth_deg = [0.0, 60.0]\n", "azimuth"),               # not six rotors
        ("[rotors]\nomega_min_radps = 2000.0\n", "omega_min_radps"),        # min above max
        ("[esc]\nthrust_expo = 1.5\n", "thrust_expo"),
        ("[esc]\npwm_min_us = 2000\npwm_max_us = 1000\n", "pwm_min_us"),
    ],
)
def test_bad_files_raise_config_error(tmp_path, text, word):
    with pytest.raises(ConfigError) as info:
        load_vehicle(_write(tmp_path, text))
    assert word in str(info.value)


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


def test_missing_file_and_bad_syntax(tmp_path):
    with pytest.raises(ConfigError):
        load_vehicle(tmp_path / "does_not_exist.toml")
    with pytest.raises(ConfigError):
        load_vehicle(_write(tmp_path, "[body\nmass_kg = 1.83\n"))


def test_wrong_length_fixed_tuple_is_rejected(tmp_path):
    with pytest.raises(ConfigError):
        load_vehicle(_write(tmp_path, "[drag]\nlinear_N_per_mps = [0.25, 0.25]\n"))


def test_with_inertia_scale():
    v = load_vehicle()
    for scale in (0.5, 1.5):
        s = v.with_inertia_scale(scale)
        assert s.body.ixx_kgm2 == pytest.approx(0.0216 * scale, rel=1e-12)
        assert s.body.iyy_kgm2 == pytest.approx(0.0216 * scale, rel=1e-12)
        assert s.body.izz_kgm2 == pytest.approx(0.0432 * scale, rel=1e-12)
        assert s.body.mass_kg == v.body.mass_kg
        assert s.rotors == v.rotors and s.drag == v.drag and s.ground == v.ground
    # the original is unchanged (frozen copies)
    assert v.body.ixx_kgm2 == pytest.approx(0.0216, rel=1e-12)
    with pytest.raises(ConfigError):
        v.with_inertia_scale(-1.0)


def test_with_body():
    v = load_vehicle()
    heavy = v.with_body(mass_kg=10.0)
    assert heavy.body.mass_kg == 10.0
    assert heavy.body.ixx_kgm2 == v.body.ixx_kgm2
    assert heavy.rotors == v.rotors
    assert v.body.mass_kg == pytest.approx(1.83)
    assert heavy.hover_omega_radps == pytest.approx(v.hover_omega_radps * math.sqrt(10.0 / 1.83), rel=1e-12)
    with pytest.raises(ConfigError):
        v.with_body(mass_kg=-2.0)
    with pytest.raises(TypeError):
        v.with_body(wingspan_m=1.0)


def test_vehicle_params_are_frozen():
    v = VehicleParams()
    with pytest.raises(AttributeError):
        v.body.mass_kg = 3.0  # type: ignore[misc]
    assert Drag((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)).linear_N_per_mps == (0.0, 0.0, 0.0)
