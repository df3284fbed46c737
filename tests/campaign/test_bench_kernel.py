"""`hexlink bench kernel`: its figures are measured and printed (never asserted against a speed)."""

from __future__ import annotations

import subprocess
import sys

from hexlink.bench import kernel


def test_measure_reports_both_paths_per_batch_size():
    m = kernel.measure(repeat=1, sizes=(1, 3), referee_seconds=0.2)
    assert [r["n"] for r in m["kernel"]] == [1, 3] and [r["n"] for r in m["referee"]] == [1, 4]
    for r in m["kernel"]:
        assert r["one_thread"] > 0 and r["all_threads"] > 0
    assert kernel.referee_rate(m, 1) == m["referee"][0]["steps_per_s"]
    table = kernel.markdown_table(m)
    assert table[0].startswith("| vehicles N | kernel, one thread |") and len(table) == 4


def test_each_vehicle_of_the_benchmark_has_its_own_mass():
    specs = kernel.specs(5, 1.0)
    masses = [s.vehicle.body.mass_kg for s in specs]
    assert len(set(masses)) == 5 and all(s.rate_hz == kernel.RATE_HZ for s in specs)


def test_the_cli_knows_the_bench():
    r = subprocess.run([sys.executable, "-m", "hexlink", "bench", "kernel", "--help"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "--profile" in r.stdout
