"""The simulator's side of ArduPilot's JSON link, measured without ArduCopter (`hexlink bench ardupilot`'s first rows):
hexlink's simulator process (``--protocol ardupilot-json``) in lockstep with a peer that does no work (servo packets
made before the run, answers not parsed), at ArduPilot's frame rates, next to the raw exchange rate of datagrams of
the same sizes between two bare processes in the same run; and the simulator's CPU per frame, from /proc.

With a real ArduCopter the tick is the simulator's turn plus ArduCopter's: these rows are the simulator's share.
"""

from __future__ import annotations

import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from hexlink.bench.lockstep import raw_ping_pong
from hexlink.link.endpoints import LOOPBACK, Instance
from sim.ardupilot_json import encode_servo_packet

BENCH_INSTANCE = 76
HOVER_PWM = 1500
ANSWER_BYTES = 400                 # about the JSON state's length
WORK = re.compile(r"work per frame p50 ([\d.]+) us p99 ([\d.]+) us")     # the simulator's done line


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def json_lockstep(frame_rate: int, frames: int, instance: int = BENCH_INSTANCE) -> dict:
    """Frames per wall second and the simulator's CPU per frame [us] over ``frames`` frames after a warm-up."""
    target = Instance(instance).fc_sim_addr
    proc = subprocess.Popen([sys.executable, "-m", "sim", "--protocol", "ardupilot-json", "--instance", str(instance),
                             "--quiet"], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    try:
        warm = 2000
        packets = [encode_servo_packet(frame_rate, k + 1, [HOVER_PWM] * 6 + [0] * 10) for k in range(warm + frames)]
        sock.settimeout(0.2)
        end = time.monotonic() + 30.0
        while True:                               # until the simulator is up and answers frame 1
            sock.sendto(packets[0], target)
            try:
                sock.recv(65535)
                break
            except (TimeoutError, ConnectionRefusedError):
                if time.monotonic() > end or proc.poll() is not None:
                    raise RuntimeError("the simulator did not answer on the JSON link") from None
        sock.settimeout(5.0)
        for p in packets[1:warm]:
            sock.sendto(p, target)
            sock.recv(65535)
        c0, t0 = _cpu_s(proc.pid), time.perf_counter()
        for p in packets[warm:]:
            sock.sendto(p, target)
            sock.recv(65535)
        wall, cpu = time.perf_counter() - t0, _cpu_s(proc.pid) - c0
    finally:
        sock.close()
        proc.send_signal(signal.SIGINT)
        try:
            err, _ = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            err = ""
    work = WORK.search(err or "")
    p50, p99 = (float(work.group(1)), float(work.group(2))) if work else (math.nan, math.nan)
    return {"frames_per_s": frames / wall, "sim_cpu_us": cpu / frames * 1e6, "compute_p50_us": p50,
            "compute_p99_us": p99}


def measure(frames: int = 20000, rates: tuple[int, ...] = (800, 1200)) -> dict:
    raw = raw_ping_pong(frames, len(encode_servo_packet(800, 0, [0] * 16)), ANSWER_BYTES)
    return {"raw": raw, "rates": {r: json_lockstep(r, frames) for r in rates}}


def table(m: dict) -> str:
    raw = m["raw"]
    lines = ["hexlink's simulator on the JSON link, against a peer that does no work (the simulator's share of a "
             "frame; same run)",
             f"{'':44}{'frames/s':>10}{'vs raw':>9}{'work p50':>10}{'work p99':>10}{'CPU/frame':>11}",
             f"{'raw exchange, the same datagram sizes':<44}{raw:>10.0f}{1.0:>9.2f}"]
    for rate, r in m["rates"].items():
        lines.append(f"{f'simulator, SIM_RATE_HZ {rate}':<44}{r['frames_per_s']:>10.0f}"
                     f"{r['frames_per_s'] / raw:>9.2f}{r['compute_p50_us']:>7.1f} us{r['compute_p99_us']:>7.1f} us"
                     f"{r['sim_cpu_us']:>8.1f} us")
    worst = max(r["compute_p50_us"] for r in m["rates"].values())
    lines += ["work: a packet's receipt to its answer (parse, motors, physics, IMU, JSON); CPU/frame: the process's "
              "CPU over the run, the wait for the next packet included (it spins for ArduPilot's short turn)",
              f"target: the simulator's work per frame <= 40 us ({'met' if worst <= 40 else 'NOT met'}: "
              f"{worst:.1f} us at the median)"]
    return "\n".join(lines)
