"""Setting up a test's vehicle: a plant's state is an immutable tuple, so a test that places the vehicle makes a
new one."""

from __future__ import annotations


def moved(x, index: int | slice, value) -> tuple[float, ...]:
    """The state ``x`` with ``x[index]`` (an index or a slice) set to ``value``."""
    out = list(x)
    out[index] = value
    return tuple(out)
