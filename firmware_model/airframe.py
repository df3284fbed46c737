"""The flight controller's configuration of the vehicle it flies (``data/airframe.toml``): its only
knowledge of the airframe, as real firmware has. A simulator's vehicle file can be given instead; its
physics tables (drag, ground contact, the battery), which no firmware knows, are skipped."""

from __future__ import annotations

from pathlib import Path

from hexlink.link.airframe import Airframe, load_airframe

VEHICLE_PHYSICS_TABLES = ("drag", "ground", "battery", "sensors")


def default_airframe_path() -> Path:
    return Path(__file__).resolve().parent / "data" / "airframe.toml"


def load_fc_airframe(path: str | Path | None = None) -> Airframe:
    """The controller's airframe: ``path`` (an airframe or a vehicle file), or the shipped nominal one."""
    return load_airframe(default_airframe_path() if path is None else Path(path), VEHICLE_PHYSICS_TABLES)
