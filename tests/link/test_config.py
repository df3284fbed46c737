"""Dataclasses from TOML and KEY=VALUE overrides (hexlink.link.config)."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from hexlink.link.config import ConfigError, apply_overrides, parse_override
from sim.params import VehicleParams


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    count: int = 3
    name: str = "smc"
    on: bool = False
    limits: tuple[float, float] = (0.0, 1.0)

    def __post_init__(self) -> None:
        if self.gain < 0:
            raise ValueError("gain must be >= 0")


@dataclass(frozen=True)
class Outer:
    rate_hz: float = 400.0
    inner: Inner = field(default_factory=Inner)


@pytest.mark.parametrize(("text", "want"), [
    ("section.key=4.0", (["section", "key"], 4.0)),
    ("a.b = 4", (["a", "b"], 4)),
    ("a.b=true", (["a", "b"], True)),
    ("a.b=[1, 2]", (["a", "b"], [1, 2])),
    ("a.b=\"quoted = text\"", (["a", "b"], "quoted = text")),
    ("a.b=smc", (["a", "b"], "smc")),
    ("key=-2.5e3", (["key"], -2500.0)),
    ("a.b.c=1", (["a", "b", "c"], 1)),
])
def test_parse_override(text, want):
    assert parse_override(text) == want


@pytest.mark.parametrize("text", ["no_equals", "=5", " = 5", ".=1", ""])
def test_parse_override_rejects(text):
    with pytest.raises(ConfigError):
        parse_override(text)


def test_apply_overrides():
    obj = Outer()
    new = apply_overrides(obj, ["rate_hz=300", "inner.gain=2.5", "inner.name=pid", "inner.on=true",
                                "inner.limits=[-1, 2]", "inner.count=7"])
    assert new == Outer(300.0, Inner(2.5, 7, "pid", True, (-1.0, 2.0)))
    assert type(new.rate_hz) is float and type(new.inner.limits) is tuple
    assert obj == Outer()                       # the original is untouched
    assert apply_overrides(obj, []) is obj


def test_apply_overrides_later_wins():
    assert apply_overrides(Outer(), ["rate_hz=100", "rate_hz=200"]).rate_hz == 200.0


@pytest.mark.parametrize("text", [
    "nope=1",                  # unknown key
    "inner.nope=1",            # unknown nested key
    "rate_hz.x=1",             # not a section
    "nope.gain=1",             # unknown section
    "rate_hz=fast",            # a string for a float
    "rate_hz=true",            # a bool is not a number
    "inner.count=1.5",         # a float for an int
    "inner.on=1",              # an int for a bool
    "inner.limits=[1, 2, 3]",  # wrong length
    "inner.gain=-1",           # the dataclass's own validation
    "inner=5",                 # a section replaced by a value
    "garbage",
])
def test_apply_overrides_rejects(text):
    with pytest.raises(ConfigError):
        apply_overrides(Outer(), [text])


def test_apply_overrides_on_vehicle_params():
    v = apply_overrides(VehicleParams(), ["body.mass_kg=2", "esc.pwm_min_us=1100"])
    assert v.body.mass_kg == 2.0 and v.esc.pwm_min_us == 1100
    assert v.rotors == VehicleParams().rotors
    with pytest.raises(ConfigError):
        apply_overrides(VehicleParams(), ["body.mass_kg=-1"])
