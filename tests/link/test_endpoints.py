"""Ports per instance, addresses and the UDP endpoint (hexlink.link.endpoints, hexlink.link.udp)."""

from __future__ import annotations

import socket

import pytest

from hexlink.link import endpoints
from hexlink.link.endpoints import (
    FC_SIM_PORT,
    GCS_UDP_PORT,
    LOOPBACK,
    MAX_INSTANCE,
    SIM_PORT,
    Instance,
    format_addr,
    parse_addr,
)
from hexlink.link.udp import UdpLink
from hexlink.link.wire import (
    FC_COMPONENT_ID,
    SIM_COMPONENT_ID,
    Codec,
    FrameAssembler,
    encode_sensor_frame,
)

FRAME = (1.5, 2.25, 3.0, -0.5, 0.75, 1.25, 0.1, 0.2, 0.3, 0.01, -0.02, 0.03)   # NWU / FLU


def sim_codec() -> Codec:
    return Codec(1, SIM_COMPONENT_ID)


def fc_codec() -> Codec:
    return Codec(1, FC_COMPONENT_ID)




@pytest.mark.parametrize("n", [0, 1, 7, MAX_INSTANCE])
def test_instance_ports_and_system_id(n):
    inst = Instance(n)
    assert inst.system_id == n + 1
    assert inst.port(5760) == 5760 + 10 * n
    assert inst.fc_sim_addr == (LOOPBACK, FC_SIM_PORT + 10 * n)
    assert inst.sim_addr == (LOOPBACK, SIM_PORT + 10 * n)
    assert inst.gcs_udp_addr == (LOOPBACK, GCS_UDP_PORT + 10 * n)
    assert 1 <= inst.system_id <= 255


def test_instance_defaults():
    assert Instance() == Instance(0)
    assert Instance().fc_sim_addr == ("127.0.0.1", 9002)
    assert Instance().sim_addr == ("127.0.0.1", 9003)
    assert Instance().gcs_udp_addr == ("127.0.0.1", 14550)


@pytest.mark.parametrize("n", [255, -1, 1000])
def test_instance_out_of_range(n):
    with pytest.raises(ValueError):
        Instance(n)


@pytest.mark.parametrize(("text", "want"), [
    ("10.0.0.2:14550", ("10.0.0.2", 14550)),
    ("localhost:5760", ("localhost", 5760)),
    (":9002", (LOOPBACK, 9002)),
    ("9002", (LOOPBACK, 9002)),
    ("  9003 ", (LOOPBACK, 9003)),
    ("[::1]:14550", ("::1", 14550)),
    ("host:1", ("host", 1)),
    ("host:65535", ("host", 65535)),
])
def test_parse_addr_accepts(text, want):
    assert parse_addr(text) == want


def test_parse_addr_default_host_and_format():
    assert parse_addr(":14550", default_host="0.0.0.0") == ("0.0.0.0", 14550)
    assert parse_addr("14550", default_host="0.0.0.0") == ("0.0.0.0", 14550)
    assert format_addr(parse_addr("1.2.3.4:5")) == "1.2.3.4:5"


@pytest.mark.parametrize("text", ["", ":", "garbage", "host:", "host:port", "1.2.3.4:12.5", "0", ":0", "h:0",
                                  "70000", "h:70000", "65536", "-1", "h:-5"])
def test_parse_addr_rejects(text):
    with pytest.raises(ValueError):
        parse_addr(text)


def test_udp_link_loopback_datagram():
    a = UdpLink(("127.0.0.1", 0), what="a")
    b = UdpLink(("127.0.0.1", 0), peer=None, what="b")
    try:
        a.peer = b.local
        tx, rx = sim_codec(), fc_codec()
        a.send(b"".join(encode_sensor_frame(tx, 2_500, FRAME)))
        data = b.recv(5.0)
        assert data is not None and b.last_sender == a.local
        frames, _ = FrameAssembler().feed(rx.parse(data))
        assert [f.t_us for f in frames] == [2_500]
        assert b.drain() == []
        assert (a.datagrams_out, b.datagrams_in) == (1, 1)
    finally:
        a.close()
        b.close()


def test_a_udp_port_is_probed_from_the_kernels_table_without_a_socket(monkeypatch):
    """A probe socket would be copied into a child another thread forks at that moment and hold the port, without
    SO_REUSEADDR, until the child execs: a ground station binding just after the probe then failed ("Address
    already in use", seen in the scenario runner's parallel flights). On Linux the UDP probe opens no socket."""
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    holder.bind(("127.0.0.1", 0))
    port = holder.getsockname()[1]
    try:
        def no_socket(*args, **kw):
            raise AssertionError("port_held opened a socket for a UDP probe")

        monkeypatch.setattr(endpoints.socket, "socket", no_socket)
        assert endpoints.port_held("udp", "127.0.0.1", port)
        assert endpoints.port_held("udp", "0.0.0.0", port)
        holder.close()
        assert not endpoints.port_held("udp", "127.0.0.1", port)
    finally:
        holder.close()
