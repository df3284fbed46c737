"""The architecture holds: the layer contracts pass and catch a violation, the repository is self-contained,
the layout, the README and the package docstrings tell the same story, and the two configurations of the
vehicle (the simulator's and the controller's own) agree by default."""

from __future__ import annotations

import dataclasses
import inspect
import re
import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

from firmware_model.airframe import load_fc_airframe
from firmware_model.autopilot import Autopilot
from firmware_model.flight import ScriptedFlight
from firmware_model.interface import FlightSoftware
from firmware_model.options import FcOptions
from hexlink.cli import build_parser
from hexlink.sitl.options import PAIR_MANAGED, PairOptions
from sim.options import SimOptions
from sim.params import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")
PACKAGES = ("hexlink", "sim", "firmware_model")


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), "--no-cache", "--no-logo"], capture_output=True, text=True, timeout=120,
                          cwd=cwd, env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(cwd)})


def test_the_layer_contracts_hold():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 kept, 0 broken" in r.stdout


@pytest.mark.parametrize("victim, line, broken", [
    ("firmware_model/autopilot.py", "from sim import params as _p  # noqa", "never import each other"),
    ("sim/simulator.py", "from firmware_model.control import mixer as _m  # noqa", "never import each other"),
    ("hexlink/link/wire.py", "from hexlink.sitl import launcher as _l  # noqa", "The link layer is the bottom"),
    ("sim/plants.py", "from hexlink.flight import metrics as _m  # noqa", "use only the link layer"),
    ("hexlink/flight/metrics.py", "from hexlink.sitl import launcher as _l  # noqa", "stands in layers"),
    ("hexlink/sitl/pair.py", "from hexlink.gcs import client as _c  # noqa", "stands in layers"),
    ("hexlink/campaign/spec.py", "from hexlink.experiments import paper as _p  # noqa", "stands in layers"),
])
def test_the_contracts_fail_on_an_import_against_the_layers(tmp_path, victim, line, broken):
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    target = tmp_path / victim
    target.write_text(target.read_text() + "\n" + line + "\n")
    r = _lint(tmp_path)
    assert r.returncode != 0, r.stdout
    assert broken in r.stdout.split("Broken contracts", 1)[-1], r.stdout


def _import_graph() -> dict[str, set[str]]:
    """Every module of the three packages and the modules of theirs it imports, imports inside functions included
    (grimp reads every import statement of a module)."""
    graph = grimp.build_graph(*PACKAGES, cache_dir=None)
    return {m: set(graph.find_modules_directly_imported_by(m)) for m in graph.modules}


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iteratively)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == node:
                        break
                if len(component) > 1:
                    out.append(sorted(component))
    return out


def test_no_import_cycle_anywhere_counting_imports_inside_functions():
    edges = _import_graph()
    assert "hexlink.flight.kernel_loop" in edges["hexlink.flight.kernel"]      # imported inside fly_batch: counted
    assert _cycles(edges) == []


def test_the_cycle_finder_finds_a_cycle_hidden_in_a_function():
    edges = _import_graph()
    assert "hexlink.sitl.launcher" in edges["hexlink.cli"]
    edges["hexlink.flight.metrics"] = edges["hexlink.flight.metrics"] | {"hexlink.cli"}   # as a deferred import would
    (cycle,) = [c for c in _cycles(edges) if "hexlink.cli" in c]
    assert "hexlink.flight.metrics" in cycle


def test_the_repository_is_self_contained():
    """Nothing points at files a user who clones the project does not have."""
    pattern = re.compile(r"CORRECTIONS|DESIGN\b|\.\./shared")
    me = Path(__file__).resolve()
    hits = []
    for path in ROOT.rglob("*"):
        if path.suffix not in (".py", ".md", ".toml") or ".venv" in path.parts or path.resolve() == me:
            continue
        for n, text in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if pattern.search(text):
                hits.append(f"{path.relative_to(ROOT)}:{n}: {text.strip()}")
    assert not hits, "\n".join(hits)


def test_every_doc_the_code_and_docs_cite_exists():
    cited = set()
    for path in list(ROOT.glob("*.md")) + list(ROOT.glob("docs/*.md")) + [p for pkg in PACKAGES
                                                                         for p in (ROOT / pkg).rglob("*.py")]:
        cited |= set(re.findall(r"docs/([a-z_]+\.md)", path.read_text()))
    missing = sorted(c for c in cited if not (ROOT / "docs" / c).exists())
    assert not missing


def _packages() -> list[str]:
    out = []
    for pkg in PACKAGES:
        for init in sorted((ROOT / pkg).rglob("__init__.py")):
            out.append(".".join(init.parent.relative_to(ROOT).parts))
    return out


def test_every_package_says_what_it_is_and_the_architecture_places_it():
    readme = (ROOT / "README.md").read_text()
    plan = (ROOT / "docs" / "architecture.md").read_text()
    table = plan.split("## Where things live", 1)[1].split("\n## ", 1)[0]
    for name in _packages():
        module = __import__(name, fromlist=["_"])
        assert module.__doc__ and len(module.__doc__.strip()) > 40, f"{name} has no docstring worth reading"
        assert f"`{name.replace('.', '/')}/`" in table, f"docs/architecture.md's table does not place {name}"
    for tool in sorted((ROOT / "tools").glob("*.py")):
        assert f"`tools/{tool.name}`" in readme, f"the README does not mention tools/{tool.name}"


def test_the_readme_is_short():
    """A newcomer reads it in minutes: what it is, the two commands, the picture, the ways in, each with a link."""
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 160, len(lines)
    prose = [line for line in lines if not line.startswith(("python3 -m venv", "```"))]
    assert max(len(line) for line in prose) <= 120


def test_the_controller_knows_the_vehicle_only_through_its_own_airframe_which_matches_by_default():
    """Two configurations of one vehicle: by default they agree section by section, so no model error creeps in
    unasked; a model error is a difference between them."""
    vehicle, airframe = load_vehicle(), load_fc_airframe()
    assert vehicle.airframe() == airframe
    assert load_fc_airframe(ROOT / "sim" / "data" / "hexacopter.toml") == airframe   # a vehicle file reads too
    assert airframe.with_body(mass_kg=2.5) != airframe


def test_both_flight_softwares_implement_the_interface_the_gcs_drives():
    wanted = {n: inspect.signature(getattr(FlightSoftware, n)) for n in dir(FlightSoftware)
              if not n.startswith("_") and callable(getattr(FlightSoftware, n))}
    assert {"status", "arm", "step", "notify", "take_changed", "simulator_reset"} <= set(wanted)
    for cls in (Autopilot, ScriptedFlight):
        for name, sig in wanted.items():
            got = list(inspect.signature(getattr(cls, name)).parameters)
            assert got[:len(sig.parameters)] == list(sig.parameters), (cls.__name__, name, got, sig)
        assert isinstance(inspect.getattr_static(cls, "changed"), property), cls


def test_options_are_declared_once():
    """The `hexlink sitl` parser is the union of the two processes' options and the launcher's, each name once."""
    sitl = build_parser()._subparsers._group_actions[0].choices["sitl"]
    dests = {a.dest for a in sitl._actions if a.dest != "help"}
    declared = {f.name for cls in (SimOptions, FcOptions, PairOptions) for f in dataclasses.fields(cls)
                if f.metadata.get("cli")} - set(PAIR_MANAGED)
    assert dests == declared


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    command = next(line for line in readme.splitlines() if line.startswith("python3 -m venv") and "pytest" in line)
    assert command in (ROOT / ".ci" / "run").read_text()
    assert "lint-imports" in command
