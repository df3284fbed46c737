"""A scenario file: the pair's options, a timeline of ground-station actions in simulated time, the disturbances,
and what must be true of the flight (docs/testing.md has every key).

    name = "takeoff-hold-land"
    duration_s = 40                        # simulated seconds; the simulator stops there
    [sitl]                                 # any `hexlink sitl` option, by its Python name
    controller = "smc"
    faults = "loss=0.1,seed=1"
    [disturbances]                         # the simulator's schedule (sim.disturbances), same keys as --disturbances
    thrust = [{t_start_s = 20, factor = 0.7}]
    [sensor_faults]                        # with sensors = "raw": the raw sensors' faults (sim.sensors.faults)
    gps_lost = [{t_start_s = 30}]
    [[timeline]]
    id = "takeoff"
    at_s = 1                               # simulated time; with `after`, seconds after that step ran
    do = "takeoff 5"
    [[timeline]]                           # a sensor fault (sensors = "raw"): scheduled in the simulator
    at_s = 30
    for_s = 10                             # how long it lasts; left out: to the end of the flight
    do = "sensor gps_glitch 20 0 0"
    [[expect]]
    what = "altitude"
    after = "takeoff"
    from_s = 10
    to_s = 20
    min = 4.9
    max = 5.1

A file is checked whole when it is read: unknown keys, unknown actions and expectations, a timeline that refers to
a step it does not have, options `hexlink sitl` refuses: each is a ``ScenarioError`` naming the file and the key.

A ``sensor`` step is a sensor fault (``sim.sensors.faults``: its kind, then its values separated by spaces) that
the simulator applies at a simulated time, so its time must be known before the flight: at_s from the start, or
``after`` another sensor step. A ground-station step runs when the vehicle acknowledges it, which is known only in
flight, so a sensor step after one is refused.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from hexlink.gcs import plans
from hexlink.gcs.client import MODES as MODE_NAMES
from hexlink.gcs.plans import Item, M, PlanError
from hexlink.link.airframe import Home
from hexlink.link.config import ConfigError, from_dict
from hexlink.sitl.options import PairOptions
from sim.disturbances import DisturbanceSchedule, DisturbanceSpec
from sim.sensors.faults import INF, SensorFaultError, SensorFaultSpec, parse_sensor_faults
from sim.sensors.faults import KINDS as FAULT_KINDS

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
    "upload": (1, "mission, fence or rally: the scenario's table of that name, by the mission protocol"),
    "start": (1, "mission: MAV_CMD_MISSION_START (AUTO, from the mission's start)"),
    "sensor": (-1, "a sensor fault's kind and its values (sim.sensors.faults), e.g. gps_lost or mag_offset 2e-5 0 0; "
                   "for_s: how long (left out: to the end)"),
}
SENSOR_ACTION = "sensor"
PLAN_KINDS = ("mission", "fence", "rally")
# [mission] items: word -> (fewest and most arguments, what they are); items[k] is mission item k + 1 (0 is home)
MISSION_ITEMS: dict[str, tuple[int, int, str]] = {
    "takeoff": (1, 1, "the altitude above home [m]"),
    "waypoint": (3, 4, "north, east, up from home [m], then optionally a hold there [s]"),
    "loiter": (4, 4, "north, east, up from home [m] and the seconds to hold there"),
    "land": (0, 2, "optionally where: north, east from home [m] (none: where it is)"),
    "rtl": (0, 0, ""),
    "jump": (2, 2, "the item number to jump to and how many times to repeat the jump (-1: for ever)"),
    "delay": (1, 1, "seconds to wait before the next item"),
    "speed": (1, 1, "the horizontal speed from here on [m/s]"),
}
FENCE_KINDS = {"max_alt": "Max Alt", "min_alt": "Min Alt", "circle": "Circle", "polygon": "Polygon"}
NEAR = ("home", "rally")
EXPECTATIONS = {
    "altitude": "the true altitude stays within [min, max] over the window",
    "position": "the true position stays within max metres of target (north, east, up) over the window",
    "attitude": "the true roll, pitch or yaw (axis) stays within [min, max] degrees over the window",
    "touchdown": "the vertical speed at touchdown is at most max [m/s] (the last touchdown of the flight)",
    "disarmed": "the vehicle reports itself disarmed by to_s (triggered = false: it never does in the window)",
    "mode": "the vehicle reports mode `mode` within the window (triggered = false: never)",
    "failsafe": "the vehicle announces a failsafe (STATUSTEXT) within the window (triggered = false: never)",
    "chattering": "the chattering index of the motor commands (mean total variation, us/s) is at most max",
    "landed": "the vehicle is on the ground (altitude below 5 cm, not moving) at the end of the window (near = home "
              "or rally, max: within max metres of home or of the nearest rally point)",
    "waypoint": "mission item seq is reached in the window (count: exactly that many times; max: the true position "
                "within max metres of the item when the ground station hears it; triggered = false: never)",
    "breach": "the vehicle reports a fence breach in the window (fence: max_alt, min_alt, circle or polygon; mode: "
              "then that mode, e.g. RTL or LAND, in the window; triggered = false: no breach)",
}
ATTITUDE_AXES = ("roll", "pitch", "yaw")
# sitl options a scenario may not set: the runner owns them
RUNNER_OWNED = ("instance", "duration", "log_dir", "disturbances", "sensor_faults", "gcs", "firmware",
                "ardupilot_bin", "px4_bin")


class ScenarioError(ValueError):
    """A scenario file that cannot be flown as written."""


@dataclass(frozen=True)
class Step:
    do: str
    at_s: float = 0.0
    after: str | None = None            # the id of an earlier step: at_s counts from when that step ran
    id: str | None = None
    for_s: float | None = None          # a sensor step: how long the fault lasts (None: to the end of the flight)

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
    seq: int | None = None              # waypoint: the mission item
    count: int | None = None            # waypoint: reached exactly this many times
    near: str | None = None             # landed: home or rally
    fence: str | None = None            # breach: which fence (FENCE_KINDS)

    def describe(self) -> str:
        window = f"{self.from_s:g}-{self.to_s:g} s" + (f" after {self.after}" if self.after else "")
        bounds = {"altitude": f"z in [{self.min}, {self.max}] m",
                  "attitude": f"{self.axis} in [{self.min}, {self.max}] deg",
                  "position": f"within {self.max} m of {self.target}",
                  "touchdown": f"<= {self.max} m/s", "chattering": f"<= {self.max} us/s",
                  "mode": f"{'' if self.triggered else 'never '}{self.mode}",
                  "failsafe": "a failsafe" if self.triggered else "no failsafe",
                  "disarmed": "disarmed" if self.triggered else "never disarmed",
                  "landed": "on the ground" + (f" within {self.max} m of {self.near}" if self.near else ""),
                  "waypoint": (f"item {self.seq} " + ("reached" if self.triggered else "never reached")
                               + (f" {self.count} times" if self.count is not None else "")
                               + (f" within {self.max} m" if self.max is not None else "")),
                  "breach": ((f"{self.fence} fence breach" if self.fence else "a fence breach")
                             + (f" then {self.mode}" if self.mode else "") if self.triggered else
                             (f"no {self.fence} fence breach" if self.fence else "no fence breach"))}
        return f"{self.what} {bounds[self.what]} ({window})"


@dataclass(frozen=True)
class MissionTable:
    """[mission]: ``items`` (strings, MISSION_ITEMS; home is added as item 0) or ``file`` (QGC WPL 110 or .plan)."""
    items: tuple[str, ...] = ()
    file: str | None = None


@dataclass(frozen=True)
class Polygon:
    points: tuple[tuple[float, float], ...]          # (north, east) from home [m]
    inclusion: bool = True


@dataclass(frozen=True)
class Circle:
    center: tuple[float, float]                      # (north, east) from home [m]
    radius_m: float
    inclusion: bool = True


@dataclass(frozen=True)
class FenceTable:
    """[fence]: ``polygons`` and ``circles`` (north, east from home), or ``file``. FENCE_* params are timeline steps."""
    polygons: tuple[Polygon, ...] = ()
    circles: tuple[Circle, ...] = ()
    file: str | None = None


@dataclass(frozen=True)
class RallyTable:
    """[rally]: ``points`` (north, east, up from home [m]) or ``file``."""
    points: tuple[tuple[float, float, float], ...] = ()
    file: str | None = None


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    description: str = ""
    sitl: dict = field(default_factory=dict)
    disturbances: dict = field(default_factory=dict)
    sensor_faults: dict = field(default_factory=dict)
    timeline: tuple[Step, ...] = ()
    expect: tuple[Expect, ...] = ()
    known_failures: dict = field(default_factory=dict)   # controller -> why it fails this scenario
    path: str | None = None
    mission: MissionTable | None = None
    fence: FenceTable | None = None
    rally: RallyTable | None = None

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

    def fault_steps(self) -> list[tuple[Step, float]]:
        """The sensor steps with their simulated times, resolved from the timeline (``_check`` made sure they can
        be)."""
        return _sensor_times(self)

    def sensor_fault_table(self) -> dict:
        """The [sensor_faults] table with the timeline's sensor steps added: what the simulator's file holds."""
        table = {k: list(v) for k, v in self.sensor_faults.items()}
        for step, t in self.fault_steps():
            spec = _fault_of(step, t)
            for f in dataclasses.fields(spec):
                events = getattr(spec, f.name)
                if events:
                    table[f.name] = [*table.get(f.name, []), *(_event_dict(e) for e in events)]
        return table

    def sensor_fault_spec(self) -> SensorFaultSpec:
        """Every sensor fault of the flight: the table's and the timeline's."""
        return SensorFaultSpec.from_dict(self.sensor_fault_table())

    def with_sitl(self, **changes: object) -> Scenario:
        """The same scenario with some `[sitl]` options changed (e.g. ``controller="pid"``), renamed to say so."""
        suffix = ",".join(f"{k}={v}" for k, v in changes.items())
        return dataclasses.replace(self, name=f"{self.name}[{suffix}]", sitl={**self.sitl, **changes})

    def plan_table(self, kind: str) -> MissionTable | FenceTable | RallyTable | None:
        return {"mission": self.mission, "fence": self.fence, "rally": self.rally}[kind]

    def plan_items(self, kind: str, home: Home) -> list[Item]:
        """The items of the [mission], [fence] or [rally] table, positions from ``home`` (the vehicle's, when it
        is uploaded); ``ScenarioError`` if they cannot be made."""
        table = self.plan_table(kind)
        if table is None:
            raise ScenarioError(f"{self.where}: there is no [{kind}] table")
        try:
            if table.file is not None:
                items = plans.load(self._file(table.file)).of_type(plans.TYPES_BY_NAME[kind])
                if not items:
                    raise ScenarioError(f"{self.where}: [{kind}] file = {table.file!r} has no {kind} items")
                return items
            return plans.check_items(_table_items(kind, table, home), f"{self.where}: [{kind}]")
        except PlanError as exc:
            raise ScenarioError(f"{self.where}: [{kind}]: {exc}") from None

    def _file(self, name: str) -> Path:
        p = Path(name)
        return p if p.is_absolute() or self.path is None else Path(self.path).parent / p


def _fault_text(step: Step, t: float) -> str:
    """A sensor step as the fault grammar's one item (``KIND@T1[-T2][=V1:V2:...]``), the values checked numbers."""
    kind, *values = step.args
    if kind.lower() not in FAULT_KINDS:
        raise SensorFaultError(f"unknown sensor fault {kind!r}; known: {', '.join(FAULT_KINDS)}")
    numbers = []
    for v in values:
        try:
            numbers.append(float(v))
        except ValueError:
            raise SensorFaultError(f"{v!r} is not a number") from None
    end = f"-{t + step.for_s!r}" if step.for_s is not None else ""
    return f"{kind}@{t!r}{end}" + ("=" + ":".join(repr(x) for x in numbers) if numbers else "")


def _fault_of(step: Step, t: float) -> SensorFaultSpec:
    return parse_sensor_faults(_fault_text(step, t))


def _event_dict(event) -> dict:
    d = dataclasses.asdict(event)
    if d["t_end_s"] == INF:
        del d["t_end_s"]
    return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def _sensor_times(sc: Scenario) -> list[tuple[Step, float]]:
    """Each sensor step's simulated time: its at_s from the start, or from the sensor step it comes after (whose
    time is fixed in simulated time too); a ``ScenarioError`` for one after a ground-station step."""
    fixed: dict[str, float] = {}
    out: list[tuple[Step, float]] = []
    for i, step in enumerate(sc.timeline):
        if step.action != SENSOR_ACTION:
            continue
        where = f"{sc.where}: timeline[{i}] ({step.do!r})"
        if step.after is not None and step.after not in fixed:
            raise ScenarioError(f"{where}: after = {step.after!r}: that step runs when the vehicle acknowledges it, "
                                "so its time is not known before the flight, and a sensor fault is scheduled in the "
                                "simulator before it starts: give at_s from the start, or after another sensor step")
        t = step.at_s + (fixed[step.after] if step.after is not None else 0.0)
        if t >= sc.duration_s:
            raise ScenarioError(f"{where}: it would start at {t:g} s, not before the flight's end (duration_s = "
                                f"{sc.duration_s:g})")
        out.append((step, t))
        if step.id is not None:
            fixed[step.id] = t
    return out


def _table_items(kind: str, table, home: Home) -> list[Item]:
    """An inline [mission], [fence] or [rally] table as items (global frames, from ``home``)."""
    if kind == "rally":
        return [Item(M.MAV_CMD_NAV_RALLY_POINT, x=lat, y=lon, z=up)
                for (lat, lon), up in ((plans.at_local(home, n, e), up) for n, e, up in table.points)]
    if kind == "fence":
        items = []
        for poly in table.polygons:
            cmd = (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if poly.inclusion
                   else M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
            size = (float(len(poly.points)), 0.0, 0.0, 0.0)
            items += [Item(cmd, M.MAV_FRAME_GLOBAL, size, *plans.at_local(home, n, e)) for n, e in poly.points]
        for c in table.circles:
            cmd = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if c.inclusion else M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
            items.append(Item(cmd, M.MAV_FRAME_GLOBAL, (c.radius_m, 0.0, 0.0, 0.0), *plans.at_local(home, *c.center)))
        return items
    items = [Item(M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL, x=home.latitude_deg, y=home.longitude_deg,
                  z=home.altitude_amsl_m)]
    for text in table.items:
        word, *a = text.split()
        v = [float(x) for x in a]
        if word == "takeoff":
            items.append(Item(M.MAV_CMD_NAV_TAKEOFF, z=v[0]))
        elif word in ("waypoint", "loiter"):
            cmd = M.MAV_CMD_NAV_WAYPOINT if word == "waypoint" else M.MAV_CMD_NAV_LOITER_TIME
            lat, lon = plans.at_local(home, v[0], v[1])
            items.append(Item(cmd, params=(v[3] if len(v) > 3 else 0.0, 0.0, 0.0, 0.0), x=lat, y=lon, z=v[2]))
        elif word == "land":
            lat, lon = plans.at_local(home, v[0], v[1]) if v else (0.0, 0.0)
            items.append(Item(M.MAV_CMD_NAV_LAND, x=lat, y=lon))
        elif word == "rtl":
            items.append(Item(M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_FRAME_MISSION))
        elif word == "jump":
            items.append(Item(M.MAV_CMD_DO_JUMP, M.MAV_FRAME_MISSION, (v[0], v[1], 0.0, 0.0)))
        elif word == "delay":
            items.append(Item(M.MAV_CMD_CONDITION_DELAY, M.MAV_FRAME_MISSION, (v[0], 0.0, 0.0, 0.0)))
        else:                                                       # speed
            items.append(Item(M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_FRAME_MISSION, (1.0, v[0], -1.0, 0.0)))
    return items


def parse(data: dict, where: str = "scenario") -> Scenario:
    """A scenario from its TOML table, checked whole (``ScenarioError`` names the key)."""
    data = dict(data)
    try:
        timeline = tuple(from_dict(Step, s, f"{where}: timeline[{i}]") for i, s in enumerate(data.pop("timeline", [])))
        expect = tuple(from_dict(Expect, e, f"{where}: expect[{i}]") for i, e in enumerate(data.pop("expect", [])))
        sc = from_dict(Scenario, {**data, "timeline": (), "expect": ()}, where)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from exc
    sc = dataclasses.replace(sc, timeline=timeline, expect=expect, path=where)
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
                            f"a [disturbances] table, sensor faults in a [sensor_faults] table)")
    sc.options()                                                    # every [sitl] option as `hexlink sitl` checks it
    if sc.disturbances:
        try:
            DisturbanceSchedule(DisturbanceSpec.from_dict(sc.disturbances))
        except (ConfigError, ValueError, TypeError) as exc:
            raise ScenarioError(f"{w}: [disturbances]: {exc}") from exc
    if sc.sensor_faults:
        if sc.sitl.get("sensors", "state") != "raw":
            raise ScenarioError(f"{w}: [sensor_faults] strike the raw sensors: set sensors = \"raw\" in [sitl]")
        try:
            SensorFaultSpec.from_dict(sc.sensor_faults)
        except (ConfigError, ValueError, TypeError) as exc:
            raise ScenarioError(f"{w}: [sensor_faults]: {exc}") from exc
    if not isinstance(sc.known_failures, dict) or not all(isinstance(v, str) and v.strip()
                                                          for v in sc.known_failures.values()):
        raise ScenarioError(f"{w}: [known_failures] maps a controller to why it fails, e.g. pid = \"...\"")
    lengths = _check_plans(sc)
    ids: set[str] = set()
    for i, step in enumerate(sc.timeline):
        where = f"{w}: timeline[{i}] ({step.do!r})"
        if not step.do.split():
            raise ScenarioError(f"{where}: `do` is empty")
        if step.action not in ACTIONS:
            raise ScenarioError(f"{where}: unknown action {step.action!r}; known: {', '.join(ACTIONS)}")
        n, what = ACTIONS[step.action]
        if step.action == SENSOR_ACTION:
            _check_sensor_step(sc, step, where)
        elif step.for_s is not None:
            raise ScenarioError(f"{where}: for_s goes with a sensor step")
        elif len(step.args) != n:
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
        if step.action == "upload":
            kind = step.args[0].lower()
            if kind not in PLAN_KINDS:
                raise ScenarioError(f"{where}: upload takes mission, fence or rally")
            if sc.plan_table(kind) is None:
                raise ScenarioError(f"{where}: there is no [{kind}] table to upload")
        if step.action == "start" and step.args[0].lower() != "mission":
            raise ScenarioError(f"{where}: start takes mission")
        if not (math.isfinite(step.at_s) and step.at_s >= 0.0):
            raise ScenarioError(f"{where}: at_s must be a non-negative number of simulated seconds")
        if step.after is not None and step.after not in ids:
            raise ScenarioError(f"{where}: after = {step.after!r} is not the id of an earlier step")
        if step.id is not None:
            if step.id in ids:
                raise ScenarioError(f"{where}: id {step.id!r} is used twice")
            ids.add(step.id)
    _sensor_times(sc)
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
                "touchdown": ("max",), "chattering": ("max",), "mode": ("mode",), "waypoint": ("seq",),
                "landed": ("max",) if e.near is not None else ()}.get(e.what, ())
        missing = [k for k in need if getattr(e, k) is None]
        if missing:
            raise ScenarioError(f"{where}: {e.what} needs {', '.join(missing)}")
        _check_plan_expect(sc, e, where, lengths)


def _check_sensor_step(sc: Scenario, step: Step, where: str) -> None:
    if sc.sitl.get("sensors", "state") != "raw":
        raise ScenarioError(f"{where}: a sensor fault strikes the raw sensors: set sensors = \"raw\" in [sitl]")
    if not step.args:
        raise ScenarioError(f"{where}: sensor takes {ACTIONS[SENSOR_ACTION][1]}")
    if step.for_s is not None and not (math.isfinite(step.for_s) and step.for_s > 0):
        raise ScenarioError(f"{where}: for_s must be a positive number of simulated seconds")
    try:
        _fault_of(step, step.at_s if math.isfinite(step.at_s) and step.at_s >= 0 else 0.0)
    except SensorFaultError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def _check_plan_expect(sc: Scenario, e: Expect, where: str, lengths: dict[str, int]) -> None:
    if e.what == "waypoint":
        if "mission" not in lengths:
            raise ScenarioError(f"{where}: waypoint needs a [mission] table")
        if not 0 < e.seq < lengths["mission"]:
            raise ScenarioError(f"{where}: seq = {e.seq}: the mission's items are 1..{lengths['mission'] - 1} "
                                f"(0 is home)")
        if e.count is not None and e.count < 1:
            raise ScenarioError(f"{where}: count must be at least 1 (triggered = false: never reached)")
    if e.near is not None:
        if e.what != "landed" or e.near not in NEAR:
            raise ScenarioError(f"{where}: near = home or rally, with landed")
        if e.near == "rally" and "rally" not in lengths:
            raise ScenarioError(f"{where}: near = \"rally\" needs a [rally] table")
    if e.fence is not None and (e.what != "breach" or e.fence not in FENCE_KINDS):
        raise ScenarioError(f"{where}: fence = {', '.join(FENCE_KINDS)}, with breach")
    if e.what == "breach" and e.mode is not None and e.mode.upper() not in MODE_NAMES:
        raise ScenarioError(f"{where}: mode {e.mode!r} unknown; known: {', '.join(MODE_NAMES)}")
    for key in ("seq", "count"):
        if getattr(e, key) is not None and e.what != "waypoint":
            raise ScenarioError(f"{where}: {key} goes with waypoint")


def _check_plans(sc: Scenario) -> dict[str, int]:
    """The [mission], [fence] and [rally] tables made into items (at the default home: the positions are checked,
    the vehicle's home is used in flight), each uploaded by a step; their lengths by kind."""
    lengths = {}
    uploads = {s.args[0].lower() for s in sc.timeline if s.action == "upload" and s.args}
    for kind in PLAN_KINDS:
        table = sc.plan_table(kind)
        if table is None:
            continue
        where = f"{sc.where}: [{kind}]"
        inline = {"mission": ("items",), "fence": ("polygons", "circles"), "rally": ("points",)}[kind]
        has_inline = any(getattr(table, k) for k in inline)
        if (table.file is None) == (not has_inline):
            raise ScenarioError(f"{where}: give either file or {' / '.join(inline)}, not " +
                                ("both" if has_inline else "neither"))
        if kind == "mission":
            _check_mission_items(table, where)
        if kind == "fence":
            for i, poly in enumerate(table.polygons):
                if len(poly.points) < 3:
                    raise ScenarioError(f"{where}: polygons[{i}] needs at least 3 points")
            for i, c in enumerate(table.circles):
                if not c.radius_m > 0:
                    raise ScenarioError(f"{where}: circles[{i}]: radius_m must be above 0")
        for name, value in _numbers(table):
            if not math.isfinite(value):
                raise ScenarioError(f"{where}: {name} {value} is not a finite number")
        lengths[kind] = len(sc.plan_items(kind, Home()))
        if kind not in uploads:
            raise ScenarioError(f"{where}: never uploaded: add a step do = \"upload {kind}\"")
    return lengths


def _numbers(table) -> list[tuple[str, float]]:
    out = []
    for p in getattr(table, "polygons", ()):
        out += [("polygon point", v) for pt in p.points for v in pt]
    for c in getattr(table, "circles", ()):
        out += [("circle", v) for v in (*c.center, c.radius_m)]
    out += [("rally point", v) for pt in getattr(table, "points", ()) for v in pt]
    return out


def _check_mission_items(table: MissionTable, where: str) -> None:
    for k, text in enumerate(table.items, start=1):
        w = f"{where}: items[{k - 1}] ({text!r}, item {k})"
        words = text.split()
        if not words or words[0] not in MISSION_ITEMS:
            raise ScenarioError(f"{w}: unknown mission item; known: {', '.join(MISSION_ITEMS)}")
        lo, hi, what = MISSION_ITEMS[words[0]]
        if not lo <= len(words) - 1 <= hi:
            n = f"{lo}" if lo == hi else f"{lo} to {hi}"
            raise ScenarioError(f"{w}: {words[0]} takes {n} argument(s){': ' + what if what else ''}")
        for a in words[1:]:
            try:
                if not math.isfinite(float(a)):
                    raise ValueError
            except ValueError:
                raise ScenarioError(f"{w}: {a!r} is not a finite number") from None
        if words[0] == "jump":
            to, repeat = float(words[1]), float(words[2])
            if to != int(to) or not 1 <= to <= len(table.items) or to == k:
                raise ScenarioError(f"{w}: jump to item {words[1]}: items are 1..{len(table.items)}, not itself")
            if repeat != int(repeat) or repeat < -1:
                raise ScenarioError(f"{w}: the repeat count must be a whole number, -1 for ever")
