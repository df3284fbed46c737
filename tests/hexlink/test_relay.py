"""The fault-injecting relay (hexlink.sitl.relay): its own accounting against what a receiver measures, and its
refusals. Loopback only, every wait bounded."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hexlink.link.linkstats import LinkStats
from hexlink.link.logs import load_states
from hexlink.link.wire import Codec, encode_sensor_frame
from tests.conftest import readline_within

ROOT = Path(__file__).resolve().parents[2]


FRAME = (0.0,) * 12


def test_relay_counts_agree_with_the_receivers_measurement(tmp_path):
    """10% random loss over 5,000 frames of two senders: the receiver's sequence-gap loss is exactly the
    relay's own count (three messages per dropped frame), and 10% +- 2 points."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.2)
    relay_port = 9004 + 600
    summary = tmp_path / "relay.json"
    relay = subprocess.Popen([sys.executable, "-m", "hexlink.sitl.relay", "--listen", f"127.0.0.1:{relay_port}",
                              "--target", f"127.0.0.1:{rx.getsockname()[1]}", "--faults", "loss=0.1,seed=11",
                              "--summary", str(summary)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, cwd=ROOT)
    stats = LinkStats()
    parser = Codec(200, 1)
    datagrams = []
    try:
        assert "relay ready" in readline_within(relay, 30)
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        senders = [Codec(1, 25), Codec(2, 25)]
        for i in range(2500):
            for codec in senders:
                tx.sendto(b"".join(encode_sensor_frame(codec, i * 2500, FRAME)), ("127.0.0.1", relay_port))
            if i % 3 == 0:
                time.sleep(0.001)               # inside the socket buffers even when loaded: only the relay may lose
        time.sleep(0.3)
        # a last frame from each sender straight to the receiver: a drop among the last frames is a gap too
        for codec in senders:
            tx.sendto(b"".join(encode_sensor_frame(codec, 2500 * 2500, FRAME)), rx.getsockname())
        tx.close()
        end = time.monotonic() + 10
        while time.monotonic() < end:
            try:
                datagrams.append(rx.recv(65535))
            except TimeoutError:
                break
    finally:
        relay.terminate()
        relay.wait(20)
        rx.close()
    for data in datagrams:
        stats.observe(parser.parse(data), len(data))
    s = json.loads(summary.read_text())["forward"]
    assert s["packets"] == 5000
    dropped = s["dropped_loss"]
    assert len(datagrams) == 5000 - dropped + 2
    assert stats.lost == 3 * dropped                                # 15,000 sequence numbers: wraps 58 times
    assert stats.senders[(1, 25)].lost + stats.senders[(2, 25)].lost == stats.lost
    assert stats.loss_fraction() == pytest.approx(3 * dropped / (3 * 5000 + 6))
    assert abs(stats.loss_fraction() - 0.10) < 0.02


def test_relay_command_refuses_a_bad_spec():
    r = subprocess.run([sys.executable, "-m", "hexlink", "relay", "--listen", "127.0.0.1:9654", "--target",
                        "127.0.0.1:9652", "--faults", "loss=2"], capture_output=True, text=True, timeout=60,
                       cwd=ROOT)
    assert r.returncode == 2 and "probability" in r.stderr
    assert load_states is not None
