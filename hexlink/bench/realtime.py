"""`hexlink bench realtime`: the realtime pair at 400 Hz with a ground station streaming, next to the
machine's floor measured in the same run.

- floor: two bare processes on absolute 400 Hz deadlines doing no work: one sends the same sim-link
  datagram each tick and notes when the answer to it comes back, the other answers the newest datagram
  it has at each of its own ticks. Its lateness and late-by-a-period rate are the machine's own; its round
  trip is what two unsynchronised 400 Hz loops cost whatever they compute.
- pair: `hexlink sitl --clock realtime` flying a 5 m step, a pymavlink ground station connected and
  reading every stream. The controller's loop log gives period error and late ticks; the simulator's
  .tlog gives the sensor-to-PWM round trip (frame sent -> the answer echoing it received).
Figures are printed with the targets of the issue, never asserted.
"""

from __future__ import annotations

import multiprocessing as mp
import pstats
import socket
import tempfile
import threading
import time
from array import array
from pathlib import Path

import numpy as np

from hexlink.bench import profiling
from hexlink.bench.load import cpu_load
from hexlink.gcs.client import Vehicle
from hexlink.link.clock import PROFILE_DIR_ENV, DeadlineLoop
from hexlink.link.endpoints import LOOPBACK
from hexlink.link.stats import percentiles_ms
from hexlink.link.wire import SIM_COMPONENT_ID, Codec, encode_sensor_frame, encode_servo_output
from hexlink.sitl.options import PairOptions
from hexlink.sitl.pair import Pair
from hexlink.sitl.report import load_loop, read_tlog, sim_link_report

BENCH_INSTANCE = 71
FRAME = (0.0,) * 12


def _answerer(port_q, result_q, seconds: float, rate: float) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    sock.setblocking(False)
    port_q.put(sock.getsockname()[1])
    codec = Codec(1, 1)
    loop = DeadlineLoop(1.0 / rate)
    end = time.monotonic() + seconds + 1.0
    starts = array("d")
    aligned = False
    while time.monotonic() < end:
        loop.wait()
        starts.append(time.monotonic())
        newest, addr = None, None
        while True:
            try:
                newest, addr = sock.recvfrom(65535)
            except BlockingIOError:
                break
        if newest is not None and not aligned:       # the same phase alignment as the controller
            aligned = True
            sock.settimeout(2.0 / rate)
            try:
                newest, addr = sock.recvfrom(65535)
                loop.align(time.monotonic(), 0.0005)
            except TimeoutError:
                pass
            sock.setblocking(False)
        if newest is not None:
            t = int.from_bytes(newest[:8], "little")
            sock.sendto(t.to_bytes(8, "little") + encode_servo_output(codec, t, [1500] * 6), addr)
    sock.close()
    result_q.put((percentiles_ms(loop.lateness_s), loop.overruns, loop.skipped, list(starts)))


def floor(seconds: float, rate: float = 400.0) -> dict:
    ctx = mp.get_context("fork")
    port_q, result_q = ctx.Queue(), ctx.Queue()
    p = ctx.Process(target=_answerer, args=(port_q, result_q, seconds, rate), daemon=True)
    p.start()
    port = port_q.get(timeout=10)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    sock.setblocking(False)
    codec = Codec(1, SIM_COMPONENT_ID)
    payload = b"".join(encode_sensor_frame(codec, 0, FRAME))
    loop = DeadlineLoop(1.0 / rate)
    sent: dict[int, float] = {}
    rtt = []
    end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < end:
        loop.wait()
        now = time.monotonic()
        while True:
            try:
                data = sock.recv(65535)
            except BlockingIOError:
                break
            t = int.from_bytes(data[:8], "little")
            if t in sent:
                rtt.append(now - sent.pop(t))
        k += 1
        sent[k] = now
        sock.sendto(k.to_bytes(8, "little") + payload, (LOOPBACK, port))
    sock.close()
    lateness, overruns, skipped, starts = result_q.get(timeout=seconds + 30)
    p.join(5)
    d = np.diff(np.array(starts))
    return {"period_error_ms": percentiles_ms(array("d", d - 1.0 / rate)), "ticks": len(starts),
            "late_by_a_period_pct": 100.0 * float(np.mean(d - 1.0 / rate > 1.0 / rate)) if len(d) else 0.0,
            "lateness_ms": lateness, "round_trip_ms": percentiles_ms(rtt)}


def pair(seconds: float, instance: int = BENCH_INSTANCE, profile: bool = False, controller: str = "smc") -> dict:
    """The pair's figures; with ``profile``, both processes run under cProfile and ``profile`` holds their reports."""
    with tempfile.TemporaryDirectory(prefix="hexlink-bench-rt-") as tmp:
        opts = PairOptions.of(instance=instance, clock="realtime", reference="z=5", duration=seconds,
                              controller=controller, log_dir=tmp, env={PROFILE_DIR_ENV: tmp} if profile else {})
        p = Pair(opts)
        p.start()
        stop = threading.Event()
        gcs = {"messages": 0, "param_lists": 0}

        def ground_station():
            """Every stream at 50 Hz, and the whole parameter list downloaded every 2 s."""
            v = Vehicle(f"udpin:127.0.0.1:{14550 + 10 * instance}", timeout_s=20)
            v.command(512, 148)          # AUTOPILOT_VERSION, as clients do on connect
            v.conn.mav.request_data_stream_send(v.target_system, 1, 0, 50, 1)       # MAV_DATA_STREAM_ALL
            lists = 0
            while not stop.is_set():
                v.conn.mav.param_request_list_send(v.target_system, 1)
                lists += 1
                v.pump(2.0, until=lambda v: stop.is_set())
            gcs["messages"], gcs["param_lists"] = v.received, lists
            v.close()

        t = threading.Thread(target=ground_station, daemon=True)
        t.start()
        try:
            p.children["sim"].proc.wait(timeout=seconds + 60)
        finally:
            stop.set()
            t.join(10)
            p.stop()
        a = load_loop(Path(tmp) / "fc_loop.f64")
        rt = sim_link_report(read_tlog(Path(tmp) / "sim_link.tlog"))
        period = 1.0 / 400.0
        err = a[1:, 1]
        out = {"period_error_ms": percentiles_ms(array("d", err)), "ticks": len(a),
               "late_by_a_period_pct": 100.0 * float(np.mean(err > period)) if len(err) else 0.0,
               "compute_ms": percentiles_ms(array("d", a[:, 2])), "round_trip_ms": rt["round_trip_ms"],
               "gcs_messages": gcs["messages"], "gcs_param_lists": gcs["param_lists"]}
        if profile:
            out["profile"] = {k: profiling.report(pstats.Stats(str(Path(tmp) / f"{k}.prof")), len(a), top=8)
                              for k in ("sim", "fc")}
        return out


def bench_realtime(seconds: float = 60.0, profile: bool = False, instance: int = BENCH_INSTANCE,
                   controller: str = "smc", load: int = 0) -> str:
    with cpu_load(load):
        fl = floor(seconds)
        pr = pair(seconds, instance, controller=controller)

    def row(name, key, sub):
        f, p = fl[key][sub] if sub else fl[key], pr[key][sub] if sub else pr[key]
        return f"{name:<40}{f:>12.3f}{p:>12.3f}{p - f:>+12.3f}"

    lines = [f"Realtime at 400 Hz for {seconds:g} s: the pair ({controller} step to 5 m, a ground station streaming "
             "everything "
             f"at 50 Hz and downloading the parameter list every 2 s: {pr['gcs_messages']} messages, "
             f"{pr['gcs_param_lists']} lists) next to the machine's floor (bare 400 Hz deadline loops, no work), "
             "measured in the same run" + (f", {load} CPU-bound processes beside both" if load else ""),
             f"{'':40}{'floor':>12}{'pair':>12}{'pair-floor':>12}"]
    for sub in ("p50", "p99", "max"):
        lines.append(row(f"controller period error {sub} [ms]", "period_error_ms", sub))
    lines.append(row("ticks late by a whole period [%]", "late_by_a_period_pct", None))
    for sub in ("p50", "p99"):
        lines.append(row(f"sensor-to-PWM round trip {sub} [ms]", "round_trip_ms", sub))
    d99 = pr["period_error_ms"]["p99"] - fl["period_error_ms"]["p99"]
    dov = pr["late_by_a_period_pct"] - fl["late_by_a_period_pct"]
    dlat = pr["round_trip_ms"]["p99"] - fl["round_trip_ms"]["p99"]
    lines.append(f"controller compute per tick p50 {pr['compute_ms']['p50']:.3f} ms, "
                 f"p99 {pr['compute_ms']['p99']:.3f} ms")
    c99 = pr["compute_ms"]["p99"]
    lines.append(f"targets: p99 period error <= floor + 0.2 ms ({'met' if d99 <= 0.2 else 'NOT met'}: {d99:+.2f}), "
                 f"late ticks <= floor + 0.1 points ({'met' if dov <= 0.1 else 'NOT met'}: {dov:+.2f}), "
                 f"round trip p99 <= floor + 0.5 ms ({'met' if dlat <= 0.5 else 'NOT met'}: {dlat:+.2f}), "
                 f"compute p99 <= 0.25 ms ({'met' if c99 <= 0.25 else 'NOT met'}: {c99:.3f})")
    if profile:
        # A run of its own: the profiler slows every call, so its timing is not the pair's.
        prof = pair(seconds, instance, profile=True, controller=controller)["profile"]
        lines += ["", "Where a tick's time goes, a second run under cProfile (own time, us per tick; the profiler "
                  "slows every call, so read the split, not the sum; waiting for the next tick is in the socket "
                  "calls and sleeps):"]
        for key, name in (("sim", "simulator"), ("fc", "flight controller")):
            lines.append(f" {name}:")
            lines += prof[key]
    return "\n".join(lines)
