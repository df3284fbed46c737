"""`hexlink experiment link-sweep`: SMC vs PID over a grid of link loss and delay."""

from __future__ import annotations


def test_link_sweep_flies_each_cell_and_draws_the_heat_map(tmp_path):
    from hexlink.experiments.link_sweep import format_link_sweep, run_link_sweep
    out = run_link_sweep(losses=(0.0, 0.3), delays_ms=(0.0, 25.0), controllers=("smc", "pid"), workers=2,
                         progress=False, plots_dir=str(tmp_path))
    assert len(out["cells"]) == 8
    clean = [c for c in out["cells"] if c["loss"] == 0 and c["delay_ms"] == 0]
    assert all(c["success"] and c["landed"] and c["hold_max_error_m"] < 0.1 for c in clean)
    smc = {(c["loss"], c["delay_ms"]): c for c in out["cells"] if c["controller"] == "smc"}
    assert smc[(0.3, 25.0)]["hold_iae"] > smc[(0.0, 0.0)]["hold_iae"]        # a bad link costs something
    assert (tmp_path / "link_sweep.png").stat().st_size > 20_000
    text = format_link_sweep(out)
    assert "SMC" in text and "PID" in text and "25 ms" in text
