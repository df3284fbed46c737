"""The simulated vehicle as data: its airframe (the paper's Table 1: body, rotors, ESC curve, home) plus the
physics only the simulator models (drag, ground contact), loaded from TOML (``sim/data/hexacopter.toml``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hexlink.link.airframe import Airframe
from hexlink.link.config import from_dict, load_toml

PHYSICS_SECTIONS = ("drag", "ground")      # what a vehicle file holds beyond its airframe


@dataclass(frozen=True)
class Drag:
    linear_N_per_mps: tuple[float, float, float] = (0.25, 0.25, 0.25)
    angular_Nm_per_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Ground:
    penalty_omega_radps: float = 50.0
    friction_per_s: float = 20.0
    level_stiffness_per_s2: float = 400.0
    level_damping_per_s: float = 40.0


@dataclass(frozen=True)
class VehicleParams(Airframe):
    """The true vehicle: what the physics flies (the flight controller never sees this, only its own airframe)."""

    drag: Drag = field(default_factory=Drag)
    ground: Ground = field(default_factory=Ground)


DEFAULT_VEHICLE_FILE = "hexacopter.toml"


def default_vehicle_path() -> Path:
    return Path(__file__).resolve().parent / "data" / DEFAULT_VEHICLE_FILE


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    """Load vehicle parameters; ``None`` loads the shipped ``hexacopter.toml`` (Table 1 defaults)."""
    source = default_vehicle_path() if path is None else Path(path)
    return from_dict(VehicleParams, load_toml(source), where=str(source))
