"""End-to-end: the real simulator and flight-controller processes on real UDP sockets on 127.0.0.1.

Every wait is bounded. Every flight takes a free instance (claimed), off the default ports (instance 0).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from firmware_model.reference import parse_reference
from hexlink.bench.lockstep import bench_lockstep
from hexlink.bench.realtime import bench_realtime
from hexlink.experiments.sitl_paper import format_sitl_report, run_paper_via_sitl
from hexlink.flight.closed_loop import RunSpec, run
from hexlink.link.endpoints import Instance
from hexlink.link.logs import load_states
from hexlink.link.wire import FC_COMPONENT_ID, Codec, FrameAssembler, encode_sensor_frame, encode_servo_output
from hexlink.sitl.launcher import fly
from hexlink.sitl.options import PairOptions
from hexlink.sitl.processes import LaunchError
from tests.e2e.conftest import assert_flown_as_in_process, read_until, run_cli

ROOT = Path(__file__).resolve().parents[2]
HOVER_FRAME = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _inprocess(controller: str, reference: str, seconds: float, **kw):
    return run(RunSpec(controller=controller, preset="default", fidelity="rigid_body", rate_hz=400.0, substeps=2,
                       duration_s=seconds, wire=True, reference=parse_reference(reference), record_every=1, **kw))


# --- the pair flies, and flies exactly as the in-process loop -------------------------------------------

@pytest.mark.parametrize("controller", ["smc", "pid"])
def test_sitl_step_matches_inprocess_bit_for_bit(fly_pair, controller):
    flight = fly_pair(controller=controller, reference="z=5", duration=4.0)
    ref = _inprocess(controller, "z=5", 4.0)
    states = flight.states
    assert states.shape == (3201, 13)
    assert_flown_as_in_process(flight, ref)
    assert 3.5 < states[-1, 3] < 6.5                                  # climbing to / around 5 m
    s = flight.summary
    assert s["ticks"] == 1600 and s["frames_lost"] == 0
    assert s["sim"]["answers"] == 1600 and s["fc"]["ticks"] == 1600
    assert s["fc"]["duplicates"] == 0 and s["fc"]["gaps"] == 0
    assert json.loads((flight.log_dir / "flight.json").read_text())["iae"]["z"] == pytest.approx(ref.iae["z"])


def test_lockstep_is_deterministic_across_runs_and_speedups(tmp_path, fly_pair):
    kw = dict(reference="z=5", duration=1.5, noise=True, seed=7, paper_disturbance="loss", disturbance_time=0.5)
    fast = fly_pair(log_dir=str(tmp_path / "a"), speedup=0.0, **kw)
    paced = fly_pair(log_dir=str(tmp_path / "b"), speedup=3.0, **kw)
    again = fly_pair(log_dir=str(tmp_path / "c"), speedup=0.0, **kw)
    blobs = [(f.log_dir / "sim_states.f64").read_bytes() for f in (fast, paced, again)]
    assert len(blobs[0]) == 1201 * 13 * 8
    assert blobs[0] == blobs[1] == blobs[2]
    # paced at 3x: 1.5 s simulated takes at least ~0.5 s of wall clock inside the simulator's loop
    assert paced.summary["sim"]["wall_time_s"] >= 0.45
    other_seed = fly_pair(log_dir=str(tmp_path / "d"), speedup=0.0, **{**kw, "seed": 8})
    assert (other_seed.log_dir / "sim_states.f64").read_bytes() != blobs[0]


@pytest.mark.slow
def test_realtime_flight_reaches_the_reference(fly_pair):
    flight = fly_pair(reference="z=5", duration=10.0, clock="realtime", speedup=1.0)
    s = flight.summary
    assert s["sim"]["clock"] == "realtime" and s["fc"]["clock"] == "realtime"
    z = flight.states[:, 3]
    assert abs(z[-1] - 5.0) < 0.5
    # the wall clock really paced it: ticks are never early, so 10 s simulated take at least 9 s; a stall beyond
    # the 5 s the physics catches up pauses simulated time, so the bound above is 3x the flight
    assert 9.0 < s["sim"]["wall_time_s"] < 30.0
    for proc in ("sim", "fc"):
        late, overruns, skipped = s[proc]["tick_lateness_ms"]["n"], s[proc]["overruns"], s[proc]["skipped_ticks"]
        assert late > 3000
        # every overrun skips the ticks it missed, and only an overrun does; a loop that missed a tenth of its
        # deadlines is broken (this machine's stalls miss well under 1%: docs/faults.md)
        assert overruns <= skipped and (overruns == 0) == (skipped == 0) and skipped < 0.1 * late
    # the controller ticked on its own clock, mostly with fresh frames
    assert s["fc"]["ticks"] > 3000
    assert s["fc"]["stale_ticks"] < 0.5 * s["fc"]["ticks"]


# --- failures are named ----------------------------------------------------------------------------------

@pytest.mark.parametrize("victim", ["sim", "fc"])
def test_killing_either_process_makes_the_launcher_exit_nonzero_naming_it(tmp_path, victim):
    proc = run_cli(["sitl", "--reference", "z=5", "--instance", "auto", "--quiet"], start_new_session=True)
    try:
        out = read_until(proc, "ready", 60)
        assert "ready" in out, out + proc.stderr.read()
        pids = out.split("pids sim ")[1].split(";")[0].split(" fc ")
        os.kill(int(pids[0] if victim == "sim" else pids[1]), signal.SIGKILL)
        rc = proc.wait(30)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc != 0
    name = "simulator" if victim == "sim" else "flight controller"
    assert f"the {name}" in err and "SIGKILL" in err
    other = int(pids[1] if victim == "sim" else pids[0])
    with pytest.raises(ProcessLookupError):
        os.kill(other, 0)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_stop_signal_stops_the_pair_cleanly_with_every_log_and_summary_complete(tmp_path, signum):
    log_dir = tmp_path / "logs"
    proc = run_cli(["sitl", "--reference", "z=5", "--instance", "auto", "--quiet", "--log-dir", str(log_dir)])
    try:
        assert "ready" in read_until(proc, "ready", 60)
        time.sleep(1.0)
        proc.send_signal(signum)
        rc = proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 0
    summary = json.loads((log_dir / "flight.json").read_text())
    sim = json.loads((log_dir / "sim_summary.json").read_text())
    fc = json.loads((log_dir / "fc_summary.json").read_text())
    ticks = summary["ticks"]
    assert ticks > 100                      # about 400 per wall second at speed-up 1
    assert sim["ticks"] == ticks and fc["ticks"] >= ticks - 1
    assert load_states(log_dir / "sim_states.f64").shape[0] == ticks * 2 + 1
    assert (log_dir / "fc_loop.f64").stat().st_size == fc["ticks"] * 4 * 8
    dump = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "SERVO_OUTPUT_RAW",
                           str(log_dir / "sim_link.tlog")], capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0
    assert dump.stdout.count("SERVO_OUTPUT_RAW") == ticks


def test_a_process_alone_says_why_it_fails(tmp_path, free_instance):
    n = free_instance()
    lonely = subprocess.run([sys.executable, "-m", "sim", "--instance", str(n), "--link-timeout", "0.5"],
                            capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert lonely.returncode == 3
    assert "no answer from the flight controller" in lonely.stderr
    bad = subprocess.run([sys.executable, "-m", "firmware_model", "--instance", str(n), "--reference", "z=nan"],
                         capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode == 2 and "must be finite" in bad.stderr
    held = free_instance()
    port = Instance(held).fc_sim_addr[1]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", port))
        busy = subprocess.run([sys.executable, "-m", "firmware_model", "--instance", str(held)],
                              capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert busy.returncode == 2 and f"cannot bind 127.0.0.1:{port}" in busy.stderr and "--instance" in busy.stderr


def test_launcher_reports_a_process_that_cannot_start():
    with pytest.raises(LaunchError, match="flight controller .* exited with code 2: .*must be finite"):
        fly(PairOptions.of(instance=None, reference="z=inf", duration=1.0), timeout_s=60)


# --- the handshake rules, played against the real flight controller -----------------------------------

def test_fc_answers_duplicates_from_cache_counts_gaps_and_resets_on_backwards_time(tmp_path, free_instance):
    log_dir = tmp_path / "fc"
    inst = Instance(free_instance())
    fc = subprocess.Popen([sys.executable, "-m", "firmware_model", "--instance", str(inst.number), "--reference", "z=5",
                           "--log-dir", str(log_dir), "--gcs", "none"], stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True, cwd=ROOT)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert "fc ready" in read_until(fc, "fc ready", 60)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(5.0)
        sim = Codec(inst.system_id, 25)
        fc_addr = inst.fc_sim_addr
        answers = Codec(99, 1)

        def exchange(t_us: int) -> tuple[bytes, object]:
            sock.sendto(b"".join(encode_sensor_frame(sim, t_us, HOVER_FRAME)), fc_addr)
            data = sock.recv(65535)
            (msg,) = answers.parse(data)
            return data, msg

        first, m0 = exchange(0)
        assert m0.get_type() == "SERVO_OUTPUT_RAW" and m0.time_usec == 0 and m0.get_srcComponent() == FC_COMPONENT_ID
        again, _ = exchange(0)
        assert again == first                                      # duplicate: the cached answer, byte for byte
        _, m1 = exchange(2500)
        _, m2 = exchange(10000)                                    # 5000 and 7500 never came: a gap
        assert (m1.time_usec, m2.time_usec) == (2500, 10000)
        sock.sendto(b"".join(encode_sensor_frame(sim, 7500, HOVER_FRAME)), fc_addr)   # late: no answer
        sock.settimeout(0.3)
        with pytest.raises(TimeoutError):
            sock.recv(65535)
        sock.settimeout(5.0)
        big = 2**32 + 2500                                         # the 32-bit echo wraps
        _, m3 = exchange(big)
        assert m3.time_usec == 2500
        _, m4 = exchange(0)                                        # time went back: a reset
        assert m4.servo1_raw == m0.servo1_raw                      # a fresh controller answers as the first did
        # a frame from another system is not ours
        stranger = Codec(7, 25)
        sock.sendto(b"".join(encode_sensor_frame(stranger, 2500, HOVER_FRAME)), fc_addr)
        with pytest.raises(TimeoutError):
            sock.settimeout(0.3)
            sock.recv(65535)
    finally:
        sock.close()
        fc.send_signal(signal.SIGTERM)
        fc.wait(30)
    s = json.loads((log_dir / "fc_summary.json").read_text())
    assert s["duplicates"] == 1 and s["gaps"] == 2 and s["resets"] == 1 and s["ticks"] == 5
    assert s["frames_missed"] >= 2 and s["foreign_messages"] == 3 and s["late_frames"] == 1


def test_sim_accepts_hil_actuator_controls_and_holds_on_silence(tmp_path, free_instance):
    """Play the flight controller with PX4-style HIL_ACTUATOR_CONTROLS: full thrust for 20 ticks."""
    log_dir = tmp_path / "sim"
    inst = Instance(free_instance())
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(inst.fc_sim_addr)
    sock.settimeout(10.0)
    sim = subprocess.Popen([sys.executable, "-m", "sim", "--instance", str(inst.number), "--speedup", "0", "--duration",
                            "0.05", "--log-dir", str(log_dir), "--answer-timeout", "0.05"], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        me = Codec(inst.system_id, 1)
        asm = FrameAssembler()
        for _ in range(20):
            data, addr = sock.recvfrom(65535)
            frames, _ = asm.feed(me.parse(data))
            (f,) = frames
            controls = [1.0] * 6 + [0.0] * 10
            sock.sendto(me.pack(mavlink.MAVLink_hil_actuator_controls_message(f.t_us, controls, 0, 0)), addr)
        assert sim.wait(30) == 0
    finally:
        sock.close()
        if sim.poll() is None:
            sim.kill()
    s = json.loads((log_dir / "sim_summary.json").read_text())
    assert s["answers"] == 20 and s["dropped_frames"] == 0 and s["ticks"] == 20
    states = load_states(log_dir / "sim_states.f64")
    assert states[-1, 6] > 0.05           # full thrust: climbing (vz up, NWU)


def test_sim_resends_then_holds_and_counts_a_dropped_frame(tmp_path, free_instance):
    """Answer the first frame, ignore one frame (every resend of it too), then answer again."""
    log_dir = tmp_path / "sim"
    inst = Instance(free_instance())
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(inst.fc_sim_addr)
    sock.settimeout(0.2)
    sim = subprocess.Popen([sys.executable, "-m", "sim", "--instance", str(inst.number), "--speedup", "0", "--duration",
                            "0.0075", "--log-dir", str(log_dir), "--answer-timeout", "0.05", "--retries", "2"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        me = Codec(inst.system_id, 1)
        asm = FrameAssembler()
        seen = []
        deadline = time.monotonic() + 30          # a loaded machine may take seconds to start the simulator
        while sim.poll() is None and len(seen) < 10 and time.monotonic() < deadline:
            try:
                data, addr = sock.recvfrom(65535)
            except TimeoutError:
                continue
            frames, _ = asm.feed(me.parse(data))
            for f in frames:
                seen.append(f.t_us)
                if f.t_us != 2500:
                    sock.sendto(encode_servo_output(me, f.t_us, [1500] * 6), addr)
        assert sim.wait(30) == 0
    finally:
        sock.close()
        if sim.poll() is None:
            sim.kill()
    while seen[:2] == [0, 0]:                     # frame 0 again before its answer came: the wait for the link
        seen.pop(0)
    assert seen == [0, 2500, 2500, 2500, 5000]      # the frame, two resends, then the next tick
    s = json.loads((log_dir / "sim_summary.json").read_text())
    assert s["dropped_frames"] == 1 and s["resends"] == 2 and s["answers"] == 2 and s["ticks"] == 3


# --- instances side by side --------------------------------------------------------------------------------

def test_two_instances_side_by_side_do_not_disturb_each_other(fly_pair, free_instance):
    a, b = free_instance(), free_instance()
    gcs = {n: mavutil.mavlink_connection(f"udpin:127.0.0.1:{14550 + 10 * n}", source_system=250) for n in (a, b)}
    results: dict[int, object] = {}
    errors: list[BaseException] = []

    def go(n: int, controller: str, reference: str) -> None:
        try:
            results[n] = fly_pair(instance=n, controller=controller, reference=reference, duration=3.0,
                                  speedup=1.5)
        except BaseException as exc:   # reported below
            errors.append(exc)

    threads = [threading.Thread(target=go, args=(a, "smc", "z=5")),
               threading.Thread(target=go, args=(b, "pid", "z=3"))]
    for t in threads:
        t.start()
    heartbeats: dict[int, int] = {}
    end = time.monotonic() + 20
    while time.monotonic() < end and len(heartbeats) < 2:
        for n, conn in gcs.items():
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if m is not None:
                heartbeats[n] = m.get_srcSystem()
    for t in threads:
        t.join(120)
    for conn in gcs.values():
        conn.close()
    assert not errors, errors
    assert heartbeats == {a: a + 1, b: b + 1}               # system id = instance + 1, each on its own port
    for n, controller, reference in ((a, "smc", "z=5"), (b, "pid", "z=3")):
        flight = results[n]
        solo = _inprocess(controller, reference, 3.0)
        np.testing.assert_array_equal(flight.states[:, 3], solo.y[:, 0])
        assert flight.summary["sim"]["foreign_messages"] == 0 and flight.summary["fc"]["foreign_messages"] == 0


@pytest.mark.slow
def test_paper_via_sitl_matches_the_inprocess_wire_run():
    out = run_paper_via_sitl(rate_hz=400.0, duration_s=1.0, groups=("tables",), progress=False, workers=1,
                             controllers=("smc", "pid"))
    assert len(out["runs"]) == 10
    assert all(r["identical"] for r in out["runs"]), format_sitl_report(out)
    assert "10 of 10 SITL runs identical" in format_sitl_report(out)


def test_bench_lockstep_runs_and_reports_ratios():
    """A smoke run of the benchmark (its figures are printed, never asserted)."""
    out = bench_lockstep(seconds=0.5, repeat=1, exchanges=300, profile=True)
    for text in ("wire limit, raw datagrams, sleeping", "raw datagrams, polling 500 us first",
                 "wire limit, packed and parsed", "pair, no logs, sleeping (--spin-wait-us 0)",
                 "pair, no logs, polling 500 us (the default)", "pair, tlog + state log", "vs wire", "targets:",
                 "raw, each side busy", "sleeping for its peer: simulator", "against the polling one",
                 " simulator:", " flight controller:", "by part (us per tick)", "physics", "control",
                 "sim link codec, per exchange", "one exchange (all four)", "precompiled <= 1/5 of pymavlink"):
        assert text in out, out


def test_bench_realtime_profiles_both_processes_in_a_run_of_their_own(free_instance):
    """A smoke run (figures printed, never asserted): the table, then the loop-only profile of each process."""
    out = bench_realtime(seconds=2.0, profile=True, instance=free_instance(), controller="pid")
    for text in ("the pair (pid step to 5 m", "controller period error p99 [ms]", "targets:", " simulator:",
                 " flight controller:", "by part (us per tick)", "ground-station side", "physics"):
        assert text in out, out


def test_the_plain_and_the_compiled_step_fly_the_pair_bit_for_bit(fly_pair):
    """A short flight takes the plain step (--physics-step auto: loading numba would cost more than it saves), a
    long one the compiled step: the same floats either way."""
    plain = fly_pair(reference="z=5", duration=1.0)
    compiled = fly_pair(reference="z=5", duration=1.0, physics_step="compiled")
    assert plain.summary["sim"]["physics_step"] == "plain" and compiled.summary["sim"]["physics_step"] == "compiled"
    assert (plain.log_dir / "sim_states.f64").read_bytes() == (compiled.log_dir / "sim_states.f64").read_bytes()

