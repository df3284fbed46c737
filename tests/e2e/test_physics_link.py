"""A third physics link is one module and one registry line: this file is the module (``ToyTcpLink``, a toy
lockstep protocol on TCP: the simulator listens, the peer connects, one text line each way per tick), and each test
adds the line to ``sim.links.LINKS`` in a real ``python -m sim`` process. The serve loop then gives the toy link what
every link gets: the vehicle from the options (``--set``), the state log, the ready/linked/done lines, the
summary, the duration, the peer's silence rules and the exit codes. No instance ports: the toy binds port 0."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hexlink.link.config import apply_overrides
from hexlink.link.endpoints import format_addr, parse_addr
from hexlink.link.logs import StateLog, load_states
from hexlink.link.rates import load_rates
from sim.params import load_vehicle
from sim.serve import Session, SummaryParts, tick_rates
from sim.simulator import Simulator

ROOT = Path(__file__).resolve().parents[2]
IDLE_S = 0.2
PWM = 1700
MASS = "body.mass_kg=2.5"
REGISTER = ("import sys, sim.links as links; from tests.e2e.test_physics_link import ToyTcpLink; "
            "links.LINKS['toy-tcp'] = ToyTcpLink; from sim.process import main; sys.exit(main())")


class ToyTcpLink:
    """Per tick the simulator sends ``"<tick> <z>\\n"``; the peer answers ``"<tick> <pwm>\\n"``, one PWM for all six
    motors; that answer applied, the physics steps one tick. A peer that hangs up may connect again."""

    flush_every = 1

    def __init__(self, session: Session):
        self.session, opts = session, session.opts
        rates = tick_rates(opts)
        self.rate, self.substeps, self.tick_s = rates.controller_hz, rates.physics_substeps, 1.0 / rates.controller_hz
        self.sim = session.vehicle.simulator(rates.physics_dt)
        self.server = socket.create_server(parse_addr(opts.bind) if opts.bind else ("127.0.0.1", 0))
        self.server.settimeout(IDLE_S)
        self.local = self.server.getsockname()
        self.conn: socket.socket | None = None
        self.peer: tuple[str, int] | None = None
        self.buf = b""
        self.states = StateLog(session.state_log_path) if session.state_log_path else None
        if self.states:
            self.states.append(self.sim.t, self.sim.euler_state())
        self.ticks = 0
        self.total = None if opts.duration is None else int(round(opts.duration * self.rate))
        self.counts = {"lines_in": 0, "stale_lines": 0, "connections": 0}

    def ready(self) -> str:
        return f"{format_addr(self.local)}, toy TCP link, plant {self.session.opts.plant}"

    def start(self) -> None:
        pass

    def finished(self) -> bool:
        return self.total is not None and self.ticks >= self.total

    def linked(self, after_s: float) -> str:
        return f"toy peer connected from {format_addr(self.peer)} after {after_s:.2f} s"

    def never_heard(self, timeout_s: float) -> str:
        return f"no toy peer on {format_addr(self.local)} within {timeout_s:g} s"

    def fell_silent(self, silent_s: float) -> str:
        return f"the toy peer has not answered for {silent_s:.1f} s"

    def done(self) -> str:
        return f"{self.counts['lines_in']} lines in"

    def step(self) -> bool:
        if self.conn is None:
            try:
                self.conn, self.peer = self.server.accept()
            except TimeoutError:
                return False
            self.conn.settimeout(IDLE_S)
            self.counts["connections"] += 1
        self.conn.sendall(f"{self.ticks} {self.sim.t!r}\n".encode())
        while True:
            line = self._line()
            if line is None:
                return False
            self.counts["lines_in"] += 1
            tick, pwm = map(int, line.split())
            if tick == self.ticks:
                break
            self.counts["stale_lines"] += 1
        self.session.heard(time.monotonic())
        sim, states = self.sim, self.states
        sim.set_pwm([pwm] * 6)
        for _ in range(self.substeps):
            sim.advance(1)
            if states:
                states.append(sim.t, sim.euler_state())
        sim.discharge(self.tick_s)
        self.ticks += 1
        return True

    def _line(self) -> bytes | None:
        while b"\n" not in self.buf:
            try:
                chunk = self.conn.recv(4096)
            except TimeoutError:
                return None
            if not chunk:                                     # hung up: listen for the next peer
                self.conn.close()
                self.conn, self.buf = None, b""
                return None
            self.buf += chunk
        line, _, self.buf = self.buf.partition(b"\n")
        return line

    def summary(self, wall_s: float) -> SummaryParts:
        return SummaryParts({"protocol": "toy-tcp", "clock": "lockstep", "sim_link": {"bind": format_addr(self.local)}},
                            dict(self.counts), {})

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self.states:
            self.states.close()
        if self.conn is not None:
            self.conn.close()
        self.server.close()



# --- the tests ---------------------------------------------------------------------------------------------------

def _start(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", REGISTER, "--protocol", "toy-tcp", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


class Output:
    """The process's output lines, read on a thread, waited for with a bound."""

    def __init__(self, proc: subprocess.Popen):
        self.lines: list[str] = []
        self._new = threading.Condition()
        threading.Thread(target=self._read, args=(proc,), daemon=True).start()

    def _read(self, proc: subprocess.Popen) -> None:
        for line in proc.stdout:
            with self._new:
                self.lines.append(line.rstrip("\n"))
                self._new.notify_all()

    def wait_for(self, pattern: str, timeout: float = 30.0) -> re.Match:
        end = time.monotonic() + timeout
        with self._new:
            while True:
                for line in self.lines:
                    if m := re.search(pattern, line):
                        return m
                left = end - time.monotonic()
                assert left > 0, f"no line matching {pattern!r} in {self.lines}"
                self._new.wait(left)


def _peer(port: int, answers: int) -> socket.socket:
    """Connect and answer the first ``answers`` frames with PWM; then stay connected, silent."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    reader = sock.makefile("rb")
    for _ in range(answers):
        line = reader.readline()
        if not line:
            break
        tick = int(line.split()[0])
        sock.sendall(f"{tick} {PWM}\n".encode())
    return sock


def _reference(ticks: int) -> np.ndarray:
    """The same flight in-process: the vehicle with --set, rates.toml's rates, PWM held, each physics step."""
    rates = load_rates()
    sim = Simulator(apply_overrides(load_vehicle(None), [MASS], "vehicle"), "rigid_body", rates.physics_dt)
    rows = [(sim.t, *sim.euler_state())]
    for _ in range(ticks):
        sim.set_pwm([PWM] * 6)
        for _ in range(rates.physics_substeps):
            sim.advance(1)
            rows.append((sim.t, *sim.euler_state()))
        sim.discharge(1.0 / rates.controller_hz)
    return np.array(rows)


def test_the_registry_line_puts_the_toy_link_on_the_command_line():
    out = subprocess.run([sys.executable, "-c", REGISTER, "--help"], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0
    text = " ".join(out.stdout.split())
    assert "{mavlink,ardupilot-json,px4,toy-tcp}" in text


def test_a_toy_link_flies_through_the_serve_loop(tmp_path):
    ticks = 200
    proc = _start("--duration", str(ticks / 400), "--set", MASS, "--log-dir", str(tmp_path), "--link-timeout", "30")
    out = Output(proc)
    try:
        port = int(out.wait_for(r"sim ready: 127\.0\.0\.1:(\d+), toy TCP link, plant rigid_body").group(1))
        peer = _peer(port, ticks)
        assert proc.wait(30) == 0
        peer.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    out.wait_for(r"sim linked: toy peer connected from 127\.0\.0\.1:\d+ after \d+\.\d\d s")
    out.wait_for(rf"sim done: {ticks} ticks, 0\.500 s simulated in \d+\.\d\d s, {ticks} lines in \(duration reached\)")
    s = json.loads((tmp_path / "sim_summary.json").read_text())
    assert list(s)[:4] == ["process", "protocol", "clock", "sim_link"]
    assert (s["process"], s["protocol"], s["ticks"], s["exit"]) == ("sim", "toy-tcp", ticks, "duration reached")
    assert s["sim_time_s"] == pytest.approx(0.5) and (s["lines_in"], s["connections"]) == (ticks, 1)
    assert s["state_log"] == {"file": "sim_states.f64", "rows": 2 * ticks + 1}
    np.testing.assert_array_equal(load_states(tmp_path / "sim_states.f64"), _reference(ticks))


def test_a_toy_peer_that_falls_silent_ends_the_process_with_code_3(tmp_path):
    proc = _start("--set", MASS, "--log-dir", str(tmp_path), "--peer-timeout", "0.5", "--link-timeout", "30")
    out = Output(proc)
    try:
        port = int(out.wait_for(r"sim ready: 127\.0\.0\.1:(\d+)").group(1))
        peer = _peer(port, 20)
        assert proc.wait(30) == 3
        peer.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    out.wait_for(r"sim: error: the toy peer has not answered for \d\.\d s \(sim time 0\.050 s\)")
    s = json.loads((tmp_path / "sim_summary.json").read_text())
    assert s["ticks"] == 20 and s["exit"].startswith("error: the toy peer has not answered")


def test_a_toy_peer_that_never_connects_ends_the_process_with_code_3():
    proc = _start("--link-timeout", "0.5")
    out = Output(proc)
    try:
        assert proc.wait(30) == 3
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    out.wait_for(r"no toy peer on 127\.0\.0\.1:\d+ within 0\.5 s")
    out.wait_for(r"sim done: 0 ticks, 0\.000 s simulated in \d+\.\d\d s, 0 lines in \(error: no toy peer")
