"""Hostile traffic against the real pair: junk on every port changes nothing, in lockstep not a bit.

A sprayer process (``python -m hexlink.testing.junk``) sends random bytes, truncated, bit-flipped and spliced
copies of real frames, frames of other system ids, own-system frames with NaN/inf/absurd fields, absurd motor
answers, MAVLink 1 and unknown message ids, and believable frames and motor answers of the pair's own system, of
another system and of another component, to both sim-link ports, a UDP ground-station port and the TCP server,
while the pair flies. It also forges datagrams from each process's own peer (a raw socket): what the receiver
must refuse even from its peer, and, timed by the vehicle's telemetry, stale, future and duplicated answers and
another system's answers to the frame the simulator is waiting for. With signing on it adds valid commands and
parameter writes, unsigned or signed with another key. Instances: free ones, chosen by the fixtures; every wait
bounded.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hexlink.link.endpoints import GCS_RELAY_PORT, SIM_RELAY_PORT, Instance, format_addr
from hexlink.sitl.launcher import fly
from hexlink.sitl.options import PairOptions
from hexlink.testing.pytest_plugin import _instance_start
from hexlink.testing.resources import rss_kib
from tests.e2e.conftest import gcs_tcp

ROOT = Path(__file__).resolve().parents[2]
PASS = "hostile-test-passphrase"
# Resends before a frame counts as dropped: a dropped frame changes the trajectory, and the junk loads the machine.
# 100 resends at the answer timeout (20 ms behind the relay, 100 ms without) ride out a 2 s stall of either process.
RETRIES = 100
FLIGHT = dict(reference="0:z=5; 3:z=3,yaw=45deg", duration=6.0, noise=True, seed=5, retries=RETRIES)


def _sprayer(instance: int, rate: float, seconds: float, udp_gcs: int | None = None, spoof=(),
             spoof_rate: float = 0.0, commands: bool = False) -> subprocess.Popen:
    inst = Instance(instance)
    ports = [inst.fc_sim_addr[1], inst.sim_addr[1]] + ([udp_gcs] if udp_gcs else [])
    args = [sys.executable, "-m", "hexlink.testing.junk", "--rate", str(rate), "--seconds", str(seconds),
            "--system", str(inst.system_id), "--seed", str(instance)]
    for p in ports:
        args += ["--target", f"127.0.0.1:{p}"]
    args += ["--tcp", gcs_tcp(instance).removeprefix("tcp:")]
    for src, dst in spoof:
        args += ["--spoof", f"{format_addr(src)}>{format_addr(dst)}"]
    if spoof:
        # the vehicle's default UDP ground-station link sends its telemetry here: the sprayer's clock
        args += ["--spoof-rate", str(spoof_rate), "--clock-from", format_addr(inst.gcs_udp_addr)]
    if commands:
        args.append("--commands")
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _sprayed(proc: subprocess.Popen, timeout: float = 60.0) -> dict:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def _await_sigterm_handler(proc: subprocess.Popen, timeout: float = 30.0) -> None:
    """Until ``proc`` catches SIGTERM (its handler is installed once its imports are done) or has ended."""
    end = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < end:
        try:
            status = Path(f"/proc/{proc.pid}/status").read_text()
        except OSError:
            return
        caught = next((int(line.split()[1], 16) for line in status.splitlines() if line.startswith("SigCgt:")), 0)
        if caught & (1 << (signal.SIGTERM - 1)):
            return
        time.sleep(0.05)


def _blob(flight) -> bytes:
    return (flight.log_dir / "sim_states.f64").read_bytes()


@pytest.fixture(scope="module")
def clean(tmp_path_factory, request):
    """The flight without junk or faults, as fast as possible (lockstep: the same bits as at any speed-up)."""
    opts = PairOptions.of(instance=None, speedup=0.0, log_dir=str(tmp_path_factory.mktemp("clean")), **FLIGHT)
    flight = fly(opts, timeout_s=120, instance_start=_instance_start(request.config))
    assert flight.summary["sim"]["dropped_frames"] == 0
    return flight


def _fly_under(pair, sprayer) -> tuple:
    sim = pair.children["sim"]
    sim.proc.wait(timeout=90)
    # The flight is over: the junk stops with it. A controller whose simulator has been silent for 2 s takes the
    # next sender of a valid frame for a new simulator (docs/sitl.md), as it should, which junk outlasting a slow
    # flight on a loaded machine would otherwise count as resets.
    _await_sigterm_handler(sprayer)          # on a loaded machine a short flight can end before it has started
    sprayer.send_signal(signal.SIGTERM)
    sent = _sprayed(sprayer)
    dead = pair.poll_dead()
    assert dead is None or dead.key == "sim" and dead.proc.returncode == 0, dead and dead.describe_exit()
    pair.stop()
    return pair.flight(), sent


@pytest.mark.slow
def test_junk_on_every_port_leaves_a_lockstep_flight_bit_identical(clean, start_pair, free_instance):
    """The same 6 s lockstep flight, once in peace and once under a few thousand junk datagrams a second on
    the two sim-link ports, a udpin ground-station port and the TCP server, and a thousand a second forged from
    each process's peer: the state logs are equal byte for byte, nothing crashed, and the junk is counted as
    rejected, not taken for frames."""
    n = free_instance()
    inst = Instance(n)
    udp_gcs = inst.port(GCS_RELAY_PORT)          # the instance's, free: its ground-station link has no relay here
    pair = start_pair(instance=n, speedup=1.0, gcs=(f"udpin:127.0.0.1:{udp_gcs}",), **FLIGHT)
    sprayer = _sprayer(n, rate=3000, seconds=6.5, udp_gcs=udp_gcs, spoof_rate=1000,
                       spoof=[(inst.sim_addr, inst.fc_sim_addr), (inst.fc_sim_addr, inst.sim_addr)])
    junk, sent = _fly_under(pair, sprayer)
    assert junk.summary["sim"]["exit"] == "duration reached"
    assert _blob(junk) == _blob(clean)                              # not a bit changed
    fc, simsum = junk.summary["fc"], junk.summary["sim"]
    # a flood while the flight lasted (3,000 and 1,000 a second, stopped with it; fewer on a loaded machine)
    assert sent["datagrams"] > 5_000 and sent["spoof_errors"] == 0 and sent["spoofed"] > 2_000
    assert all(sent["kinds"][k] > 0 for k in sent["kinds"] if k not in ("unsigned_command", "wrongly_signed_command"))
    assert sent["clock_readings"] > 20                              # timed answers were sent: the clock ran
    assert fc["foreign_datagrams"] > 2_000 and simsum["foreign_datagrams"] > 2_000
    assert fc["foreign_messages"] > 500 and fc["rejected_frames"] > 50       # forged from the simulator's address
    assert simsum["foreign_messages"] > 500                                  # forged from the controller's address
    assert fc["resets"] == 0 and fc["gaps"] == 0 and fc["sim_peer_changes"] == 0 and fc["late_frames"] == 0
    assert fc["ticks"] == clean.summary["fc"]["ticks"] and simsum["dropped_frames"] == 0
    gcs = fc["gcs_links"][f"udpin:127.0.0.1:{udp_gcs}"]
    assert gcs["received"]["rejected"] > 100                          # parsed, counted, dropped
    assert fc["gcs_counts"]["commands"] > 0 and fc["gcs_counts"]["refused"] + fc["gcs_counts"]["unsupported"] > 0
    print(f"junk: {sent['datagrams']:,} datagrams and {sent['spoofed']:,} forged in {sent['seconds']:.1f} s; state "
          f"logs identical; dropped unread fc {fc['foreign_datagrams']:,}, sim {simsum['foreign_datagrams']:,}; "
          f"foreign messages fc {fc['foreign_messages']:,}, sim {simsum['foreign_messages']:,}; late/future "
          f"answers {simsum['late_answers']:,}/{simsum['future_answers']:,}; GCS rejected "
          f"{gcs['received']['rejected']:,}, commands refused {fc['gcs_counts']['refused']:,}")


@pytest.mark.slow
def test_junk_through_delay_and_duplication_on_a_signed_vehicle_leaves_the_flight_bit_identical(clean, start_pair,
                                                                                                  free_instance):
    """The same flight through the relay with 2 ms delay and 20% duplicated datagrams each way, on a vehicle with
    signing on, under junk with valid unsigned and wrongly signed commands on every port and junk forged from each
    process's peer (to the controller through the relay, as the simulator): the state log is the clean flight's,
    byte for byte, and not one command or parameter write was obeyed."""
    n = free_instance()
    inst = Instance(n)
    udp_gcs, relay = inst.port(GCS_RELAY_PORT), ("127.0.0.1", inst.port(SIM_RELAY_PORT))
    pair = start_pair(instance=n, speedup=1.0, faults="delay=2ms,dup=0.2,seed=3", signing_passphrase=PASS,
                      gcs=(f"udpin:127.0.0.1:{udp_gcs}",), **FLIGHT)
    sprayer = _sprayer(n, rate=2000, seconds=6.5, udp_gcs=udp_gcs, spoof_rate=600, commands=True,
                       spoof=[(inst.sim_addr, relay), (relay, inst.sim_addr)])
    junk, sent = _fly_under(pair, sprayer)
    assert junk.summary["sim"]["exit"] == "duration reached"
    assert _blob(junk) == _blob(clean)                              # not a bit changed
    fc, simsum, relayed = junk.summary["fc"], junk.summary["sim"], junk.summary["relay"]
    assert relayed["forward"]["duplicated"] > 100 and relayed["backward"]["duplicated"] > 100
    assert fc["duplicates"] > 100 and simsum["dropped_frames"] == 0 and fc["ticks"] == clean.summary["fc"]["ticks"]
    assert fc["resets"] == 0 and fc["sim_peer_changes"] == 0 and fc["late_frames"] == 0
    assert sent["spoof_errors"] == 0 and sent["clock_readings"] > 20
    assert sent["kinds"]["unsigned_command"] > 0 and sent["kinds"]["wrongly_signed_command"] > 0
    assert fc["foreign_messages"] > 200 and simsum["foreign_messages"] > 200
    counts, signing = fc["gcs_counts"], fc["gcs_links"]["signing"]
    assert counts["commands"] == 0 and counts["param_sets"] == 0 and signing["good"] == 0   # nobody authorised
    assert counts["unsigned_refused"] > 50 and signing["bad_signature"] > 10 and signing["unsigned"] > 20
    print(f"junk through the relay: {sent['datagrams']:,} datagrams, {sent['spoofed']:,} forged; relay duplicated "
          f"{relayed['forward']['duplicated']:,}/{relayed['backward']['duplicated']:,}; fc duplicates "
          f"{fc['duplicates']:,}; sim late answers {simsum['late_answers']:,}; refused unsigned "
          f"{counts['unsigned_refused']:,}, bad signatures {signing['bad_signature']:,}")


@pytest.mark.slow
def test_a_flood_of_10000_datagrams_a_second_for_10_s_is_survived_in_bounded_memory(start_pair, free_instance):
    """10,000 datagrams/s for 10 s at the sim-link ports and the ground-station ports during a lockstep flight:
    no crash, no hang (the flight finishes within its bound), memory of both processes flat."""
    n = free_instance()
    udp_gcs = Instance(n).port(GCS_RELAY_PORT)
    pair = start_pair(instance=n, reference="z=5", duration=12.0, speedup=1.0, gcs=(f"udpin:127.0.0.1:{udp_gcs}",),
                      quiet=True)
    pids = {k: pair.children[k].proc.pid for k in ("sim", "fc")}
    before = {k: rss_kib(p) for k, p in pids.items()}
    sprayer = _sprayer(n, rate=10_000, seconds=10.0, udp_gcs=udp_gcs)
    # The peak while the flood lasts, sampled: on a loaded machine the sprayer may outlast the flight.
    after, samples = dict(before), 0
    deadline = time.monotonic() + 60
    while sprayer.poll() is None and time.monotonic() < deadline:
        time.sleep(0.25)
        try:
            now = {k: rss_kib(p) for k, p in pids.items()}
        except (OSError, RuntimeError):      # a process that finished its flight has no memory left to read
            break
        after = {k: max(after[k], now[k]) for k in pids}
        samples += 1
    sent = _sprayed(sprayer, timeout=60)
    assert samples >= 8, samples                  # two seconds of the flood at least, read while it lasted
    pair.children["sim"].proc.wait(timeout=60)
    pair.stop()
    flight = pair.flight()
    assert flight.summary["sim"]["exit"] == "duration reached" and flight.summary["ticks"] == 4800
    assert sent["datagrams"] > 80_000
    print(f"flood: {sent['datagrams']:,} datagrams in {sent['seconds']:.1f} s; RSS KiB before/after "
          + ", ".join(f"{k} {before[k]:,}/{after[k]:,}" for k in pids))
    for k in pids:
        assert after[k] - before[k] < 20_000, (k, before[k], after[k])     # KiB: flat, not growing with the flood
    assert abs(flight.states[-1, 3] - 5.0) < 0.3
