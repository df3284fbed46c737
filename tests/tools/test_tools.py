"""Every script in tools/ says what it is, answers --help, and does its job in a short real run (the three
ground-station flights run in tests/e2e/test_gcs.py, against the real pair). Instances 91-94."""

from __future__ import annotations

import ast
import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
TOOLS = sorted((ROOT / "tools").glob("*.py"))


def _run(name: str, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "tools" / name), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_there_are_tools():
    assert {t.name for t in TOOLS} >= {"fly_pymavlink.py", "fly_mavsdk.py", "fly_mavproxy.py", "soak.py",
                                      "profile_tick.py", "readme_tables.py", "fuzz_link.py"}


@pytest.mark.parametrize("tool", TOOLS, ids=lambda p: p.name)
def test_each_tool_has_a_docstring_and_answers_help(tool):
    doc = ast.get_docstring(ast.parse(tool.read_text()))
    assert doc and len(doc) > 80, f"{tool.name} does not say what it does"
    r = _run(tool.name, "--help", timeout=60)
    assert r.returncode == 0, r.stderr
    assert doc.split("\n\n")[0].split()[0] in r.stdout and "usage:" in r.stdout


@pytest.mark.parametrize("table", ["cli", "params", "commands"])
def test_the_reference_pages_tables_are_current(table):
    r = _run("readme_tables.py", table, "--check", "docs/reference.md")
    assert r.returncode == 0, r.stdout + r.stderr


def test_a_short_fuzz_campaign_finds_nothing_and_counts_the_junk(tmp_path):
    out = tmp_path / "fuzz.json"
    r = _run("fuzz_link.py", "--examples", "300", "--seed", "3", "--instance", "94", "--json", str(out), timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    report = json.loads(out.read_text())
    assert report["findings"] == [] and set(report["targets"]) == {"fc", "sim", "gcs"}
    assert all(t["datagrams"] >= 300 for t in report["targets"].values())
    assert report["fc_ticks"] > 0 and report["sim_answers"] > 0 and report["gcs_messages"] > 0   # inner paths ran
    assert all(n > 100 for n in report["rejected"].values())


def test_readme_tables_notices_a_stale_table(tmp_path):
    stale = tmp_path / "reference.md"
    text = (ROOT / "docs" / "reference.md").read_text()
    stale.write_text(text.replace("| `LAND_SPEED` | 50 |", "| `LAND_SPEED` | 55 |"))
    r = _run("readme_tables.py", "params", "--check", str(stale))
    assert r.returncode == 1 and "out of date" in r.stdout
    assert _run("readme_tables.py", "params", "--write", str(stale)).returncode == 0
    assert stale.read_text() == text


def test_profile_tick_splits_a_tick():
    r = _run("profile_tick.py", "--seconds", "0.5", "--top", "12")
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "us per tick without the profiler" in out and "codec (precompiled)" in out and "sim/plants.py" in out
    assert re.search(r"by part \(us per tick\): .*physics \d+\.\d", out), out
    assert len(out.strip().splitlines()) == 15


@pytest.mark.slow
def test_soak_reports_memory_and_the_flight():
    r = _run("soak.py", "--minutes", "0.15", "--gcs", "2", "--sample", "2", "--warmup", "2", "--instance", "91")
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["ok"] and out["samples"] >= 3 and out["sim_time_s"] > 5
    for key in ("sim", "fc"):
        assert 10_000 < out[key]["rss_start_kib"] <= out[key]["rss_max_kib"] < 1_000_000
    assert out["gcs0_param_lists"] >= 1 and out["gcs1_param_lists"] >= 1 and out["fc_rejected"] == 0


@pytest.mark.slow
def test_readme_tables_bench_prints_the_three_tables():
    r = _run("readme_tables.py", "bench", "--seconds", "0.3", "--repeat", "1", "--exchanges", "200",
             "--realtime-seconds", "2", "--instance", "92", timeout=240)
    assert r.returncode == 0, r.stderr
    for text in ("| configuration | simulated s per wall s", "| lockstep pair, no logs, polling (the default) |",
                 "| lockstep pair, no logs, sleeping (`--spin-wait-us 0`) |", "| raw datagrams, polling 500 us first |",
                 "| controller period error p99 [ms] |", "| sim link codec, per exchange |",
                 "| one exchange (all four) |", "| controller compute per tick p99 [ms] |", "| vs raw datagrams |"):
        assert text in r.stdout, r.stdout


# --- the ground-station tools on an instance ---------------------------------------------------------------

FLY_TOOLS = {"fly_pymavlink.py": ("connect", "udpin:"), "fly_mavsdk.py": ("connect", "udpin://"),
             "fly_mavproxy.py": ("master", "udpin:")}          # the URL option, and the default URL's scheme


def _load(name: str):
    if name == "fly_mavsdk.py":
        pytest.importorskip("mavsdk.asyncio")
    spec = importlib.util.spec_from_file_location(name.removesuffix(".py"), ROOT / "tools" / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("tool", sorted(FLY_TOOLS))
def test_fly_tools_instance_shifts_the_default_url_and_the_url_option_overrides_it(tool):
    parse, (option, scheme) = _load(tool).parse_args, FLY_TOOLS[tool]
    assert getattr(parse([]), option) == f"{scheme}127.0.0.1:14550"
    assert getattr(parse(["--instance", "7"]), option) == f"{scheme}127.0.0.1:14620"
    tcp = "tcp:127.0.0.1:5830"                                   # instance 7's TCP server, named outright
    assert getattr(parse(["--instance", "7", f"--{option}", tcp]), option) == tcp
    for bad in ("-1", "255", "two"):
        with pytest.raises(SystemExit):
            parse(["--instance", bad])


@pytest.mark.parametrize(("tool", "wait_s"), [("fly_pymavlink.py", 1), ("fly_mavsdk.py", 1),
                                             pytest.param("fly_mavproxy.py", 6, marks=pytest.mark.slow)])
def test_fly_tools_listen_on_their_instances_port(tool, wait_s, free_instance):
    """Nothing on the instance: each tool gives up after --timeout, naming the port it listened on (MAVProxy's
    own output names it, once it has started: seconds)."""
    if tool == "fly_mavsdk.py":
        pytest.importorskip("mavsdk.asyncio")
    n = free_instance()
    r = _run(tool, "--instance", str(n), "--timeout", str(wait_s), timeout=60)
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert r.returncode == 1 and not report["ok"], r.stdout + r.stderr
    assert f"127.0.0.1:{14550 + 10 * n}" in report["error"], report
