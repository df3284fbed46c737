"""The simulated vehicle as data: its airframe (the paper's Table 1: body, rotors, ESC curve, home) plus the
physics only the simulator models (drag, ground contact, the battery), loaded from TOML
(``sim/data/hexacopter.toml``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from hexlink.link.airframe import Airframe
from hexlink.link.config import from_dict, load_toml

PHYSICS_SECTIONS = ("drag", "ground", "battery")      # what a vehicle file holds beyond its airframe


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
class BatteryParams:
    """The flight pack and what draws on it (``sim.battery``; docs/autopilot.md says where the numbers come from)."""

    cells: int = 4                                   # in series
    capacity_mah: float = 5000.0
    internal_resistance_ohm: float = 0.025           # the whole pack, leads included
    initial_charge: float = 1.0                      # state of charge at the start, 0..1
    # Open-circuit (resting) voltage of one cell against the state of charge: a piecewise-linear table.
    soc_points: tuple[float, ...] = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65,
                                     0.7, 0.75, 0.8, 0.85, 0.9, 0.95, 1.0)
    cell_ocv_v: tuple[float, ...] = (3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84, 3.85, 3.87,
                                     3.91, 3.95, 3.98, 4.02, 4.08, 4.11, 4.15, 4.20)
    # The electrical power the rotors draw, from momentum theory: T^1.5 / sqrt(2 rho A) per rotor, over the
    # rotor's figure of merit and the motor-and-ESC efficiency; plus the avionics.
    rotor_diameter_m: float = 0.254                  # 10-inch propellers
    air_density_kgpm3: float = 1.225
    figure_of_merit: float = 0.6
    motor_esc_efficiency: float = 0.7
    avionics_w: float = 5.0

    def __post_init__(self) -> None:
        if self.cells < 1:
            raise ValueError(f"battery.cells must be >= 1, got {self.cells}")
        for name in ("capacity_mah", "rotor_diameter_m", "air_density_kgpm3"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"battery.{name} must be a positive number, got {getattr(self, name)!r}")
        for name in ("internal_resistance_ohm", "avionics_w"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"battery.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("initial_charge", "figure_of_merit", "motor_esc_efficiency"):
            v = getattr(self, name)
            if not (0 < v <= 1 or (name == "initial_charge" and v == 0)):
                raise ValueError(f"battery.{name} must be in (0, 1], got {v!r}")
        soc, ocv = self.soc_points, self.cell_ocv_v
        if len(soc) < 2 or len(soc) != len(ocv):
            raise ValueError("battery.soc_points and battery.cell_ocv_v must be lists of the same length (>= 2)")
        if soc[0] != 0.0 or soc[-1] != 1.0 or any(b <= a for a, b in zip(soc, soc[1:])):
            raise ValueError("battery.soc_points must rise strictly from 0 to 1")
        if any(not (math.isfinite(v) and v > 0) for v in ocv) or any(b < a for a, b in zip(ocv, ocv[1:])):
            raise ValueError("battery.cell_ocv_v must be positive and never fall as the charge rises")


@dataclass(frozen=True)
class VehicleParams(Airframe):
    """The true vehicle: what the physics flies (the flight controller never sees this, only its own airframe)."""

    drag: Drag = field(default_factory=Drag)
    ground: Ground = field(default_factory=Ground)
    battery: BatteryParams = field(default_factory=BatteryParams)


DEFAULT_VEHICLE_FILE = "hexacopter.toml"


def default_vehicle_path() -> Path:
    return Path(__file__).resolve().parent / "data" / DEFAULT_VEHICLE_FILE


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    """Load vehicle parameters; ``None`` loads the shipped ``hexacopter.toml`` (Table 1 defaults)."""
    source = default_vehicle_path() if path is None else Path(path)
    return from_dict(VehicleParams, load_toml(source), where=str(source))
