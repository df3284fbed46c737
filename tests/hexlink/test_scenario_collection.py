"""The pytest plugin collects scenario files (test_*.toml) as tests: a passing one passes, a failing one fails
with the measured figures, a known failure is an xfail, --hexlink-controllers makes one test per controller, and
a file that cannot be flown is a collection error naming the key."""

from __future__ import annotations

import pytest

from hexlink.scenario.spec import library_dir

pytest_plugins = ["pytester"]
pytestmark = pytest.mark.slow


def test_scenario_files_are_collected_and_flown(pytester):
    hold = (library_dir() / "takeoff-hold-land.toml").read_text()
    pytester.makefile(".toml", test_hold=hold, test_too_high=hold.replace("min = 4.9", "min = 7.0")
                      .replace("max = 5.1", "max = 8.0"))
    pytester.makefile(".toml", pyproject="[tool.other]\nkey = 1\n")          # not a scenario: not collected
    r = pytester.runpytest_subprocess("-p", "no:cacheprovider", timeout=240)
    r.assert_outcomes(passed=1, failed=1)
    out = r.stdout.str()
    assert "FAIL  altitude z in [7.0, 8.0] m" in out and "scenario: takeoff-hold-land" in out


def test_known_failures_are_xfail_and_each_controller_is_a_test(pytester):
    pytester.makefile(".toml", test_loss=(library_dir() / "paper-loss-of-lift.toml").read_text())
    r = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--hexlink-controllers", "smc,pid", "-v",
                                      timeout=240)
    r.assert_outcomes(passed=1, xfailed=1)
    r.stdout.fnmatch_lines(["*paper-loss-of-lift?smc? PASSED*", "*paper-loss-of-lift?pid? XFAIL*"])


def test_a_scenario_file_that_cannot_be_flown_is_a_collection_error(pytester):
    pytester.makefile(".toml", test_bad='name = "bad"\nduration_s = 5\n[[timeline]]\ndo = "barrel roll"\n')
    r = pytester.runpytest_subprocess("-p", "no:cacheprovider", timeout=60)
    r.assert_outcomes(errors=1)
    assert "unknown action 'barrel'" in r.stdout.str()
