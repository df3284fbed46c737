"""The flight controller's ground-station links (``--gcs URL``, repeatable; ``none`` drops the defaults):

- ``udpout:HOST:PORT`` sends to a ground station listening there (default 127.0.0.1:14550 + 10 N) and
  answers on the same socket;
- ``udpin:HOST:PORT`` listens and answers every address it has heard from;
- ``tcpin:HOST:PORT`` a TCP server (default 127.0.0.1:5760 + 10 N), any number of clients.

Each link has its own .tlog; each peer on it (a UDP address, a TCP connection) its own MAVLink sequence
numbers, parser and stream intervals. Sockets are non-blocking: a ground station never holds up the loop.
"""

from __future__ import annotations

import errno
import socket
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hexlink.link.endpoints import LOOPBACK, parse_addr
from hexlink.link.linkstats import LinkStats
from hexlink.link.logs import TlogWriter
from hexlink.link.udp import MAX_DATAGRAM, LinkError
from hexlink.link.wire import FC_COMPONENT_ID, Codec

MAX_TCP_CLIENTS = 8


@dataclass(frozen=True)
class LinkSpec:
    kind: str            # udpout | udpin | tcpin
    addr: tuple[str, int]

    @property
    def label(self) -> str:
        return f"{self.kind}:{self.addr[0]}:{self.addr[1]}"


SCHEMES = {"udpout": "udpout", "udpin": "udpin", "tcpin": "tcpin", "udp": "udpin", "tcp": "tcpin"}


def parse_gcs_url(text: str) -> LinkSpec:
    """``udpout:H:P``, ``udpin:H:P``, ``tcpin:H:P`` (``udp:`` = udpin, ``tcp:`` = tcpin; ``://`` allowed,
    case-insensitive), or a bare ``H:P`` = udpout. An unknown scheme is an error, not a host name."""
    t = text.strip().replace("://", ":")
    head, sep, rest = t.partition(":")
    kind = SCHEMES.get(head.lower())
    if kind is None:
        if ":" in rest:
            raise ValueError(f"unknown GCS link scheme {head!r} in {text!r}: use udpout:, udpin: or tcpin:")
        kind, rest = "udpout", t
    return LinkSpec(kind, parse_addr(rest))


class Peer:
    """One conversation: a UDP target address or a TCP connection, with its own parser state."""

    def __init__(self, codec: Codec, send: Callable[[bytes], bool], intervals: dict[int, float | None]):
        self.codec = codec
        self.send_raw = send
        self.intervals = dict(intervals)
        self.due: dict[int, float] = {}
        self.messages_in = 0
        self.dropped_out = 0


class GcsLink:
    def __init__(self, spec: LinkSpec, system_id: int, log_path: Path | None,
                 intervals: dict[int, float | None]):
        self.spec = spec
        self.intervals = intervals              # the streams a new peer gets
        self.system_id = system_id
        self.tlog = TlogWriter(log_path) if log_path else None
        self.peers: dict[object, Peer] = {}
        self.stats = LinkStats(spec.label)
        self.sock: socket.socket | None = None
        self.clients: dict[socket.socket, Peer] = {}
        try:
            if spec.kind == "tcpin":
                self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.sock.bind(spec.addr)
                self.sock.listen(MAX_TCP_CLIENTS)
            else:
                self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                if spec.kind == "udpin":
                    self.sock.bind(spec.addr)
                else:
                    # loopback unless the ground station is on another host (the user asked for it)
                    self.sock.bind((LOOPBACK if spec.addr[0].startswith("127.") else "0.0.0.0", 0))
                    self._udp_peer(spec.addr)
        except OSError as exc:
            if self.sock:
                self.sock.close()
            hint = " (another hexlink instance? try --instance N)" if exc.errno == errno.EADDRINUSE else ""
            raise LinkError(f"GCS link {spec.label}: {exc.strerror}{hint}") from None
        self.sock.setblocking(False)

    def _udp_peer(self, addr) -> Peer:
        peer = self.peers.get(addr)
        if peer is None:
            sock = self.sock

            def send(buf: bytes, addr=addr) -> bool:
                try:
                    sock.sendto(buf, addr)
                    return True
                except OSError:
                    return False

            peer = self.peers[addr] = Peer(Codec(self.system_id, FC_COMPONENT_ID), send, self.intervals)
        return peer

    def _tcp_peer(self, conn: socket.socket) -> Peer:
        def send(buf: bytes, conn=conn) -> bool:
            try:
                return conn.send(buf) == len(buf)
            except (BlockingIOError, OSError):
                return False

        peer = Peer(Codec(self.system_id, FC_COMPONENT_ID), send, self.intervals)
        self.clients[conn] = peer
        return peer

    def receive(self) -> list[tuple[Peer, object]]:
        """Messages that arrived, with the peer to answer."""
        out = []
        if self.spec.kind == "tcpin":
            while len(self.clients) < MAX_TCP_CLIENTS:
                try:
                    conn, _ = self.sock.accept()
                except (BlockingIOError, OSError):
                    break
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._tcp_peer(conn)
            for conn, peer in list(self.clients.items()):
                while True:
                    try:
                        data = conn.recv(MAX_DATAGRAM)
                    except BlockingIOError:
                        break
                    except OSError:
                        data = b""
                    if not data:
                        conn.close()
                        del self.clients[conn]
                        break
                    out += [(peer, m) for m in self._parse(peer, data)]
        else:
            while True:
                try:
                    data, addr = self.sock.recvfrom(MAX_DATAGRAM)
                except (BlockingIOError, OSError):
                    break
                if self.spec.kind == "udpout":
                    peer = self.peers[self.spec.addr]
                else:
                    peer = self._udp_peer(addr)
                out += [(peer, m) for m in self._parse(peer, data)]
        return out

    def _parse(self, peer: Peer, data: bytes) -> list:
        msgs = peer.codec.parse(data)
        self.stats.observe(msgs, len(data))
        peer.messages_in += len(msgs)
        if self.tlog:
            for m in msgs:
                self.tlog.write(m.get_msgbuf())
        return msgs

    def all_peers(self) -> list[Peer]:
        return list(self.peers.values()) + list(self.clients.values())

    def send(self, peer: Peer, msg) -> None:
        buf = peer.codec.pack(msg)
        if not peer.send_raw(buf):
            peer.dropped_out += 1
        if self.tlog:
            self.tlog.write(buf)

    def close(self) -> None:
        for conn in self.clients:
            conn.close()
        if self.sock:
            self.sock.close()
        if self.tlog:
            self.tlog.close()
