"""Fault injection and failsafes: the fault models, the relay's own accounting against what the receiver
measures, lockstep determinism through the relay, and the failsafes on real processes (loopback only,
every wait bounded). Instances 60-69 (the relay ports are 9004 + 10 N and 14551 + 10 N)."""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hexlink.client import Vehicle
from hexlink.faults import FaultModel, FaultSpec, FaultSpecError, parse_faults
from hexlink.launcher import Pair, PairOptions, fly
from hexlink.linkstats import LinkStats, SenderSeq
from hexlink.logs import load_states
from hexlink.wire import Codec, encode_sensor_frame

ROOT = Path(__file__).resolve().parents[1]
FRAME = (0.0,) * 12


# --- the SPEC and the models -------------------------------------------------------------------------------

def test_fault_spec_parses_every_key_and_describes_itself():
    s = parse_faults("loss=0.1,burst=0.01:0.3:0.9,delay=5ms,jitter=0.003s,jitter_dist=normal,reorder=0.05,"
                     "dup=0.01,corrupt=0.001,rate=57600,blackout=10-11;20-25,seed=7")
    assert s == FaultSpec(0.1, (0.01, 0.3, 0.9), 0.005, 0.003, "normal", 0.05, 0.01, 0.001, 57600.0,
                          ((10.0, 11.0), (20.0, 25.0)), 7)
    assert parse_faults(s.describe()) == s
    assert parse_faults("").empty and parse_faults("seed=3").empty


@pytest.mark.parametrize("bad", ["loss=1.5", "loss=abc", "burst=0.1:0.2", "delay=-1ms", "delay=100s", "rate=0",
                                 "blackout=5-3", "blackout=x", "seed=1.5", "flood=1", "loss"])
def test_fault_spec_errors_are_clear(bad):
    with pytest.raises(FaultSpecError):
        parse_faults(bad)


def test_random_loss_rate_and_burst_loss_mean():
    m = FaultModel(parse_faults("loss=0.1,seed=1"), 0)
    dropped = sum(not m.decide(b"x" * 40, 0.0, 0.0).copies for _ in range(20000))
    assert abs(dropped / 20000 - 0.1) < 0.01
    p, r, h = 0.02, 0.2, 1.0
    g = FaultModel(parse_faults(f"burst={p}:{r}:{h},seed=2"), 0)
    fates = [bool(g.decide(b"x", 0.0, 0.0).copies) for _ in range(50000)]
    assert abs(fates.count(False) / 50000 - h * p / (p + r)) < 0.015         # stationary loss of the chain
    runs, cur = [], 0
    for ok in fates:
        if not ok:
            cur += 1
        elif cur:
            runs.append(cur)
            cur = 0
    assert abs(np.mean(runs) - 1 / r) < 0.6                                   # bursts last 1/r packets


def test_delay_jitter_duplication_rate_cap_and_blackout():
    m = FaultModel(parse_faults("delay=5ms,jitter=3ms,dup=0.5,seed=3"), 0)
    delays, copies = [], 0
    for _ in range(4000):
        fate = m.decide(b"x" * 10, 0.0, 0.0)
        copies += len(fate.copies)
        delays += [d for d, _ in fate.copies]
    assert 0.002 - 1e-9 <= min(delays) and max(delays) <= 0.008 + 1e-9
    assert abs(np.mean(delays) - 0.005) < 0.0003 and abs(copies / 4000 - 1.5) < 0.05
    radio = FaultModel(parse_faults("rate=8000"), 0)                        # 1000 bytes/s
    d = [radio.decide(b"x" * 100, 0.0, 0.0).copies[0][0] for _ in range(5)]
    assert d == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])                     # queued behind each other
    b = FaultModel(parse_faults("blackout=1-2"), 0)
    assert b.decide(b"x", 0.0, 1.5).why == "blackout" and b.decide(b"x", 0.0, 2.0).copies


def test_corruption_is_rejected_by_the_receiver():
    m = FaultModel(parse_faults("corrupt=1,seed=4"), 0)
    codec, rx = Codec(1, 25), Codec(1, 1)
    good = 0
    for i in range(200):
        data = b"".join(encode_sensor_frame(codec, i * 2500, FRAME))
        (delay, bad), = m.decide(data, 0.0, 0.0).copies
        assert bad != data
        good += len(rx.parse(bad))
    # one flipped byte per datagram of three messages: that message never passes the CRC (it may take a
    # neighbour with it when the length byte is hit); most show up as counted bad data
    assert good <= 400 and rx.bad_data > 150


def test_decisions_are_keyed_by_simulation_time_not_arrival_order():
    spec = parse_faults("loss=0.3,jitter=2ms,seed=5")
    a, b = FaultModel(spec, 0), FaultModel(spec, 0)
    times = list(range(0, 2500 * 400, 2500))
    fa = {t: a.decide(b"x", 0.0, t / 1e6, t).copies for t in times}
    fb = {t: b.decide(b"x", 0.0, t / 1e6, t).copies for t in reversed(times)}
    assert fa == fb
    # a resend of the same frame (the second time that time is seen) gets its own, fixed decision
    c, d = FaultModel(spec, 0), FaultModel(spec, 0)
    assert [c.decide(b"x", 0, 0, 2500).copies for _ in range(5)] == [d.decide(b"x", 0, 0, 2500).copies
                                                                     for _ in range(5)]


# --- sequence-gap accounting ------------------------------------------------------------------------------

def test_sequence_accounting_wraps_at_255_and_keeps_senders_apart():
    s = SenderSeq()
    for seq in [250, 251, 252, 254, 255, 0, 1, 1, 5, 3, 6]:
        s.observe(seq)
    # 253 lost, 1 duplicated, 2..4 skipped (3 counted), then 3 arrives late and 4 stays lost
    assert (s.received, s.duplicates, s.out_of_order, s.lost) == (11, 1, 1, 3)

    class Msg:
        def __init__(self, sys_id, seq):
            self.sys_id, self.seq = sys_id, seq

        def get_srcSystem(self):
            return self.sys_id

        def get_srcComponent(self):
            return 1

        def get_seq(self):
            return self.seq

        def get_type(self):
            return "ATTITUDE"

    stats = LinkStats()
    for i in range(1000):                       # two senders interleaved, each losing every 10th message
        for sys_id in (1, 2):
            if i % 10 != 9:
                stats.observe([Msg(sys_id, i & 0xFF)])
    assert stats.senders[(1, 1)].lost == stats.senders[(2, 1)].lost == 99
    assert stats.loss_fraction() == pytest.approx(198 / 1998)


def test_relay_counts_agree_with_the_receivers_measurement(tmp_path):
    """10% random loss over 5,000 frames of two senders: the receiver's sequence-gap loss is exactly the
    relay's own count (three messages per dropped frame), and 10% +- 2 points."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.2)
    relay_port = 9004 + 600
    summary = tmp_path / "relay.json"
    relay = subprocess.Popen([sys.executable, "-m", "hexlink.relay", "--listen", f"127.0.0.1:{relay_port}",
                              "--target", f"127.0.0.1:{rx.getsockname()[1]}", "--faults", "loss=0.1,seed=11",
                              "--summary", str(summary)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, cwd=ROOT)
    stats = LinkStats()
    parser = Codec(200, 1)
    datagrams = []
    try:
        assert "relay ready" in relay.stdout.readline()
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        senders = [Codec(1, 25), Codec(2, 25)]
        for i in range(2500):
            for codec in senders:
                tx.sendto(b"".join(encode_sensor_frame(codec, i * 2500, FRAME)), ("127.0.0.1", relay_port))
            if i % 10 == 0:
                time.sleep(0.001)               # stay inside the socket buffers: only the relay may lose
        time.sleep(0.3)
        # a last frame from each sender straight to the receiver: a drop among the last frames is a gap too
        for codec in senders:
            tx.sendto(b"".join(encode_sensor_frame(codec, 2500 * 2500, FRAME)), rx.getsockname())
        tx.close()
        end = time.monotonic() + 10
        while time.monotonic() < end:
            try:
                datagrams.append(rx.recv(65535))
            except TimeoutError:
                break
    finally:
        relay.terminate()
        relay.wait(20)
        rx.close()
    for data in datagrams:
        stats.observe(parser.parse(data), len(data))
    s = json.loads(summary.read_text())["forward"]
    assert s["packets"] == 5000
    dropped = s["dropped_loss"]
    assert len(datagrams) == 5000 - dropped + 2
    assert stats.lost == 3 * dropped                                # 15,000 sequence numbers: wraps 58 times
    assert stats.senders[(1, 25)].lost + stats.senders[(2, 25)].lost == stats.lost
    assert stats.loss_fraction() == pytest.approx(3 * dropped / (3 * 5000 + 6))
    assert abs(stats.loss_fraction() - 0.10) < 0.02


# --- lockstep determinism through the relay ---------------------------------------------------------------

def test_lockstep_through_a_lossy_jittery_relay_is_deterministic(tmp_path):
    """With resends a lost frame is only late, so the flight is the loss-free one; without them (--retries 0)
    each loss is a dropped frame with the PWMs held, and the same seed still gives the same flight."""
    def run(instance: int, seed: int, sub: str, retries: int):
        return fly(PairOptions(instance=instance, speedup=0.0, reference="z=5", duration_s=1.5,
                               log_dir=str(tmp_path / sub), faults=f"loss=0.05,jitter=1ms,seed={seed}",
                               extra_sim=("--retries", str(retries))), timeout_s=120)

    blob = lambda f: (f.log_dir / "sim_states.f64").read_bytes()  # noqa: E731
    a, b, c = run(60, 3, "a", 0), run(61, 3, "b", 0), run(60, 4, "c", 0)
    assert blob(a) == blob(b) and blob(a) != blob(c)
    ra, rb = a.summary["relay"], b.summary["relay"]
    assert ra["forward"] == rb["forward"] and ra["backward"] == rb["backward"]
    assert a.summary["sim"]["dropped_frames"] > 10 and a.summary["sim"]["resends"] <= 1   # frame 0 waits for the link
    assert abs(a.states[-1, 3] - 5.0) < 1.5
    clean = fly(PairOptions(instance=60, speedup=0.0, reference="z=5", duration_s=1.5,
                            log_dir=str(tmp_path / "clean")), timeout_s=120)
    resent = run(61, 3, "d", 3)
    assert resent.summary["sim"]["resends"] > 10 and resent.summary["sim"]["dropped_frames"] == 0
    assert blob(resent) == blob(clean)


# --- failsafes on the real processes ---------------------------------------------------------------------

def _connect(instance: int) -> Vehicle:
    v = Vehicle(f"udpin:127.0.0.1:{14550 + 10 * instance}")
    v.wait(lambda v: v.prearm_ok and "GLOBAL_POSITION_INT" in v.latest, 15, "pre-arm ok")
    return v


def _take_off(v: Vehicle, alt: float = 5.0, timeout: float = 20.0) -> None:
    assert v.set_mode("GUIDED") == 0 and v.arm() == 0 and v.takeoff(alt) == 0
    v.wait(lambda v: v.altitude_m > alt - 0.15, timeout, f"{alt} m")


def test_gcs_heartbeat_loss_lands_the_vehicle(tmp_path):
    pair = Pair(PairOptions(instance=62, speedup=2.0, log_dir=str(tmp_path)))
    pair.start()
    try:
        v = _connect(62)
        try:
            assert v.param_set("FS_GCS_TIMEOUT", 2) == 2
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
        finally:
            v.close()
    finally:
        pair.stop()


@pytest.mark.parametrize("controller, instance", [("smc", 63), ("pid", 66)])
def test_realtime_flight_through_10pct_loss_and_jitter_takes_off_holds_and_lands(tmp_path, controller, instance):
    pair = Pair(PairOptions(instance=instance, clock="realtime", log_dir=str(tmp_path), controller=controller,
                            faults="loss=0.1,delay=5ms,jitter=3ms,seed=8"))
    pair.start()
    try:
        v = _connect(instance)
        try:
            _take_off(v)
            v.pump(5.0)
            assert v.set_mode("LAND") == 0
            v.wait(lambda v: not v.armed, 40, "landed and disarmed")
        finally:
            v.close()
    finally:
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


@pytest.mark.parametrize("controller, instance", [("smc", 64), ("pid", 67)])
def test_a_1s_sim_link_blackout_while_hovering_trips_the_failsafe_and_the_vehicle_recovers(tmp_path, controller,
                                                                                          instance):
    blackout = (14.0, 15.0)                                    # simulation time: after the climb, while hovering
    pair = Pair(PairOptions(instance=instance, clock="realtime", log_dir=str(tmp_path), controller=controller,
                            faults=f"blackout={blackout[0]:g}-{blackout[1]:g}"))
    pair.start()
    try:
        v = _connect(instance)
        try:
            _take_off(v)
            v.wait(lambda v: any("no sensor frames" in t for t in v.statustexts), 25, "the sensor failsafe")
            v.wait(lambda v: any("ESC: motor signal back" in t for t in v.statustexts), 10, "the ESCs' report")
            assert any("ESC: no motor signal" in t for t in v.statustexts)
            v.wait(lambda v: not v.armed, 40, "landed and disarmed")
        finally:
            v.close()
    finally:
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


def test_relay_command_refuses_a_bad_spec():
    r = subprocess.run([sys.executable, "-m", "hexlink", "relay", "--listen", "127.0.0.1:9654", "--target",
                        "127.0.0.1:9652", "--faults", "loss=2"], capture_output=True, text=True, timeout=60,
                       cwd=ROOT)
    assert r.returncode == 2 and "probability" in r.stderr
    assert load_states is not None


def test_report_recovers_loss_and_timing_from_the_logs(tmp_path):
    """A realtime flight through 10% loss; `hexlink report` re-reads the .tlogs and finds the loss the relay
    injected on the answers, the round trip, the loop timing, and writes its plots."""
    log_dir = tmp_path / "flight"
    flight = fly(PairOptions(instance=65, clock="realtime", reference="z=5", duration_s=4.0, log_dir=str(log_dir),
                             faults="loss=0.1,seed=9"), timeout_s=120)
    r = subprocess.run([sys.executable, "-m", "hexlink", "report", str(log_dir), "--json", str(tmp_path / "r.json")],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "r.json").read_text())
    back = flight.summary["relay"]["backward"]
    injected = back["dropped_loss"] / back["packets"]
    measured = rep["sim_link"]["received"]["loss_fraction"]
    assert abs(measured - injected) < 0.01 and abs(measured - 0.1) < 0.04
    assert rep["sim_link"]["round_trip_ms"]["n"] > 1000
    assert rep["loop"]["ticks"] > 1200 and rep["loop"]["compute_ms"]["p50"] < rep["loop"]["period_error_ms"]["max"] + 50
    for name in ("altitude", "loss", "latency", "loop"):
        assert (log_dir / "report" / f"report_{name}.png").stat().st_size > 5000
    assert "Controller loop" in r.stdout and "round trip" in r.stdout
    bad = subprocess.run([sys.executable, "-m", "hexlink", "report", str(tmp_path / "nothing")],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode == 1 and "no such flight directory" in bad.stderr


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
