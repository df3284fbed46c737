"""The rigid body's RK4 step compiled with numba: the very functions of ``sim.rigid_body``, compiled as they stand
(``hexlink.link.batch.compile_modules``), behind the one cached entry point ``sim.plants.RigidBodyPlant`` calls.

The compiled step runs the same formulas in the same operation order (``fastmath`` off) and gives the same floats
as the plain one; what it saves is the interpreter's work per float, about 20 us of CPU per 400 Hz tick at two
steps a tick (docs/benchmarks.md). ``steps`` takes a tick's physics steps in one call where the disturbance is one
constant for all of them (no schedule, or a constant one), so the call costs one dispatch, not one per step.

The code is cached beside this module (numba's ``cache=True``): a warm start loads it in a few tenths of a second;
a cold one compiles it once, one process at a time (``hexlink.link.batch.compile_once``).
"""

from __future__ import annotations

import sys

from numba import njit

from hexlink.link import batch, kinematics
from sim import rigid_body

LAW_MODULES = (kinematics, rigid_body)
_rb = batch.compile_modules(*LAW_MODULES)["sim.rigid_body"]


@njit(cache=True, fastmath=False)
def steps(P, x, u, h, lag, d0, dh, d1, f0, n):
    """``n`` of ``sim.rigid_body.step`` from state ``x``: (the state after them, the wrench of its rotor speeds). One
    step takes the disturbances at its start, middle and end (``d0``, ``dh``, ``d1``); more than one are under one
    constant disturbance, ``d0``."""
    if n == 1:
        return _rb.step(P, x, u, h, lag, d0, dh, d1, f0)
    for _ in range(n):
        x, f0 = _rb.step(P, x, u, h, lag, d0, d0, d0, f0)
    return x, f0


batch.refresh_stale_cache(steps, [sys.modules[__name__], *LAW_MODULES], "sim-steps")


def compile_for(P: rigid_body.RigidBody, probe_blas: bool = True) -> None:
    """Compile (or load from the cache) the entry point for this vehicle's record types, before the first step.

    ``probe_blas`` False: numba probes once per process for a BLAS, by importing scipy.linalg (about 0.2 s), when it
    first loads its array library; the compiled physics uses none, so a process that has not imported scipy.linalg
    (the simulator) may skip the probe: numba then has no BLAS in that process (np.dot stays uncompiled there)."""
    if steps.signatures:
        return
    x = rigid_body.INITIAL_STATE
    lag, d = rigid_body.motor_lag(P, 1e-3), (0.0,) * 10
    args = (P, x, rigid_body.command(P, [0.0] * 6), 1e-3, lag, d, d, d, rigid_body.start_wrench(P, x), 1)
    skip = not probe_blas and "scipy.linalg" not in sys.modules
    if skip:
        sys.modules["scipy.linalg"] = None          # the probe's import fails at once: no BLAS
    try:
        batch.compile_once(steps, args, "sim-steps")
    finally:
        if skip and sys.modules.get("scipy.linalg", 0) is None:
            del sys.modules["scipy.linalg"]
