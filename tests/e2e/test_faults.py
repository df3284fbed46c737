"""Faults and failsafes on the real processes: lockstep determinism through the relay, GCS and sim-link loss,
realtime flights through a bad link, and `hexlink report` (loopback only, every wait bounded). Instances
60-69 (the relay ports are 9004 + 10 N and 14551 + 10 N)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hexlink.gcs.client import Vehicle

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_lockstep_through_a_lossy_jittery_relay_is_deterministic(tmp_path, fly_pair):
    """With resends a lost frame is only late, so the flight is the loss-free one; without them (--retries 0)
    each loss is a dropped frame with the PWMs held, and the same seed still gives the same flight."""
    def run(seed: int, sub: str, retries: int):
        # Without resends an answer later than the answer timeout (a machine stalled by the other workers) is a
        # drop too, and the flight differs: a generous timeout, and few enough relay drops to wait it out.
        return fly_pair(reference="z=5", duration=1.5, log_dir=str(tmp_path / sub),
                        faults=f"loss=0.02,jitter=1ms,seed={seed}", retries=retries, answer_timeout=0.3)

    blob = lambda f: (f.log_dir / "sim_states.f64").read_bytes()  # noqa: E731
    a, b, c = run(3, "a", 0), run(3, "b", 0), run(4, "c", 0)
    assert blob(a) == blob(b) and blob(a) != blob(c)
    assert _relay_fates(a) == _relay_fates(b)
    assert a.summary["sim"]["dropped_frames"] > 10 and a.summary["sim"]["resends"] <= 1   # frame 0 waits for the link
    assert abs(a.states[-1, 3] - 5.0) < 1.5
    clean = fly_pair(reference="z=5", duration=1.5, log_dir=str(tmp_path / "clean"))
    resent = run(3, "d", 3)
    assert resent.summary["sim"]["resends"] > 10 and resent.summary["sim"]["dropped_frames"] == 0
    assert blob(resent) == blob(clean)


def _relay_fates(flight) -> dict:
    """What the relay's faults did to the flight once linked. The link-up is left out: the simulator sends its first
    frame again until the controller listens (link_attempts), as often as the start-up takes. Each copy draws its
    own fate, and the controller may answer two of them (the second answer is late)."""
    sim, fc = flight.summary["sim"], flight.summary["fc"]
    return {"frames_sent": flight.summary["relay"]["forward"]["packets"] - sim["link_attempts"] - sim["resends"],
            **{k: sim[k] for k in ("answers", "dropped_frames")},
            **{k: fc[k] for k in ("ticks", "frames_missed", "gaps")}}


@pytest.mark.slow
def test_lockstep_through_loss_resends_at_the_measured_round_trip_not_the_fixed_timeout(fly_pair):
    """Through the relay the simulator resends a lost frame after the round trip it measured (at least 5 ms), so a
    flight through 10 % loss costs a fraction of the 0.1 s a fixed wait spends on each resend."""
    f = fly_pair(reference="z=5", duration=3.0, faults="loss=0.1,seed=2")
    sim = f.summary["sim"]
    wait = sim["resend_wait"]
    assert wait["mode"] == "adaptive" and wait["floor_ms"] == 5.0 and wait["cap_ms"] == 100.0
    assert sim["resends"] > 100
    # each resend waited a few ms (5 idle, the round trip + 4 deviations on a loaded machine): the whole flight
    # takes less than the fixed waits alone would (idle here: 1-2 s against 23 s; with 4 test workers: 13 s)
    assert sim["wall_time_s"] < sim["resends"] * 0.1
    assert f.states[-1, 3] > 1.0                                              # climbing to 5 m


def _ready(v: Vehicle) -> Vehicle:
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 15, "pre-arm ok")
    return v


def _take_off(v: Vehicle, alt: float = 5.0, timeout: float = 20.0) -> None:
    assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(alt) == 0
    v.wait(lambda v: v.altitude_m > alt - 0.15, timeout, f"{alt} m")


@pytest.mark.slow
def test_gcs_heartbeat_loss_lands_the_vehicle(start_pair, ground_station):
    pair = start_pair(speedup=2.0)
    v = _ready(ground_station(pair.opts.instance))
    assert v.param_set("FS_GCS_TIMEOUT", 2) == 2 and v.param_set("FS_GCS_ENABLE", 5) == 5    # off by default
    _take_off(v)
    v.pump(1.0)
    assert v.mode == "GUIDED"
    v.send_heartbeats = False                       # the ground station goes quiet
    v.wait(lambda v: v.mode == "LAND", 6, "the GCS failsafe's LAND")
    assert any("GCS heartbeat lost" in t for t in v.statustexts)
    assert v.heartbeat.system_status == 5                 # MAV_STATE_CRITICAL while the failsafe holds
    v.wait(lambda v: not v.armed, 30, "landed and disarmed")
    v.send_heartbeats = True
    v.wait(lambda v: any("GCS heartbeat back" in t for t in v.statustexts), 5, "the recovery message")


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_realtime_flight_through_10pct_loss_and_jitter_takes_off_holds_and_lands(start_pair, ground_station,
                                                                                  controller):
    pair = start_pair(clock="realtime", controller=controller,
                      faults="loss=0.1,delay=5ms,jitter=3ms,seed=8")
    v = _ready(ground_station(pair.opts.instance))
    _take_off(v)
    v.pump(5.0)
    assert v.set_mode("LAND") == 0
    v.wait(lambda v: not v.armed, 40, "landed and disarmed")
    v.close()
    pair.stop()
    flight = pair.flight()
    t, z = flight.states[:, 0], flight.states[:, 3]
    reached = np.nonzero(z > 4.85)[0][0]
    hold = (t > t[reached] + 2.0) & (t < t[reached] + 5.0)
    assert np.max(np.abs(z[hold] - 5.0)) < 0.4                 # the band held under the bad link (PID: overshoot)
    assert z[-1] < 0.05
    relay = flight.summary["relay"]
    fwd = relay["forward"]
    assert abs(fwd["dropped_loss"] / fwd["packets"] - 0.1) < 0.03
    fc_in = flight.summary["fc"]["link_in"]
    assert abs(fc_in["loss_fraction"] - fwd["dropped_loss"] / fwd["packets"]) < 0.02   # measured = injected
    assert flight.summary["fc"]["failsafe_ticks"] == 0         # 10% loss is not a sensor failure


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_a_1s_sim_link_blackout_while_hovering_trips_the_failsafe_and_the_vehicle_recovers(start_pair,
                                                                                          ground_station,
                                                                                          controller):
    blackout = (14.0, 15.0)                                    # simulation time: after the climb, while hovering
    pair = start_pair(clock="realtime", controller=controller,
                      faults=f"blackout={blackout[0]:g}-{blackout[1]:g}")
    v = _ready(ground_station(pair.opts.instance))
    _take_off(v)
    v.wait(lambda v: any("no sensor frames" in t for t in v.statustexts), 25, "the sensor failsafe")
    v.wait(lambda v: any("ESC: motor signal back" in t for t in v.statustexts), 10, "the ESCs' report")
    assert any("ESC: no motor signal" in t for t in v.statustexts)
    v.wait(lambda v: not v.armed, 40, "landed and disarmed")
    v.close()
    pair.stop()
    flight = pair.flight()
    t, z, vz = flight.states[:, 0], flight.states[:, 3], flight.states[:, 6]
    during = (t > blackout[0]) & (t < blackout[1] + 3.0)
    assert abs(z[(t > blackout[0] - 1) & (t < blackout[0])] - 5.0).max() < 0.3   # hovering when it went down
    assert z[during].min() > 0.5                                       # never hit the ground while blind
    touch = np.nonzero(z > 0.05)[0][-1]
    assert -vz[touch - 40:touch].min() < 1.0                           # and landed gently afterwards
    assert flight.summary["sim"]["pwm_timeouts"] >= 1 and flight.summary["fc"]["failsafe_ticks"] > 0
    assert math.isclose(t[-1], flight.summary["sim"]["sim_time_s"], abs_tol=0.01)


@pytest.mark.slow
def test_report_recovers_loss_and_timing_from_the_logs(tmp_path, fly_pair):
    """A realtime flight through 10% loss; `hexlink report` re-reads the .tlogs and finds the loss the relay
    injected on the answers, the round trip, the loop timing, and writes its plots."""
    log_dir = tmp_path / "flight"
    flight = fly_pair(clock="realtime", speedup=1.0, reference="z=5", duration=4.0,
                      log_dir=str(log_dir), faults="loss=0.1,seed=9")
    r = subprocess.run([sys.executable, "-m", "hexlink", "report", str(log_dir), "--json", str(tmp_path / "r.json")],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    back = flight.summary["relay"]["backward"]
    injected = back["dropped_loss"] / back["packets"]
    measured = rep["sim_link"]["received"]["loss_fraction"]
    assert abs(measured - injected) < 0.01 and abs(measured - 0.1) < 0.04
    # Round trips matched from the two .tlogs: one per frame the controller answered (its ticks on a new frame, not
    # those repeating the last: a loaded machine makes the realtime controller miss frames), 0.9 of them surviving
    # the 10 % loss on the way back. Counted against the frames sent, a loaded CI run had 565 of 1,600.
    fc = flight.summary["fc"]
    answered = fc["ticks"] - fc["stale_ticks"] + fc["failsafe_ticks"]     # a failsafe tick is stale, not a tick
    assert rep["sim_link"]["round_trip_ms"]["n"] > 0.8 * answered > 0
    # every tick the controller counted, whatever a loaded machine made it skip (1,168 of 1,600 in one CI run)
    assert rep["loop"]["ticks"] == fc["ticks"] > 0
    assert rep["loop"]["compute_ms"]["p50"] < rep["loop"]["period_error_ms"]["max"] + 50
    for name in ("altitude", "loss", "latency", "loop"):
        assert (log_dir / "report" / f"report_{name}.png").stat().st_size > 5000
    assert "Controller loop" in r.stdout and "round trip" in r.stdout
    bad = subprocess.run([sys.executable, "-m", "hexlink", "report", str(tmp_path / "nothing")],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode == 1 and "no such flight directory" in bad.stderr
