"""The paper's controller variants as RunSpec fields: the keys the paper experiment's tables and the campaign
files name (``smc_true_mass`` flies the plant's own airframe as the model; the experiment sets that apart)."""

from __future__ import annotations

from dataclasses import replace

from hexlink.flight.closed_loop import RunSpec

# The RunSpec fields that make each controller key (smc_true_mass: the plant's own airframe as the model, set apart).
CONTROLLER_FIELDS = {
    "smc": dict(controller="smc"),
    "smc_true_mass": dict(controller="smc"),
    "pid": dict(controller="pid", feedforward=False),
    "pid_ff": dict(controller="pid", feedforward=True),
    "pid_unclipped": dict(controller="pid", feedforward=False, ideal_actuator=True),
    "pid_ff_unclipped": dict(controller="pid", feedforward=True, ideal_actuator=True),
}


def controller_spec(name: str, base: RunSpec) -> RunSpec:
    """The RunSpec fields that make each JSON controller key."""
    return replace(base, **CONTROLLER_FIELDS[name])
