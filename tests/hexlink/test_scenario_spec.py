"""Scenario files: parsed and checked whole, every refusal names its key; the expectations judged on known
states; the reports (table, JUnit, JSON) say what was measured."""

from __future__ import annotations

import json
import math
import tomllib
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from hexlink.gcs import plans
from hexlink.link.airframe import Home
from hexlink.scenario import report
from hexlink.scenario.expectations import judge, window
from hexlink.scenario.runner import Flown, Result, dump_toml
from hexlink.scenario.spec import EXPECTATIONS, Expect, ScenarioError, library, load, parse

BASE = {"name": "t", "duration_s": 10.0}
HOME = Home()


def test_every_shipped_scenario_parses_says_what_it_is_and_checks_something():
    paths = library()
    assert {p.stem for p in paths} >= {"takeoff-hold-land", "guided-move", "rtl", "gcs-loss", "sensor-link-loss",
                                      "link-blackout", "wind-gust", "paper-step", "paper-loss-of-lift",
                                      "paper-attitude-steps", "mission-waypoints-rtl", "mission-do-jump",
                                      "fence-max-alt", "fence-min-alt", "fence-circle", "fence-polygon",
                                      "fence-exclusion", "rally-rtl", "ekf-gps-loss"}
    for p in paths:
        sc = load(p)
        assert sc.name == p.stem and len(sc.description) > 40 and sc.expect, p


@pytest.mark.parametrize("change, says", [
    ({"speed": 1}, "unknown key(s) ['speed']"),
    ({"duration_s": -1}, "duration_s must be in (0, 3600]"),
    ({"sitl": {"controler": "pid"}}, "[sitl]: unknown pair option(s): controler"),
    ({"sitl": {"controller": "lqr"}}, "[sitl]"),
    ({"sitl": {"instance": 3}}, "may not set instance"),
    ({"timeline": [{"do": "fly away"}]}, "unknown action 'fly'"),
    ({"timeline": [{"do": "takeoff"}]}, "takeoff takes 1 argument(s)"),
    ({"timeline": [{"do": "takeoff high"}]}, "'high' is not a finite number"),
    ({"timeline": [{"do": "goto 1 2 nan"}]}, "'nan' is not a finite number"),
    ({"timeline": [{"do": "gcs maybe"}]}, "gcs takes on or off"),
    ({"timeline": [{"do": "arm", "after": "later"}]}, "not the id of an earlier step"),
    ({"timeline": [{"do": "arm", "id": "a"}, {"do": "land", "id": "a"}]}, "used twice"),
    ({"timeline": [{"do": "arm", "at_s": -2}]}, "at_s must be a non-negative"),
    ({"expect": [{"what": "happiness"}]}, "unknown expectation 'happiness'"),
    ({"expect": [{"what": "altitude", "min": 1}]}, "altitude needs max"),
    ({"expect": [{"what": "position", "max": 1}]}, "position needs target"),
    ({"expect": [{"what": "mode"}]}, "mode needs mode"),
    ({"expect": [{"what": "attitude", "min": 1, "max": 2}]}, "attitude needs axis = roll, pitch or yaw"),
    ({"expect": [{"what": "attitude", "axis": "roll", "max": 2}]}, "attitude needs min"),
    ({"expect": [{"what": "landed", "from_s": 5, "to_s": 1}]}, "from_s must not be after to_s"),
    ({"expect": [{"what": "landed", "after": "x"}]}, "not the id of a step"),
    ({"expect": [{"what": "altitude", "min": "low", "max": 2}]}, "expected a number"),
    ({"disturbances": {"thrust": [{"t_start_s": 1, "factor": 0.7, "t_end": 3}]}}, "[disturbances]"),
    ({"known_failures": {"pid": ""}}, "[known_failures]"),
    ({"sensor_faults": {"gps_lost": [{"t_start_s": 3}]}}, "set sensors = \"raw\" in [sitl]"),
    ({"sitl": {"sensors": "raw"}, "sensor_faults": {"gps_lost": [{"t_start_s": -3}]}}, "[sensor_faults]"),
    ({"sitl": {"sensors": "raw"}, "sensor_faults": {"gps_gone": [{"t_start_s": 3}]}}, "[sensor_faults]"),
    ({"sitl": {"sensors": "raw", "sensor_faults": "gps_lost@3"}}, "may not set sensor_faults"),
])
def test_a_bad_scenario_is_refused_naming_the_key(change, says):
    with pytest.raises(ScenarioError) as err:
        parse({**BASE, **change}, "bad.toml")
    assert says in str(err.value) and "bad.toml" in str(err.value)


def test_a_file_that_is_not_toml_or_not_there_is_refused(tmp_path):
    (tmp_path / "x.toml").write_text("name = [")
    with pytest.raises(ScenarioError, match="not TOML"):
        load(tmp_path / "x.toml")
    with pytest.raises(ScenarioError, match="cannot read"):
        load(tmp_path / "missing.toml")


def test_controllers_and_known_failures():
    sc = parse({**BASE, "known_failures": {"pid": "it overshoots"}})
    assert sc.known_failure is None and sc.with_sitl(controller="pid").known_failure == "it overshoots"
    assert sc.with_sitl(controller="pid").name == "t[controller=pid]"
    assert sc.with_sitl(controller="pid").options(instance=3).fc.controller == "pid"


def test_disturbances_are_written_back_as_the_same_toml():
    table = {"forces": [{"t_start_s": 15.0, "t_end_s": 18.0, "force_N": [0.0, 3.0, 0.0]}],
             "thrust": [{"t_start_s": 10, "factor": 0.7}], "wind": {"steady_mps": [1.0, 0.0, 0.0], "seed": 3}}
    assert tomllib.loads(dump_toml(table)) == table


def _states(t, z, x=None, vz=None):
    n = len(t)
    s = np.zeros((n, 13))
    s[:, 0], s[:, 3] = t, z
    if x is not None:
        s[:, 1] = x
    s[:, 6] = np.gradient(z, t) if vz is None else vz
    return s


def test_altitude_position_touchdown_and_landed_are_judged_on_the_true_state(tmp_path):
    t = np.arange(0.0, 35.0, 0.01)
    z = np.clip(np.minimum(t, 5.0), 0, None)
    z[t > 20] = np.maximum(5.0 - 0.5 * (t[t > 20] - 20), 0.0)          # LAND at 0.5 m/s from 20 s: ground at 30 s
    s = _states(t, z, x=np.where(t > 10, 0.1, 0.0))
    flown = Flown(step_times={"takeoff": 0.0})
    ok = judge(Expect("altitude", after="takeoff", from_s=6, to_s=19, min=4.9, max=5.1), s, flown, tmp_path)
    assert ok.passed and ok.measured == "z 5.000..5.000 m"
    low = judge(Expect("altitude", from_s=2, to_s=8, min=4.9, max=5.1), s, flown, tmp_path)
    assert not low.passed and low.measured.startswith("z 2.000")
    pos = judge(Expect("position", from_s=12, to_s=19, target=(0.0, 0.0, 5.0), max=0.05), s, flown, tmp_path)
    assert not pos.passed and pos.measured == "max error 0.100 m"
    td = judge(Expect("touchdown", max=0.6), s, flown, tmp_path)
    assert td.passed and math.isclose(float(td.measured.split()[0]), 0.5, abs_tol=0.01)
    assert judge(Expect("landed", from_s=31, to_s=34), s, flown, tmp_path).passed
    assert not judge(Expect("landed", from_s=10, to_s=12), s, flown, tmp_path).passed
    s[:, 7] = np.radians(np.where(t > 3, 5.0, 0.0))                    # a 5 degree roll step at 3 s
    roll = judge(Expect("attitude", axis="roll", from_s=4, to_s=30, min=4.9, max=5.1), s, flown, tmp_path)
    assert roll.passed and roll.measured == "roll 5.000..5.000 deg"
    assert not judge(Expect("attitude", axis="roll", from_s=0, to_s=30, min=4.9, max=5.1), s, flown, tmp_path).passed
    assert judge(Expect("attitude", axis="pitch", min=-0.1, max=0.1), s, flown, tmp_path).passed
    late = judge(Expect("altitude", from_s=40, to_s=50, min=0, max=1), s, flown, tmp_path)
    assert not late.passed and "no state" in late.measured


def test_modes_arming_and_failsafes_are_judged_on_what_the_ground_station_heard(tmp_path):
    s = _states(np.arange(0, 30, 0.1), np.zeros(300))
    flown = Flown(step_times={"silent": 10.0}, modes=[(0.0, "STABILIZE"), (1.0, "GUIDED"), (15.2, "LAND")],
                  armed=[(0.0, False), (1.0, True), (25.0, False)],
                  texts=[(1.0, "Arming motors"), (15.2, "Failsafe: GCS heartbeat lost, landing")])
    j = lambda e: judge(e, s, flown, tmp_path)                                     # noqa: E731
    assert j(Expect("failsafe", after="silent", from_s=4, to_s=7)).measured == "failsafe at 15.2 s"
    assert not j(Expect("failsafe", to_s=10)).passed and j(Expect("failsafe", to_s=10, triggered=False)).passed
    assert j(Expect("mode", mode="land", after="silent", from_s=0, to_s=6)).passed
    assert j(Expect("mode", mode="GUIDED", from_s=5, to_s=6)).passed               # held from before the window
    assert not j(Expect("mode", mode="RTL")).passed and j(Expect("mode", mode="RTL", triggered=False)).passed
    assert j(Expect("disarmed", to_s=26)).measured == "disarmed at 25.0 s"       # not the disarmed start
    assert not j(Expect("disarmed", to_s=20)).passed
    assert not j(Expect("landed", after="never")).passed


def test_the_window_counts_from_the_step_when_it_ran():
    assert window(Expect("landed", after="land", from_s=2, to_s=5), {"land": 20.5}) == (22.5, 25.5)
    assert window(Expect("landed", from_s=2), {}) == (2.0, math.inf)


def test_reports_say_pass_fail_and_known_failures_with_the_figures(tmp_path):
    sc = parse({**BASE, "expect": [{"what": "landed"}], "known_failures": {"pid": "slow"}})
    s = _states(np.arange(0, 10, 0.1), np.zeros(100))
    good = Result(sc, [judge(sc.expect[0], s, Flown(), tmp_path)], None, 10.0, 2.0, 0.5, "", Flown())
    pid = sc.with_sitl(controller="pid")
    bad = Result(pid, [judge(pid.expect[0], _states(np.arange(0, 10, 0.1), np.ones(100)), Flown(), tmp_path)], None,
                 10.0, 2.0, 0.5, "", Flown())
    broken = Result(sc, [], "the simulator exited with code 2", 0.0, 0.1, math.nan, "", Flown())
    assert (good.verdict, bad.verdict, broken.verdict) == ("PASS", "XFAIL", "FAIL")
    assert good.ok and bad.ok and not broken.ok
    text = report.table([good, bad, broken])
    assert "XFAIL t[controller=pid]" in text and "known to fail: slow" in text and "error: the simulator" in text
    assert "1 of 3 scenarios passed, 1 failed as known" in text
    suite = ET.fromstring(report.junit([good, bad, broken]))
    counts = [suite.get(k) for k in ("tests", "failures", "errors", "skipped")]
    assert counts == ["3", "0", "1", "1"]
    report.write_json([good, bad, broken], tmp_path / "r.json")
    out = json.loads((tmp_path / "r.json").read_text())
    assert out["passed"] == 1 and [r["verdict"] for r in out["scenarios"]] == ["PASS", "XFAIL", "FAIL"]


def test_every_expectation_kind_is_documented_and_judged():
    assert set(EXPECTATIONS) == {"altitude", "attitude", "position", "touchdown", "disarmed", "mode", "failsafe",
                                 "chattering", "landed", "waypoint", "breach"}


# --- missions, fences and rally points -------------------------------------------------------------------------

MISSION = {"mission": {"items": ["takeoff 5", "waypoint 10 0 5", "waypoint 10 8 5 2", "jump 2 1", "rtl"]},
           "timeline": [{"do": "upload mission"}, {"do": "start mission"}]}
FENCE = {"fence": {"polygons": [{"points": [[-8, -8], [8, -8], [8, 8]]}],
                   "circles": [{"inclusion": False, "center": [3, 0], "radius_m": 2}]},
         "timeline": [{"do": "upload fence"}]}
RALLY = {"rally": {"points": [[12, 6, 6]]}, "timeline": [{"do": "upload rally"}]}


def test_inline_plans_become_items_from_the_vehicles_home():
    sc = parse({**BASE, **MISSION})
    items = sc.plan_items("mission", HOME)
    assert [it.command for it in items] == [16, 22, 16, 16, 177, 20]
    assert (items[0].x, items[0].y, items[0].z, items[0].frame) == (HOME.latitude_deg, HOME.longitude_deg,
                                                                     HOME.altitude_amsl_m, 0)
    assert items[1].z == 5.0 and (items[1].x, items[1].y) == (0.0, 0.0)         # the takeoff where it is
    assert plans.local_of(HOME, items[3]) == (pytest.approx(10.0), pytest.approx(8.0), 5.0)
    assert items[3].params[0] == 2.0 and items[4].params[:2] == (2.0, 1.0)
    other = Home(47.0, 8.0, 400.0)
    assert plans.local_of(other, sc.plan_items("mission", other)[2])[:2] == (pytest.approx(10.0), pytest.approx(0.0))
    fence = parse({**BASE, **FENCE}).plan_items("fence", HOME)
    assert [(it.command, it.params[0]) for it in fence] == [(5001, 3.0)] * 3 + [(5004, 2.0)]
    assert plans.local_of(HOME, fence[1])[:2] == (pytest.approx(8.0), pytest.approx(-8.0))
    rally = parse({**BASE, **RALLY}).plan_items("rally", HOME)
    assert [(it.command, it.frame, it.z) for it in rally] == [(5100, 3, 6.0)]


def test_a_plan_file_is_read_relative_to_the_scenario(tmp_path):
    (tmp_path / "m.waypoints").write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.36\t149.16\t584\t1\n"
                                          "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t5\t1\n")
    (tmp_path / "f.plan").write_text(json.dumps({"fileType": "Plan", "rallyPoints": {"points": [[-35.36, 149.16, 9]]}}))
    (tmp_path / "s.toml").write_text('name = "s"\nduration_s = 5\n[mission]\nfile = "m.waypoints"\n'
                                     '[rally]\nfile = "f.plan"\n[[timeline]]\ndo = "upload mission"\n'
                                     '[[timeline]]\ndo = "upload rally"\n'
                                     '[[expect]]\nwhat = "waypoint"\nseq = 1\n')
    sc = load(tmp_path / "s.toml")
    assert [it.command for it in sc.plan_items("mission", HOME)] == [16, 22]
    assert sc.plan_items("rally", HOME)[0].z == 9.0


@pytest.mark.parametrize("change, says", [
    ({"mission": {"items": ["fly 1 2"]}}, "unknown mission item; known: takeoff"),
    ({"mission": {"items": ["waypoint 1 2"]}}, "waypoint takes 3 to 4 argument(s)"),
    ({"mission": {"items": ["takeoff high"]}}, "'high' is not a finite number"),
    ({"mission": {"items": ["takeoff inf"]}}, "'inf' is not a finite number"),
    ({"mission": {"items": ["takeoff 5", "jump 7 1"]}}, "jump to item 7: items are 1..2"),
    ({"mission": {"items": ["takeoff 5", "jump 2 1"]}}, "not itself"),
    ({"mission": {"items": ["takeoff 5", "jump 1 1.5"]}}, "the repeat count must be a whole number"),
    ({"mission": {"items": ["takeoff 5"], "file": "x.plan"}}, "give either file or items, not both"),
    ({"mission": {}}, "give either file or items, not neither"),
    ({"mission": {"items": ["takeoff 5"], "speed": 3}}, "unknown key(s) ['speed']"),
    ({"mission": {"file": "nowhere.waypoints"}}, "cannot read it"),
    ({"mission": {"items": ["takeoff 5"]}}, "[mission]: never uploaded: add a step do = \"upload mission\""),
    ({"fence": {"polygons": [{"points": [[0, 0], [1, 1]]}]}, "timeline": [{"do": "upload fence"}]},
     "polygons[0] needs at least 3 points"),
    ({"fence": {"circles": [{"center": [0, 0], "radius_m": -1}]}, "timeline": [{"do": "upload fence"}]},
     "circles[0]: radius_m must be above 0"),
    ({"fence": {"circles": [{"center": [0, 0]}]}, "timeline": [{"do": "upload fence"}]}, "radius_m"),
    ({"fence": {"circles": [{"center": [0, math.nan], "radius_m": 3}]}, "timeline": [{"do": "upload fence"}]},
     "circle nan is not a finite number"),
    ({"rally": {"points": [[1, 2]]}, "timeline": [{"do": "upload rally"}]}, "expected 3 values"),
    ({"timeline": [{"do": "upload geofence"}]}, "upload takes mission, fence or rally"),
    ({"timeline": [{"do": "upload rally"}]}, "there is no [rally] table to upload"),
    ({"timeline": [{"do": "start rally"}]}, "start takes mission"),
    ({"expect": [{"what": "waypoint"}]}, "waypoint needs seq"),
    ({"expect": [{"what": "waypoint", "seq": 1}]}, "waypoint needs a [mission] table"),
    ({**MISSION, "expect": [{"what": "waypoint", "seq": 6}]}, "seq = 6: the mission's items are 1..5"),
    ({**MISSION, "expect": [{"what": "waypoint", "seq": 0}]}, "(0 is home)"),
    ({**MISSION, "expect": [{"what": "waypoint", "seq": 2, "count": 0}]}, "count must be at least 1"),
    ({"expect": [{"what": "landed", "near": "home"}]}, "landed needs max"),
    ({"expect": [{"what": "landed", "near": "shed", "max": 1}]}, "near = home or rally"),
    ({"expect": [{"what": "landed", "near": "rally", "max": 1}]}, "needs a [rally] table"),
    ({"expect": [{"what": "breach", "fence": "wall"}]}, "fence = max_alt, min_alt, circle, polygon"),
    ({"expect": [{"what": "breach", "mode": "HOME"}]}, "mode 'HOME' unknown"),
    ({"expect": [{"what": "altitude", "min": 1, "max": 2, "seq": 3}]}, "seq goes with waypoint"),
])
def test_a_bad_plan_table_or_plan_step_is_refused_naming_it(change, says):
    with pytest.raises(ScenarioError) as err:
        parse({**BASE, **change}, "bad.toml")
    assert says in str(err.value) and "bad.toml" in str(err.value), str(err.value)


def test_waypoints_breaches_and_landing_places_are_judged(tmp_path):
    t = np.arange(0.0, 30.0, 0.1)
    s = _states(t, np.full(len(t), 5.0), x=np.where(t > 10, 10.0, 0.0))
    s[t > 20, 2] = -8.0                                                   # 8 m east (the log is NWU: y west)
    s[t > 25, 3] = 0.0
    s[t > 25, 6] = 0.0
    flown = Flown(step_times={"start": 1.0}, reached=[(5.0, 1), (12.0, 2), (14.0, 2), (16.0, 2), (21.0, 3)],
                  plans={"mission": [(0.0, 0.0, 0.0), (math.nan, math.nan, 5.0), (10.0, 0.0, 5.0), (10.0, 8.0, 5.0)],
                         "rally": [(10.0, 8.0, 6.0)]},
                  modes=[(0.0, "GUIDED"), (1.0, "AUTO"), (18.5, "RTL")],
                  breaches=[(18.4, frozenset({"circle"}))])
    j = lambda e: judge(e, s, flown, tmp_path)                                     # noqa: E731
    wp = j(Expect("waypoint", seq=2, count=3, max=0.5))
    assert wp.passed and wp.measured == "reached 3 time(s) at 12.0, 14.0, 16.0 s, 0.00 m off at worst"
    assert not j(Expect("waypoint", seq=2, count=2)).passed
    assert not j(Expect("waypoint", seq=2, after="start", to_s=5)).passed         # not by t = 6 s
    assert j(Expect("waypoint", seq=3, max=0.01)).passed
    assert j(Expect("waypoint", seq=1, max=0.1)).measured.endswith("0.00 m off at worst")   # the takeoff: altitude
    flown.reached.append((22.0, 2))                                               # heard there, 8 m east of it
    far = j(Expect("waypoint", seq=2, max=1.0))
    assert not far.passed and "8.00 m off" in far.measured
    assert j(Expect("waypoint", seq=4, triggered=False)).passed
    assert not j(Expect("waypoint", seq=3, triggered=False)).passed
    b = j(Expect("breach", fence="circle", mode="RTL"))
    assert b.passed and b.measured == "breach at 18.4 s, RTL at 18.5 s"
    assert not j(Expect("breach", fence="circle", mode="LAND")).passed
    assert not j(Expect("breach", fence="max_alt")).passed and j(Expect("breach", to_s=18, triggered=False)).passed
    assert not j(Expect("breach", triggered=False)).passed
    assert j(Expect("landed", near="rally", max=0.5)).passed
    home = j(Expect("landed", near="home", max=5.0))
    assert not home.passed and home.measured.endswith("12.81 m from home")
    assert not judge(Expect("landed", near="rally", max=1.0), s, Flown(), tmp_path).passed    # nothing uploaded
