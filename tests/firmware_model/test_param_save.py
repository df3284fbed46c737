"""Parameter saves are atomic (write, fsync, rename): a process killed with SIGKILL while it saves in a loop
leaves the old set or the new set on disk, never a torn file."""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from firmware_model.control.gains import load_preset
from firmware_model.params import ParamStore, parameter_table
from firmware_model.settings import load_flight_settings
from tests.conftest import readline_within

ROOT = Path(__file__).resolve().parents[2]
SAVER = """
import sys
from firmware_model.control.gains import load_preset
from firmware_model.settings import load_flight_settings
from firmware_model.params import ParamStore, parameter_table
pre = load_preset()
store = ParamStore(parameter_table(pre.smc, pre.pid, load_flight_settings(), "smc", 400.0, 1))
d = store.defs
a = {n: (v if d[n].read_only else d[n].lo) for n, v in store.values.items()}
b = {n: (v if d[n].read_only else d[n].hi) for n, v in store.values.items()}
print("saving", flush=True)
while True:
    for values in (a, b):
        store.values = dict(values)
        store.save(sys.argv[1])
"""


def _store() -> ParamStore:
    pre = load_preset()
    return ParamStore(parameter_table(pre.smc, pre.pid, load_flight_settings(), "smc", 400.0, 1))


def test_a_save_killed_at_any_moment_leaves_the_old_or_the_new_set(tmp_path):
    path = tmp_path / "params.parm"
    store = _store()
    d = store.defs
    a = {n: (v if d[n].read_only else d[n].lo) for n, v in store.values.items()}
    b = {n: (v if d[n].read_only else d[n].hi) for n, v in store.values.items()}
    assert a != b and store.values not in (a, b)
    rng = random.Random(7)
    seen = {"a": 0, "b": 0}
    for _ in range(25):
        saver = subprocess.Popen([sys.executable, "-c", SAVER, str(path)], stdout=subprocess.PIPE, text=True,
                                 cwd=ROOT)
        try:
            assert readline_within(saver, 30).strip() == "saving"
            time.sleep(rng.uniform(0.0, 0.05))
            saver.send_signal(signal.SIGKILL)
            saver.wait(10)
        finally:
            if saver.poll() is None:
                saver.kill()
            saver.stdout.close()
        if not path.exists():                 # killed before its first rename: nothing there yet, never a part
            continue
        names = [line.split()[0] for line in path.read_text().splitlines() if line.strip()]
        assert names == store.names, "a torn parameter file"
        loaded = _store()
        assert loaded.load(path) == []
        assert loaded.values in (a, b), "a torn parameter file"
        seen["a" if loaded.values == a else "b"] += 1
    assert seen["a"] + seen["b"] >= 20
