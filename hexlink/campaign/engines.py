"""The engines that fly a chunk of campaign flights, each returning one row per flight.

- ``kernel``: the vectorised flight kernel (``hexlink.flight.kernel``), all of a chunk's flights at once;
- ``inprocess``: the per-vehicle closed loop (``hexlink.flight.closed_loop``), one flight after another;
- ``wire``: the same loop through the sim link's MAVLink messages and whole-microsecond PWMs (bit for bit a lockstep
  SITL flight);
- ``sitl``: the two real processes on a free instance, in lockstep as fast as they go;
- ``auto``: the kernel for every flight it can fly, the in-process loop for the rest.

A flight that fails (bad inputs for this engine, a diverging plant) gives a row with its ``error`` and no metrics:
a property of the flight, not of the machine, so it is kept and not retried. A chunk whose worker dies is the
runner's business (``hexlink.campaign.runner``).
"""

from __future__ import annotations

import math
import multiprocessing
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from firmware_model.airframe import load_fc_airframe
from hexlink.campaign.flights import (
    MOTOR_OUT_S,
    check_inputs,
    fault_spec_text,
    metrics_row,
    motor_out_metrics,
    run_spec,
    samples,
    scenario_of,
    step_values,
)
from hexlink.flight.closed_loop import AXES, LIFT_OFF_M, RunSpec, run
from hexlink.flight.kernel import fly_batch, kernel_supports
from hexlink.flight.metrics import step_metrics
from hexlink.flight.mission import MISSIONS, Sensors
from hexlink.link.config import dump_toml
from hexlink.link.logs import STATE_COLUMNS
from hexlink.scenario.expectations import FAILSAFE_WORDS
from hexlink.scenario.runner import run as run_scenario
from hexlink.sitl.launcher import fly
from hexlink.sitl.options import PairOptions, body_overrides
from sim.params import load_vehicle

CHUNK_SIZES = {"kernel": 256, "auto": 256, "inprocess": 4, "wire": 2, "sitl": 1}
SITL_INSTANCE_START = 100       # the sitl engine claims free instances from here (docs/campaigns.md)


def parallel_kernel() -> bool:
    """The kernel on all of numba's threads, unless this process is one of several workers of a pool (each then
    flies on one thread, and the pool spreads the chunks over the cores)."""
    return multiprocessing.parent_process() is None and not _in_dask_worker()


def _in_dask_worker() -> bool:
    try:
        from distributed import get_worker  # noqa: PLC0415 - Dask is an optional extra, imported when a cluster is asked for
        get_worker()
        return True
    except (ImportError, ValueError):
        return False


SAMPLES_PER_CHUNK = 1_000_000   # the kernel's traces of a chunk: 88 bytes a sample, about 90 MB


def chunk_size(engine: str, given: int | None, flights: list[dict] | None = None) -> int:
    """Flights per task: the campaign's ``chunk``, else the engine's size, for the kernel no more than its traces'
    memory allows for the longest of ``flights``."""
    if given:
        return given
    size = CHUNK_SIZES[engine]
    if engine in ("kernel", "auto") and flights:
        longest, seen = 1, set()
        for inputs in flights:
            length = tuple(inputs.get(name) for name in ("duration_s", "rate_hz", "substeps", "record_every"))
            if length in seen:                # the traces' length depends on these alone: one flight of each
                continue
            seen.add(length)
            try:
                longest = max(longest, samples(run_spec(inputs)))
            except Exception:             # noqa: BLE001 - a flight that cannot be built fails in its own row
                continue
        size = max(1, min(size, SAMPLES_PER_CHUNK // longest))
    return size


def fly_chunk(engine: str, flights: list[tuple[str, int, dict]]) -> list[dict]:
    """Fly ``(key, index, inputs)`` flights with ``engine``; one row per flight, in the order given."""
    special = [f for f in flights if "mission" in f[2] or "scenario" in f[2]]
    if special:
        done = {f[0]: _scenario_row(f) if "scenario" in f[2] else _mission_row(f) for f in special}
        rest = [f for f in flights if f[0] not in done]
        by_key = {**done, **{r["key"]: r for r in (fly_chunk(engine, rest) if rest else [])}}
        return [by_key[f[0]] for f in flights]
    if engine == "sitl":
        return [_sitl_row(key, index, inputs) for key, index, inputs in flights]
    specs: list[RunSpec | None] = []
    errors: list[str | None] = []
    for _, _, inputs in flights:
        try:
            specs.append(run_spec(inputs))
            errors.append(None)
        except Exception as e:           # noqa: BLE001 - a flight's own bad input is its row's error
            specs.append(None)
            errors.append(f"{type(e).__name__}: {e}")
    use_kernel = [False] * len(flights)
    if engine in ("kernel", "auto"):
        for i, spec in enumerate(specs):
            if spec is None:
                continue
            try:
                why = kernel_supports(spec)
            except Exception as e:        # noqa: BLE001 - the flight's own bad input
                errors[i], specs[i] = f"{type(e).__name__}: {e}", None
                continue
            if why is None:
                use_kernel[i] = True
            elif engine == "kernel":
                errors[i] = f"the kernel cannot fly this: {why} (engine auto flies it in-process)"
                specs[i] = None
    rows: list[dict | None] = [None] * len(flights)
    by_every: dict[int, list[int]] = {}
    for i, k in enumerate(use_kernel):
        if k:
            by_every.setdefault(specs[i].record_every, []).append(i)
    for every, batch in by_every.items():         # the metrics need the traces at each flight's record_every
        t0 = time.perf_counter()
        try:
            results = fly_batch([specs[i] for i in batch], record_every=every, parallel=parallel_kernel())
        except Exception:                   # noqa: BLE001 - one flight's fault: fly them one by one to find it
            for i in batch:
                alone = specs[i]
                rows[i] = _row(flights[i], "kernel", None,
                               lambda alone=alone, every=every: fly_batch([alone], every, parallel=False)[0],
                               time.perf_counter())
            continue
        wall = (time.perf_counter() - t0) / len(batch)
        for i, res in zip(batch, results):
            rows[i] = _row(flights[i], "kernel", wall, lambda res=res: res)
    for i, (flight, spec) in enumerate(zip(flights, specs)):
        if rows[i] is not None:
            continue
        if spec is None:
            rows[i] = _error_row(flight, engine, errors[i])
            continue
        wire = engine == "wire"
        t0 = time.perf_counter()
        rows[i] = _row(flight, "wire" if wire else "inprocess", None,
                       lambda spec=spec, wire=wire: run(replace(spec, wire=True) if wire else spec), t0)
    return rows  # type: ignore[return-value]


def _base(flight: tuple[str, int, dict], engine: str) -> dict:
    key, index, inputs = flight
    return {"key": key, "index": index, "engine": engine, **inputs}


def _error_row(flight, engine: str, error: str | None) -> dict:
    return {**_base(flight, engine), "error": error, "wall_s": 0.0}


def _row(flight, engine: str, wall: float | None, fly, t0: float | None = None) -> dict:
    try:
        result = fly()
        row = {**_base(flight, engine), **metrics_row(flight[2], result), "error": None}
    except Exception as e:               # noqa: BLE001 - recorded as the flight's error
        row = _error_row(flight, engine, f"{type(e).__name__}: {e}")
    row["wall_s"] = wall if wall is not None else time.perf_counter() - (t0 or time.perf_counter())
    return row


def _mission_row(flight) -> dict:
    """A mission flight: the autopilot in-process on the faulty link, as `hexlink experiment link-sweep` flies it
    (``hexlink.flight.mission.MISSIONS``)."""
    _, _, inputs = flight
    t0 = time.perf_counter()
    try:
        check_inputs(inputs)
        sensors = None
        if inputs.get("sensors", "state") == "raw":
            sensors = Sensors(float(inputs.get("imu_noise_x", 1.0)), inputs.get("gps_rate_hz"),
                              inputs.get("gps_latency_s"), inputs.get("sensor_faults") or None)
        cell = MISSIONS[inputs["mission"]](inputs.get("controller", "smc"), float(inputs.get("loss", 0.0)),
                                           float(inputs.get("link_delay_ms", 0.0)), int(inputs.get("seed", 0)),
                                           sensors=sensors)
        metrics = {k: v for k, v in cell.items() if k not in ("controller", "loss", "delay_ms")}
        row = {**_base(flight, "inprocess"), **metrics, "error": None}
    except Exception as e:               # noqa: BLE001 - recorded as the flight's error
        row = _error_row(flight, "inprocess", f"{type(e).__name__}: {e}")
    row["wall_s"] = time.perf_counter() - t0
    return row


def _scenario_row(flight) -> dict:
    """A scenario flight: the scenario file flown by a real SITL pair on a free instance, its verdict and checks."""
    _, _, inputs = flight
    t0 = time.perf_counter()
    try:
        result = run_scenario(scenario_of(inputs), instance_start=SITL_INSTANCE_START)
        failed = [c.description for c in result.checks if not c.passed]
        row = {**_base(flight, "sitl"), "verdict": result.verdict, "passed": result.passed,
               "checks": len(result.checks), "checks_failed": "; ".join(failed) or None,
               "failsafes": sum(1 for _, text in result.flown.texts if any(w in text.lower() for w in FAILSAFE_WORDS)),
               "command_retries": result.flown.retries, "sim_s": result.sim_s, "error": result.error}
    except Exception as e:               # noqa: BLE001 - recorded as the flight's error
        row = _error_row(flight, "sitl", f"{type(e).__name__}: {e}")
    row["wall_s"] = time.perf_counter() - t0
    return row


# --- SITL -----------------------------------------------------------------------------------------------------
LINK_INPUTS = ("faults", "loss", "link_delay_ms", "jitter_ms")


def sitl_spec(inputs: dict) -> RunSpec:
    """A SITL flight's description without its link faults (the relay flies those, not the in-process loop)."""
    return run_spec({k: v for k, v in inputs.items() if k not in LINK_INPUTS})


def sitl_options(inputs: dict, spec: RunSpec, log_dir: Path):
    """The pair's options for a campaign flight (an instance claimed when it starts); ``spec`` is its ``sitl_spec``."""
    if spec.rate_hz is None:
        raise ValueError("the sitl engine flies a sampled controller: rate_hz > 0")
    if spec.gains:
        raise ValueError("the sitl engine flies the presets' gains: gain.* inputs are for the in-process engines")
    if spec.delay_s:
        raise ValueError("the sitl engine has no loop_delay_ms: give the link a delay (link_delay_ms)")
    if spec.ideal_actuator:
        raise ValueError("the ideal-actuator diagnostics cannot be flown over PWM")
    dist = inputs.get("disturbance", "none")
    disturbances = None
    if spec.disturbance.motors:
        if spec.motor_detect_s is not None:
            raise ValueError("the SITL flight controller is never told of a failed motor: give motor_detect_ms = -1")
        if dist in ("jump", "load", "loss"):
            raise ValueError("the sitl engine flies a motor failure or a paper disturbance, not both")
        disturbances = log_dir / "motors.toml"
        disturbances.write_text(dump_toml({"motors": [asdict(m) for m in spec.disturbance.motors]}))
    return PairOptions.of(disturbances=str(disturbances) if disturbances else None,
        instance=None, clock="lockstep", speedup=0.0, rate=spec.rate_hz, physics_substeps=spec.resolved_substeps(),
        controller=spec.controller, preset=spec.preset, feedforward=spec.feedforward,
        reference=str(inputs.get("reference", "paper")), duration=spec.duration_s, log_dir=str(log_dir),
        plant=spec.fidelity, vehicle_set=body_overrides(spec.vehicle, load_vehicle()),
        airframe_set=body_overrides(spec.model, load_fc_airframe()),
        paper_disturbance=dist if dist in ("jump", "load", "loss") else None,
        disturbance_time=float(inputs.get("disturbance_time_s", 10.0)), noise=spec.noise is not None,
        seed=int(inputs.get("seed", 0)), faults=fault_spec_text(inputs))


def _sitl_row(key: str, index: int, inputs: dict) -> dict:
    flight = (key, index, inputs)
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="hexlink-campaign-") as tmp:
            spec = sitl_spec(inputs)
            opts: PairOptions = sitl_options(inputs, spec, Path(tmp))
            done = fly(opts, timeout_s=max(120.0, 20.0 * opts.sim.duration), instance_start=SITL_INSTANCE_START)
            row = {**_base(flight, "sitl"), **_sitl_metrics(inputs, spec, done), "error": None}
    except Exception as e:               # noqa: BLE001 - recorded as the flight's error
        row = _error_row(flight, "sitl", f"{type(e).__name__}: {e}")
    row["wall_s"] = time.perf_counter() - t0
    return row


def _sitl_metrics(inputs: dict, spec: RunSpec, flight) -> dict:
    """IAE and the step metrics from the simulator's state log; the link's statistics from its summary."""

    states = flight.states
    ref = step_values(spec.reference)
    row: dict = {}
    t = states[:, 0]
    columns = {axis: STATE_COLUMNS.index(axis) for axis in AXES}
    dist = inputs.get("disturbance", "none")
    t_end = float(inputs.get("disturbance_time_s", 10.0)) if dist in ("jump", "load", "loss") else None
    for axis in AXES:
        m = step_metrics(t, states[:, columns[axis]], ref[axis], t_end=t_end)
        row[f"iae_{axis}"] = float(flight.iae[axis])
        row[f"settling_{axis}_s"] = m["settling_time_s"]
        row[f"overshoot_{axis}_pct"] = m["overshoot_pct"]
        row[f"sse_{axis}"] = m["steady_state_error"]
    z = states[:, columns["z"]]
    row["final_error_z_m"] = float(ref["z"] - z[-1])
    if "motor_out" in inputs:
        truth = states[:, [columns[axis] for axis in AXES]]          # z, roll, pitch, yaw as the in-process traces
        row.update(motor_out_metrics(t, truth, float(inputs.get("motor_out_s", MOTOR_OUT_S))))
    row["lifted_off"] = bool(np.any(z > LIFT_OFF_M))
    sim = flight.summary.get("sim", {})
    for name in ("ticks", "dropped_frames", "resends"):
        v = sim.get(name)
        row[f"link_{name}"] = int(v) if isinstance(v, (int, float)) and math.isfinite(v) else None
    return row
