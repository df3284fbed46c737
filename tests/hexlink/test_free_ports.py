"""``--instance auto``: every port an instance uses, the claims that keep racing launchers apart, the retry when
a port is taken between the probe and the bind, and two real ``hexlink sitl --instance auto`` started at once.

Instances: chosen from 230 up (shared with the sitl fixture's choices, which the claims keep apart); none fixed.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

import hexlink.sitl.processes as processes
from hexlink.cli import build_parser
from hexlink.link.endpoints import (
    GCS_TAP_PORT,
    MAX_INSTANCE,
    Instance,
    InstanceClaim,
    PairLock,
    claim_free_instance,
)
from hexlink.sitl.launcher import make_pair
from hexlink.sitl.options import PairOptions
from hexlink.sitl.pair import Pair
from hexlink.sitl.processes import LaunchError
from tests.conftest import readline_within

ROOT = Path(__file__).resolve().parents[2]
START = 230
# a holder that chooses its instance itself (so a concurrent test cannot take it between a probe and the hold), as
# a chooser (argv "claim") or a launcher with its pair lock (argv "pair") holds it, until its stdin closes
HOLD = ("import sys\nfrom hexlink.link.endpoints import claim_free_instance\n"
        "c = claim_free_instance(int(sys.argv[1]), running=sys.argv[2] == 'pair')\n"
        "print(c.number, flush=True)\nsys.stdin.read()\n")


def _ports_in(argv: list[str]) -> set[int]:
    return {int(p) for a in argv for p in re.findall(r"127\.0\.0\.1:(\d+)", a)}


def test_the_probed_ports_cover_every_port_the_launcher_gives_its_processes():
    n = 225
    opts = PairOptions.of(instance=n, faults="loss=0.1", gcs_faults="loss=0.1", log_dir="/nonexistent")
    inst = Instance(n)
    used = _ports_in(opts.sim_argv() + opts.fc_argv() + opts.relay_argv("relay") + opts.relay_argv("gcs_relay"))
    used |= {inst.fc_sim_addr[1], inst.sim_addr[1], inst.gcs_udp_addr[1], inst.gcs_tcp_addr[1]}
    ports = inst.ports()
    assert used and used <= set(ports["udp"]) | set(ports["tcp"])
    assert inst.gcs_tcp_addr[1] in ports["tcp"] and inst.gcs_udp_addr[1] in ports["udp"]
    assert inst.port(GCS_TAP_PORT) in ports["udp"]          # the ArduCopter pair's GCS tap is probed too


def test_instance_auto_is_an_option_value_and_a_process_alone_refuses_it():
    parser = build_parser()
    assert PairOptions.from_args(parser.parse_args(["sitl", "--instance", "auto"])).instance is None
    assert PairOptions.from_args(parser.parse_args(["sitl", "--instance", "7"])).instance == 7
    assert PairOptions.of(instance="auto").instance is None and PairOptions.of(instance="auto").fc.instance is None
    with pytest.raises(SystemExit):
        parser.parse_args(["sitl", "--instance", "somewhere"])
    with pytest.raises(ValueError, match="auto"):
        PairOptions.of(instance="auto").sim_argv()              # never a command line with no instance
    r = subprocess.run([sys.executable, "-m", "hexlink", "fc", "--instance", "auto"], capture_output=True, text=True,
                       cwd=ROOT, timeout=60)
    assert r.returncode == 2 and "--instance auto is for hexlink sitl" in r.stderr, r.stderr


def test_claims_in_one_process_differ_and_a_released_one_is_free_again():
    a = claim_free_instance(START)
    b = claim_free_instance(START)
    try:
        assert a.number != b.number and a.held and b.held
        assert InstanceClaim.take(a.number) is None
        a.release()
        again = InstanceClaim.take(a.number)
        assert again is not None
        again.release()
    finally:
        a.release()
        b.release()


def test_racing_choosers_get_distinct_instances():
    barrier = threading.Barrier(8)
    claims: list[InstanceClaim] = []
    lock = threading.Lock()

    def choose():
        barrier.wait(10)
        c = claim_free_instance(START)
        with lock:
            claims.append(c)

    threads = [threading.Thread(target=choose) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    try:
        numbers = [c.number for c in claims]
        assert len(numbers) == 8 and len(set(numbers)) == 8, numbers
    finally:
        for c in claims:
            c.release()


def _holder(kind: str = "claim") -> tuple[subprocess.Popen, int]:
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(START), kind], stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True, cwd=ROOT)
    return p, int(readline_within(p, 30))


def test_an_instance_another_process_holds_is_skipped_until_that_process_dies():
    holder, n = _holder()
    try:
        c = claim_free_instance(n)
        assert c.number != n
        c.release()
        assert InstanceClaim.take(n) is None
        holder.send_signal(signal.SIGKILL)               # no clean-up at all: the kernel drops the lock
        holder.wait(10)
        after = InstanceClaim.take(n)
        assert after is not None
        after.release()
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait(10)


@pytest.mark.parametrize("kind", ["udp-reuseaddr", "udp", "tcp-listen"])
def test_a_port_in_use_makes_its_instance_busy(kind):
    probe = claim_free_instance(START)
    n = probe.number
    probe.release()
    inst = Instance(n)
    if kind == "udp-reuseaddr":          # a ground station on the instance's port, as pymavlink's udpin binds
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        port = inst.gcs_udp_addr[1]
    elif kind == "udp":                  # something on the fault relay's port
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        port = inst.port(9004)
    else:                                # a server on the ground stations' TCP port
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        port = inst.gcs_tcp_addr[1]
    with s:
        s.bind(("127.0.0.1", port))
        if kind == "tcp-listen":
            s.listen(1)
        assert f"{'tcp' if kind.startswith('tcp') else 'udp'} {port}" in inst.busy_ports()
        c = claim_free_instance(n)
        try:
            assert c.number != n and not Instance(c.number).busy_ports()
        finally:
            c.release()


def test_none_free_is_a_clear_error():
    holders = [InstanceClaim.take(MAX_INSTANCE)]
    try:
        if holders[0] is None:
            pytest.skip("the last instance is in use")
        with pytest.raises(RuntimeError, match=f"no free instance in {MAX_INSTANCE}..{MAX_INSTANCE}"):
            claim_free_instance(MAX_INSTANCE)
        with pytest.raises(ValueError):
            claim_free_instance(10, 5)
    finally:
        for h in holders:
            if h:
                h.release()


def test_a_pair_claims_its_instance_until_it_stops():
    auto = make_pair(PairOptions.of(instance="auto"), instance_start=START)
    try:
        n = auto.opts.instance
        assert isinstance(n, int) and n >= START and auto.opts.sim.instance == auto.opts.fc.instance == n
        assert InstanceClaim.take(n) is None and PairLock.take(n) is None
        with pytest.raises(LaunchError, match=f"instance {n} is in use by another hexlink pair "
                                              f"\\(its launcher is pid {os.getpid()}\\)"):
            make_pair(PairOptions.of(instance=n))                # a second pair on it, on a fixed --instance
    finally:
        auto.stop()
    assert not auto.claim.held and not auto.claim.pair_lock.held
    again = make_pair(PairOptions.of(instance=n))
    assert again.claim.held and again.pair_lock.held
    again.stop()


def test_a_fixed_instance_claimed_by_the_process_that_starts_it_is_handed_over(free_instance):
    """A test's ``free_instance`` claims N and starts the pair on ``--instance N`` itself: the pair runs, takes
    N's pair lock (so a second pair on N is refused) and leaves the claim to its holder."""
    n = free_instance()
    first = make_pair(PairOptions.of(instance=n))
    try:
        assert first.claim is None and first.pair_lock.held
        with pytest.raises(LaunchError, match=f"instance {n} is in use by another hexlink pair"):
            make_pair(PairOptions.of(instance=n))
        other = claim_free_instance(n)
        assert other.number != n                                # choosers skip it too
        other.release()
    finally:
        first.stop()
    second = make_pair(PairOptions.of(instance=n))
    second.stop()


# a launcher's locks, as `--instance auto` holds them while its pair runs
def test_a_chooser_skips_an_instance_running_a_pair_it_does_not_claim():
    c = claim_free_instance(START)
    n = c.number
    running = PairLock.take(n)
    c.release()                                 # only the pair lock is left, as a pair handed its claim over holds
    try:
        assert running is not None
        other = claim_free_instance(n)
        assert other.number != n
        other.release()
    finally:
        running.release()


def test_a_running_pair_on_a_fixed_instance_refuses_another_launcher_by_name():
    """The real command: a second ``hexlink sitl --instance N`` while a pair (here its locks' holder, another
    process) runs on N exits 1 at once, saying so, before it binds a port."""
    holder, n = _holder("pair")
    try:
        r = subprocess.run([sys.executable, "-m", "hexlink", "sitl", "--instance", str(n), "--quiet"],
                           capture_output=True, text=True, cwd=ROOT, timeout=60)
        assert r.returncode == 1, r.stdout + r.stderr
        assert f"hexlink sitl: instance {n} is in use by another hexlink pair (its launcher is pid {holder.pid})" \
            in r.stderr, r.stderr
        assert "Traceback" not in r.stderr and "ready" not in r.stdout
    finally:
        holder.kill()
        holder.wait(10)


def test_a_bad_start_for_the_search_is_a_launch_error(monkeypatch):
    monkeypatch.setenv("HEXLINK_INSTANCE_START", "300")
    with pytest.raises(LaunchError, match="HEXLINK_INSTANCE_START"):
        make_pair(PairOptions.of(instance="auto"))


def test_a_port_taken_between_the_probe_and_the_bind_moves_the_pair_on(monkeypatch, tmp_path):
    """The residual race, forced: the chooser hands out an instance whose simulator port a stranger holds (as if
    bound just after the probe); the simulator cannot bind, and the launcher starts on the next free instance."""
    probe = claim_free_instance(START)
    n = probe.number
    probe.release()
    real = processes.claim_free_instance
    calls = []

    def chooser(start, stop, running=False):
        calls.append(start)
        if len(calls) == 1:
            c = InstanceClaim.take(n)
            if c is not None:
                return c
        return real(start, stop, running=running)

    monkeypatch.setattr(processes, "claim_free_instance", chooser)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
        stranger.bind(Instance(n).sim_addr)
        pair = Pair(PairOptions.of(instance=None, speedup=0, quiet=True, log_dir=str(tmp_path)), instance_start=n)
        try:
            assert pair.opts.instance == n
            pair.start()
            assert pair.opts.instance > n and len(calls) == 2 and calls[1] == n + 1
            assert pair.poll_dead() is None
        finally:
            pair.stop()


def _ready(proc: subprocess.Popen, timeout_s: float) -> str:
    got: list[str] = []
    done = threading.Event()

    def read():
        for line in proc.stdout:
            got.append(line)
            if "ready" in line:
                break
        done.set()

    threading.Thread(target=read, daemon=True).start()
    done.wait(timeout_s)
    return "".join(got)


def test_two_launchers_started_at_once_get_different_instances(tmp_path):
    env = dict(os.environ, HEXLINK_INSTANCE_START=str(START))
    argv = [sys.executable, "-m", "hexlink", "sitl", "--instance", "auto", "--quiet", "--speedup", "1"]
    procs = [subprocess.Popen(argv + ["--log-dir", str(tmp_path / f"l{i}")], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env) for i in range(2)]
    try:
        lines = [_ready(p, 90) for p in procs]
        found = []
        for text in lines:
            m = re.search(r"ready: instance (\d+) \(system (\d+)\); sim 127\.0\.0\.1:(\d+) <-> fc 127\.0\.0\.1:(\d+); "
                          r"GCS udp 127\.0\.0\.1:(\d+), tcp 127\.0\.0\.1:(\d+)", text)
            assert m, text
            n, system, sim, fc, udp, tcp = map(int, m.groups())
            assert n >= START and system == n + 1
            assert (sim, fc, udp, tcp) == (9003 + 10 * n, 9002 + 10 * n, 14550 + 10 * n, 5760 + 10 * n)
            found.append(n)
        assert found[0] != found[1]
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)
    assert [p.returncode for p in procs] == [0, 0], [p.stderr.read() for p in procs]
