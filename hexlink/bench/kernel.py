"""`hexlink bench kernel`: the vectorised flight kernel's vehicle-steps per wall second, next to the per-vehicle path.

The flight is ``hexlink bench sim``'s at 1 kHz physics (rigid_body, SMC default gains, climb to 5 m and hold,
500 Hz control x 2 physics steps), each vehicle with its own mass (0.9 to 1.1 of nominal). A vehicle-step is one
physics step of one vehicle; the figures are physics steps x vehicles per wall second, the batch's set-up (building
its arrays) and the results included, the compile (or the cache load) not: that is printed apart. The per-vehicle
path (``closed_loop.run``) is measured in the same run, at N = 1 and N = 4 one after the other; its figure per
vehicle does not depend on N, so the ratios at larger N use the N = 4 one.
"""

from __future__ import annotations

import time
from dataclasses import replace

from firmware_model.control.plugin import Setpoint
from hexlink.flight.closed_loop import RunSpec, run
from hexlink.flight.kernel import Batch, fly_batch
from sim.params import load_vehicle

SIZES = (1, 16, 256, 1024)
RATE_HZ, SUBSTEPS = 500.0, 2
PHYSICS_HZ = RATE_HZ * SUBSTEPS
BUDGET_STEPS = 2_000_000        # vehicle-steps per kernel measurement (each vehicle flies at least 1 s)
REFEREE_SIZES = (1, 4)
NO_TRACE = 10 ** 9              # the per-vehicle path keeps its first and last state only, as the kernel does here


def specs(n: int, seconds: float) -> list[RunSpec]:
    vehicle = load_vehicle()
    base = RunSpec(controller="smc", preset="default", fidelity="rigid_body", reference=Setpoint(z=5.0),
                   rate_hz=RATE_HZ, substeps=SUBSTEPS, duration_s=seconds)
    spread = [0.9 + 0.2 * i / max(1, n - 1) for i in range(n)]
    return [replace(base, vehicle=vehicle.with_body(mass_kg=vehicle.body.mass_kg * s)) for s in spread]


def seconds_for(n: int) -> float:
    return min(20.0, max(1.0, BUDGET_STEPS / (n * PHYSICS_HZ)))


def kernel_loop():
    """The compiled loop's module (it imports numba: loaded when a kernel bench runs)."""
    from hexlink.flight import kernel_loop as loop  # noqa: PLC0415 - numba, deferred as the kernel defers it

    return loop


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def measure(repeat: int = 3, sizes: tuple[int, ...] = SIZES, referee_seconds: float = 5.0) -> dict:
    t0 = time.perf_counter()
    fly_batch(specs(1, 0.01))
    warm = time.perf_counter() - t0
    out: dict = {"compile_or_load_s": warm, "threads": kernel_loop().numba.get_num_threads(), "kernel": [],
                 "referee": []}
    for n in REFEREE_SIZES:
        batch = [replace(s, record_every=NO_TRACE) for s in specs(n, referee_seconds)]
        wall = _best(lambda b=batch: [run(s) for s in b], max(1, repeat - 1))
        out["referee"].append({"n": n, "seconds": referee_seconds,
                               "steps_per_s": n * referee_seconds * PHYSICS_HZ / wall})
    for n in sizes:
        sec = seconds_for(n)
        batch = specs(n, sec)
        row = {"n": n, "seconds": sec}
        for mode, parallel in (("one_thread", False), ("all_threads", True)):
            wall = _best(lambda b=batch, p=parallel: fly_batch(b, parallel=p), repeat)
            row[mode] = n * sec * PHYSICS_HZ / wall
        out["kernel"].append(row)
    return out


def referee_rate(m: dict, n: int) -> float:
    """The per-vehicle path's vehicle-steps per s for a batch of n (its N = 1 figure, else the N = 4 one)."""
    rows = m["referee"]
    return rows[0]["steps_per_s"] if n == 1 else rows[-1]["steps_per_s"]


def markdown_table(m: dict) -> list[str]:
    """The README's table of a ``measure`` result."""
    threads = m["threads"]
    out = [f"| vehicles N | kernel, one thread | kernel, {threads} threads | per-vehicle path | "
           f"{threads} threads vs per-vehicle |", "|---|---|---|---|---|"]
    for r in m["kernel"]:
        ref = referee_rate(m, r["n"])
        out.append(f"| {r['n']:,} | {r['one_thread'] / 1e6:.2f} M | {r['all_threads'] / 1e6:.2f} M | "
                   f"{ref / 1e6:.3f} M | {r['all_threads'] / ref:.0f}x |")
    return out


def _profile(n: int = 1024) -> list[str]:
    """Where a batch's wall time goes: building the arrays, the compiled loop, the results."""
    loop = kernel_loop()
    sec = seconds_for(n)
    batch_specs = specs(n, sec)
    t0 = time.perf_counter()
    batch = Batch(batch_specs, None)
    t1 = time.perf_counter()
    batch.fly(loop.fly, threads=n)
    t2 = time.perf_counter()
    batch.results()
    t3 = time.perf_counter()
    total = t3 - t0
    return [f"Where a batch of {n} x {sec:g} s goes (the loop on {loop.numba.get_num_threads()} threads):",
            f"  set-up (specs to arrays, in Python): {1e3 * (t1 - t0):8.1f} ms  {100 * (t1 - t0) / total:5.1f} %",
            f"  the compiled loop:                    {1e3 * (t2 - t1):8.1f} ms  {100 * (t2 - t1) / total:5.1f} %",
            f"  results (RunResult per vehicle):      {1e3 * (t3 - t2):8.1f} ms  {100 * (t3 - t2) / total:5.1f} %"]


def bench_kernel(repeat: int = 3, profile: bool = False) -> str:
    m = measure(repeat)
    lines = [f"hexlink bench kernel: vehicle-steps per wall s (physics steps x vehicles), rigid_body, SMC default "
             f"gains, climb to 5 m and hold, {RATE_HZ:g} Hz control x {SUBSTEPS} = {PHYSICS_HZ:g} Hz physics, "
             f"each vehicle its own mass; best of {repeat}",
             f"  compile or cache load (first calls, not in the figures): {m['compile_or_load_s']:.2f} s"]
    for r in m["referee"]:
        lines.append(f"  per-vehicle path (closed_loop.run), N = {r['n']:>4}, {r['seconds']:g} s each: "
                     f"{r['steps_per_s']:>12,.0f} vehicle-steps/s")
    for r in m["kernel"]:
        ref = referee_rate(m, r["n"])
        lines.append(f"  kernel N = {r['n']:>4} ({r['seconds']:g} s each): one thread {r['one_thread']:>12,.0f}, "
                     f"{m['threads']} threads {r['all_threads']:>12,.0f} vehicle-steps/s; "
                     f"{r['one_thread'] / ref:6.1f} x / {r['all_threads'] / ref:6.1f} x the per-vehicle path")
    if profile:
        lines.append("")
        lines.extend(_profile())
    return "\n".join(lines)
