"""What `hexlink campaign` and `hexlink tune` offer before any campaign is loaded: the engines a flight may run on
and where the shipped campaign and tuning files live (light, so the command line starts without the campaign
machinery)."""

from __future__ import annotations

from pathlib import Path

ENGINES = ("auto", "kernel", "inprocess", "wire", "sitl")


def shipped_dir() -> Path:
    return Path(__file__).resolve().parent.parent / "data" / "campaigns"
