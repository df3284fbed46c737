"""Hostile traffic against the real pair: junk on every port changes nothing, in lockstep not a bit.

A sprayer process (``python -m hexlink.testing.junk``) sends random bytes, truncated, bit-flipped and spliced
copies of real frames, frames of other system ids, own-system frames with NaN/inf/absurd fields, absurd motor
answers, MAVLink 1 and unknown message ids to both sim-link ports, a UDP ground-station port and the TCP
server, while the pair flies. Instances 140-149; every wait bounded."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hexlink.testing.resources import rss_kib
from tests.e2e.conftest import gcs_tcp

ROOT = Path(__file__).resolve().parents[2]


def _sprayer(instance: int, rate: float, seconds: float, udp_gcs: int | None = None) -> subprocess.Popen:
    ports = [9002 + 10 * instance, 9003 + 10 * instance] + ([udp_gcs] if udp_gcs else [])
    args = [sys.executable, "-m", "hexlink.testing.junk", "--rate", str(rate), "--seconds", str(seconds),
            "--system", str(instance + 1), "--seed", str(instance)]
    for p in ports:
        args += ["--target", f"127.0.0.1:{p}"]
    args += ["--tcp", gcs_tcp(instance).removeprefix("tcp:")]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _sprayed(proc: subprocess.Popen, timeout: float = 60.0) -> dict:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def _blob(flight) -> bytes:
    return (flight.log_dir / "sim_states.f64").read_bytes()


@pytest.mark.slow
def test_junk_on_every_port_leaves_a_lockstep_flight_bit_identical(tmp_path, start_pair, fly_pair):
    """The same 6 s lockstep flight, once in peace and once under a few thousand junk datagrams a second on
    the two sim-link ports, a udpin ground-station port and the TCP server: the state logs are equal byte for
    byte, nothing crashed, and the junk is counted as rejected, not taken for frames."""
    kw = dict(reference="0:z=5; 3:z=3,yaw=45deg", duration=6.0, noise=True, seed=5, speedup=1.0)
    clean = fly_pair(instance=140, log_dir=str(tmp_path / "clean"), **kw)
    udp_gcs = 16000 + 10 * 141
    pair = start_pair(instance=141, log_dir=str(tmp_path / "junk"), gcs=(f"udpin:127.0.0.1:{udp_gcs}",), **kw)
    sprayer = _sprayer(141, rate=3000, seconds=6.5, udp_gcs=udp_gcs)
    sim = pair.children["sim"]
    sim.proc.wait(timeout=90)
    sent = _sprayed(sprayer)
    dead = pair.poll_dead()
    assert dead is None or dead.key == "sim" and dead.proc.returncode == 0, dead and dead.describe_exit()
    pair.stop()
    junk = pair.flight()
    assert junk.summary["sim"]["exit"] == "duration reached"
    assert _blob(junk) == _blob(clean)                              # not a bit changed
    fc, simsum = junk.summary["fc"], junk.summary["sim"]
    assert sent["datagrams"] > 10_000 and all(n > 0 for n in sent["kinds"].values())
    assert fc["foreign_datagrams"] > 2_000 and simsum["foreign_datagrams"] > 2_000
    assert fc["resets"] == 0 and fc["gaps"] == 0 and fc["sim_peer_changes"] == 0
    assert fc["ticks"] == clean.summary["fc"]["ticks"] and simsum["dropped_frames"] == 0
    gcs = fc["gcs_links"][f"udpin:127.0.0.1:{udp_gcs}"]
    assert gcs["received"]["rejected"] > 100                          # parsed, counted, dropped
    assert fc["gcs_counts"]["commands"] > 0 and fc["gcs_counts"]["refused"] + fc["gcs_counts"]["unsupported"] > 0
    print(f"junk: {sent['datagrams']:,} datagrams in {sent['seconds']:.1f} s; state logs identical; dropped unread "
          f"fc {fc['foreign_datagrams']:,}, sim {simsum['foreign_datagrams']:,}; GCS rejected "
          f"{gcs['received']['rejected']:,}, commands refused {fc['gcs_counts']['refused']:,}")


@pytest.mark.slow
def test_a_flood_of_10000_datagrams_a_second_for_10_s_is_survived_in_bounded_memory(tmp_path, start_pair):
    """10,000 datagrams/s for 10 s at the sim-link ports and the ground-station ports during a lockstep flight:
    no crash, no hang (the flight finishes within its bound), memory of both processes flat."""
    udp_gcs = 16000 + 10 * 142
    pair = start_pair(instance=142, reference="z=5", duration=12.0, speedup=1.0, gcs=(f"udpin:127.0.0.1:{udp_gcs}",),
                      quiet=True)
    pids = {k: pair.children[k].proc.pid for k in ("sim", "fc")}
    before = {k: rss_kib(p) for k, p in pids.items()}
    sprayer = _sprayer(142, rate=10_000, seconds=10.0, udp_gcs=udp_gcs)
    sent = _sprayed(sprayer, timeout=60)
    after = {k: rss_kib(p) for k, p in pids.items()}
    pair.children["sim"].proc.wait(timeout=60)
    pair.stop()
    flight = pair.flight()
    assert flight.summary["sim"]["exit"] == "duration reached" and flight.summary["ticks"] == 4800
    assert sent["datagrams"] > 80_000 and sent["seconds"] < 15
    print(f"flood: {sent['datagrams']:,} datagrams in {sent['seconds']:.1f} s; RSS KiB before/after "
          + ", ".join(f"{k} {before[k]:,}/{after[k]:,}" for k in pids))
    for k in pids:
        assert after[k] - before[k] < 20_000, (k, before[k], after[k])     # KiB: flat, not growing with the flood
    assert abs(flight.states[-1, 3] - 5.0) < 0.3
