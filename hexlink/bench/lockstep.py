"""`hexlink bench lockstep`: lockstep SITL ticks per second against the wire limit measured in the same run.

- wire limit, raw: two processes bounce the same datagrams (ATTITUDE + LOCAL_POSITION_NED + SYSTEM_TIME
  out, SERVO_OUTPUT_RAW back), pre-encoded: only system calls and process wake-ups.
- wire limit, codec: the same ping-pong, each side packing and parsing its messages with the sim link's
  own code (hexlink.link.wire), but no physics and no control. This is the limit a lockstep tick can reach.
- lockstep: the real pair (``hexlink.sitl.launcher``) at speed-up 0, with and without logs.
- ``--profile``: both processes under cProfile; a tick's time split into codec, system calls, physics,
  control, logging and the rest.
"""

from __future__ import annotations

import multiprocessing as mp
import pstats
import re
import signal
import socket
import tempfile
import time
from pathlib import Path

from hexlink.bench import codec, profiling
from hexlink.link.clock import PROFILE_DIR_ENV
from hexlink.link.endpoints import LOOPBACK
from hexlink.link.rates import load_rates
from hexlink.link.wire import (
    FC_COMPONENT_ID,
    SIM_COMPONENT_ID,
    Codec,
    FrameAssembler,
    decode_motor_answer,
    encode_sensor_frame,
    encode_servo_output,
)
from hexlink.sitl.options import PairOptions
from hexlink.sitl.pair import Pair

FRAME = (1.0, 2.0, 5.0, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03, 0.001, 0.002, 0.003)
PWM = [1500] * 6
BENCH_INSTANCE = 70
PLAIN_TARGET, LOGGED_TARGET = 0.5, 0.45      # of the raw-datagram rate: the pair near the wire's limit
DONE = re.compile(r"sim done: (\d+) ticks, ([\d.]+) s simulated in ([\d.]+) s")


def _echo(port_q, n: int, codec_on: bool) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # a terminal's Ctrl-C reaches it too: the parent ends it
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    port_q.put(sock.getsockname()[1])
    codec = Codec(1, FC_COMPONENT_ID)
    asm = FrameAssembler()
    answer = encode_servo_output(codec, 0, PWM)
    for _ in range(n):
        data, addr = sock.recvfrom(65535)
        if codec_on:
            frames, _ = asm.feed(codec.parse(data))
            answer = encode_servo_output(codec, frames[0].t_us, PWM)
        sock.sendto(answer, addr)
    sock.close()


def ping_pong(n: int, codec_on: bool) -> float:
    """Exchanges per second between this process and an echo process over loopback UDP."""
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    warm = 200
    p = ctx.Process(target=_echo, args=(q, n + warm, codec_on), daemon=True)
    p.start()
    port = q.get(timeout=10)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    sock.settimeout(5.0)
    target = (LOOPBACK, port)
    codec = Codec(1, SIM_COMPONENT_ID)
    fixed = b"".join(encode_sensor_frame(codec, 0, FRAME))
    t0 = 0.0
    for i in range(n + warm):
        if i == warm:
            t0 = time.perf_counter()
        if codec_on:
            sock.sendto(b"".join(encode_sensor_frame(codec, i * 2500, FRAME)), target)
            data = sock.recv(65535)
            for m in codec.parse(data):
                decode_motor_answer(m)
        else:
            sock.sendto(fixed, target)
            sock.recv(65535)
    rate = n / (time.perf_counter() - t0)
    sock.close()
    p.join(5)
    return rate


def lockstep_rate(seconds: float, log: bool, instance: int, env: dict[str, str] | None = None,
                  log_dir: str | None = None, controller: str = "smc") -> float:
    """Ticks per wall second of the real pair at speed-up 0 (measured by the simulator over its loop)."""
    with tempfile.TemporaryDirectory(prefix="hexlink-bench-") as tmp:
        opts = PairOptions.of(instance=instance, speedup=0.0, reference="z=5", duration=seconds, controller=controller,
                              log_dir=(log_dir or tmp) if log else None, env=env or {})
        pair = Pair(opts)
        pair.start()
        sim = pair.children["sim"]
        try:
            sim.proc.wait(timeout=60 + 10 * seconds)
        finally:
            pair.stop()
        for line in sim.lines:
            m = DONE.search(line)
            if m:
                return int(m.group(1)) / float(m.group(3))
        raise RuntimeError("the simulator did not report its loop: " + sim.last_error())


def measure(seconds: float = 20.0, repeat: int = 3, exchanges: int = 20000, instance: int = BENCH_INSTANCE,
            controller: str = "smc") -> dict:
    """The figures of the benchmark, each the best of ``repeat``: exchanges or ticks per second."""
    return {"seconds": seconds, "repeat": repeat, "exchanges": exchanges, "rate_hz": load_rates().controller_hz,
            "codec": codec.measure(),
            "raw": max(ping_pong(exchanges, codec_on=False) for _ in range(repeat)),
            "wire": max(ping_pong(exchanges, codec_on=True) for _ in range(repeat)),
            "plain": max(lockstep_rate(seconds, False, instance, controller=controller) for _ in range(repeat)),
            "logged": max(lockstep_rate(seconds, True, instance, controller=controller) for _ in range(repeat))}


def bench_lockstep(seconds: float = 20.0, repeat: int = 3, exchanges: int = 20000, profile: bool = False,
                   controller: str = "smc") -> str:
    rates = load_rates()
    m = measure(seconds, repeat, exchanges, controller=controller)
    raw, wire, plain, logged = m["raw"], m["wire"], m["plain"], m["logged"]
    hz = rates.controller_hz
    lines = [f"Lockstep SITL at speed-up 0: controller {hz:g} Hz, physics {rates.physics_hz:g} Hz "
             f"(rigid body, {controller}), {seconds:g} simulated s per run, best of {repeat}; wire limits from "
             f"{exchanges} exchanges in the same run",
             f"{'':44}{'per s':>10}{'vs wire':>9}{'x real time':>13}",
             f"{'wire limit, raw datagrams (no codec)':<44}{raw:>10.0f}{raw / wire:>9.2f}{raw / hz:>13.1f}",
             f"{'wire limit, same frames packed and parsed':<44}{wire:>10.0f}{1.0:>9.2f}{wire / hz:>13.1f}",
             f"{'lockstep pair, no logs':<44}{plain:>10.0f}{plain / wire:>9.2f}{plain / hz:>13.1f}",
             f"{'lockstep pair, tlog + state log':<44}{logged:>10.0f}{logged / wire:>9.2f}{logged / hz:>13.1f}",
             f"targets: >= {PLAIN_TARGET:.2f} of the raw-datagram rate with logs off, >= {LOGGED_TARGET:.2f} with "
             f"logs ({'met' if plain >= PLAIN_TARGET * raw and logged >= LOGGED_TARGET * raw else 'NOT met'}: "
             f"{plain / raw:.2f}, {logged / raw:.2f}), "
             f">= 5x real time at 400 Hz = 2000 ticks/s ({'met' if plain >= 2000 else 'NOT met'})",
             "", codec.table(m["codec"])]
    if profile:
        with tempfile.TemporaryDirectory(prefix="hexlink-prof-") as tmp:
            lockstep_rate(seconds, False, BENCH_INSTANCE, env={PROFILE_DIR_ENV: tmp}, controller=controller)
            ticks = int(round(seconds * hz))
            lines += ["", "Where a tick's time goes (cProfile own time, us per tick; profiling slows everything "
                      "about 2x, so read the split, not the sum):"]
            for key, name in (("sim", "simulator"), ("fc", "flight controller")):
                lines.append(f" {name}:")
                lines += profiling.report(pstats.Stats(str(Path(tmp) / f"{key}.prof")), ticks, top=8)
    return "\n".join(lines)
