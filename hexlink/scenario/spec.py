"""A scenario file: the pair's options, a timeline of ground-station actions in simulated time, the disturbances,
and what must be true of the flight (docs/testing.md has every key).

    name = "takeoff-hold-land"
    duration_s = 40                        # simulated seconds; the simulator stops there
    [sitl]                                 # any `hexlink sitl` option, by its Python name
    controller = "smc"
    faults = "loss=0.1,seed=1"
    [disturbances]                         # the simulator's schedule (sim.disturbances), same keys as --disturbances
    thrust = [{t_start_s = 20, factor = 0.7}]
    [[timeline]]
    id = "takeoff"
    at_s = 1                               # simulated time; with `after`, seconds after that step ran
    do = "takeoff 5"
    [[expect]]
    what = "altitude"
    after = "takeoff"
    from_s = 10
    to_s = 20
    min = 4.9
    max = 5.1

A file is checked whole when it is read: unknown keys, unknown actions and expectations, a timeline that refers to
a step it does not have, options `hexlink sitl` refuses: each is a ``ScenarioError`` naming the file and the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from hexlink.link.config import ConfigError, from_dict
from hexlink.sitl.options import PairOptions
from sim.disturbances import DisturbanceSchedule, DisturbanceSpec

# action -> (number of arguments, what they are)
ACTIONS: dict[str, tuple[int, str]] = {
    "mode": (1, "a mode name (GUIDED, LOITER, RTL, LAND, ...)"),
    "arm": (0, ""),
    "disarm": (0, ""),
    "takeoff": (1, "the altitude [m]"),
    "goto": (3, "north, east and up from home [m]"),
    "land": (0, ""),
    "rtl": (0, ""),
    "param": (2, "a parameter name and its value"),
    "gcs": (1, "off (the ground station falls silent: no heartbeats) or on"),
}
EXPECTATIONS = {
    "altitude": "the true altitude stays within [min, max] over the window",
    "position": "the true position stays within max metres of target (north, east, up) over the window",
    "attitude": "the true roll, pitch or yaw (axis) stays within [min, max] degrees over the window",
    "touchdown": "the vertical speed at touchdown is at most max [m/s] (the last touchdown of the flight)",
    "disarmed": "the vehicle reports itself disarmed by to_s (triggered = false: it never does in the window)",
    "mode": "the vehicle reports mode `mode` within the window (triggered = false: never)",
    "failsafe": "the vehicle announces a failsafe (STATUSTEXT) within the window (triggered = false: never)",
    "chattering": "the chattering index of the motor commands (mean total variation, us/s) is at most max",
    "landed": "the vehicle is on the ground (altitude below 5 cm, not moving) at the end of the window",
}
ATTITUDE_AXES = ("roll", "pitch", "yaw")
# sitl options a scenario may not set: the runner owns them
RUNNER_OWNED = ("instance", "duration", "log_dir", "disturbances", "gcs", "firmware", "ardupilot_bin")


class ScenarioError(ValueError):
    """A scenario file that cannot be flown as written."""


@dataclass(frozen=True)
class Step:
    do: str
    at_s: float = 0.0
    after: str | None = None            # the id of an earlier step: at_s counts from when that step ran
    id: str | None = None

    @property
    def action(self) -> str:
        return self.do.split()[0].lower()

    @property
    def args(self) -> list[str]:
        return self.do.split()[1:]


@dataclass(frozen=True)
class Expect:
    what: str
    after: str | None = None            # a step id: the window counts from when it ran (else from t = 0)
    from_s: float = 0.0
    to_s: float = math.inf
    min: float | None = None
    max: float | None = None
    target: tuple[float, float, float] | None = None
    mode: str | None = None
    axis: str | None = None             # attitude: roll, pitch or yaw
    triggered: bool = True

    def describe(self) -> str:
        window = f"{self.from_s:g}-{self.to_s:g} s" + (f" after {self.after}" if self.after else "")
        bounds = {"altitude": f"z in [{self.min}, {self.max}] m",
                  "attitude": f"{self.axis} in [{self.min}, {self.max}] deg",
                  "position": f"within {self.max} m of {self.target}",
                  "touchdown": f"<= {self.max} m/s", "chattering": f"<= {self.max} us/s",
                  "mode": f"{'' if self.triggered else 'never '}{self.mode}",
                  "failsafe": "a failsafe" if self.triggered else "no failsafe",
                  "disarmed": "disarmed" if self.triggered else "never disarmed", "landed": "on the ground"}
        return f"{self.what} {bounds[self.what]} ({window})"


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    description: str = ""
    sitl: dict = field(default_factory=dict)
    disturbances: dict = field(default_factory=dict)
    timeline: tuple[Step, ...] = ()
    expect: tuple[Expect, ...] = ()
    known_failures: dict = field(default_factory=dict)   # controller -> why it fails this scenario
    path: str | None = None

    @property
    def known_failure(self) -> str | None:
        """Why this scenario's controller is known to fail it (``known_failures``), or None."""
        return self.known_failures.get(str(self.sitl.get("controller", "smc")))

    def options(self, **runner: object) -> PairOptions:
        """The pair's options: the scenario's ``[sitl]`` with the runner's own (instance, duration, log_dir)."""
        if not isinstance(self.sitl, dict):
            raise ScenarioError(f"{self.where}: [sitl] must be a table of `hexlink sitl` options")
        sitl = {k: tuple(v) if isinstance(v, list) else v for k, v in self.sitl.items()}
        try:
            return PairOptions.of(**{**sitl, "duration": self.duration_s, **runner})
        except (TypeError, ValueError) as exc:
            raise ScenarioError(f"{self.where}: [sitl]: {exc}") from exc

    @property
    def where(self) -> str:
        return self.path or self.name

    def with_sitl(self, **changes: object) -> Scenario:
        """The same scenario with some `[sitl]` options changed (e.g. ``controller="pid"``), renamed to say so."""
        suffix = ",".join(f"{k}={v}" for k, v in changes.items())
        return Scenario(name=f"{self.name}[{suffix}]", duration_s=self.duration_s, description=self.description,
                        sitl={**self.sitl, **changes}, disturbances=self.disturbances, timeline=self.timeline,
                        expect=self.expect, known_failures=self.known_failures, path=self.path)


def parse(data: dict, where: str = "scenario") -> Scenario:
    """A scenario from its TOML table, checked whole (``ScenarioError`` names the key)."""
    data = dict(data)
    try:
        timeline = tuple(from_dict(Step, s, f"{where}: timeline[{i}]") for i, s in enumerate(data.pop("timeline", [])))
        expect = tuple(from_dict(Expect, e, f"{where}: expect[{i}]") for i, e in enumerate(data.pop("expect", [])))
        sc = from_dict(Scenario, {**data, "timeline": (), "expect": ()}, where)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from exc
    sc = Scenario(name=sc.name, duration_s=sc.duration_s, description=sc.description, sitl=sc.sitl,
                  disturbances=sc.disturbances, timeline=timeline, expect=expect, known_failures=sc.known_failures,
                  path=where)
    _check(sc)
    return sc


def load(path: str | Path) -> Scenario:
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text())
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read it: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{p}: not TOML: {exc}") from exc
    return parse(data, str(p))


def library_dir() -> Path:
    """The shipped scenarios (``hexlink/data/scenarios``)."""
    return Path(__file__).resolve().parents[1] / "data" / "scenarios"


def library() -> list[Path]:
    return sorted(library_dir().glob("*.toml"))


def _check(sc: Scenario) -> None:
    w = sc.where
    if not (math.isfinite(sc.duration_s) and 0.0 < sc.duration_s <= 3600.0):
        raise ScenarioError(f"{w}: duration_s must be in (0, 3600] simulated seconds, got {sc.duration_s}")
    owned = sorted(set(sc.sitl) & set(RUNNER_OWNED))
    if owned:
        raise ScenarioError(f"{w}: [sitl] may not set {', '.join(owned)} (the runner sets them; disturbances go in "
                            f"a [disturbances] table)")
    sc.options()                                                    # every [sitl] option as `hexlink sitl` checks it
    if sc.disturbances:
        try:
            DisturbanceSchedule(DisturbanceSpec.from_dict(sc.disturbances))
        except (ConfigError, ValueError, TypeError) as exc:
            raise ScenarioError(f"{w}: [disturbances]: {exc}") from exc
    if not isinstance(sc.known_failures, dict) or not all(isinstance(v, str) and v.strip()
                                                          for v in sc.known_failures.values()):
        raise ScenarioError(f"{w}: [known_failures] maps a controller to why it fails, e.g. pid = \"...\"")
    ids: set[str] = set()
    for i, step in enumerate(sc.timeline):
        where = f"{w}: timeline[{i}] ({step.do!r})"
        if not step.do.split():
            raise ScenarioError(f"{where}: `do` is empty")
        if step.action not in ACTIONS:
            raise ScenarioError(f"{where}: unknown action {step.action!r}; known: {', '.join(ACTIONS)}")
        n, what = ACTIONS[step.action]
        if len(step.args) != n:
            raise ScenarioError(f"{where}: {step.action} takes {n} argument(s){': ' + what if what else ''}")
        if step.action in ("takeoff", "goto") or step.action == "param":
            for a in step.args[-1:] if step.action == "param" else step.args:
                try:
                    if not math.isfinite(float(a)):
                        raise ValueError
                except ValueError:
                    raise ScenarioError(f"{where}: {a!r} is not a finite number") from None
        if step.action == "gcs" and step.args[0].lower() not in ("on", "off"):
            raise ScenarioError(f"{where}: gcs takes on or off")
        if not (math.isfinite(step.at_s) and step.at_s >= 0.0):
            raise ScenarioError(f"{where}: at_s must be a non-negative number of simulated seconds")
        if step.after is not None and step.after not in ids:
            raise ScenarioError(f"{where}: after = {step.after!r} is not the id of an earlier step")
        if step.id is not None:
            if step.id in ids:
                raise ScenarioError(f"{where}: id {step.id!r} is used twice")
            ids.add(step.id)
    for i, e in enumerate(sc.expect):
        where = f"{w}: expect[{i}]"
        if e.what not in EXPECTATIONS:
            raise ScenarioError(f"{where}: unknown expectation {e.what!r}; known: {', '.join(EXPECTATIONS)}")
        if e.after is not None and e.after not in ids:
            raise ScenarioError(f"{where}: after = {e.after!r} is not the id of a step")
        if not e.from_s <= e.to_s:
            raise ScenarioError(f"{where}: from_s must not be after to_s")
        if e.what == "attitude" and e.axis not in ATTITUDE_AXES:
            raise ScenarioError(f"{where}: attitude needs axis = roll, pitch or yaw")
        need = {"altitude": ("min", "max"), "attitude": ("min", "max"), "position": ("max", "target"),
                "touchdown": ("max",), "chattering": ("max",), "mode": ("mode",)}.get(e.what, ())
        missing = [k for k in need if getattr(e, k) is None]
        if missing:
            raise ScenarioError(f"{where}: {e.what} needs {', '.join(missing)}")
