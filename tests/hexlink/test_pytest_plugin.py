"""hexlink's pytest plugin (hexlink/testing/pytest_plugin.py, the ``pytest11`` entry point): user test files run
by pytest in a subprocess (pytester), as a user of the installed package runs them: the ``sitl`` fixture, its
report, its teardown, two flight tests in parallel under ``-n 2``, and the worked example of docs/testing.md
taken from the page itself.

Instances: chosen by the fixture in the subprocesses (230 up, or from --hexlink-instance-start); none fixed.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[2]
RUN_S = 300            # the bound on one pytest subprocess (wall clock)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_the_plugin_is_registered_and_imports_nothing_heavy():
    code = ("import sys, importlib.metadata as md\n"
            "eps = [e.value for e in md.entry_points(group='pytest11') if e.name == 'hexlink']\n"
            "import hexlink.testing.pytest_plugin\n"
            "print(eps, sorted(m for m in ('pymavlink', 'hexlink.sitl.launcher', 'hexlink.gcs.client', 'numpy') "
            "if m in sys.modules))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.stdout.strip() == "['hexlink.testing.pytest_plugin'] []", r.stdout + r.stderr


@pytest.mark.slow
def test_a_flight_test_passes_and_a_failing_one_reports_its_flight_and_stops_its_pair(pytester):
    pytester.makepyfile(test_user="""
        from pathlib import Path

        def test_flies(sitl):
            run = sitl(controller="pid", seed=3)
            assert run.instance >= 230 and run.options.fc.controller == "pid" and run.options.sim.seed == 3
            v = run.vehicle
            assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(2) == 0
            assert abs(v.wait_altitude(2, within=0.2, timeout=15) - 2) <= 0.2
            flight = run.stop()
            assert run.stop() is flight
            assert flight.summary["controller"] == "pid" and (run.log_dir / "flight.json").exists()
            assert run.link_stats["answers"] > 0 and run.link_stats["gcs_messages_received"] > 0

        def test_fails_in_flight(sitl):
            run = sitl()
            pids = [c.proc.pid for c in run.pair.children.values()]
            Path("pids.txt").write_text(" ".join(map(str, pids)))
            assert run.vehicle.altitude_m > 100, "failing on purpose"
    """)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", timeout=RUN_S)
    result.assert_outcomes(passed=1, failed=1)
    out = result.stdout.str()
    assert "failing on purpose" in out
    section = re.search(r"Captured hexlink sitl instance (\d+) call -+\n(.*?)\n(.*?)\n", out)
    assert section, out
    assert int(section.group(1)) >= 230 and "s simulated in" in section.group(2) and "frames lost" in section.group(2)
    assert "answers" in section.group(3)
    pids = [int(p) for p in (pytester.path / "pids.txt").read_text().split()]
    assert len(pids) == 2 and not any(_alive(p) for p in pids)


@pytest.mark.slow
def test_two_flight_tests_run_in_parallel_under_xdist_without_a_port_collision(pytester):
    flight = """
        def test_{name}(sitl, worker_id):
            run = sitl(controller="{controller}")
            assert run.instance >= 235
            v = run.vehicle
            (DIR / "instance-{name}").write_text(f"{{run.instance}} {{worker_id}}")
            end = time.monotonic() + 120
            while len(list(DIR.glob("instance-*"))) < 2:     # both pairs up at once, each on its own ports
                assert time.monotonic() < end, "the other test never started its pair"
                v.pump(0.2)
            assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(2) == 0
            v.wait_altitude(2, within=0.2, timeout=15)
            assert v.set_mode("LAND") == 0
            v.wait_disarmed(timeout=30)
    """
    header = f"import time\nfrom pathlib import Path\n\nDIR = Path({str(pytester.path)!r})\n"
    pytester.makepyfile(test_parallel=header + "\n".join(
        __import__("textwrap").dedent(flight).format(name=n, controller=c) for n, c in (("a", "smc"), ("b", "pid"))))
    result = pytester.runpytest_subprocess("-n", "2", "-p", "no:cacheprovider", "--hexlink-instance-start", "235",
                                           timeout=RUN_S)
    result.assert_outcomes(passed=2)
    got = [(pytester.path / f"instance-{n}").read_text().split() for n in "ab"]
    assert got[0][0] != got[1][0], got                  # different instances
    assert got[0][1] != got[1][1], got                  # on different workers, at the same time


def worked_example() -> str:
    text = (ROOT / "docs" / "testing.md").read_text()
    m = re.search(r"## Worked example[^\n]*\n.*?```python\n(.*?)```", text, re.S)
    assert m, "docs/testing.md has no worked example"
    return m.group(1)


def test_the_worked_example_is_15_lines_under_loss():
    code = worked_example()
    assert len(code.strip().splitlines()) <= 15
    assert 'faults="loss=0.1"' in code and "def test_" in code and "wait_disarmed" in code


@pytest.mark.slow
def test_the_worked_example_in_docs_testing_md_passes(pytester):
    pytester.makepyfile(test_under_loss=worked_example())
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", timeout=RUN_S)
    result.assert_outcomes(passed=1)
