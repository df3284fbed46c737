"""hexlink's pytest plugin, registered by the package's ``pytest11`` entry point (docs/testing.md): the ``sitl``
fixture starts real SITL pairs on free instances and connects a ground station to each.

    def test_hover(sitl):
        run = sitl(controller="pid", faults="loss=0.1")
        v = run.vehicle
        v.set_mode("GUIDED"); v.arm(); v.takeoff(5)
        v.wait_altitude(5, within=0.2, timeout=20)        # 20 simulated seconds, at any --speedup

    def test_mission(sitl):
        v = sitl().vehicle
        assert v.upload_mission("square.plan") == 0        # the mission protocol (hexlink.gcs.plans)
        v.set_mode("GUIDED"); v.arm(); v.start_mission()
        v.wait_waypoint(2, timeout=30, within_m=3)         # MISSION_ITEM_REACHED, simulated seconds

Every pair a test starts is stopped when its body ends, passed or failed (before the report is made, so a
failure's report carries each flight's summary), and again at teardown if it was not. Importing this module
costs nothing but pytest: the launcher and the client are imported when a test asks for the fixture.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from hexlink.gcs.client import Vehicle
    from hexlink.sitl.options import PairOptions
    from hexlink.sitl.pair import Pair
    from hexlink.sitl.processes import Flight

DEFAULT_INSTANCE_START = 230        # above the fixed instances of hexlink's own tests (20..229)
DEFAULT_TELEMETRY_HZ = 50.0         # GLOBAL_POSITION_INT and ATTITUDE: the resolution of the vehicle's time seen
READY_WALL_S = 30.0                 # a started pair's vehicle must be armable within this (wall clock)
_RUNS = pytest.StashKey[list]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("hexlink", "hexlink SITL pairs (the sitl fixture)")
    group.addoption("--hexlink-instance-start", type=int, default=None, metavar="N",
                    help=f"the sitl fixture chooses free instances from N up (default $HEXLINK_INSTANCE_START, "
                         f"else {DEFAULT_INSTANCE_START})")
    group.addoption("--hexlink-controllers", default=None, metavar="LIST",
                    help="fly each collected scenario file (test_*.toml) once per controller, e.g. smc,pid")


def _instance_start(config: pytest.Config) -> int:
    given = config.getoption("--hexlink-instance-start", None)
    if given is not None:
        return given
    env = os.environ.get("HEXLINK_INSTANCE_START")
    return int(env) if env else DEFAULT_INSTANCE_START


class SitlRun:
    """One pair started by the ``sitl`` fixture: ``vehicle`` (a connected ``hexlink.gcs.client.Vehicle`` whose
    ``wait_*`` methods count simulated seconds, with its mission methods: ``upload_mission``, ``start_mission``,
    ``wait_waypoint``, ...), ``pair`` (``hexlink.sitl.pair.Pair``), ``options``, ``instance``,
    ``log_dir``; after ``stop()`` (or the test) ``flight`` (``Pair.flight()``), ``summary`` and ``link_stats``."""

    def __init__(self, pair: Pair):
        self.pair = pair
        self.vehicle: Vehicle | None = None
        self.flight: Flight | None = None
        self._stations: list[Vehicle] = []

    @property
    def options(self) -> PairOptions:
        return self.pair.opts

    @property
    def instance(self) -> int:
        return self.pair.opts.instance

    @property
    def log_dir(self) -> Path | None:
        return Path(self.options.log_dir) if self.options.log_dir else None

    @property
    def gcs_udp(self) -> str:
        return f"udpin:127.0.0.1:{14550 + 10 * self.instance}"

    @property
    def gcs_tcp(self) -> str:
        return f"tcp:127.0.0.1:{5760 + 10 * self.instance}"

    def connect(self, url: str | None = None, **kw: Any) -> Vehicle:
        """Another ground station on this pair (default: its UDP port, 14550 + 10 N), closed at ``stop()``;
        waits raise at once if a process of the pair died."""
        from hexlink.gcs.client import Vehicle

        pair = self.pair

        class PairVehicle(Vehicle):
            def pump(self, duration_s: float = 0.0, until=None):
                import time

                from hexlink.gcs.client import ClientError
                end = time.monotonic() + duration_s
                while True:
                    dead = pair.poll_dead()
                    if dead is not None:
                        raise ClientError(f"the pair of instance {pair.opts.instance} is down: {dead.describe_exit()}")
                    got = super().pump(min(0.5, max(0.0, end - time.monotonic())), until)
                    if got or time.monotonic() >= end:
                        return got

        v = PairVehicle(url or self.gcs_udp, **kw)
        self._stations.append(v)
        return v

    def stop(self) -> Flight:
        """Close the ground stations, stop the pair, and return (and keep) its flight; again, the same flight."""
        if self.flight is None:
            for v in self._stations:
                v.close()
            self.pair.stop()
            self.flight = self.pair.flight()
        return self.flight

    @property
    def summary(self) -> dict:
        """The flight summary (flight.json's content); stops the pair first if it still runs."""
        return self.stop().summary

    @property
    def link_stats(self) -> dict:
        """The sim link's and the relays' statistics from the processes' summaries (needs a ``log_dir``, which the
        fixture gives by default): frames sent, answered, resent, dropped; the controller's gaps and duplicates;
        each relay's counts per direction; what this test's ground station received."""
        s = self.summary
        sim, fc = s.get("sim", {}), s.get("fc", {})
        out: dict[str, Any] = {k: sim.get(k) for k in ("frames_sent", "answers", "resends", "dropped_frames",
                                                        "late_answers", "pwm_timeouts")}
        out.update({f"fc_{k}": fc.get(k) for k in ("frames", "gaps", "frames_missed", "duplicates", "late_frames")})
        for key in ("relay", "gcs_relay"):
            if key in s:
                out[key] = {d: s[key][d] for d in ("forward", "backward") if d in s[key]}
        if self.vehicle is not None:
            out["gcs_messages_received"] = self.vehicle.received
        return out

    def describe(self) -> str:
        if self.flight is None:
            return f"instance {self.instance}: still running"
        s = self.flight.summary
        line = (f"instance {self.instance}: {s.get('duration_s') or 0:.2f} s simulated in "
                f"{s.get('launcher_wall_time_s', 0):.1f} s of wall clock, {s.get('ticks')} ticks, "
                f"{s.get('frames_lost')} frames lost; logs {self.log_dir}")
        try:
            stats = self.link_stats
        except Exception as exc:       # a report must not fail on a half-written summary
            return line + f"; link statistics unreadable: {exc}"
        return line + "\nlink: " + ", ".join(f"{k} {v}" for k, v in stats.items())


def _stop_all(runs: list[SitlRun], item: pytest.Item | None) -> None:
    errors = []
    for run in runs:
        if run.flight is not None:
            continue
        try:
            run.stop()
            text = run.describe()
        except Exception as exc:        # every pair is stopped even if one's summary is broken
            errors.append(exc)
            run.pair.stop()
            text = f"instance {run.instance}: the flight summary could not be read: {exc!r}"
        if item is not None:
            item.add_report_section("call", f"hexlink sitl instance {run.instance}", text)
    if errors and item is None:         # at teardown: the test errors; while the report is made, it says so above
        raise errors[0]


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    if call.when == "call":
        runs = item.stash.get(_RUNS, None)
        if runs:
            _stop_all(runs, item)
    yield


@pytest.fixture
def sitl(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Callable[..., SitlRun]]:
    """``sitl(**options)``: a SITL pair started with ``PairOptions.of(**options)`` (controller, clock, speedup,
    faults, gcs_faults, disturbances, seed, reference, duration, ...; ``speedup`` defaults to 0, as fast as
    possible; ``log_dir`` to a directory in the test's tmp_path) on a free instance (``instance=N`` fixes one),
    with a connected ground station (``connect=False``: none) that sees the vehicle armable (``ready=False``:
    do not wait) and gets position and attitude at ``telemetry_hz`` (None: the vehicle's default 10 Hz).
    Returns a ``SitlRun``. Every pair is stopped after the test, passed or failed."""
    from hexlink.sitl.launcher import make_pair
    from hexlink.sitl.options import PairOptions
    from hexlink.sitl.processes import START_TIMEOUT_S

    runs: list[SitlRun] = []
    request.node.stash[_RUNS] = runs
    start_from = _instance_start(request.config)

    def start(*, connect: bool = True, ready: bool = True, telemetry_hz: float | None = DEFAULT_TELEMETRY_HZ,
              start_timeout_s: float = START_TIMEOUT_S, **options: Any) -> SitlRun:
        options.setdefault("speedup", 0.0)
        options.setdefault("instance", None)
        options.setdefault("log_dir", str(tmp_path / f"sitl{len(runs)}"))
        pair = make_pair(PairOptions.of(**options), instance_start=start_from)
        run = SitlRun(pair)
        runs.append(run)
        pair.start(start_timeout_s)
        if connect:
            v = run.vehicle = run.connect()
            if telemetry_hz:
                for message in ("GLOBAL_POSITION_INT", "ATTITUDE"):
                    v.set_message_rate(message, telemetry_hz)
            if ready:
                v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, READY_WALL_S,
                       "the vehicle armable, with a position")
        return run

    try:
        yield start
    finally:
        _stop_all(runs, None)


# --- scenario files as tests --------------------------------------------------------------------------------------

def pytest_collect_file(file_path: Path, parent: pytest.Collector):
    """``test_*.toml`` files are scenario files (docs/testing.md): one test each, flown as `hexlink scenario run`
    flies it; ``--hexlink-controllers smc,pid`` makes one test per controller."""
    if file_path.suffix == ".toml" and file_path.name.startswith("test_"):
        return ScenarioFile.from_parent(parent, path=file_path)
    return None


class ScenarioFile(pytest.File):
    def collect(self):
        from hexlink.scenario.spec import ScenarioError, load
        try:
            sc = load(self.path)
        except ScenarioError as exc:
            raise self.CollectError(str(exc)) from None
        controllers = self.config.getoption("--hexlink-controllers", None)
        if not controllers:
            yield ScenarioItem.from_parent(self, name=sc.name, scenario=sc)
            return
        for c in (c.strip() for c in controllers.split(",") if c.strip()):
            yield ScenarioItem.from_parent(self, name=f"{sc.name}[{c}]", scenario=sc.with_sitl(controller=c))


class ScenarioItem(pytest.Item):
    def __init__(self, *, scenario, **kw):
        super().__init__(**kw)
        self.scenario = scenario

    def runtest(self) -> None:
        from hexlink.scenario.runner import run
        result = run(self.scenario, None, None, _instance_start(self.config))
        self.add_report_section("call", "scenario", _scenario_text(result))
        if result.verdict == "XFAIL":
            pytest.xfail(f"known to fail: {self.scenario.known_failure}")
        if not result.passed:
            raise ScenarioFailed(result)

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, ScenarioFailed):
            return _scenario_text(excinfo.value.result)
        return super().repr_failure(excinfo)

    def reportinfo(self):
        return self.path, 0, f"scenario: {self.name}"


class ScenarioFailed(Exception):
    def __init__(self, result):
        super().__init__(result.scenario.name)
        self.result = result


def _scenario_text(result) -> str:
    from hexlink.scenario.report import table
    return table([result])
