"""The small `hexlink tune` example of docs/campaigns.md, run exactly as the page writes it (read from the page, so the
two cannot drift apart): it finishes, prints a report of the shape the page shows and writes its three files."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "campaigns.md"
pytestmark = pytest.mark.slow


def _blocks(text: str) -> list[list[str]]:
    return [b.strip("\n").splitlines() for b in re.findall(r"^```[a-z]*\n(.*?)^```", text, re.S | re.M)]


def _shape(line: str) -> tuple[str, int]:
    """A report line's label and its number of fields: what stays when the figures change."""
    words = line.split()
    return (words[0] if words else "", len(words))


def test_the_small_tune_example_runs_as_documented_and_writes_its_result(tmp_path):
    blocks = _blocks(DOC.read_text())
    at = [i for i, b in enumerate(blocks) if b and b[0].startswith("hexlink tune ")]
    assert len(at) == 1, "docs/campaigns.md should show one `hexlink tune` command in a code block"
    command, shown = blocks[at[0]], blocks[at[0] + 1]              # the command, then what it prints
    assert len(command) == 1
    args = shlex.split(command[0])[1:]
    run = subprocess.run([sys.executable, "-m", "hexlink", *args], capture_output=True, text=True,
                         timeout=300, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    printed = run.stdout.splitlines()
    head = re.compile(r"Tuned SMC at 400 Hz: (\d+) generations, (\d+) gain sets, (\d+) flights; robustness-set cost ")
    assert head.match(printed[0]).groups() == head.match(shown[0]).groups(), printed[0]
    report = [line for line in printed if not line.startswith("  wrote ")]
    assert len(report) == len(shown), run.stdout
    for got, doc in zip(report, shown):
        if doc.endswith("..."):                                    # the page shortens the long legend line
            assert got.startswith(doc[:-3]), got
        else:
            assert _shape(got) == _shape(doc), (got, doc)
    out = tmp_path / args[args.index("--out") + 1]
    assert sorted(p.name for p in out.iterdir()) == ["tuned_smc.json", "tuned_smc.parm", "tuned_smc.txt"]
    assert f"  wrote {out.relative_to(tmp_path)}/tuned_smc.parm" in run.stdout
    parm = [line.split() for line in (out / "tuned_smc.parm").read_text().splitlines() if not line.startswith("#")]
    assert len(parm) == 13 and parm[-1] == ["HX_CTRL", "0"] and all(p[0].startswith("SMC_") for p in parm[:-1])
    result = json.loads((out / "tuned_smc.json").read_text())
    assert set(result["gains"]) == {"z", "roll", "pitch", "yaw"}
    assert result["held_out"]["tuned"]["cost"] <= result["held_out"]["default"]["cost"]    # as the page says
