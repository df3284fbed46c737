"""`hexlink bench campaign`: flights per second of each campaign engine on the same flights, and what a Dask
LocalCluster costs over the local process pool on the same campaign.

The flights: rigid body, SMC and PID with the default gains at 400 Hz, a climb to 5 m and hold for
``--seconds`` simulated seconds, over a random sample of masses (1.5-3 kg) and sensor-noise seeds. Each engine
flies a number of flights sized to take a few seconds (the kernel many, a SITL pair a few); flights per second and
vehicle-steps per second (physics steps x flights per wall second) are printed with their ratios to the in-process
per-vehicle loop measured in the same run.
"""

from __future__ import annotations

import os
import tempfile
import time

from hexlink.campaign.flights import run_spec
from hexlink.campaign.optional import dask_distributed
from hexlink.campaign.runner import run_campaign
from hexlink.campaign.spec import from_dict

RATE_HZ = 400.0


def campaign(n: int, seconds: float, name: str, engine: str) -> dict:
    """n flights: SMC and PID x n/4 random masses x 2 noise seeds."""
    return {"name": name, "engine": engine,
            "base": {"rate_hz": RATE_HZ, "fidelity": "rigid_body", "preset": "default", "duration_s": seconds,
                     "reference": "z=5", "noise": True},
            "grid": {"controller": ["smc", "pid"]},
            "random": {"n": max(1, n // 4), "seed": 1, "mass_kg": {"uniform": [1.5, 3.0]}},
            "seeds": {"count": 2}}


def _time(data: dict, workers: int | None = None, dask: str | None = None) -> tuple[float, int, str]:
    spec = from_dict(data)
    with tempfile.TemporaryDirectory(prefix="hexlink-bench-campaign-") as tmp:
        t0 = time.perf_counter()
        out = run_campaign(spec, tmp, workers=workers, dask=dask, progress=False)
        wall = time.perf_counter() - t0
    if out.failed or out.lost_chunks:
        raise RuntimeError(f"bench campaign {spec.name}: {out.failed} flights failed, {len(out.lost_chunks)} chunks "
                           "lost")
    return wall, out.flown, out.executor


def measure(seconds: float = 5.0, workers: int | None = None, with_sitl: bool = True,
            with_dask: bool = True) -> dict:
    # a missing extra is said before anything flies
    distributed = dask_distributed("bench campaign's Dask row (or --no-dask)") if with_dask else None
    workers = workers or os.cpu_count() or 1
    first = from_dict(campaign(4, seconds, "probe", "inprocess")).flights()[0].inputs
    steps_per_flight = seconds * RATE_HZ * run_spec(first).resolved_substeps()
    rows = []
    plan = [("kernel", "kernel", 512), ("inprocess", "inprocess", 16)]
    if with_sitl:
        plan.append(("sitl", "sitl", 4))
    for label, engine, n in plan:
        wall, flown, where = _time(campaign(n, seconds, f"bench-{label}", engine), workers=workers)
        rows.append({"engine": label, "flights": flown, "wall_s": wall, "flights_per_s": flown / wall,
                     "vehicle_steps_per_s": flown * steps_per_flight / wall, "executor": where})
    out = {"seconds": seconds, "workers": workers, "engines": rows}
    if with_dask:
        Client, LocalCluster = distributed.Client, distributed.LocalCluster
        same = campaign(32, seconds, "bench-overhead", "inprocess")
        pool_wall, n, pool_where = _time(same, workers=workers)
        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address="127.0.0.1:0")
        client = Client(cluster)
        start = time.perf_counter() - t0
        try:
            dask_wall, _, _ = _time(same, dask=cluster.scheduler_address)
        finally:
            client.close()
            cluster.close()
        out["overhead"] = {"flights": n, "pool_wall_s": pool_wall, "dask_wall_s": dask_wall, "start_s": start,
                           "pool": pool_where, "dask": f"a Dask LocalCluster of {workers} worker process(es)"}
    return out


def bench_campaign(seconds: float = 5.0, workers: int | None = None, with_sitl: bool = True,
                   with_dask: bool = True) -> str:
    m = measure(seconds, workers, with_sitl, with_dask)
    base = next(r for r in m["engines"] if r["engine"] == "inprocess")
    lines = [f"hexlink bench campaign: climb to 5 m and hold, {seconds:g} simulated s per flight, rigid body, SMC and "
             f"PID at {RATE_HZ:g} Hz, random masses and noise seeds; {m['workers']} worker(s)",
             f"  {'engine':<10}{'flights':>8}{'wall s':>9}{'flights/s':>11}{'vehicle-steps/s':>17}{'x in-process':>14}"]
    for r in m["engines"]:
        lines.append(f"  {r['engine']:<10}{r['flights']:>8}{r['wall_s']:>9.2f}{r['flights_per_s']:>11.2f}"
                     f"{r['vehicle_steps_per_s']:>17,.0f}{r['flights_per_s'] / base['flights_per_s']:>14.2f}")
    if "overhead" in m:
        o = m["overhead"]
        ratio = o["dask_wall_s"] / o["pool_wall_s"]
        lines.append(f"  the same {o['flights']} in-process flights on {o['pool']}: {o['pool_wall_s']:.2f} s; on "
                     f"{o['dask']}, already running: {o['dask_wall_s']:.2f} s, {ratio:.2f}x the pool (starting the "
                     f"cluster took {o['start_s']:.2f} s more)")
    return "\n".join(lines)
