"""`hexlink bench ardupilot`: how fast a real ArduCopter flies hexlink's physics in lockstep, next to ArduCopter on
its own built-in physics and hexlink's own pair, measured in the same run.

Each configuration runs for ``seconds`` of wall clock after a warm-up, disarmed on the ground (the EKF working, the
physics stepping: what a test spends most of its time on is the EKF's wait). The rate is the vehicle's own clock
(``time_boot_ms`` of the telemetry a ground station reads, UDP 14550 + 10 N) over the wall clock; the CPU share of
each process from /proc. Rows:

- ArduCopter on its own physics: ``arducopter --model hexa`` (SITL's internal hexacopter, physics in-process,
  SIM_RATE_HZ 1200 as ArduPilot ships it, and 800 as here), at ``--speedup`` 20, 50 and as fast as it goes;
- ArduCopter on hexlink: ``hexlink sitl --firmware ardupilot`` (two processes in lockstep on the JSON link, 800 Hz
  physics frames), at 20, 50 and as fast as it goes, and that again with the logs on;
- hexlink's pair: ``hexlink sitl`` at speed-up 0 (400 Hz controller, 800 Hz physics, MAVLink in lockstep);
- with a PX4 binary (``px4_bin``): PX4 on hexlink's physics, ``hexlink sitl --firmware px4`` (PX4's TCP simulator
  link in lockstep, one step per IMU sample), its clock read on PX4's MAVSDK port (14540 + N).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil

from hexlink.link.endpoints import Instance
from hexlink.sitl.ardupilot import FAST_SPEEDUP, ArduCopterChild, arducopter_command, parm_files
from hexlink.sitl.launcher import make_pair
from hexlink.sitl.options import PairOptions
from hexlink.sitl.px4 import gcs_urls

BENCH_INSTANCE = 75
WARMUP_S = 2.0


def _cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _clock_rate(instance: int, pids: dict[str, int], seconds: float, ask_streams: bool,
                warmup_s: float = WARMUP_S, url: str | None = None) -> dict:
    """The vehicle's simulated seconds per wall second over ``seconds``, and each process's CPU share (its telemetry
    on ``url``, by default the UDP GCS port 14550 + 10 N)."""
    url = url or f"udpin:127.0.0.1:{Instance(instance).port(14550)}"
    conn = mavutil.mavlink_connection(url, source_system=252)
    try:
        hb = conn.wait_heartbeat(timeout=30)
        if hb is None:
            raise RuntimeError("no heartbeat from the vehicle")
        if ask_streams:
            conn.mav.request_data_stream_send(hb.get_srcSystem(), 1, mavutil.mavlink.MAV_DATA_STREAM_POSITION, 2, 1)

        def sample() -> tuple[float, float]:
            end = time.monotonic() + 10.0
            while time.monotonic() < end:
                m = conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.5)
                if m is not None:
                    return time.monotonic(), m.time_boot_ms / 1000.0
            raise RuntimeError("no GLOBAL_POSITION_INT from the vehicle")

        end_warm = time.monotonic() + warmup_s
        while time.monotonic() < end_warm:
            conn.recv_match(blocking=True, timeout=0.2)
        w0, s0 = sample()
        cpu0 = {k: _cpu_s(p) for k, p in pids.items()}
        time.sleep(seconds)
        conn.recv_match(blocking=False)
        while conn.recv_match(blocking=False) is not None:      # the backlog: the newest sample is what counts
            pass
        w1, s1 = sample()
        cpu1 = {k: _cpu_s(p) for k, p in pids.items()}
    finally:
        conn.close()
    return {"x_real_time": (s1 - s0) / (w1 - w0), "sim_s": s1 - s0, "wall_s": w1 - w0,
            "cpu": {k: (cpu1[k] - cpu0[k]) / (w1 - w0) for k in pids}}


def own_physics(binary: str, speedup: float, sim_rate_hz: int | None, seconds: float, instance: int,
                warmup_s: float = WARMUP_S) -> dict:
    """ArduCopter alone, its SITL's own hexacopter (``--model hexa``)."""
    run_dir = tempfile.mkdtemp(prefix="hexlink-bench-arducopter-")
    rate = Path(run_dir) / "rate.parm"
    rate.write_text(f"SIM_RATE_HZ {sim_rate_hz or 1200}\n")     # None: ArduPilot's own default, over the shipped 800
    defaults = [str(p) for p in parm_files()] + [str(rate)]
    args = ["--model", "hexa", "--speedup", f"{speedup or FAST_SPEEDUP:g}", "-I", str(instance), "--wipe",
            "--defaults", ",".join(defaults), "--serial0", "tcp:0", "--serial1",
            f"udpclient:127.0.0.1:{Instance(instance).port(14550)}"]
    child = ArduCopterChild("fc", arducopter_command(binary, run_dir, args), echo=False)
    try:
        return _clock_rate(instance, {"arducopter": child.proc.pid}, seconds, True, warmup_s)
    finally:
        child.stop()
        child.join(5.0)
        shutil.rmtree(run_dir, ignore_errors=True)


PAIR_FC = {"hexlink": "fc", "ardupilot": "arducopter", "px4": "px4"}      # the flight software's column


def _pair_rate(opts: PairOptions, seconds: float, warmup_s: float) -> dict:
    """``_clock_rate`` of a pair (hexlink's own, ArduCopter or PX4 on hexlink's physics), started and stopped here.
    ArduCopter streams on request; PX4 streams to its MAVSDK port unasked."""
    pair = make_pair(opts)
    pair.start()
    try:
        pids = {"sim": pair.children["sim"].proc.pid, PAIR_FC[opts.firmware]: pair.children["fc"].proc.pid}
        url = gcs_urls(opts.instance)["mavsdk"] if opts.firmware == "px4" else None
        return _clock_rate(opts.instance, pids, seconds, opts.firmware == "ardupilot", warmup_s, url)
    finally:
        pair.stop()


def on_hexlink(binary: str, speedup: float, seconds: float, instance: int, logs: bool = False,
               warmup_s: float = WARMUP_S) -> dict:
    tmp = tempfile.mkdtemp(prefix="hexlink-bench-logs-") if logs else None
    try:
        return _pair_rate(PairOptions.of(instance=instance, firmware="ardupilot", ardupilot_bin=binary,
                                         speedup=speedup, quiet=True, log_dir=tmp), seconds, warmup_s)
    finally:
        if tmp:
            shutil.rmtree(tmp, ignore_errors=True)


def hexlink_pair(seconds: float, instance: int, warmup_s: float = WARMUP_S) -> dict:
    return _pair_rate(PairOptions.of(instance=instance, speedup=0.0, quiet=True), seconds, warmup_s)


def px4_on_hexlink(px4_bin: str, seconds: float, instance: int, warmup_s: float = WARMUP_S) -> dict:
    return _pair_rate(PairOptions.of(instance=instance, firmware="px4", px4_bin=px4_bin, speedup=0.0, quiet=True),
                      seconds, warmup_s)


PX4_ROW = "PX4 on hexlink's physics (TCP lockstep, one step per IMU sample)"


OWN = ((20.0, None), (50.0, None), (50.0, 800), (0.0, 800))   # (speedup (0: max), SIM_RATE_HZ or None: 1200)
ON_HEXLINK = (20.0, 50.0, 0.0)                                # speedups (0: as fast as the lockstep goes)


def measure(binary: str | None, seconds: float = 5.0, instance: int = BENCH_INSTANCE, own=OWN, on=ON_HEXLINK,
            logs: bool = True, pair: bool = True, warmup_s: float = WARMUP_S, px4_bin: str | None = None) -> list[dict]:
    """One row per configuration, one after the other on the same instance (so they do not compete); PX4's row
    last, if ``px4_bin`` is given."""
    rows = []
    for speedup, rate in own:
        rows.append({"what": f"ArduCopter on its own physics (--model hexa, SIM_RATE_HZ {rate or 1200})",
                     "speedup": speedup, **own_physics(binary, speedup, rate, seconds, instance, warmup_s)})
    for speedup in on:
        rows.append({"what": "ArduCopter on hexlink (JSON lockstep, SIM_RATE_HZ 800)", "speedup": speedup,
                     **on_hexlink(binary, speedup, seconds, instance, warmup_s=warmup_s)})
    if on and logs:
        rows.append({"what": "ArduCopter on hexlink, with --log-dir (state log, GCS tap)", "speedup": on[-1],
                     **on_hexlink(binary, on[-1], seconds, instance, logs=True, warmup_s=warmup_s)})
    if pair:
        rows.append({"what": "hexlink's pair (MAVLink lockstep, 400 Hz control, 800 Hz physics)", "speedup": 0.0,
                     **hexlink_pair(seconds, instance, warmup_s)})
    if px4_bin:
        rows.append({"what": PX4_ROW, "speedup": 0.0, **px4_on_hexlink(px4_bin, seconds, instance, warmup_s)})
    return rows


def format_rows(rows: list[dict], seconds: float) -> str:
    lines = [f"ArduCopter SITL rates, disarmed on the ground with the EKF running, {seconds:g} s of wall clock each "
             f"(the vehicle's clock over the wall clock; CPU as a share of one core)",
             f"{'configuration':<68}{'speedup':>9}{'x real time':>13}  CPU"]
    for r in rows:
        asked = "max" if r["speedup"] == 0 else f"{r['speedup']:g}"
        cpu = ", ".join(f"{k} {100 * v:.0f}%" for k, v in r["cpu"].items())
        lines.append(f"{r['what']:<68}{asked:>9}{r['x_real_time']:>13.1f}  {cpu}")
    return "\n".join(lines)


def bench_ardupilot(binary: str, seconds: float = 5.0, instance: int = BENCH_INSTANCE,
                    px4_bin: str | None = None) -> str:
    return format_rows(measure(binary, seconds, instance, px4_bin=px4_bin), seconds)
