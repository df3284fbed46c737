"""Scenario results as a pass/fail table, JUnit XML (for CI systems) and JSON."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

from hexlink.scenario.runner import Result


def table(results: list[Result]) -> str:
    lines = []
    for r in results:
        head = (f"{r.verdict:<5} {r.scenario.name}: {r.sim_s:.1f} s simulated in {r.wall_s:.1f} s"
                f" (start-up {r.start_wall_s:.1f} s)")
        lines.append(head)
        if r.verdict in ("XFAIL", "XPASS"):
            lines.append(f"      known to fail: {r.scenario.known_failure}")
        if r.error:
            lines.append(f"      error: {r.error}")
        for c in r.checks:
            lines.append(f"      {'ok  ' if c.passed else 'FAIL'}  {c.description}: {c.measured}")
    passed = sum(r.passed for r in results)
    xfail = sum(r.verdict == "XFAIL" for r in results)
    sim = sum(r.sim_s for r in results)
    wall = sum(r.wall_s for r in results)
    lines.append(f"{passed} of {len(results)} scenarios passed" + (f", {xfail} failed as known" if xfail else "")
                 + f"; {sim:.0f} simulated s in {wall:.0f} s of flights")
    return "\n".join(lines)


def as_dict(r: Result) -> dict:
    f = r.flown
    return {"name": r.scenario.name, "file": r.scenario.path, "passed": r.passed, "verdict": r.verdict,
            "known_failure": r.scenario.known_failure, "error": r.error,
            "sim_s": r.sim_s, "wall_s": r.wall_s, "start_wall_s": r.start_wall_s, "log_dir": r.log_dir,
            "checks": [{"expect": c.description, "passed": c.passed, "measured": c.measured} for c in r.checks],
            "steps": [{"t_s": t, "do": do, "outcome": out} for t, do, out in f.steps],
            "modes": f.modes, "statustexts": f.texts, "command_retries": f.retries,
            "reached": f.reached, "breaches": [(t, sorted(which)) for t, which in f.breaches]}


def write_json(results: list[Result], path: str | Path) -> None:
    Path(path).write_text(json.dumps({"scenarios": [as_dict(r) for r in results],
                                      "passed": sum(r.passed for r in results), "total": len(results)}, indent=1))


def junit(results: list[Result]) -> str:
    """One testsuite, one testcase per scenario; a failed expectation or an error is its failure."""
    suite = ET.Element("testsuite", name="hexlink scenarios", tests=str(len(results)),
                       failures=str(sum(1 for r in results if r.verdict == "FAIL" and r.error is None)),
                       skipped=str(sum(1 for r in results if r.verdict == "XFAIL")),
                       errors=str(sum(1 for r in results if r.error is not None)),
                       time=f"{sum(r.wall_s for r in results):.3f}")
    for r in results:
        case = ET.SubElement(suite, "testcase", classname="hexlink.scenario", name=r.scenario.name,
                             file=r.scenario.path or "", time=f"{r.wall_s:.3f}")
        if r.error is not None:
            ET.SubElement(case, "error", message=r.error).text = r.error
        elif r.verdict == "XFAIL":
            ET.SubElement(case, "skipped", message=f"known to fail: {r.scenario.known_failure}")
        elif not r.passed:
            bad = [c for c in r.checks if not c.passed]
            msg = "; ".join(f"{c.description}: {c.measured}" for c in bad)
            ET.SubElement(case, "failure", message=msg).text = msg
        ET.SubElement(case, "system-out").text = "\n".join(
            f"{'ok' if c.passed else 'FAIL'} {c.description}: {c.measured}" for c in r.checks)
    return ET.tostring(suite, encoding="unicode")
