"""A missing optional extra is a clear refusal naming the extra to install: exit 2, no traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hexlink.campaign.optional import MissingExtra, dask_distributed

ROOT = Path(__file__).resolve().parents[2]
WITHOUT_DASK = ("import sys; sys.modules['distributed'] = None\n"
                "from hexlink.cli import main\nsys.exit(main(sys.argv[1:]))")


def test_dask_without_the_extra_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)          # as if it were not installed
    with pytest.raises(MissingExtra, match=r"--dask needs the dask extra: pip install 'hexlink\[dask\]'"):
        dask_distributed("--dask")


@pytest.mark.parametrize("args", [
    ["campaign", "run", "paper", "--dask", "local:2", "--quiet"],
    ["bench", "campaign", "--seconds", "0.1", "--no-sitl"],
])
def test_the_command_refuses_with_exit_2_and_no_traceback(tmp_path, args):
    if args[0] == "campaign":
        args = [*args, "--out", str(tmp_path / "out")]
    r = subprocess.run([sys.executable, "-c", WITHOUT_DASK, *args], capture_output=True, text=True, timeout=300,
                       cwd=ROOT)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "needs the dask extra: pip install 'hexlink[dask]'" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out" / "results").exists() or not any((tmp_path / "out").rglob("*.parquet"))
