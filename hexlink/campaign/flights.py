"""One campaign flight: its inputs (a flat dict, one column each in the results table) as the in-process loop's
``RunSpec``, and its result as one row of metrics.

The inputs are the names below, plus three families that reach into the data files:
``vehicle.<section>.<key>`` (the true vehicle, e.g. ``vehicle.body.mass_kg``), ``model.<section>.<key>`` (the
controller's own airframe) and ``gain.<smc|pid>.<axis>.<key>`` (the gains preset, e.g. ``gain.smc.roll.k_d``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.gains import PidGains, SmcGains, load_preset, load_presets
from firmware_model.reference import PAPER_STEP, Reference, parse_reference
from hexlink.flight.closed_loop import AXES, RunResult, RunSpec
from hexlink.flight.metrics import chatter_scale, run_metrics, steady_chatter, touchdown_speed
from hexlink.flight.mission import MISSIONS
from hexlink.flight.variants import CONTROLLER_FIELDS
from hexlink.link.config import apply_overrides, toml_value
from hexlink.link.faults import parse_faults
from hexlink.scenario.spec import library_dir, load
from sim.disturbances import MotorFailure, paper_disturbance
from sim.noise import NoiseSpec
from sim.params import VehicleParams, load_vehicle
from sim.sensors.faults import parse_sensor_faults

INPUTS: dict[str, str] = {
    "controller": "smc | pid | pid_ff | pid_unclipped | pid_ff_unclipped | smc_true_mass | package.module:Class",
    "preset": "the gains preset (paper | default)",
    "fidelity": "the plant: paper | rigid_body",
    "rate_hz": "the controller's rate [Hz]; 0 flies the paper's continuous-time controller",
    "substeps": "physics steps per controller tick (default: steps of 1 ms or less)",
    "duration_s": "simulated seconds",
    "reference": "'paper' (the 5 m / 5 degree steps) or a schedule such as 'z=5;10:z=6,roll=5deg'",
    "disturbance": "the paper's disturbance at disturbance_time_s: none | jump | load | loss | noise",
    "disturbance_time_s": "when the paper's disturbance starts [s] (default 10)",
    "noise": "true: Gaussian sensor noise (the paper's standard deviations)",
    "seed": "the random streams of the sensor noise and the link faults",
    "mass_kg": "the true vehicle's mass [kg] (the controller keeps its own unless controller = smc_true_mass)",
    "inertia_scale": "the true vehicle's Ix, Iy, Iz times this",
    "loop_delay_ms": "a fixed loop delay added to every command [ms]",
    "faults": "sim-link faults, a SPEC as `hexlink sitl --faults` takes (docs/faults.md)",
    "loss": "sim-link random loss probability (added to faults)",
    "link_delay_ms": "sim-link one-way delay [ms] (added to faults)",
    "jitter_ms": "sim-link delay jitter [ms] (added to faults)",
    "motor_out": "a motor (1..6) fails at motor_out_s (default 5 s), making motor_factor (default 0) of its thrust",
    "motor_out_s": "when the motor fails [s]",
    "motor_factor": "what the failed motor still makes of its thrust command (0 dead, 0.5 a damaged propeller)",
    "motor_detect_ms": "the controller mixes without a dead motor this long after it fails (default 100 ms); "
                       "-1: it never learns of it",
    "record_every": "physics steps between the samples the metrics are computed from (default 1: every step, which "
                    "the chattering counts need)",
    "mission": "fly the autopilot instead of a reference: 'takeoff-hold-land' (GUIDED takeoff to 5 m, a 10 s hold, "
               "LAND) or 'waypoints' (AUTO: takeoff to 5 m, a 20 m square of waypoints, LAND); with controller, "
               "loss, link_delay_ms (+-30% jitter) and seed only",
    "sensors": "mission flights: 'state' (the default: the autopilot flies on the true state) or 'raw' (on its "
               "estimator from the raw sensors, docs/sensors.md; a clean link only)",
    "imu_noise_x": "raw-sensor mission flights: the IMU's white noise times this (default 1)",
    "gps_rate_hz": "raw-sensor mission flights: the GPS's rate [Hz] (default the vehicle file's, 5)",
    "gps_latency_s": "raw-sensor mission flights: the GPS's latency [s] (default the vehicle file's, 0.15)",
    "sensor_faults": "raw-sensor mission flights: sensor faults, inline as --sensor-faults takes them "
                     "('gps_lost@28', docs/sensors.md); '' none",
    "sensor_fault": "raw-sensor mission flights: a name of the campaign's [sensor_faults] table, whose spec the "
                    "flight's sensor_faults becomes (a label for the table and the plots)",
    "scenario": "fly a scenario file through a real SITL pair (a shipped scenario's name or a path; docs/testing.md), "
                "with controller, the sim-link faults and sitl.<option> (any `hexlink sitl` option) changed",
}
INT_INPUTS = {"seed", "substeps", "motor_out", "record_every"}
SCENARIO_INPUTS = {"scenario", "controller", "faults", "loss", "link_delay_ms", "jitter_ms", "seed"}
MISSION_INPUTS = {"mission", "controller", "loss", "link_delay_ms", "seed", "sensors", "imu_noise_x", "gps_rate_hz",
                  "gps_latency_s", "sensor_faults", "sensor_fault"}
SENSOR_INPUTS = {"imu_noise_x", "gps_rate_hz", "gps_latency_s", "sensor_faults", "sensor_fault"}
DEFAULTS = {"controller": "smc", "preset": "paper", "fidelity": "paper", "rate_hz": 400.0, "duration_s": 20.0,
            "reference": "paper", "disturbance": "none", "disturbance_time_s": 10.0, "noise": False, "seed": 0}
MOTOR_OUT_S = 5.0
MOTOR_DETECT_MS = 100.0
RECORD_EVERY = 1             # physics steps between recorded samples for the step metrics


@functools.lru_cache(maxsize=8)
def _nominal_vehicle() -> VehicleParams:
    return load_vehicle()


@functools.lru_cache(maxsize=8)
def _nominal_model():
    return load_fc_airframe()


@functools.lru_cache(maxsize=8)
def _preset(name: str):
    return load_preset(name)


@functools.lru_cache(maxsize=1)
def _preset_names() -> frozenset[str]:
    return frozenset(load_presets())


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def canonical(inputs: dict) -> dict:
    """The inputs with their numbers in one type each (whole-number inputs as int, the rest as float), so that
    ``rate_hz = 400`` and ``400.0`` are the same flight, with the same key, in the same column type."""
    out = {}
    for k, v in inputs.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            out[k] = v
        elif k in INT_INPUTS:
            out[k] = int(v) if isinstance(v, float) and v.is_integer() else v
        else:
            out[k] = float(v)
    return out


@functools.lru_cache(maxsize=64)
def _reference(text: str) -> Reference:
    return parse_reference(text)


def _family(inputs: dict, prefix: str) -> list[str]:
    return [f"{k[len(prefix):]}={toml_value(v)}" for k, v in sorted(inputs.items()) if k.startswith(prefix)]


def fault_spec_text(inputs: dict) -> str | None:
    """The sim-link fault SPEC of a flight (faults, loss, link_delay_ms, jitter_ms, seed), or None for a clean link."""
    parts = [inputs["faults"]] if inputs.get("faults") else []
    if inputs.get("loss"):
        parts.append(f"loss={inputs['loss']!r}")
    if inputs.get("link_delay_ms"):
        parts.append(f"delay={inputs['link_delay_ms']!r}ms")
    if inputs.get("jitter_ms"):
        parts.append(f"jitter={inputs['jitter_ms']!r}ms")
    if not parts:
        return None
    if "seed=" not in ",".join(parts):
        parts.append(f"seed={int(inputs.get('seed', 0))}")
    return ",".join(parts)


def _value(inputs: dict, name: str):
    return inputs.get(name, DEFAULTS.get(name))


def check_inputs(inputs: dict) -> None:
    """Every input named and of a sensible value: a ValueError naming the first that is not (cheap: no flight)."""
    for k in inputs:
        if k not in INPUTS and not k.startswith(("vehicle.", "model.", "gain.", "sitl.")):
            raise ValueError(f"unknown flight input {k!r}")
    for name in ("controller", "preset", "fidelity", "reference", "disturbance", "faults", "mission", "scenario"):
        if name in inputs and not isinstance(inputs[name], str):
            raise ValueError(f"{name} = {inputs[name]!r}: a string")
    for name in INT_INPUTS:
        v = inputs.get(name)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < (1 if name != "seed" else 0)):
            raise ValueError(f"{name} = {v!r}: a whole number >= {1 if name != 'seed' else 0}")
    for name in ("loss", "link_delay_ms", "jitter_ms"):
        v = inputs.get(name)
        if v is not None and not (_number(v) and v >= 0):
            raise ValueError(f"{name} = {v!r}: a finite number >= 0")
    if "scenario" in inputs:
        extra = {k for k in inputs if k not in SCENARIO_INPUTS and not k.startswith("sitl.")}
        if extra:
            raise ValueError(f"a scenario flight takes only {sorted(SCENARIO_INPUTS)} and sitl.<option>, not "
                             f"{sorted(extra)}")
        scenario_of(inputs)                  # the file is read and checked whole now
        return
    if any(k.startswith("sitl.") for k in inputs):
        raise ValueError("sitl.<option> inputs are for scenario flights")
    if "mission" in inputs:
        if inputs["mission"] not in MISSIONS:
            raise ValueError(f"mission {inputs['mission']!r}: expected one of {sorted(MISSIONS)}")
        extra = set(inputs) - MISSION_INPUTS
        if extra:
            raise ValueError(f"a mission flight takes only {sorted(MISSION_INPUTS)}, not {sorted(extra)}")
        if inputs.get("sensors", "state") not in ("state", "raw"):
            raise ValueError(f"sensors {inputs['sensors']!r}: expected 'state' or 'raw'")
        if inputs.get("sensors", "state") == "state" and SENSOR_INPUTS & set(inputs):
            raise ValueError(f"{sorted(SENSOR_INPUTS & set(inputs))} need sensors = 'raw'")
        if "sensor_fault" in inputs and "sensor_faults" not in inputs:
            raise ValueError("sensor_fault names a spec of a campaign file's [sensor_faults] table")
        if inputs.get("sensor_faults"):
            parse_sensor_faults(str(inputs["sensor_faults"]))             # a bad spec refused before any flight
        if _value(inputs, "controller") not in ("smc", "pid") and ":" not in str(inputs.get("controller")):
            raise ValueError("a mission flight flies smc, pid or a plug-in")
    if "noise" in inputs and not isinstance(inputs["noise"], bool):
        raise ValueError(f"noise = {inputs['noise']!r}: true or false")
    if _value(inputs, "preset") not in _preset_names():
        raise ValueError(f"preset {_value(inputs, 'preset')!r}: expected one of {sorted(_preset_names())}")
    c = _value(inputs, "controller")
    if c not in CONTROLLER_FIELDS and ":" not in str(c):
        raise ValueError(f"controller {c!r}: expected one of {sorted(CONTROLLER_FIELDS)} or package.module:Class")
    if _value(inputs, "fidelity") not in ("paper", "rigid_body"):
        raise ValueError(f"fidelity {_value(inputs, 'fidelity')!r}: expected paper or rigid_body")
    for name in ("rate_hz", "duration_s", "mass_kg", "inertia_scale", "loop_delay_ms", "loss", "link_delay_ms",
                 "jitter_ms", "disturbance_time_s"):
        v = inputs.get(name)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
                              or v < 0):
            raise ValueError(f"{name} = {v!r}: a finite number >= 0")
    m = inputs.get("motor_out")
    if m is not None and not 1 <= m <= 6:
        raise ValueError(f"motor_out = {m!r}: a motor 1..6")
    f = inputs.get("motor_factor")
    if f is not None and not (_number(f) and 0.0 <= f <= 1.0):
        raise ValueError(f"motor_factor = {f!r}: in [0, 1]")
    d = inputs.get("motor_detect_ms")
    if d is not None and not (_number(d) and (d == -1 or 0 <= d < 1e6)):
        raise ValueError(f"motor_detect_ms = {d!r}: >= 0, or -1 for never")
    t_out = inputs.get("motor_out_s", MOTOR_OUT_S)
    if m is not None and not (_number(t_out) and 0 <= t_out < float(_value(inputs, "duration_s"))):
        raise ValueError(f"motor_out_s = {t_out!r}: a time within the flight (0 <= t < duration_s)")
    if m is None and any(k in inputs for k in ("motor_out_s", "motor_factor", "motor_detect_ms")):
        raise ValueError("motor_out_s, motor_factor and motor_detect_ms need motor_out")
    for name in ("duration_s", "mass_kg", "inertia_scale"):
        if name in inputs and not inputs[name] > 0:
            raise ValueError(f"{name} must be > 0")
    if _value(inputs, "disturbance") not in ("none", "jump", "load", "loss", "noise"):
        raise ValueError(f"disturbance {_value(inputs, 'disturbance')!r}: none, jump, load, loss or noise")
    _reference(str(_value(inputs, "reference")))
    spec = fault_spec_text(inputs)
    if spec is not None:
        parse_faults(spec)
    for prefix, base in (("vehicle.", _nominal_vehicle()), ("model.", _nominal_model()),
                         ("gain.", _preset(_value(inputs, "preset")))):
        overrides = _family(inputs, prefix)
        if overrides:
            apply_overrides(base, overrides, prefix.rstrip("."))      # an unknown key or a bad value: refused now


def scenario_of(inputs: dict):
    """The scenario file of a scenario flight, with the flight's controller, link faults and sitl.<option> inputs."""
    name = str(inputs["scenario"])
    path = library_dir() / f"{name}.toml"
    sc = load(path if path.exists() and "/" not in name else name)
    changes = {k[len("sitl."):]: v for k, v in sorted(inputs.items()) if k.startswith("sitl.")}
    if "controller" in inputs:
        changes["controller"] = inputs["controller"]
    faults = fault_spec_text(inputs)
    if faults is not None:
        changes["faults"] = faults
    if changes:
        sc = sc.with_sitl(**changes)
        sc.options()                         # an option `hexlink sitl` refuses is refused now
    return sc


def run_spec(inputs: dict) -> RunSpec:
    """The in-process loop's description of a flight."""
    check_inputs(inputs)
    vehicle = _nominal_vehicle()
    if "mass_kg" in inputs:
        vehicle = vehicle.with_body(mass_kg=float(inputs["mass_kg"]))
    if "inertia_scale" in inputs:
        vehicle = vehicle.with_inertia_scale(float(inputs["inertia_scale"]))
    vehicle = apply_overrides(vehicle, _family(inputs, "vehicle."), "vehicle")
    key = _value(inputs, "controller")
    model = vehicle.airframe() if key == "smc_true_mass" else _nominal_model()
    model = apply_overrides(model, _family(inputs, "model."), "model")
    overrides = _family(inputs, "gain.")
    gains = None
    if overrides:
        if key not in CONTROLLER_FIELDS:
            raise ValueError("gain.* inputs change the built-in smc and pid, not a plug-in")
        preset = apply_overrides(_preset(_value(inputs, "preset")), overrides, "gains")
        gains = preset.smc if CONTROLLER_FIELDS[key]["controller"] == "smc" else preset.pid
    dist = _value(inputs, "disturbance")
    g = vehicle.body.gravity_mps2
    rate = float(_value(inputs, "rate_hz"))
    t_d = float(_value(inputs, "disturbance_time_s"))
    noisy = dist == "noise" or bool(_value(inputs, "noise"))
    spec = RunSpec(preset=_value(inputs, "preset"), gains=gains, fidelity=_value(inputs, "fidelity"),
                   vehicle=vehicle, model=model, disturbance=paper_disturbance(dist, vehicle.body.mass_kg, g, t_d),
                   noise=NoiseSpec(seed=int(_value(inputs, "seed"))) if noisy else None,
                   reference=_reference(str(_value(inputs, "reference"))),
                   duration_s=float(_value(inputs, "duration_s")),
                   rate_hz=rate if rate > 0 else None, substeps=inputs.get("substeps"),
                   delay_s=float(inputs.get("loop_delay_ms", 0.0)) / 1e3,
                   record_every=int(inputs.get("record_every", RECORD_EVERY)))
    spec = replace(spec, **CONTROLLER_FIELDS.get(key, dict(controller=key)))
    if "motor_out" in inputs:
        failure = MotorFailure(float(inputs.get("motor_out_s", MOTOR_OUT_S)), int(inputs["motor_out"]),
                               float(inputs.get("motor_factor", 0.0)))
        detect = float(inputs.get("motor_detect_ms", MOTOR_DETECT_MS))
        spec = replace(spec, disturbance=replace(spec.disturbance, motors=(*spec.disturbance.motors, failure)),
                       motor_detect_s=None if detect < 0 else detect / 1e3)
    faults = fault_spec_text(inputs)
    if faults is not None:
        if not hasattr(spec, "link"):
            raise ValueError("sim-link faults are flown by the sitl engine only in this version")
        spec = replace(spec, link=parse_faults(faults))
    return spec


def samples(spec: RunSpec) -> int:
    """How many trace samples a flight keeps (the memory a batch of them needs)."""
    sub = spec.resolved_substeps()
    steps = spec.duration_s * (spec.rate_hz or 1.0 / spec.physics_dt) * (sub if spec.rate_hz else 1)
    return int(steps // max(1, spec.record_every)) + 2


def step_values(reference: Reference) -> dict[str, float]:
    """The values the step metrics measure against: the reference's last setpoint."""
    sp = reference.segments[-1][1] if reference.segments else PAPER_STEP
    return {"z": sp.z, "roll": sp.roll, "pitch": sp.pitch, "yaw": sp.yaw}


def motor_out_metrics(t: np.ndarray, y: np.ndarray, t_fail: float) -> dict:
    """After a motor failure (``y``: z, roll, pitch, ... at times ``t``): the height lost below the altitude at the
    failure, the largest tilt, and whether the vehicle survived: still above 1 m and within 45 degrees of level over
    the last second."""
    after = t >= t_fail
    if not after.any():
        return {"alt_loss_m": None, "max_tilt_after_deg": None, "survived": None}
    z0 = float(np.interp(t_fail, t, y[:, 0]))
    tilt = np.degrees(np.maximum(np.abs(y[:, 1]), np.abs(y[:, 2])))
    last = t >= t[-1] - 1.0
    alive = bool(np.all(np.isfinite(y[last])) and np.all(y[last, 0] > 1.0) and np.all(tilt[last] < 45.0))
    return {"alt_loss_m": max(0.0, z0 - float(np.min(y[after, 0]))), "max_tilt_after_deg": float(np.max(tilt[after])),
            "survived": alive}


def metrics_row(inputs: dict, result: RunResult) -> dict:
    """The metrics of an in-process (or kernel) flight, flat: iae_<axis>, settling_<axis>_s, overshoot_<axis>_pct,
    sse_<axis>, chatter_<axis>_per_s, steady_chatter_<axis> (full swings per second over the last 2 s, as
    `hexlink experiment rate` counts them), peak_thrust_N, final_error_z_m, lifted_off, touchdown_mps (the sink
    rate at the last touchdown, from the recorded altitude; None if the vehicle never came down)."""
    spec = result.spec
    dist = _value(inputs, "disturbance")
    t_d = float(_value(inputs, "disturbance_time_s")) if dist in ("jump", "load", "loss") else None
    ref = spec.reference if isinstance(spec.reference, Reference) else Reference.constant(spec.reference)
    m = run_metrics(result, step_values(ref), disturbance_time=t_d)
    row: dict = {}
    for axis in AXES:
        a = m[axis]
        row[f"iae_{axis}"] = float(result.iae[axis])
        row[f"settling_{axis}_s"] = a["settling_time_s"]
        row[f"overshoot_{axis}_pct"] = a["overshoot_pct"]
        row[f"sse_{axis}"] = a["steady_state_error"]
        row[f"chatter_{axis}_per_s"] = a["chattering_per_s"]
    preset = _preset(spec.preset)
    if isinstance(spec.gains, SmcGains):             # the flight's own gains (gain.* inputs, the tuner's candidates)
        preset = replace(preset, smc=spec.gains)
    elif isinstance(spec.gains, PidGains):
        preset = replace(preset, pid=spec.gains)
    for i, axis in enumerate(AXES):
        scale = chatter_scale(preset, spec.controller, axis)
        row[f"steady_chatter_{axis}"] = steady_chatter(result.t, result.u[:, i], scale)
    row["peak_thrust_N"] = m["z"]["peak_thrust_N"]
    row["final_error_z_m"] = m["z"]["final_error_m"]
    row["lifted_off"] = bool(result.lifted_off)
    if "motor_out" in inputs:
        row.update(motor_out_metrics(result.t, result.y, float(inputs.get("motor_out_s", MOTOR_OUT_S))))
    z = result.y[:, 0]
    row["touchdown_mps"] = touchdown_speed(result.t, z, np.gradient(z, result.t)) if len(z) > 2 else None
    return row
