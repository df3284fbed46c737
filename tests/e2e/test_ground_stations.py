"""Ground stations side by side: a station listening on the vehicle's UDP port (as MAVProxy or QGroundControl do
on 14550 + 10 N) keeps its telemetry while hexlink's own commands run; a listening URL given by hand on a held
port is refused with the reason; ``--gcs`` adds outputs (as MAVProxy's ``--out`` does for ArduPilot SITL).

Instances: the pairs' from ``start_pair`` (free, claimed); an extra output's port from ``free_instance``."""

from __future__ import annotations

import threading
import time

from pymavlink import mavutil

from hexlink.link.endpoints import Instance
from tests.e2e.conftest import run_cli

HEARTBEAT_GAP_S = 2.5           # the vehicle sends 1 Hz heartbeats: a gap this long means the datagrams went elsewhere


class Listener:
    """A passive ground station bound on a UDP port (pymavlink's udpin, with SO_REUSEADDR as MAVProxy binds):
    the wall-clock times of the vehicle's heartbeats it receives."""

    def __init__(self, port: int, system_id: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
        self.system_id = system_id
        self.times: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if m is not None and m.get_srcSystem() == self.system_id and m.get_srcComponent() == 1:
                self.times.append(time.monotonic())

    def wait_first(self, timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while not self.times and time.monotonic() < end:
            time.sleep(0.05)
        assert self.times, f"no heartbeat within {timeout_s:g} s"

    def largest_gap(self, since: float, until: float) -> float:
        beats = [since] + [t for t in self.times if since < t <= until] + [until]
        return max(b - a for a, b in zip(beats, beats[1:], strict=False))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.conn.close()


def _finish(proc, timeout_s: float) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=timeout_s)
    return proc.returncode, out, err


def test_a_listening_ground_station_keeps_its_telemetry_while_hexlink_commands_run(start_pair):
    n = start_pair(speedup=1.0).opts.instance
    station = Listener(Instance(n).gcs_udp_addr[1], n + 1)
    try:
        station.wait_first(30)
        t0 = time.monotonic()
        rc, out, err = _finish(run_cli(["param", "get", "SMC_Z_LAMBDA", "--instance", str(n)]), 60)
        assert rc == 0 and out.startswith("SMC_Z_LAMBDA "), out + err
        rc, out, err = _finish(run_cli(["watch", "--seconds", "4", "--instance", str(n)]), 60)
        assert rc == 0 and "mode STABILIZE" in out and f"on tcp:127.0.0.1:{5760 + 10 * n}" in out, out + err
        t1 = time.monotonic()
        assert t1 - t0 > 4
        gap = station.largest_gap(t0, t1)
        assert gap < HEARTBEAT_GAP_S, f"the station went {gap:.1f} s without a heartbeat while the commands ran"
    finally:
        station.close()


def test_listening_by_hand_on_a_held_port_is_refused_with_the_reason(start_pair):
    n = start_pair(speedup=1.0).opts.instance
    port = Instance(n).gcs_udp_addr[1]
    station = Listener(port, n + 1)
    try:
        station.wait_first(30)
        rc, out, err = _finish(run_cli(["param", "get", "SMC_Z_LAMBDA", "--connect", f"udpin:127.0.0.1:{port}",
                                        "--timeout", "5"]), 60)
        assert rc == 1 and f"UDP 127.0.0.1:{port} is held by another program" in err, out + err
        assert "would take its telemetry" in err and "Traceback" not in err
    finally:
        station.close()


def test_more_outputs_with_gcs_each_get_the_telemetry(start_pair, free_instance):
    extra = Instance(free_instance()).gcs_udp_addr[1]
    pair = start_pair(speedup=1.0, gcs=(f"udpout:127.0.0.1:{extra}",))
    n = pair.opts.instance
    first, second = Listener(Instance(n).gcs_udp_addr[1], n + 1), Listener(extra, n + 1)
    try:
        first.wait_first(30)
        second.wait_first(30)
        t0 = time.monotonic()
        time.sleep(3.5)
        t1 = time.monotonic()
        assert first.largest_gap(t0, t1) < HEARTBEAT_GAP_S and second.largest_gap(t0, t1) < HEARTBEAT_GAP_S
        assert f"udpout:127.0.0.1:{extra}" in pair.ready_line()
    finally:
        first.close()
        second.close()


def test_watch_names_the_failing_pre_arm_check(process, free_instance):
    """The flight controller alone (no simulator): its pre-arm checks fail, and ``hexlink watch`` says which, as
    it learns it from the vehicle (RUN_PREARM_CHECKS, answered with "PreArm: ..." texts)."""
    n = free_instance()
    fc = process("fc", "--instance", str(n), "--quiet")
    assert fc.wait_for("ready", 30)
    rc, out, err = _finish(run_cli(["watch", "--seconds", "3", "--instance", str(n)]), 60)
    assert rc == 0, err
    status = [line for line in out.splitlines() if line.startswith("mode ")]
    assert status and status[-1].endswith("pre-arm FAIL: no sensor frames from the simulator"), out
