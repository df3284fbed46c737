"""`hexlink bench lockstep`: lockstep SITL ticks per second against the wire limit measured in the same run.

- wire limit, raw: two processes bounce the same datagrams (ATTITUDE + LOCAL_POSITION_NED + SYSTEM_TIME
  out, SERVO_OUTPUT_RAW back), pre-encoded: only system calls and process wake-ups. Each side sleeps in the
  kernel for the other, or (the pair's way, ``--spin-wait-us``) polls first.
- wire limit, codec: the same ping-pong, each side packing and parsing its messages with the sim link's
  own code (hexlink.link.wire), but no physics and no control, waiting as the pair does.
- busy floors: the raw exchange with each side holding the CPU for the pair's loop CPU per tick first.
- lockstep: the real pair (``hexlink.sitl.launcher``) at speed-up 0, with and without logs, and with logs off
  sleeping for its peer (``--spin-wait-us 0``, on one CPU as ``--cpu auto`` then holds it).
- ``--profile``: both processes under cProfile; a tick's time split into codec, system calls, physics,
  control, logging and the rest.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import pstats
import re
import signal
import socket
import tempfile
import time
from pathlib import Path

from hexlink.bench import codec, profiling
from hexlink.bench.load import cpu_load
from hexlink.link.clock import PROFILE_DIR_ENV
from hexlink.link.endpoints import LOOPBACK
from hexlink.link.options import ProcessOptions
from hexlink.link.rates import load_rates
from hexlink.link.spin import SpinWait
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
LOOP_CPU = re.compile(r"done: .*; loop CPU ([\d.]+) s")


def _busy(seconds: float) -> None:
    """Hold the CPU for ``seconds`` of wall clock, as a process computing its turn of a tick does."""
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def _recv(sock: socket.socket, spin: SpinWait) -> tuple[bytes, tuple[str, int]]:
    """A datagram, polled for first as the pair's waits poll (backing off alike), then waited for asleep."""
    got, _ = spin.poll_socket(sock, 65535, None)
    if got is None:
        sock.settimeout(5.0)
        got = sock.recvfrom(65535)
    return got


def _echo(port_q, n: int, codec_on: bool, answer: bytes | None, work_s: float = 0.0, spin_s: float = 0.0) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # a terminal's Ctrl-C reaches it too: the parent ends it
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    port_q.put(sock.getsockname()[1])
    codec = Codec(1, FC_COMPONENT_ID)
    asm = FrameAssembler()
    spin = SpinWait(spin_s)
    if answer is None:
        answer = encode_servo_output(codec, 0, PWM)
    for _ in range(n):
        data, addr = _recv(sock, spin)
        if codec_on:
            frames, _ = asm.feed(codec.parse(data))
            answer = encode_servo_output(codec, frames[0].t_us, PWM)
        if work_s:
            _busy(work_s)
        sock.sendto(answer, addr)
    sock.close()


def _exchange_rate(n: int, codec_on: bool, out: bytes | None = None, answer: bytes | None = None,
                   work_s: tuple[float, float] = (0.0, 0.0), cpus: set[int] | None = None,
                   spin_s: float = 0.0) -> float:
    """Exchanges per second between this process and an echo process over loopback UDP: the sim link's frames
    (packed and parsed with ``codec_on``), or the datagrams ``out`` and ``answer`` as they are; with ``work_s``,
    each side holds the CPU that long (this side, the echo) before it sends; with ``cpus``, both sides are held
    to those CPUs, as ``--cpu`` holds the pair; each side polls for ``spin_s`` before it sleeps."""
    with _held_to(cpus):
        return _exchange(n, codec_on, out, answer, work_s, spin_s)


@contextlib.contextmanager
def _held_to(cpus: set[int] | None):
    """This process (and what it forks) held to ``cpus`` inside, its own affinity back after."""
    if cpus is None:
        yield
        return
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, cpus)
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


def _exchange(n: int, codec_on: bool, out: bytes | None, answer: bytes | None, work_s: tuple[float, float],
              spin_s: float) -> float:
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    warm = 200
    p = ctx.Process(target=_echo, args=(q, n + warm, codec_on, answer, work_s[1], spin_s), daemon=True)
    p.start()
    port = q.get(timeout=10)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    target = (LOOPBACK, port)
    codec = Codec(1, SIM_COMPONENT_ID)
    fixed = out if out is not None else b"".join(encode_sensor_frame(codec, 0, FRAME))
    spin = SpinWait(spin_s)
    t0 = 0.0
    for i in range(n + warm):
        if i == warm:
            t0 = time.perf_counter()
        if codec_on:
            sock.sendto(b"".join(encode_sensor_frame(codec, i * 2500, FRAME)), target)
            data, _ = _recv(sock, spin)
            for m in codec.parse(data):
                decode_motor_answer(m)
        else:
            if work_s[0]:
                _busy(work_s[0])
            sock.sendto(fixed, target)
            _recv(sock, spin)
    rate = n / (time.perf_counter() - t0)
    sock.close()
    p.join(5)
    return rate


def ping_pong(n: int, codec_on: bool, cpus: set[int] | None = None, spin_s: float = 0.0) -> float:
    """Exchanges per second of the sim link's datagrams between this process and an echo process (both held to
    ``cpus`` if given; each polling for ``spin_s`` before it sleeps)."""
    return _exchange_rate(n, codec_on, cpus=cpus, spin_s=spin_s)


def working_ping_pong(n: int, work_s: tuple[float, float], cpus: set[int] | None = None,
                      spin_s: float = 0.0) -> float:
    """The sim link's datagrams exchanged as they are, each side first holding the CPU for its share of ``work_s``
    (the simulator's, the controller's): the raw exchange sleeping (or polling) and waking as the pair's processes
    do."""
    return _exchange_rate(n, False, work_s=work_s, cpus=cpus, spin_s=spin_s)


def raw_ping_pong(n: int, out_bytes: int, answer_bytes: int) -> float:
    """Exchanges per second of datagrams of these sizes, as they are, between this process and an echo process."""
    return _exchange_rate(n, False, bytes(out_bytes), bytes(answer_bytes))


def lockstep_rate(seconds: float, log: bool, instance: int, env: dict[str, str] | None = None,
                  log_dir: str | None = None, controller: str = "smc") -> float:
    """Ticks per wall second of the real pair at speed-up 0 (measured by the simulator over its loop)."""
    return lockstep_run(seconds, log, instance, env, log_dir, controller)["rate"]


def lockstep_run(seconds: float, log: bool, instance: int, env: dict[str, str] | None = None,
                 log_dir: str | None = None, controller: str = "smc", spin_wait_us: float | None = None) -> dict:
    """The real pair at speed-up 0: ticks per wall second (measured by the simulator over its loop) and each
    process's loop CPU per tick [s] (their ``done`` lines; a process that polls for its peer counts the polling
    too). ``spin_wait_us`` None: the default ``--spin-wait-us``."""
    with tempfile.TemporaryDirectory(prefix="hexlink-bench-") as tmp:
        # the compiled step, as a flight long enough to pay for loading it flies (--physics-step auto)
        opts = PairOptions.of(instance=instance, speedup=0.0, reference="z=5", duration=seconds, controller=controller,
                              physics_step="compiled", **({} if spin_wait_us is None else
                                                          {"spin_wait_us": spin_wait_us}),
                              log_dir=(log_dir or tmp) if log else None, env=env or {})
        pair = Pair(opts)
        pair.start()
        sim = pair.children["sim"]
        try:
            sim.proc.wait(timeout=60 + 10 * seconds)
        finally:
            pair.stop()
        out: dict[str, float] = {}
        for line in sim.lines:
            m = DONE.search(line)
            if m:
                ticks = int(m.group(1))
                out["rate"] = ticks / float(m.group(3))
        if "rate" not in out:
            raise RuntimeError("the simulator did not report its loop: " + sim.last_error())
        for key in ("sim", "fc"):
            cpu = [float(m.group(1)) for line in pair.children[key].lines if (m := LOOP_CPU.search(line))]
            out[f"{key}_cpu_s"] = cpu[-1] / ticks if cpu else float("nan")
        return out


def measure(seconds: float = 20.0, repeat: int = 3, exchanges: int = 20000, instance: int = BENCH_INSTANCE,
            controller: str = "smc") -> dict:
    """The figures of the benchmark, each the best of ``repeat``: exchanges or ticks per second; the loop CPU per
    tick [s] of each process of the pair sleeping for its peer (logs off, the best run's), and the raw exchange
    with that CPU on each side, sleeping as that pair does and polling as the default pair does."""
    spin_s = ProcessOptions().spin_wait_us * 1e-6                            # how the pair waits by default
    cpus = PairOptions.of(instance=instance, speedup=0.0, spin_wait_us=0.0).cpus()    # where it sleeps on one CPU

    def best(run) -> float:
        return max(run() for _ in range(repeat))

    out = {"seconds": seconds, "repeat": repeat, "exchanges": exchanges, "rate_hz": load_rates().controller_hz,
           "codec": codec.measure(), "cpus": cpus, "spin_us": spin_s * 1e6,
           "raw": best(lambda: ping_pong(exchanges, codec_on=False)),
           "raw_polling": best(lambda: ping_pong(exchanges, codec_on=False, spin_s=spin_s)),
           "raw_one_cpu": best(lambda: ping_pong(exchanges, codec_on=False, cpus=cpus)) if cpus else float("nan"),
           "wire": best(lambda: ping_pong(exchanges, codec_on=True, spin_s=spin_s))}
    sleeping = max((lockstep_run(seconds, False, instance, controller=controller, spin_wait_us=0.0)
                    for _ in range(repeat)), key=lambda r: r["rate"])
    work = (sleeping["sim_cpu_s"], sleeping["fc_cpu_s"])
    n = max(100, exchanges // 4)
    measured = all(w == w for w in work)
    out.update(sleeping=sleeping["rate"], work_s=work,
               plain=best(lambda: lockstep_rate(seconds, False, instance, controller=controller)),
               logged=best(lambda: lockstep_rate(seconds, True, instance, controller=controller)),
               working=best(lambda: working_ping_pong(n, work, cpus)) if measured else float("nan"),
               working_polling=best(lambda: working_ping_pong(n, work, spin_s=spin_s)) if measured else float("nan"))
    return out


def bench_lockstep(seconds: float = 20.0, repeat: int = 3, exchanges: int = 20000, profile: bool = False,
                   controller: str = "smc", load: int = 0) -> str:
    rates = load_rates()
    with cpu_load(load):
        m = measure(seconds, repeat, exchanges, controller=controller)
    raw, wire, plain, logged, working = m["raw"], m["wire"], m["plain"], m["logged"], m["working"]
    where = f"on CPU {','.join(map(str, sorted(m['cpus'])))}" if m["cpus"] else "where it runs"
    spin = f"polling {m['spin_us']:g} us"
    hz = rates.controller_hz
    w_sim, w_fc = (w * 1e6 for w in m["work_s"])
    lines = [f"Lockstep SITL at speed-up 0: controller {hz:g} Hz, physics {rates.physics_hz:g} Hz "
             f"(rigid body, {controller}), {seconds:g} simulated s per run, best of {repeat}; wire limits from "
             f"{exchanges} exchanges in the same run" + (f"; {load} CPU-bound processes beside it" if load else ""),
             f"{'':52}{'per s':>10}{'vs raw':>8}{'vs wire':>9}{'x real time':>13}"]
    for name, rate in (("wire limit, raw datagrams, sleeping", raw),
                       (f"raw datagrams, {spin} first", m["raw_polling"]),
                       *((("raw datagrams, sleeping, both on one CPU", m["raw_one_cpu"]),) if m["cpus"] else ()),
                       (f"wire limit, packed and parsed, {spin}", wire),
                       (f"raw, each side busy {w_sim:.0f} / {w_fc:.0f} us, sleeping {where}", working),
                       (f"raw, each side busy {w_sim:.0f} / {w_fc:.0f} us, {spin}", m["working_polling"]),
                       ("pair, no logs, sleeping (--spin-wait-us 0)", m["sleeping"]),
                       (f"pair, no logs, {spin} (the default)", plain), (f"pair, tlog + state log, {spin}", logged)):
        lines.append(f"{name:<52}{rate:>10.0f}{rate / raw:>8.2f}{rate / wire:>9.2f}{rate / hz:>13.1f}")
    lines += [f"the loop CPU per tick of the pair sleeping for its peer: simulator {w_sim:.1f} us, flight controller "
              f"{w_fc:.1f} us (the busy floors hold the CPU that long on each side: the raw exchange computing, "
              f"sleeping and waking as that pair does, or polling as the default pair does; the pairs at "
              f"{m['sleeping'] / working:.2f} and {plain / m['working_polling']:.2f} of them)",
              f"targets: >= {PLAIN_TARGET:.2f} of the raw-datagram rate with logs off, >= {LOGGED_TARGET:.2f} with "
              f"logs ({'met' if plain >= PLAIN_TARGET * raw and logged >= LOGGED_TARGET * raw else 'NOT met'} "
              f"against the sleeping raw exchange: {plain / raw:.2f}, {logged / raw:.2f}; against the polling one "
              f"{plain / m['raw_polling']:.2f}, {logged / m['raw_polling']:.2f}), "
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
