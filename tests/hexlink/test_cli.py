"""The `hexlink` command line, run as a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _hexlink(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hexlink", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def _reject_constant(name):
    raise ValueError(f"non-standard JSON constant {name}")


def test_experiment_paper_inertia_writes_json(tmp_path):
    out = tmp_path / "sub" / "inertia.json"
    proc = _hexlink("experiment", "paper", "--only", "inertia", "--duration", "0.5", "--json", str(out),
                    "--no-progress", "--workers", "2")
    assert proc.returncode == 0, proc.stderr
    assert out.is_file()
    data = json.loads(out.read_text(), parse_constant=_reject_constant)
    assert data["tables"] == {} and data["mass_sweep"] == []
    assert [row["scale"] for row in data["inertia"]] == [0.5, 1.5]
    for row in data["inertia"]:
        assert set(row) == {"scale", "smc", "pid", "pid_ff"}
        for ctrl in ("smc", "pid", "pid_ff"):
            assert set(row[ctrl]) == {"z", "roll", "pitch", "yaw"}
            assert all(isinstance(v, float) and v > 0 for v in row[ctrl].values())
    assert "Inertia errors" in proc.stdout
    assert f"JSON written to {out}" in proc.stdout


@pytest.mark.parametrize("bad", ["-5", "0", "abc", "nan", "inf"])
def test_bad_rate_is_rejected(tmp_path, bad):
    out = tmp_path / "never.json"
    proc = _hexlink("experiment", "paper", "--rate", bad, "--only", "inertia", "--duration", "0.1",
                    "--json", str(out), "--no-progress", timeout=60.0)
    assert proc.returncode != 0
    assert proc.returncode == 2  # argparse usage error, not a crash
    assert "--rate" in proc.stderr
    assert ("rate must be a positive number" in proc.stderr) or ("not a number" in proc.stderr)
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_no_command_is_a_usage_error():
    proc = _hexlink(timeout=60.0)
    assert proc.returncode == 2
    assert "usage" in proc.stderr.lower()


@pytest.mark.parametrize("cmd, option", [("sim", "--fc"), ("fc", "--listen"), ("sitl", "--speedup")])
def test_process_commands_have_their_options(cmd, option):
    proc = _hexlink(cmd, "--help")
    assert proc.returncode == 0, proc.stderr
    assert option in proc.stdout and f"hexlink {cmd}" in proc.stdout


@pytest.mark.parametrize("args, message", [
    (("sitl", "--speedup", "-1"), "speed-up must be >= 0"),
    (("sim", "--rate", "0", "--instance", "40"), "--rate must be in [1, 10000] Hz"),
    (("fc", "--instance", "300"), "--instance must be in 0..254"),
    (("fc", "--instance", "40", "--set", "body.mass_kg=-1"), "mass_kg must be a positive"),
])
def test_bad_process_options_are_refused_clearly(args, message):
    proc = _hexlink(*args, timeout=60)
    assert proc.returncode == 2
    assert message in proc.stderr


def test_the_command_line_loads_only_what_the_command_runs():
    """Every `hexlink` command builds the whole parser: the campaign, scenario, experiment machinery and the real
    firmwares' launchers load only when their command runs (about 0.5 s of start-up for `hexlink param get`)."""
    probe = ("import sys, hexlink.cli; hexlink.cli.build_parser(); "
             "print(' '.join(sorted(m for m in sys.modules if m.startswith(('hexlink', 'sim', 'scipy', 'numba')))))")
    loaded = set(subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60,
                                check=True).stdout.split())
    assert "hexlink.cli" in loaded and "hexlink.campaign.catalog" in loaded
    heavy = {"hexlink.campaign.spec", "hexlink.campaign.runner", "hexlink.scenario.runner", "hexlink.scenario.spec",
             "hexlink.sitl.ardupilot", "hexlink.sitl.px4", "hexlink.flight.closed_loop", "numba", "scipy"}
    assert not heavy & loaded, heavy & loaded
