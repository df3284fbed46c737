"""A campaign file: a base flight, a grid and/or a random sample over any flight input, and seeds
(docs/campaigns.md has every key).

    name = "smc-vs-pid-link"
    engine = "auto"                  # kernel | inprocess | wire | sitl | auto (the kernel where it can fly)
    [base]                           # the inputs every flight starts from (hexlink.campaign.flights.INPUTS)
    rate_hz = 400
    fidelity = "rigid_body"
    duration_s = 10
    [grid]                           # every combination of these lists ([[grid]] tables: the union of several)
    controller = ["smc", "pid"]
    loss = [0.0, 0.1, 0.2]
    [random]                         # n draws, seeded; each axis a distribution
    n = 20
    seed = 1
    mass_kg = {uniform = [1.8, 10.0]}
    [seeds]                          # each flight of grid x random flown once per seed (input "seed")
    count = 3
    [sensor_faults]                  # named sensor-fault specs: the input sensor_fault takes a name
    none = ""
    gps_glitch = "gps_glitch@20-25=5"

A file is checked whole when it is read: unknown keys, unknown inputs, a distribution that is not one, an empty grid
axis: each is a ``CampaignError`` naming the file and the key. Flights come out in a fixed order with a key that
is a digest of their inputs, so a campaign resumed or re-run finds the flights it already has.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import random
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from hexlink.campaign.catalog import ENGINES, shipped_dir
from hexlink.campaign.flights import INPUTS, canonical, check_inputs
from sim.sensors.faults import SensorFaultError, parse_sensor_faults

DISTRIBUTIONS = {
    "uniform": "[low, high]: uniform",
    "loguniform": "[low, high]: uniform in log (both > 0)",
    "normal": "[mean, sd]: Gaussian",
    "choice": "[a, b, ...]: one of the values, equally likely",
    "integers": "[low, high]: a whole number, both included",
}
TOP_KEYS = {"name", "description", "engine", "base", "grid", "random", "seeds", "chunk", "report", "sensor_faults"}


class CampaignError(ValueError):
    pass


@dataclass(frozen=True)
class Flight:
    key: str                 # digest of the inputs: the flight's identity in the results table
    index: int               # its place in the campaign's order
    inputs: dict


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    engine: str = "auto"
    description: str = ""
    base: dict = field(default_factory=dict)
    grids: tuple[dict, ...] = ()           # each a table of lists; the flights are the union of their products
    random_n: int = 0
    random_seed: int = 0
    random_axes: dict = field(default_factory=dict)
    seeds: tuple[int, ...] = ()
    chunk: int | None = None               # flights per task; None: the engine's own size
    report: dict = field(default_factory=dict)   # plots: heatmap = [x, y, metric], ...
    source: str = ""
    sensor_faults: dict = field(default_factory=dict)   # name -> a sensor-fault spec (the input sensor_fault)

    def flights(self) -> list[Flight]:
        """Every flight: base, then grid x random x seeds, in a fixed order."""
        grid_rows = [dict(zip(grid, combo)) for grid in self.grids
                     for combo in itertools.product(*grid.values())] or [{}]
        random_rows = self._random_rows() or [{}]
        seed_rows = [{"seed": s} for s in self.seeds] or [{}]
        out: list[Flight] = []
        for g, r, s in itertools.product(grid_rows, random_rows, seed_rows):
            inputs = canonical(self.named({**self.base, **g, **r, **s}))
            out.append(Flight(flight_key(inputs), len(out), inputs))
        keys = [f.key for f in out]
        if len(set(keys)) != len(keys):
            raise CampaignError(f"{self.source or self.name}: two flights have the same inputs (a grid value "
                                "repeated, or a random axis that draws the same value twice)")
        return out

    def named(self, inputs: dict) -> dict:
        """The inputs with ``sensor_fault`` (a name of the [sensor_faults] table) resolved into ``sensor_faults``."""
        if "sensor_fault" not in inputs:
            return inputs
        name = inputs["sensor_fault"]
        if not isinstance(name, str) or name not in self.sensor_faults:
            raise CampaignError(f"{self.source or self.name}: sensor_fault = {name!r} is not a name of the "
                                f"[sensor_faults] table; known: {sorted(self.sensor_faults)}")
        return {**inputs, "sensor_faults": self.sensor_faults[name]}

    @property
    def grid(self) -> dict:
        """Every grid axis with all its values (over all grids), in order of appearance."""
        out: dict[str, list] = {}
        for grid in self.grids:
            for k, values in grid.items():
                out.setdefault(k, [])
                out[k] += [v for v in values if v not in out[k]]
        return out

    def _random_rows(self) -> list[dict]:
        if not self.random_n:
            return []
        rng = random.Random(self.random_seed)
        rows = []
        for _ in range(self.random_n):
            rows.append({name: draw(rng, dist) for name, dist in self.random_axes.items()})
        return rows


def flight_key(inputs: dict) -> str:
    text = json.dumps(inputs, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def draw(rng: random.Random, dist: dict):
    (kind, args), = dist.items()
    if kind == "uniform":
        return rng.uniform(*args)
    if kind == "loguniform":
        return math.exp(rng.uniform(math.log(args[0]), math.log(args[1])))
    if kind == "normal":
        return rng.gauss(*args)
    if kind == "choice":
        return rng.choice(args)
    return rng.randint(int(args[0]), int(args[1]))


def _check_dist(where: str, dist) -> None:
    if not isinstance(dist, dict) or len(dist) != 1:
        raise CampaignError(f"{where}: a distribution is one of {sorted(DISTRIBUTIONS)} = [...], e.g. "
                            "{uniform = [1.8, 10.0]}")
    (kind, args), = dist.items()
    if kind not in DISTRIBUTIONS:
        raise CampaignError(f"{where}: unknown distribution {kind!r}; known: {sorted(DISTRIBUTIONS)}")
    if not isinstance(args, list) or not args:
        raise CampaignError(f"{where}: {kind} takes a list ({DISTRIBUTIONS[kind]})")
    if kind == "choice" and not all(isinstance(a, (str, int, float)) for a in args):
        raise CampaignError(f"{where}: choice takes plain values (numbers, strings, true/false)")
    if kind != "choice":
        if len(args) != 2 or not all(isinstance(a, (int, float)) and math.isfinite(a) for a in args):
            raise CampaignError(f"{where}: {kind} takes two finite numbers ({DISTRIBUTIONS[kind]})")
        if kind in ("uniform", "loguniform", "integers") and args[0] > args[1]:
            raise CampaignError(f"{where}: {kind} needs low <= high, got {args}")
        if kind == "loguniform" and args[0] <= 0:
            raise CampaignError(f"{where}: loguniform needs low > 0")
        if kind == "normal" and args[1] < 0:
            raise CampaignError(f"{where}: normal needs sd >= 0")
        if kind == "integers" and not all(isinstance(a, int) for a in args):
            raise CampaignError(f"{where}: integers takes whole numbers")


def _check_input_name(where: str, name: str) -> None:
    if name not in INPUTS and not any(name.startswith(p) for p in ("vehicle.", "model.", "gain.", "sitl.")):
        raise CampaignError(f"{where}: unknown flight input {name!r}; known: {sorted(INPUTS)} and "
                            "vehicle.<section>.<key>, model.<section>.<key>, gain.<smc|pid>.<axis>.<key>, "
                            "sitl.<option> (scenario flights)")


REPORT_KEYS = {"by": "list of inputs", "table": "list of metrics", "heatmap": "[x input, y input, metric]",
               "distribution": "list of metrics", "compare": "list of metrics"}


def from_dict(data: dict, source: str = "") -> CampaignSpec:
    """A campaign from its TOML table, checked whole: a ``CampaignError`` names the file and the key."""
    try:
        return _from_dict(data, source)
    except CampaignError:
        raise
    except (TypeError, ValueError, AttributeError, KeyError) as e:
        raise CampaignError(f"{source or 'campaign'}: {type(e).__name__}: {e}") from None


def _check_report(where: str, report) -> None:
    if not isinstance(report, dict):
        raise CampaignError(f"{where} [report]: a table with {sorted(REPORT_KEYS)}")
    for k, v in report.items():
        if k not in REPORT_KEYS:
            raise CampaignError(f"{where} [report]: unknown key {k!r}; known: {sorted(REPORT_KEYS)}")
        if not (isinstance(v, list) and v and all(isinstance(x, str) for x in v)):
            raise CampaignError(f"{where} [report] {k}: {REPORT_KEYS[k]}, as a list of names")
        if k == "heatmap" and len(v) != 3:
            raise CampaignError(f"{where} [report] heatmap: {REPORT_KEYS[k]}")


def _from_dict(data: dict, source: str = "") -> CampaignSpec:
    where = source or "campaign"
    if not isinstance(data, dict):
        raise CampaignError(f"{where}: a campaign is a table")
    for key, kind in (("base", dict), ("random", dict)):
        if not isinstance(data.get(key, {}), kind):
            raise CampaignError(f"{where}: [{key}] must be a table")
    raw = data.get("grid", {})
    if not (isinstance(raw, dict) or (isinstance(raw, list) and all(isinstance(g, dict) for g in raw))):
        raise CampaignError(f"{where}: grid is a table of lists, or [[grid]] tables")
    unknown = set(data) - TOP_KEYS
    if unknown:
        raise CampaignError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(TOP_KEYS)}")
    name = data.get("name") or (Path(source).stem if source else "")
    if not isinstance(name, str) or not name:
        raise CampaignError(f"{where}: name must be a non-empty string")
    engine = data.get("engine", "auto")
    if engine not in ENGINES:
        raise CampaignError(f"{where}: engine {engine!r}; expected one of {ENGINES}")
    base = dict(data.get("base", {}))
    raw_grid = data.get("grid", {})
    grids = tuple(dict(g) for g in (raw_grid if isinstance(raw_grid, list) else [raw_grid] if raw_grid else []))
    for k in base:
        _check_input_name(f"{where} [base]", k)
    for grid in grids:
        for k, values in grid.items():
            _check_input_name(f"{where} [grid]", k)
            if not isinstance(values, list) or not values:
                raise CampaignError(f"{where} [grid] {k}: a non-empty list of values")
    grid = {k: v for g in grids for k, v in g.items()}
    rnd = dict(data.get("random", {}))
    random_n = rnd.pop("n", 0)
    random_seed = rnd.pop("seed", 0)
    if not isinstance(random_seed, int) or isinstance(random_seed, bool):
        raise CampaignError(f"{where} [random]: seed must be a whole number")
    if isinstance(random_n, bool) or not isinstance(random_n, int) or random_n < 0 or (rnd and random_n == 0):
        raise CampaignError(f"{where} [random]: n must be a whole number of draws >= 1 when axes are given")
    for k, dist in rnd.items():
        _check_input_name(f"{where} [random]", k)
        _check_dist(f"{where} [random] {k}", dist)
    seeds_tab = data.get("seeds", {})
    if isinstance(seeds_tab, list):
        seeds = tuple(seeds_tab)
    elif isinstance(seeds_tab, dict):
        extra = set(seeds_tab) - {"count", "first"}
        if extra:
            raise CampaignError(f"{where} [seeds]: unknown key(s) {sorted(extra)}; known: count, first")
        count, first = seeds_tab.get("count", 0), seeds_tab.get("first", 0)
        if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in (count, first)):
            raise CampaignError(f"{where} [seeds]: count and first must be whole numbers >= 0")
        seeds = tuple(range(first, first + count))
    else:
        raise CampaignError(f"{where}: seeds is a list of seeds or a table with count (and first)")
    if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds):
        raise CampaignError(f"{where}: seeds must be whole numbers >= 0")
    overlap = ((set(base) & set(grid)) | (set(grid) & set(rnd)) | (set(base) & set(rnd))
               | ({"seed"} & (set(base) | set(grid) | set(rnd)) if seeds else set()))
    if overlap:
        raise CampaignError(f"{where}: input(s) {sorted(overlap)} given twice (base, grid, random, seeds)")
    _check_report(where, data.get("report", {}))
    named = _check_named_faults(where, data.get("sensor_faults", {}))
    given = set(base) | set(grid) | set(rnd)
    if "sensor_fault" in given and "sensor_faults" in given:
        raise CampaignError(f"{where}: give sensor_fault (a name of [sensor_faults]) or sensor_faults, not both")
    chunk = data.get("chunk")
    if chunk is not None and (not isinstance(chunk, int) or chunk < 1):
        raise CampaignError(f"{where}: chunk must be a whole number of flights >= 1")
    spec = CampaignSpec(name=name, engine=engine, description=str(data.get("description", "")), base=base,
                        grids=grids, random_n=random_n, random_seed=random_seed, random_axes=rnd, seeds=seeds,
                        chunk=chunk, report=dict(data.get("report", {})), source=source, sensor_faults=named)
    flights = spec.flights()
    try:
        check_inputs(flights[0].inputs)
        for f in flights[1:]:
            check_inputs(f.inputs)
    except ValueError as e:
        raise CampaignError(f"{where}: {e}") from None
    return spec


def _check_named_faults(where: str, table) -> dict[str, str]:
    """[sensor_faults]: names to specs as `--sensor-faults` takes them (``sim.sensors.faults``), each parsed now."""
    if not isinstance(table, dict):
        raise CampaignError(f"{where} [sensor_faults]: a table of names to sensor-fault specs, e.g. "
                            "gps_glitch = \"gps_glitch@20-25=5\"")
    for name, text in table.items():
        if not isinstance(text, str):
            raise CampaignError(f"{where} [sensor_faults] {name}: a spec string (\"\" for none), got {text!r}")
        try:
            parse_sensor_faults(text)
        except SensorFaultError as e:
            raise CampaignError(f"{where} [sensor_faults] {name}: {e}") from None
    return dict(table)


def load_campaign(path: str | Path) -> CampaignSpec:
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise CampaignError(f"{p}: no such campaign file") from None
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{p}: not TOML: {e}") from None
    return from_dict(data, str(p))


def shipped() -> dict[str, Path]:
    return {p.stem: p for p in sorted(shipped_dir().glob("*.toml"))}


def resolve(name_or_path: str) -> Path:
    """A file path, or the name of a campaign shipped with the package (``hexlink campaign list``)."""
    p = Path(name_or_path)
    if p.exists() or p.suffix == ".toml":
        return p
    found = shipped().get(name_or_path)
    if found is None:
        raise CampaignError(f"{name_or_path!r}: no such file and no shipped campaign of that name; shipped: "
                            f"{sorted(shipped())}")
    return found
