"""`hexlink scenario run`: real pairs flown from scenario files by a ground station in simulated time; the shipped
library passes with the SMC and the PID, or fails only where it says why. Instances 240-254."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from hexlink.bench import scenarios as scenario_bench
from hexlink.bench.scenarios import measure, table
from hexlink.gcs import plans
from hexlink.link.airframe import Home
from hexlink.scenario.command import expand
from hexlink.scenario.spec import library, library_dir
from hexlink.scenario.spec import load as load_scenario

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def scenario_run(*args: str, timeout: float = 400.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hexlink", "scenario", "run", "--quiet", *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


@pytest.mark.parametrize("path", library(), ids=lambda p: p.stem)
def test_each_shipped_scenario_passes_with_smc_and_pid_or_fails_only_where_it_says_why(tmp_path, path):
    # One scenario file a test, so the suite's workers share the library.
    r = scenario_run(str(path), "--controllers", "smc,pid", "--workers", "2", "--instance-start", "240",
                     "--json", str(tmp_path / "r.json"), "--junit", str(tmp_path / "r.xml"))
    out = json.loads((tmp_path / "r.json").read_text())
    verdicts = {s["name"]: s["verdict"] for s in out["scenarios"]}
    failed = [s for s in out["scenarios"] if s["verdict"] not in ("PASS", "XFAIL")]
    assert r.returncode == 0 and not failed, json.dumps(failed, indent=1)[-6000:] + r.stderr[-2000:]
    assert len(verdicts) == 2
    assert all(v == "PASS" for name, v in verdicts.items() if "controller=smc" in name), verdicts
    for s in out["scenarios"]:
        if s["verdict"] == "XFAIL":
            assert s["known_failure"] and any(not c["passed"] for c in s["checks"])
        assert s["sim_s"] > 0 and s["checks"]
    suite = ET.parse(tmp_path / "r.xml").getroot()
    assert int(suite.get("tests")) == len(verdicts) and suite.get("failures") == "0" and suite.get("errors") == "0"
    assert "scenarios passed" in r.stdout and "simulated s in" in r.stdout


def test_library_selects_every_shipped_scenario_once_per_controller():
    scenarios = expand([], True, "smc,pid")
    assert len(scenarios) == 2 * len(library())
    assert {s.name for s in scenarios} == {s.name for s in expand([str(p) for p in library()], False, "smc,pid")}


def test_a_failed_expectation_exits_1_with_what_was_measured(tmp_path):
    text = (library_dir() / "takeoff-hold-land.toml").read_text()
    bad = tmp_path / "too-high.toml"
    bad.write_text(text.replace('name = "takeoff-hold-land"', 'name = "too-high"').replace("min = 4.9", "min = 7.0")
                   .replace("max = 5.1", "max = 8.0"))
    r = scenario_run(str(bad), "--instance-start", "240", "--junit", str(tmp_path / "r.xml"))
    assert r.returncode == 1, r.stdout + r.stderr
    measured = re.search(r"FAIL  altitude z in \[7.0, 8.0\] m \(8-18 s after takeoff\): (z [45]\.\d+\.\.5\.\d+ m)",
                         r.stdout)
    assert "FAIL  too-high" in r.stdout and measured, r.stdout
    failure = ET.parse(tmp_path / "r.xml").getroot().find("testcase/failure")
    assert failure is not None and measured.group(1) in failure.get("message")


def test_a_scenario_that_cannot_be_flown_is_refused_before_anything_starts(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nduration_s = 5\n[[timeline]]\ndo = "loop the loop"\n')
    r = scenario_run(str(bad), timeout=60)
    assert r.returncode == 2 and "unknown action 'loop'" in r.stderr and str(bad) in r.stderr
    r = scenario_run(timeout=60)
    assert r.returncode == 2 and "no scenario files given" in r.stderr


def test_scenario_list_names_every_shipped_scenario():
    r = subprocess.run([sys.executable, "-m", "hexlink", "scenario", "list"], capture_output=True, text=True,
                       timeout=60, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    for path in library():
        assert f"{path.stem}: " in r.stdout
    assert "expects altitude" in r.stdout


def test_the_scenario_bench_leaves_out_what_waits_on_the_wall_clock_and_floors_raw_sensors_on_the_estimator(
        monkeypatch):
    """A sim-link blackout in lockstep waits out resends and the sensor failsafe on the wall clock: paced, left out.
    A scenario on raw sensors is compared with the autopilot in-process on its estimator, not the wire-mode loop,
    which flies on the true state."""
    m = measure(instance=74, names=("link-blackout", "gcs-loss", "sensor-link-loss"))
    assert m["rows"] == [] and sorted(m["paced"]) == ["gcs-loss", "link-blackout", "sensor-link-loss"]
    flown = []
    monkeypatch.setattr(scenario_bench, "fly_seconds", lambda c, s, sensors: flown.append(("estimator", c, sensors)))
    monkeypatch.setattr(scenario_bench, "run_inprocess", lambda spec: flown.append(("wire", spec.controller)))
    by_name = {p.stem: load_scenario(p) for p in library()}
    for name in ("ekf-gps-loss", "takeoff-hold-land"):
        assert scenario_bench.floor_x(by_name[name], 1.0) > 0
    assert [f[0] for f in flown] == ["estimator", "wire"]
    assert flown[0][2].faults.gps_lost                    # the scenario's GPS loss, flown in the floor too


def test_the_scenario_bench_reports_the_pair_next_to_its_floor_and_the_harness_apart():
    """A smoke run on two scenarios (figures printed, never asserted)."""
    m = measure(instance=73, names=("paper-step", "gcs-loss"))
    assert [r["name"] for r in m["rows"]] == ["paper-step"] and m["paced"] == ["gcs-loss"]
    r = m["rows"][0]
    assert r["sim_s"] > 19.9 and r["floor_x"] > 0 and 0 < r["start_wall_s"] < r["wall_s"] and r["passed"]
    text = table(m)
    for s in ("pair/floor", "start-up s", "harness overhead", "paced on the wall clock by design, left out: gcs-loss"):
        assert s in text, text


def test_a_scenario_flies_a_mission_from_a_wpl_file_next_to_it(tmp_path):
    """[mission] file = ...: a QGC WPL 110 file found next to the scenario, uploaded and flown; its waypoints judged
    against the file's positions."""
    home = Home()
    wp = [plans.at_local(home, north, east) for north, east in ((8.0, 0.0), (8.0, 5.0))]
    (tmp_path / "square.waypoints").write_text(
        "QGC WPL 110\n"
        f"0\t1\t0\t16\t0\t0\t0\t0\t{home.latitude_deg}\t{home.longitude_deg}\t{home.altitude_amsl_m}\t1\n"
        "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t4\t1\n"
        + "".join(f"{2 + i}\t0\t3\t16\t0\t0\t0\t0\t{lat:.8f}\t{lon:.8f}\t4\t1\n" for i, (lat, lon) in enumerate(wp))
        + "4\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1\n")
    (tmp_path / "from-file.toml").write_text(
        'name = "from-file"\nduration_s = 25\n[sitl]\nspeedup = 0\n[mission]\nfile = "square.waypoints"\n'
        '[[timeline]]\nat_s = 0.2\ndo = "upload mission"\n[[timeline]]\nat_s = 0.5\ndo = "mode GUIDED"\n'
        '[[timeline]]\ndo = "arm"\n[[timeline]]\nid = "start"\ndo = "start mission"\n'
        '[[expect]]\nwhat = "waypoint"\nseq = 2\nmax = 3\ncount = 1\nafter = "start"\nto_s = 10\n'
        '[[expect]]\nwhat = "waypoint"\nseq = 3\nmax = 3\nafter = "start"\nto_s = 14\n'
        '[[expect]]\nwhat = "position"\nafter = "start"\nfrom_s = 22\ntarget = [8, 5, 0]\nmax = 2\n')
    r = scenario_run(str(tmp_path / "from-file.toml"), "--instance-start", "240", "--json", str(tmp_path / "r.json"))
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    out = json.loads((tmp_path / "r.json").read_text())["scenarios"][0]
    assert out["verdict"] == "PASS", json.dumps(out, indent=1)[-4000:]
    assert [seq for _, seq in out["reached"]][:3] == [1, 2, 3]
