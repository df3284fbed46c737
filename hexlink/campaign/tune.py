"""`hexlink tune`: gains from flights. scipy's differential evolution over the SMC's (lambda, k_D, delta) or the PID's
(kp, ki, kd) per axis, each candidate flown over a robustness set of flights by the campaign engines (the
vectorised kernel: a whole generation of candidates times the set in one batch), then judged on a held-out set
next to the paper's gains and the defaults.

The cost of a gain set is the mean over the set's flights of

    sum over z, roll, pitch, yaw of IAE / IAE of the default gains on the nominal flight
    + CHATTER_WEIGHT x sum over the axes of the steady chattering (full command swings per second, last 2 s)
    + PEAK_WEIGHT x peak U1 / (m g)

and a flight that diverges or ends on the ground costs FAILED_COST. The SMC's boundary layer is searched as
g = (a / delta) h, kept under LIMIT_MARGIN of the sampled-control limit for the set's largest loop delay
(docs/paper.md section 5), so no candidate breaks it; a PID candidate whose discretised loop is unstable at the
rate (``firmware_model.control.sampling_limits``) costs FAILED_COST without flying.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.gains import PidAxis, load_preset
from firmware_model.control.sampling_limits import (
    PID_STABLE_BELOW,
    channel_authority,
    max_stable_gain,
    pid_spectral_radius,
)
from firmware_model.params import AXIS_CODES, CONTROLLERS
from hexlink.campaign import engines
from hexlink.campaign.spec import CampaignSpec, flight_key

AXES = ("z", "roll", "pitch", "yaw")
PARAM_CODES = dict(AXIS_CODES)            # the flight controller's parameter names: SMC_RLL_KD, ...
CHATTER_WEIGHT = 0.05
PEAK_WEIGHT = 0.5
FAILED_COST = 1e3
LIMIT_MARGIN = 0.5
SMC_BOUNDS = {"lam": (0.2, 60.0), "k_d": (0.05, 100.0)}          # log-uniform search ranges
PID_BOUNDS = {"kp": (0.05, 100.0), "ki": (0.001, 20.0), "kd": (0.005, 20.0)}
G_MIN = 0.01


@dataclass
class TuneResult:
    controller: str
    rate_hz: float
    gains: dict[str, dict[str, float]]            # axis -> gain -> value
    cost: float
    evaluations: int
    flights: int
    generations: int
    held_out: dict[str, dict] = field(default_factory=dict)     # gain set name -> {cost, iae medians, ...}
    robust_costs: dict[str, float] = field(default_factory=dict)  # gain set name -> cost over the robustness set


class TuneInterrupted(KeyboardInterrupt):
    """Ctrl-C on `hexlink tune`: how far the search got and the best cost it had flown; nothing is written."""

    def __init__(self, problem: Problem, done: int, generations: int):
        text = f"interrupted after {done} of {generations} generations ({problem.evaluations} gain sets flown)"
        if problem.best_x is not None:
            text += (f": the best so far costs {problem.best_cost:.4g} over the robustness set (the default gains "
                     f"{problem.default_cost:.4g})")
        super().__init__(text + "; not judged on the held-out set, nothing written (fewer --generations end sooner)")


def _flights(spec: CampaignSpec) -> list[dict]:
    return [f.inputs for f in spec.flights()]


def _max_delay_periods(flights: list[dict], rate_hz: float) -> float:
    worst = max((float(f.get("loop_delay_ms", 0.0)) + float(f.get("link_delay_ms", 0.0))
                 + float(f.get("jitter_ms", 0.0)) for f in flights), default=0.0)
    return worst * 1e-3 * rate_hz


class Problem:
    """The decision vector <-> gains, and the cost of a population of candidates over the robustness set."""

    def __init__(self, controller: str, robust: CampaignSpec, preset: str = "default"):
        if controller not in ("smc", "pid"):
            raise ValueError("hexlink tune tunes smc or pid")
        self.controller, self.preset = controller, preset
        self.flights = _flights(robust)
        if not self.flights:
            raise ValueError("the robustness set has no flights")
        for f in self.flights:
            if any(k == "controller" or k.startswith("gain.") for k in f):
                raise ValueError("the robustness set gives the flights, not the controller or its gains")
        rates = {float(f.get("rate_hz", 400.0)) for f in self.flights}
        if len(rates) != 1:
            raise ValueError("the robustness set must fly one controller rate")
        self.rate_hz = rates.pop()
        if not self.rate_hz > 0:
            raise ValueError("tune a sampled controller: rate_hz > 0")
        self.airframe = load_fc_airframe()
        self.base = load_preset(preset)
        h = 1.0 / self.rate_hz
        self.g_max = LIMIT_MARGIN * max_stable_gain(_max_delay_periods(self.flights, self.rate_hz))
        self.h = h
        self.evaluations = 0
        self.flown = 0
        self.best_x: np.ndarray | None = None          # the best candidate the search has flown, and its cost
        self.best_cost = math.inf
        default = self.fly_gains(self._preset_gains(load_preset("default")), count=False)
        nominal = default[0]
        if nominal.get("error") or nominal.get("iae_z") is None:
            raise ValueError(f"the robustness set's first flight, which sets the cost's scale, failed with the "
                             f"default gains: {nominal.get('error')}")
        self.iae_ref = {a: max(nominal[f"iae_{a}"], 1e-9) for a in AXES}
        self.default_cost = self.cost(default)

    # --- the decision vector ---------------------------------------------------------------------------------
    @property
    def bounds(self) -> list[tuple[float, float]]:
        out = []
        for _ in AXES:
            if self.controller == "smc":
                out += [tuple(math.log(v) for v in SMC_BOUNDS["lam"]), tuple(math.log(v) for v in SMC_BOUNDS["k_d"]),
                        (math.log(G_MIN), math.log(self.g_max))]
            else:
                out += [tuple(math.log(v) for v in PID_BOUNDS[k]) for k in ("kp", "ki", "kd")]
        return out

    def gains_of(self, x: np.ndarray) -> dict[str, dict[str, float]]:
        out = {}
        for i, axis in enumerate(AXES):
            a, b, c = (float(math.exp(v)) for v in x[3 * i:3 * i + 3])
            if self.controller == "smc":
                delta = channel_authority(axis, self.airframe) * b * self.h / c      # g = (b_axis k_D / delta) h
                out[axis] = {"lam": a, "k_d": b, "delta": delta}
            else:
                out[axis] = {"kp": a, "ki": b, "kd": c}
        return out

    def _preset_gains(self, preset) -> dict[str, dict[str, float]]:
        if self.controller == "smc":
            return {a: {"lam": preset.smc.axis(a).lam, "k_d": preset.smc.axis(a).k_d,
                        "delta": preset.smc.axis(a).delta} for a in AXES}
        return {a: {"kp": preset.pid.axis(a).kp, "ki": preset.pid.axis(a).ki, "kd": preset.pid.axis(a).kd}
                for a in AXES}

    def x_of(self, gains: dict[str, dict[str, float]]) -> np.ndarray:
        x = []
        for axis in AXES:
            g = gains[axis]
            if self.controller == "smc":
                ratio = channel_authority(axis, self.airframe) * g["k_d"] * self.h / g["delta"]
                x += [math.log(g["lam"]), math.log(g["k_d"]), math.log(ratio)]
            else:
                x += [math.log(g["kp"]), math.log(g["ki"]), math.log(g["kd"])]
        return np.array(x)

    # --- flying ----------------------------------------------------------------------------------------------
    def _unstable(self, gains: dict[str, dict[str, float]]) -> bool:
        if self.controller != "pid":
            return False
        for axis in AXES:
            base = self.base.pid.axis(axis)
            g = PidAxis(gains[axis]["kp"], gains[axis]["ki"], gains[axis]["kd"], base.n, base.output_min,
                        base.output_max)
            if pid_spectral_radius(g, channel_authority(axis, self.airframe), self.rate_hz) >= PID_STABLE_BELOW:
                return True
        return False

    def inputs(self, gains: dict[str, dict[str, float]], flight: dict) -> dict:
        return {**flight, "controller": self.controller, "preset": self.preset,
                **{f"gain.{self.controller}.{a}.{k}": v for a, g in gains.items() for k, v in g.items()}}

    def fly_gains(self, gains: dict[str, dict[str, float]], flights: list[dict] | None = None,
                  count: bool = True) -> list[dict]:
        return self.fly_population([gains], flights, count)[0]

    def fly_population(self, population: list[dict], flights: list[dict] | None = None,
                       count: bool = True) -> list[list[dict]]:
        flights = self.flights if flights is None else flights
        batch = []
        for c, gains in enumerate(population):
            for j, f in enumerate(flights):
                inputs = self.inputs(gains, f)
                batch.append((flight_key(inputs), c * len(flights) + j, inputs))
        size = engines.chunk_size("kernel", None, [inputs for _, _, inputs in batch[:len(flights)]])
        rows = [row for k in range(0, len(batch), size) for row in engines.fly_chunk("auto", batch[k:k + size])]
        if count:
            self.evaluations += len(population)
            self.flown += len(batch)
        return [rows[c * len(flights):(c + 1) * len(flights)] for c in range(len(population))]

    def flight_cost(self, row: dict) -> float:
        if row.get("error") or row.get("iae_z") is None:
            return FAILED_COST
        iae = [row[f"iae_{a}"] for a in AXES]
        if not all(math.isfinite(v) for v in iae) or not row.get("lifted_off") or abs(row["final_error_z_m"]) > 2.0:
            return FAILED_COST
        mg = self.airframe.body.mass_kg * self.airframe.body.gravity_mps2
        chatter = sum(row.get(f"steady_chatter_{a}") or 0.0 for a in AXES)
        return (sum(v / self.iae_ref[a] for v, a in zip(iae, AXES)) + CHATTER_WEIGHT * chatter
                + PEAK_WEIGHT * row["peak_thrust_N"] / mg)

    def cost(self, rows: list[dict]) -> float:
        return float(np.mean([self.flight_cost(r) for r in rows]))

    def population_cost(self, xs: np.ndarray) -> np.ndarray:
        """Vectorised objective: xs has one candidate per column (scipy's vectorized=True)."""
        pop = [self.gains_of(xs[:, i]) for i in range(xs.shape[1])]
        fly = [i for i, g in enumerate(pop) if not self._unstable(g)]
        out = np.full(len(pop), FAILED_COST)
        if fly:
            for i, rows in zip(fly, self.fly_population([pop[i] for i in fly])):
                out[i] = self.cost(rows)
        self.evaluations += len(pop) - len(fly)
        i = int(np.argmin(out))
        if out[i] < self.best_cost:
            self.best_x, self.best_cost = xs[:, i].copy(), float(out[i])
        return out


def tune(controller: str, robust: CampaignSpec, held_out: CampaignSpec, generations: int = 20, popsize: int = 8,
         seed: int = 0, preset: str = "default", progress: bool = True) -> TuneResult:
    from scipy.optimize import differential_evolution  # noqa: PLC0415 - scipy.optimize: loaded when a tuning runs
    problem = Problem(controller, robust, preset)
    start_gains = problem._preset_gains(load_preset(preset))
    start = problem.x_of(start_gains)
    lo, hi = np.array(problem.bounds).T
    start = np.clip(start, lo, hi)
    bar = None
    if progress:
        bar = tqdm(total=generations, desc=f"tune {controller}", unit="gen", dynamic_ncols=True, file=sys.stderr)

    done = [0]

    def step(*_args, **_kw) -> bool:
        done[0] += 1
        if bar:
            bar.update()
        return False
    try:
        res = differential_evolution(problem.population_cost, problem.bounds, maxiter=generations, popsize=popsize,
                                     seed=seed, x0=start, vectorized=True, updating="deferred", polish=False,
                                     tol=1e-6, callback=step)
        if bar:
            bar.close()
        best, cost = problem.gains_of(res.x), float(res.fun)
        start_cost = problem.cost(problem.fly_gains(start_gains, count=False))
        if start_cost <= cost:      # nothing beat the start (whose round trip through the search space is inexact)
            best, cost = start_gains, start_cost
        out = TuneResult(controller, problem.rate_hz, best, cost, problem.evaluations, problem.flown, int(res.nit))
        _judge(problem, out, _flights(held_out))
    except KeyboardInterrupt:
        if bar:
            bar.close()
        raise TuneInterrupted(problem, done[0], generations) from None
    return out


def _judge(problem: Problem, out: TuneResult, held: list[dict]) -> None:
    """The tuned, default and paper gains flown over the robustness and the held-out sets, into ``out``."""
    sets = {"tuned": out.gains, "default": problem._preset_gains(load_preset("default")),
            "paper": problem._preset_gains(load_preset("paper"))}
    for name, gains in sets.items():
        out.robust_costs[name] = out.cost if name == "tuned" else problem.cost(problem.fly_gains(gains, count=False))
        rows = problem.fly_gains(gains, held, count=False)
        costs = [problem.flight_cost(r) for r in rows]
        ok = [r for r, c in zip(rows, costs) if c < FAILED_COST]
        out.held_out[name] = {
            "cost": float(np.mean(costs)), "failed": len(rows) - len(ok), "flights": len(rows),
            **{f"iae_{a}": float(np.median([r[f"iae_{a}"] for r in ok])) if ok else math.nan for a in AXES},
            "steady_chatter": float(np.median([sum(r.get(f"steady_chatter_{a}") or 0 for a in AXES) for r in ok]))
            if ok else math.nan}


def parm_text(result: TuneResult) -> str:
    """A parameter file any ground station loads (MAVProxy `param load`, Mission Planner, QGroundControl)."""
    lines = [f"# hexlink tune: {result.controller} at {result.rate_hz:g} Hz, cost {result.cost:.4g} over the "
             f"robustness set ({result.flights} flights, {result.evaluations} gain sets)"]
    names = {"lam": "LAMBDA", "k_d": "KD", "delta": "DELTA", "kp": "KP", "ki": "KI", "kd": "KD"}
    prefix = "SMC" if result.controller == "smc" else "PID"
    for axis in AXES:
        for k, v in result.gains[axis].items():
            lines.append(f"{prefix}_{PARAM_CODES[axis]}_{names[k]} {v:.6g}")
    lines.append(f"HX_CTRL {CONTROLLERS.index(result.controller)}")
    return "\n".join(lines) + "\n"


def report_text(result: TuneResult) -> str:
    lines = [f"Tuned {result.controller.upper()} at {result.rate_hz:g} Hz: {result.generations} generations, "
             f"{result.evaluations} gain sets, {result.flights} flights; robustness-set cost {result.cost:.4g}",
             f"{'axis':<7}" + "".join(f"{k:>12}" for k in result.gains["z"])]
    for axis in AXES:
        lines.append(f"{axis:<7}" + "".join(f"{v:>12.4g}" for v in result.gains[axis].values()))
    lines.append("")
    lines.append("Mean cost (lower is better) over the robustness set and over the held-out set (flights the tuner "
                 "never saw); on the held-out set: failed flights, median IAE, median steady chattering (swings/s, "
                 "all axes)")
    lines.append(f"{'gains':<9}{'robust':>9}{'held-out':>10}{'failed':>8}" + "".join(f"{'iae ' + a:>11}" for a in AXES)
                 + f"{'chatter':>10}")
    for name, h in result.held_out.items():
        lines.append(f"{name:<9}{result.robust_costs.get(name, math.nan):>9.4g}{h['cost']:>10.4g}"
                     f"{h['failed']:>5}/{h['flights']:<2}"
                     + "".join(f"{h[f'iae_{a}']:>11.4g}" for a in AXES) + f"{h['steady_chatter']:>10.3g}")
    return "\n".join(lines)


def write_outputs(result: TuneResult, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    parm = out_dir / f"tuned_{result.controller}.parm"
    parm.write_text(parm_text(result))
    rep = out_dir / f"tuned_{result.controller}.txt"
    rep.write_text(report_text(result) + "\n")
    js = out_dir / f"tuned_{result.controller}.json"
    js.write_text(json.dumps({"controller": result.controller, "rate_hz": result.rate_hz, "gains": result.gains,
                              "cost": result.cost, "evaluations": result.evaluations, "flights": result.flights,
                              "generations": result.generations, "held_out": result.held_out,
                              "robust_costs": result.robust_costs}, indent=2))
    return [parm, rep, js]
