"""One MAVLink parameter's definition: its name, default, range, units and text (the tables are in
``firmware_model.params`` and the subsystems that own them)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ParamDef:
    name: str
    default: float
    lo: float
    hi: float
    units: str
    description: str
    integer: bool = False
    read_only: bool = False
    target: tuple[str, ...] = ()          # where it lands: ("smc", axis, field), ("flight", field, scale), ...

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"parameter name {self.name!r} is longer than MAVLink's 16 characters")
