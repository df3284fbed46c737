"""The processes a test run starts reuse the project's bytecode (``tests/conftest.py``), whether or not the run
was started under PYTHONDONTWRITEBYTECODE; nothing is written beside the sources when it was."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBE = ("import importlib.util, json, os, sys, hexlink.link.wire as w; "
         "print(json.dumps([sys.dont_write_bytecode, os.path.exists(importlib.util.cache_from_source(w.__file__)), "
         "sys.pycache_prefix]))")


def test_a_process_the_tests_start_imports_the_project_from_bytecode_it_can_reuse():
    for _ in range(2):                      # the first may be the one that writes it
        out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=60, cwd=ROOT)
        assert out.returncode == 0, out.stderr
    dont_write, cached, prefix = json.loads(out.stdout)
    assert not dont_write and cached, out.stdout
    if prefix is not None:                  # the run's own cache: not beside the sources
        assert not str(Path(prefix).resolve()).startswith(str(ROOT)), prefix
        assert os.environ.get("PYTHONPYCACHEPREFIX") == prefix
