"""The loop rates as data: the controller's fixed rate and the physics steps per controller tick."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from hexlink.link.config import ConfigError, from_dict, load_toml


@dataclass(frozen=True)
class Rates:
    controller_hz: float = 400.0
    physics_substeps: int = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.controller_hz) and 1.0 <= self.controller_hz <= 10000.0):
            raise ConfigError(f"controller_hz must be in [1, 10000], got {self.controller_hz}")
        if not 1 <= self.physics_substeps <= 100:
            raise ConfigError(f"physics_substeps must be in [1, 100], got {self.physics_substeps}")

    @property
    def physics_hz(self) -> float:
        return self.controller_hz * self.physics_substeps

    @property
    def physics_dt(self) -> float:
        return 1.0 / self.physics_hz


def default_rates_path() -> Path:
    return Path(__file__).resolve().parent / "data" / "rates.toml"


def load_rates(path: str | Path | None = None) -> Rates:
    source = default_rates_path() if path is None else Path(path)
    return from_dict(Rates, load_toml(source), where=str(source))
