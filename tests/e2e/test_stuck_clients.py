"""Resource bounds: a ground station that stops reading (a TCP client with a full receive window) or that
vanished (a UDP peer whose socket is gone) never blocks or slows the realtime control loop (compared with the
same flight flown alone at the same time); the vehicle's outgoing backlog to it stays bounded and is counted as
dropped. Instances: free ones, chosen by the fixtures; every wait bounded."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from hexlink.link.endpoints import GCS_RELAY_PORT, Instance
from hexlink.link.wire import Codec
from tests.e2e.conftest import gcs_tcp

FLIGHT = dict(reference="z=3", duration=8.0, clock="realtime", speedup=1.0, quiet=True)


def _heartbeat_and_streams(codec: Codec, target: int) -> bytes:
    hb = codec.pack(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    streams = codec.pack(m.MAVLink_request_data_stream_message(target, 1, m.MAV_DATA_STREAM_ALL, 50, 1))
    return hb + streams


def _parameter_lists(codec: Codec, target: int, n: int) -> bytes:
    """A buggy ground station asking for the whole parameter list again and again: a few hundred kB to send."""
    return b"".join(codec.pack(m.MAVLink_param_request_list_message(target, 1)) for _ in range(n))


def _loop(flight) -> dict:
    return flight.summary["fc"]["loop"]


@pytest.mark.slow
def test_a_ground_station_that_stops_reading_never_slows_the_realtime_loop(start_pair, free_instance):
    # The same flight alone, at the same time: both see the same load from the rest of the machine.
    baseline = start_pair(**FLIGHT)
    n = free_instance()
    udp_port = Instance(n).port(GCS_RELAY_PORT)           # the instance's, free: its ground-station link has no relay
    tcp_addr = gcs_tcp(n).removeprefix("tcp:").split(":")
    pair = start_pair(instance=n, gcs=(f"udpin:127.0.0.1:{udp_port}",),
                      **FLIGHT)
    codec = Codec(255, 190)
    stuck = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)      # a receive window that fills at once
    gone = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                stuck.connect((tcp_addr[0], int(tcp_addr[1])))
                break
            except ConnectionRefusedError:
                assert time.monotonic() < deadline, "the TCP ground-station port never opened"
                time.sleep(0.1)
        sysid = n + 1                                                # the vehicle's SYSID_THISMAV: instance + 1
        stuck.sendall(_heartbeat_and_streams(codec, sysid) + _parameter_lists(codec, sysid, 100))
        gone.sendto(_heartbeat_and_streams(codec, sysid), ("127.0.0.1", udp_port))
        gone.close()                                                 # it vanished: sends to it are refused
        pair.children["sim"].proc.wait(timeout=60)                   # never read from `stuck`
        baseline.children["sim"].proc.wait(timeout=60)
    finally:
        pair.stop()
        baseline.stop()
        stuck.close()
    calm = _loop(baseline.flight())
    flight = pair.flight()
    fc = flight.summary["fc"]
    loop = _loop(flight)
    tcp = fc["gcs_links"][f"tcpin:{tcp_addr[0]}:{tcp_addr[1]}"]
    assert tcp["peers_seen"] == 1 and tcp["sent_dropped"] > 100, tcp       # it filled, and the excess was dropped
    assert fc["gcs_links"][f"udpin:127.0.0.1:{udp_port}"]["peers_seen"] == 1
    # Ticks per second of each controller's life (the two start and stop at different times under load): a loop
    # blocked on the client would lose most of them.
    rate, calm_rate = (f.summary["fc"]["loop"]["ticks"] / f.summary["fc"]["wall_time_s"]
                       for f in (flight, baseline.flight()))
    assert flight.summary["sim"]["exit"] == "duration reached" and rate >= 0.75 * calm_rate, (rate, calm_rate)
    print(f"stuck client: {tcp['sent_dropped']} messages dropped; loop p99 period error "
          f"{loop['period_error_ms']['p99']:.3f} ms (alone {calm['period_error_ms']['p99']:.3f} ms), late by a period "
          f"{loop['late_by_a_period_pct']:.2f}% (alone {calm['late_by_a_period_pct']:.2f}%)")
    # Generous bounds: on a loaded 2-core machine (a test suite's other workers) the pair that also answers the
    # client's hundred parameter lists has measured a p99 of 8.7 ms next to its baseline's 0.95 ms; a loop that
    # blocked on the client would be late by seconds.
    assert loop["period_error_ms"]["p99"] < 3 * calm["period_error_ms"]["p99"] + 15.0, (loop, calm)
    assert loop["late_by_a_period_pct"] < calm["late_by_a_period_pct"] + 5.0, (loop, calm)
    assert abs(flight.states[-1, 3] - 3.0) < 0.3
