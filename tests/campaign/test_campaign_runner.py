"""The campaign runner: rows as chunks finish, resumable, retried when a worker dies, on a pool or on Dask."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pyarrow.parquet as pq
import pytest

from firmware_model.airframe import load_fc_airframe
from firmware_model.control.gains import load_preset
from firmware_model.control.sampling_limits import channel_authority, max_stable_gain
from firmware_model.params import ParamStore, gains_from, parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.bench.campaign import bench_campaign
from hexlink.campaign import engines
from hexlink.campaign.flights import run_spec
from hexlink.campaign.runner import run_campaign
from hexlink.campaign.spec import from_dict, load_campaign, shipped
from hexlink.campaign.table import read_results
from hexlink.campaign.tune import AXES, LIMIT_MARGIN, parm_text, tune, write_outputs
from hexlink.experiments.paper import build_jobs
from hexlink.experiments.rate import run_rate_study
from hexlink.flight.closed_loop import run
from hexlink.flight.mission import fly_cell

SMALL = {"name": "small", "engine": "inprocess", "chunk": 2,
         "base": {"rate_hz": 400, "duration_s": 1.0, "preset": "default"},
         "grid": {"controller": ["smc", "pid"], "mass_kg": [1.83, 2.5, 3.0]}}
METRICS = ("iae_z", "iae_roll", "iae_pitch", "iae_yaw", "peak_thrust_N", "settling_z_s")


def _by_key(rows):
    return {r["key"]: r for r in rows}


def test_a_campaign_writes_one_row_per_flight_with_its_inputs_and_metrics(tmp_path):
    spec = from_dict(SMALL)
    out = run_campaign(spec, tmp_path, workers=2, progress=False)
    assert (out.flights, out.flown, out.failed, out.skipped) == (6, 6, 0, 0)
    table = pq.read_table(out.results)
    assert table.num_rows == 6
    for col in ("key", "controller", "mass_kg", "rate_hz", *METRICS, "chatter_roll_per_s", "error", "engine"):
        assert col in table.column_names
    rows = table.to_pylist()
    assert [r["index"] for r in rows] == list(range(6))
    for r in rows:
        direct = run(run_spec({k: r[k] for k in ("rate_hz", "duration_s", "preset", "controller", "mass_kg")}))
        assert r["iae_z"] == direct.iae["z"] and r["iae_yaw"] == direct.iae["yaw"]


def test_an_interrupted_campaign_resumes_with_only_the_missing_flights(tmp_path):
    spec = from_dict(SMALL)
    first = run_campaign(spec, tmp_path, workers=1, progress=False, limit=3)
    assert first.flown == 3 and first.results is None
    (tmp_path / "parts" / ".part-000099.parquet.1234.tmp").write_bytes(b"half a file")   # a write cut short
    second = run_campaign(spec, tmp_path, workers=2, progress=False)
    assert (second.skipped, second.flown) == (3, 3)
    rows = read_results(tmp_path)
    assert sorted(r["index"] for r in rows) == list(range(6))
    whole = read_results(run_campaign(spec, tmp_path / "again", workers=2, progress=False).directory)
    a, b = _by_key(rows), _by_key(whole)
    assert a.keys() == b.keys()
    for k in a:
        assert all(a[k][m] == b[k][m] for m in METRICS)
    third = run_campaign(spec, tmp_path, workers=1, progress=False)
    assert (third.skipped, third.flown) == (6, 0)


def test_a_worker_that_dies_loses_only_its_chunk_which_is_flown_again(tmp_path, monkeypatch):
    marker = tmp_path / "died"
    real = engines.fly_chunk

    def dies_once(engine, chunk):
        if any(index == 2 for _, index, _ in chunk) and not marker.exists():
            marker.touch()
            os._exit(9)                       # the worker process vanishes mid-chunk
        return real(engine, chunk)

    monkeypatch.setattr(engines, "fly_chunk", dies_once)
    out = run_campaign(from_dict(SMALL), tmp_path / "out", workers=2, progress=False)
    assert marker.exists()
    assert out.retried_chunks >= 1 and not out.lost_chunks
    rows = read_results(out.results)
    assert sorted(r["index"] for r in rows) == list(range(6))


def test_a_chunk_that_always_kills_its_worker_is_lost_alone_and_the_others_land(tmp_path, monkeypatch):
    real = engines.fly_chunk

    def poison(engine, chunk):
        if any(index == 2 for _, index, _ in chunk):
            os._exit(9)
        return real(engine, chunk)

    monkeypatch.setattr(engines, "fly_chunk", poison)
    spec = from_dict({**SMALL, "chunk": 1})
    out = run_campaign(spec, tmp_path, workers=2, progress=False)
    assert out.lost_chunks == [2] and out.results is None
    rows = read_results(tmp_path)
    assert sorted(r["index"] for r in rows) == [0, 1, 3, 4, 5]
    assert "failed 3 times" in out.summary()


def test_a_bad_flight_is_a_row_with_its_error_not_a_failed_campaign(tmp_path):
    spec = from_dict({**SMALL, "grid": {"controller": ["smc", "nosuch.module:Law"]}})
    out = run_campaign(spec, tmp_path, workers=1, progress=False)
    rows = read_results(out.results)
    assert out.failed == 1
    bad = [r for r in rows if r["error"]]
    assert len(bad) == 1 and "nosuch" in bad[0]["error"] and bad[0]["iae_z"] is None
    again = run_campaign(spec, tmp_path, workers=1, progress=False)     # a failed flight is flown again, alone
    assert (again.skipped, again.flown, again.failed) == (1, 1, 1) and len(read_results(again.results)) == 2


def test_the_paper_campaign_gives_the_paper_experiments_figures(tmp_path):
    """The shipped paper campaign's inputs fly the same runs as `hexlink experiment paper` (shortened here)."""
    shipped_spec = load_campaign(shipped()["paper"])
    data = {"name": "paper-short", "engine": "inprocess", "base": {**shipped_spec.base, "duration_s": 12.0},
            "grid": [{"disturbance": ["none", "loss", "noise"], "controller": ["smc", "pid_ff_unclipped"]},
                     {"mass_kg": [4.0], "controller": ["smc_true_mass", "pid"]},
                     {"inertia_scale": [0.5], "controller": ["pid_ff"]}]}
    for grid in data["grid"]:
        for k in grid:
            assert set(grid[k]) <= set(shipped_spec.grid[k])
    out = run_campaign(from_dict(data), tmp_path, workers=2, progress=False)
    rows = read_results(out.results)
    jobs = {(j.group, j.key, j.controller): j for j in build_jobs(None, "paper", 12.0, "paper")}
    for r in rows:
        if r.get("mass_kg") is not None:
            job = jobs[("mass", repr(r["mass_kg"]), r["controller"])]
        elif r.get("inertia_scale") is not None:
            job = jobs[("inertia", repr(r["inertia_scale"]), r["controller"])]
        else:
            job = jobs[("tables", r["disturbance"], r["controller"])]
        ref = run(job.spec)
        assert [r[f"iae_{a}"] for a in ("z", "roll", "pitch", "yaw")] == [ref.iae[a] for a in
                                                                            ("z", "roll", "pitch", "yaw")]
    assert len(rows) == 9


@pytest.mark.slow
def test_on_a_dask_cluster_a_killed_worker_loses_nothing(tmp_path):
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address="127.0.0.1:0")
    client = distributed.Client(cluster)
    try:
        spec = from_dict({**SMALL, "chunk": 1, "base": {**SMALL["base"], "duration_s": 3.0},
                          "grid": {"controller": ["smc", "pid"], "mass_kg": [1.83, 2.0, 2.5, 3.0, 3.5, 4.0]}})
        result: dict = {}
        worker = threading.Thread(target=lambda: result.update(
            run=run_campaign(spec, tmp_path, dask=cluster.scheduler_address, progress=False)))
        worker.start()
        deadline = time.monotonic() + 120
        while not list((tmp_path / "parts").glob("part-*.parquet")) and time.monotonic() < deadline:
            time.sleep(0.05)
        pids = client.run(os.getpid)
        os.kill(next(iter(pids.values())), signal.SIGKILL)      # a worker dies with its task
        worker.join(timeout=240)
        assert not worker.is_alive()
        out = result["run"]
        assert not out.lost_chunks
        rows = read_results(out.results)
        assert sorted(r["index"] for r in rows) == list(range(12))
        assert len({r["key"] for r in rows}) == 12
        assert "Dask" in out.executor
    finally:
        client.close()
        cluster.close()


def test_dask_local_cluster_gives_the_pools_rows(tmp_path):
    pytest.importorskip("distributed")
    spec = from_dict(SMALL)
    pool = _by_key(read_results(run_campaign(spec, tmp_path / "pool", workers=2, progress=False).results))
    dask = _by_key(read_results(run_campaign(spec, tmp_path / "dask", dask="local:2", progress=False).results))
    assert pool.keys() == dask.keys()
    for k in pool:
        assert all(pool[k][m] == dask[k][m] for m in METRICS)


def test_the_command_runs_reports_and_lists(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('name = "cli"\nengine = "inprocess"\n[base]\nrate_hz = 400\nduration_s = 1.0\n'
                    '[grid]\ncontroller = ["smc", "pid"]\nmass_kg = [1.83, 2.5]\n')
    hexlink = [sys.executable, "-m", "hexlink"]
    done = subprocess.run([*hexlink, "campaign", "run", str(path), "--out", str(tmp_path / "o"), "--workers", "2",
                           "--quiet"], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert "4 flown" in done.stdout and "smc" in done.stdout and "distributions.png" in done.stdout
    assert (tmp_path / "o" / "results.parquet").exists() and (tmp_path / "o" / "campaign.toml").exists()
    rep = subprocess.run([*hexlink, "campaign", "report", str(tmp_path / "o")], capture_output=True, text=True,
                         timeout=120)
    assert rep.returncode == 0 and "4 of 4 flights" in rep.stdout
    ls = subprocess.run([*hexlink, "campaign", "list"], capture_output=True, text=True, timeout=60)
    assert ls.returncode == 0 and "paper-400hz" in ls.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[grid]\nmas_kg = [1]\n')
    refused = subprocess.run([*hexlink, "campaign", "run", str(bad)], capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and "unknown flight input 'mas_kg'" in refused.stderr


def test_the_rate_campaign_gives_the_rate_experiments_figures(tmp_path):
    shipped_spec = load_campaign(shipped()["rate"])
    grid = {"preset": ["paper"], "controller": ["smc", "pid"], "rate_hz": [200, 1000], "loop_delay_ms": [0, 5]}
    for k, values in grid.items():
        assert set(values) <= set(shipped_spec.grid[k])
    spec = from_dict({"name": "rate-short", "engine": "inprocess", "base": {**shipped_spec.base, "duration_s": 2.5},
                      "grid": grid})
    rows = read_results(run_campaign(spec, tmp_path, workers=2, progress=False).results)
    study = run_rate_study([200.0, 1000.0], [0.0, 0.005], presets=("paper",), duration_s=2.5, workers=2,
                           progress=False)["results"]["paper"]
    assert len(rows) == 8
    for r in rows:
        cell = study[r["controller"]][f"{r['rate_hz']:g}"][f"{r['loop_delay_ms']:g}"]
        for axis in ("z", "roll", "pitch", "yaw"):
            assert r[f"iae_{axis}"] == cell["iae"][axis]
            assert r[f"steady_chatter_{axis}"] == cell["chatter"][axis]


def test_the_link_sweep_campaign_gives_the_link_sweep_experiments_cells(tmp_path):
    spec = from_dict({"name": "ls-short", "engine": "auto", "base": {"mission": "takeoff-hold-land", "seed": 3},
                      "grid": {"controller": ["smc"], "loss": [0.2], "link_delay_ms": [0.0, 25.0]}})
    rows = read_results(run_campaign(spec, tmp_path, workers=2, progress=False).results)
    for r in rows:
        cell = fly_cell("smc", 0.2, r["link_delay_ms"], 3)
        for k in ("hold_iae", "hold_max_error_m", "reached", "landed", "touchdown_speed_mps", "success"):
            assert r[k] == cell[k], k
    with pytest.raises(Exception, match="mission flight takes only"):
        from_dict({"name": "x", "base": {"mission": "takeoff-hold-land", "mass_kg": 3.0}})


def test_a_motor_out_campaign_reports_altitude_loss_and_survival(tmp_path):
    spec = from_dict({"name": "mo", "engine": "inprocess",
                      "base": {"rate_hz": 400, "fidelity": "rigid_body", "preset": "default", "reference": "z=5",
                               "duration_s": 7, "motor_out_s": 4.0, "controller": "smc"},
                      "grid": {"motor_out": [1, 4], "motor_detect_ms": [-1, 50]}})
    rows = read_results(run_campaign(spec, tmp_path, workers=2, progress=False).results)
    assert len(rows) == 4 and all(r["survived"] is True for r in rows)
    for motor in (1, 4):
        blind, known = (next(r for r in rows if r["motor_out"] == motor and r["motor_detect_ms"] == d)
                        for d in (-1, 50))
        assert known["alt_loss_m"] < blind["alt_loss_m"]
        assert blind["max_tilt_after_deg"] > 0
    with pytest.raises(Exception, match="need motor_out"):
        from_dict({"name": "x", "base": {"motor_factor": 0.5}})
    with pytest.raises(Exception, match="a motor 1..6"):
        from_dict({"name": "x", "base": {"motor_out": 7}})


def test_tune_improves_on_its_start_within_the_limit_and_writes_a_parameter_file(tmp_path):
    robust = from_dict({"name": "r", "base": {"reference": "paper", "rate_hz": 400, "fidelity": "rigid_body",
                                               "duration_s": 2.0},
                        "grid": {"mass_kg": [1.83, 2.4], "loop_delay_ms": [0.0, 5.0]}})
    held = from_dict({"name": "h", "base": {"reference": "paper", "rate_hz": 400, "fidelity": "rigid_body",
                                             "duration_s": 2.0}, "grid": {"mass_kg": [2.1]}})
    result = tune("smc", robust, held, generations=2, popsize=2, seed=1, progress=False)
    assert result.cost <= result.robust_costs["default"]          # the start (the defaults) is in the population
    assert set(result.held_out) == {"tuned", "default", "paper"}
    assert result.held_out["paper"]["cost"] > result.held_out["default"]["cost"]   # the paper's gains chatter here
    airframe, h = load_fc_airframe(), 1.0 / 400
    limit = max_stable_gain(5e-3 * 400) * LIMIT_MARGIN
    for axis in AXES:
        g = result.gains[axis]
        assert channel_authority(axis, airframe) * g["k_d"] / g["delta"] * h <= limit * (1 + 1e-9)
    known = {p.name for p in parameter_table(*_presets())}
    lines = [ln.split() for ln in parm_text(result).splitlines() if not ln.startswith("#")]
    assert len(lines) == 13 and all(name in known for name, _ in lines)
    written = write_outputs(result, tmp_path)
    assert all(p.exists() for p in written)
    store = ParamStore(parameter_table(*_presets()))
    assert store.load(written[0]) == []                           # the flight controller takes every line
    smc, _ = gains_from(store, *_presets()[:2])
    assert smc.roll.k_d == pytest.approx(result.gains["roll"]["k_d"], rel=1e-5)
    assert smc.z.delta == pytest.approx(result.gains["z"]["delta"], rel=1e-5)


def _presets():
    preset = load_preset("default")
    return preset.smc, preset.pid, load_flight_settings(), "smc", 400.0, 1


def test_bench_campaign_prints_every_engine_and_the_overhead():
    text = bench_campaign(seconds=0.3, workers=2, with_sitl=False, with_dask=True)
    for word in ("kernel", "inprocess", "x in-process", "Dask LocalCluster", "the pool"):
        assert word in text


@pytest.mark.slow
def test_a_scenario_file_is_a_campaign_axis_flown_by_real_sitl_pairs(tmp_path):
    spec = from_dict({"name": "scen", "engine": "auto", "base": {"scenario": "takeoff-hold-land"},
                      "grid": {"controller": ["smc", "pid"]}})
    rows = read_results(run_campaign(spec, tmp_path, workers=2, progress=False).results)
    assert {r["controller"] for r in rows} == {"smc", "pid"}
    for r in rows:
        assert r["engine"] == "sitl" and r["error"] is None
        assert r["verdict"] == "PASS" and r["checks"] >= 3 and r["failsafes"] == 0 and r["sim_s"] > 30, r
    with pytest.raises(Exception, match="scenario flight takes only"):
        from_dict({"name": "x", "base": {"scenario": "takeoff-hold-land", "mass_kg": 2.0}})
    with pytest.raises(Exception, match="sitl.<option> inputs are for scenario flights"):
        from_dict({"name": "x", "base": {"sitl.rate": 200}})
