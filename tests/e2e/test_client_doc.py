"""docs/client.md: the ground-station client's whole public API, generated from its docstrings, current, with a
docstring for every public name; and its example flies a real pair as written.

Instances: the pair's from ``start_pair`` (free, claimed)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

from hexlink.gcs import client

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "client.md"


def _tables():
    spec = importlib.util.spec_from_file_location("readme_tables", ROOT / "tools" / "readme_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_public_name_of_the_client_has_a_docstring_and_the_page_is_current():
    tables = _tables()
    api = tables.public_api(client)
    names = {name for name, _ in api}
    assert {"Vehicle", "Vehicle.goto_local", "Vehicle.local_ned", "Vehicle.param_set", "default_url"} <= names
    assert [name for name, obj in api if not (obj.__doc__ or "").strip()] == []
    made = tables.client_reference()
    assert tables.file_block(DOC.read_text(), "client").group(1) == made, \
        "docs/client.md is out of date: python tools/readme_tables.py client --write docs/client.md"
    for name in names:
        assert f"`{name}" in made or f"`class {name}" in made, name


def test_the_pages_example_flies_a_pair(start_pair):
    n = start_pair(speedup=4.0).opts.instance
    example = re.search(r"```python\n(.*?)```", DOC.read_text(), re.S).group(1)
    assert "default_url(0)" in example
    r = subprocess.run([sys.executable, "-c", example.replace("default_url(0)", f"default_url({n})")],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    north, east, down = (float(x) for x in re.search(r"\(([^)]*)\)", r.stdout).group(1).split(","))
    assert abs(north - 3.0) < 0.3 and abs(east + 2.0) < 0.3 and abs(down + 5.0) < 0.3, r.stdout
