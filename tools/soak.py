#!/usr/bin/env python3
"""A long soak of the SITL pair: memory and link health over minutes of flight with ground stations attached.

Starts `hexlink sitl` in lockstep (as fast as possible unless --speedup), flying a scripted reference that
climbs and descends for ever, with --gcs pymavlink ground stations attached that read every stream and
download the whole parameter list every few seconds. Every --sample seconds it reads the resident memory
(VmRSS) of the simulator and the controller from /proc. At the end it prints one JSON line: RSS at start
(after a warm-up) and at the end for each process, the growth per hour, the simulated seconds flown, and the
link figures of both summaries. It exits non-zero if a process died.

    python tools/soak.py --minutes 10 --gcs 2
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time

from hexlink.gcs.client import Vehicle
from hexlink.sitl.options import PairOptions
from hexlink.sitl.pair import Pair
from hexlink.sitl.processes import LaunchError
from hexlink.testing.resources import rss_kib

CYCLE = "0:z=5; 10:z=2; 20:z=5; 30:z=3,yaw=90deg; 40:z=5,yaw=0deg"   # 50 s, then it holds 5 m


def ground_station(url: str, stop: threading.Event, counts: dict, key: int, param_every_s: float) -> None:
    v = Vehicle(url, timeout_s=20)
    try:
        next_list = time.monotonic()
        while not stop.is_set():
            if time.monotonic() >= next_list:
                next_list = time.monotonic() + param_every_s
                try:
                    counts[f"gcs{key}_param_lists"] = counts.get(f"gcs{key}_param_lists", 0) + bool(v.param_list())
                except Exception:
                    counts[f"gcs{key}_param_list_failures"] = counts.get(f"gcs{key}_param_list_failures", 0) + 1
            v.pump(0.5)
        counts[f"gcs{key}_messages"] = v.received
    finally:
        v.close()


def soak(minutes: float, gcs: int, speedup: float, instance: int, sample_s: float, warmup_s: float,
         log_dir: str | None) -> dict:
    with tempfile.TemporaryDirectory(prefix="hexlink-soak-") as tmp:
        logs = log_dir or tmp
        pair = Pair(PairOptions.of(instance=instance, speedup=speedup, reference=CYCLE, log_dir=logs, quiet=True))
        pair.start()
        stop, counts, threads = threading.Event(), {}, []
        try:
            udp, tcp = f"udpin:127.0.0.1:{14550 + 10 * instance}", f"tcp:127.0.0.1:{5760 + 10 * instance}"
            for k in range(gcs):
                url = udp if k == 0 else tcp       # one UDP ground station, the others on the TCP server
                t = threading.Thread(target=ground_station, args=(url, stop, counts, k, 5.0), daemon=True)
                t.start()
                threads.append(t)
            pids = {key: pair.children[key].proc.pid for key in ("sim", "fc")}
            t0 = time.monotonic()
            time.sleep(warmup_s)
            samples = []
            end = t0 + 60.0 * minutes
            while True:
                now = time.monotonic()
                dead = pair.poll_dead()
                if dead is not None:
                    raise LaunchError(dead.describe_exit())
                samples.append((now - t0, {k: rss_kib(p) for k, p in pids.items()}))
                if now >= end:
                    break
                time.sleep(min(sample_s, max(0.0, end - now)))
        finally:
            stop.set()
            for t in threads:
                t.join(30)
            pair.stop()
        flight = pair.flight()
    first, mid, last = samples[0], samples[len(samples) // 2], samples[-1]
    out = {"minutes": minutes, "ground_stations": gcs, "speedup": speedup, "samples": len(samples),
           "sim_time_s": flight.summary.get("duration_s"), "ticks": flight.summary.get("ticks"), **counts}
    for key in ("sim", "fc"):
        a, m, b = first[1][key], mid[1][key], last[1][key]
        # the second half's rate too: allocator warm-up shows in the first half, a leak in both
        out[key] = {"rss_start_kib": a, "rss_mid_kib": m, "rss_end_kib": b,
                    "rss_max_kib": max(s[1][key] for s in samples),
                    "growth_kib_per_hour": _per_hour(a, b, first[0], last[0]),
                    "second_half_growth_kib_per_hour": _per_hour(m, b, mid[0], last[0])}
    fc = flight.summary.get("fc", {})
    out["fc_frames"], out["fc_rejected"] = fc.get("frames"), fc.get("rejected_frames")
    out["sim_dropped_frames"] = flight.summary.get("frames_lost")
    return out


def _per_hour(a_kib: int, b_kib: int, t_a: float, t_b: float) -> float | None:
    return (b_kib - a_kib) * 3600.0 / (t_b - t_a) if t_b > t_a else None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="how long to soak (wall clock)")
    p.add_argument("--gcs", type=int, default=2, help="ground stations attached (the first on UDP, others TCP)")
    p.add_argument("--speedup", type=float, default=0.0, help="lockstep pacing (default 0: as fast as possible)")
    p.add_argument("--instance", type=int, default=90, help="the pair's instance (ports + 10 N)")
    p.add_argument("--sample", type=float, default=10.0, help="seconds between memory samples")
    p.add_argument("--warmup", type=float, default=5.0, help="seconds before the first sample (imports, buffers)")
    p.add_argument("--log-dir", help="keep the pair's logs here")
    args = p.parse_args(argv)
    try:
        out = soak(args.minutes, args.gcs, args.speedup, args.instance, args.sample, args.warmup, args.log_dir)
    except LaunchError as exc:
        print(json.dumps({"ok": False, "error": str(exc)}))
        return 1
    out["ok"] = True
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
