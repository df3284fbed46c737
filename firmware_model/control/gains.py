"""Controller gains as data. The paper's Table 2 / Table 3 values are the ``paper`` preset; the
``default`` preset is what the flight controller flies at its default rate (see docs/rates.md).

Presets live in ``firmware_model/data/controllers.toml``; a user file with the same layout overrides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from hexlink.link.config import ConfigError, from_dict, load_toml

AXES = ("z", "roll", "pitch", "yaw")


def _positive(name: str, value: float, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ConfigError(f"{name} must be {'non-negative' if allow_zero else 'positive'} and finite, "
                          f"got {value!r}")


@dataclass(frozen=True)
class SmcAxis:
    lam: float      # lambda of the sliding surface s = e_dot + lambda e (eq 13)
    k_d: float      # k_D of the discontinuous part (eq 26)
    delta: float    # boundary-layer width delta (eq 26; Table 2's "Delta")

    def __post_init__(self) -> None:
        _positive("lam", self.lam)
        _positive("k_d", self.k_d, allow_zero=True)
        _positive("delta", self.delta)


@dataclass(frozen=True)
class SmcGains:
    z: SmcAxis
    roll: SmcAxis
    pitch: SmcAxis
    yaw: SmcAxis

    def axis(self, name: str) -> SmcAxis:
        return getattr(self, name)


@dataclass(frozen=True)
class PidAxis:
    kp: float
    ki: float
    kd: float
    n: float                                 # derivative filter coefficient N [1/s]
    output_min: float = -math.inf            # anti-windup limits (used only when anti_windup is on)
    output_max: float = math.inf

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            _positive(name, getattr(self, name), allow_zero=True)
        _positive("n", self.n)
        if not self.output_min < self.output_max:
            raise ConfigError("output_min must be below output_max")


@dataclass(frozen=True)
class PidGains:
    z: PidAxis
    roll: PidAxis
    pitch: PidAxis
    yaw: PidAxis
    hover_feedforward: bool = False    # add m g / (cos(phi) cos(theta)) to U1 ("PID+FF")
    anti_windup: bool = False          # conditional integration against output_min/max

    def axis(self, name: str) -> PidAxis:
        return getattr(self, name)


@dataclass(frozen=True)
class ControllerPreset:
    smc: SmcGains
    pid: PidGains
    description: str = ""


@dataclass(frozen=True)
class PresetFile:
    presets: dict[str, ControllerPreset] = field(default_factory=dict)


def presets_path() -> Path:
    return Path(__file__).resolve().parent.parent / "data" / "controllers.toml"


def load_presets(path: str | Path | None = None) -> dict[str, ControllerPreset]:
    source = presets_path() if path is None else Path(path)
    raw = load_toml(source)
    out = {}
    for name, table in raw.items():
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: [{name}] must be a table")
        out[name] = from_dict(ControllerPreset, table, where=f"{source}:{name}")
    return out


def load_preset(name: str = "default", path: str | Path | None = None) -> ControllerPreset:
    presets = load_presets(path)
    if name not in presets:
        raise ConfigError(f"no controller preset {name!r}; have {sorted(presets)}")
    return presets[name]
