"""The flight controller's ground-station links (``--gcs URL``, repeatable; ``none`` drops the defaults):

- ``udpout:HOST:PORT`` sends to a ground station listening there (default 127.0.0.1:14550 + 10 N) and
  answers on the same socket;
- ``udpin:HOST:PORT`` listens and answers every address it has heard from;
- ``tcpin:HOST:PORT`` a TCP server (default 127.0.0.1:5760 + 10 N), any number of clients.

Each link has its own .tlog; each peer on it (a UDP address, a TCP connection) its own MAVLink sequence
numbers, parser and stream intervals.

Every datagram may be junk: a UDP datagram is parsed on its own, a peer exists only once it has sent a valid
MAVLink message, a `udpout` link listens only to the ground station it sends to, and a `udpin` link keeps at
most ``MAX_UDP_PEERS`` (a silent one makes room for a new one). Nothing here can hold up the control loop:
the sockets are non-blocking, a link reads at most ``MAX_DATAGRAMS_PER_SERVICE`` datagrams per service call,
and a TCP client that stops reading gets at most ``MAX_TCP_BACKLOG`` bytes queued, whole messages, the rest
dropped and counted, so its stream is never cut in the middle of a message.
"""

from __future__ import annotations

import errno
import logging
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from hexlink.link.endpoints import LOOPBACK, parse_addr
from hexlink.link.linkstats import LinkStats
from hexlink.link.logs import TlogWriter
from hexlink.link.udp import MAX_DATAGRAM, LinkError
from hexlink.link.wire import FC_COMPONENT_ID, Codec

MAX_TCP_CLIENTS = 8
MAX_UDP_PEERS = 8
UDP_PEER_IDLE_S = 10.0            # a udpin peer silent this long gives its place to a new one
MAX_DATAGRAMS_PER_SERVICE = 64    # per link and service call: a flood waits in the kernel, not in the loop
MAX_TCP_BACKLOG = 64 * 1024       # bytes queued for a TCP client that does not read
log = logging.getLogger("hexlink.fc.gcs")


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
    """One conversation: a UDP address or a TCP connection, with its own codec (sequence numbers, parser state
    for a stream) and stream intervals."""

    def __init__(self, codec: Codec, send: Callable[[bytes], bool], intervals: dict[int, float | None],
                 label: str):
        self.codec = codec
        self.send_raw = send
        self.intervals = dict(intervals)
        self.due: dict[int, float] = {}
        self.label = label
        self.messages_in = 0
        self.last_heard = time.monotonic()
        self.next_refusal_text = 0.0            # a refusal's STATUSTEXT to this peer, at most once a second


class TcpOut:
    """What a TCP client has not taken yet: whole messages, at most ``MAX_TCP_BACKLOG`` bytes."""

    def __init__(self, conn: socket.socket):
        self.conn = conn
        self.pending = bytearray()

    def send(self, buf: bytes) -> bool:
        if len(self.pending) + len(buf) > MAX_TCP_BACKLOG:
            self.flush()
            if len(self.pending) + len(buf) > MAX_TCP_BACKLOG:
                return False                   # the client is not reading: drop this message, whole
        self.pending += buf
        self.flush()
        return True

    def flush(self) -> None:
        while self.pending:
            try:
                n = self.conn.send(self.pending)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.pending.clear()
                return
            if n <= 0:
                return
            del self.pending[:n]


class GcsLink:
    def __init__(self, spec: LinkSpec, system_id: int, log_path: Path | None,
                 intervals: dict[int, float | None], link_id: int = 0, signer=None):
        self.spec = spec
        self.intervals = intervals              # the streams a new peer gets
        self.system_id = system_id
        self.link_id = link_id                  # the MAVLink 2 signing link id of this link's frames
        self.signer = signer                    # (secret key, clock) when frames are signed
        self.tlog = TlogWriter(log_path) if log_path else None
        self.peers: dict[object, Peer] = {}
        self.stats = LinkStats(spec.label)
        self.sock: socket.socket | None = None
        self.clients: dict[socket.socket, Peer] = {}
        self.outs: dict[socket.socket, TcpOut] = {}
        self.reader = Codec(system_id, FC_COMPONENT_ID)     # UDP: one datagram at a time, no state between them
        self.counts = {"peers_seen": 0, "sent_dropped": 0, "datagrams_from_strangers": 0, "peers_refused": 0,
                       "pack_errors": 0}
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

    def _codec(self) -> Codec:
        codec = Codec(self.system_id, FC_COMPONENT_ID)
        if self.signer is not None:
            key, clock = self.signer
            codec.sign_outgoing(key, self.link_id, clock)
        return codec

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

            peer = self.peers[addr] = Peer(self._codec(), send, self.intervals, f"{addr[0]}:{addr[1]}")
            self.counts["peers_seen"] += 1
        return peer

    def _room_for_a_udp_peer(self, now: float) -> bool:
        if len(self.peers) < MAX_UDP_PEERS:
            return True
        idle = min(self.peers, key=lambda a: self.peers[a].last_heard)
        if now - self.peers[idle].last_heard > UDP_PEER_IDLE_S:
            del self.peers[idle]
            return True
        return False

    def _tcp_peer(self, conn: socket.socket) -> Peer:
        out = self.outs[conn] = TcpOut(conn)
        name = conn.getpeername()
        peer = Peer(self._codec(), out.send, self.intervals, f"tcp {name[0]}:{name[1]}")
        self.clients[conn] = peer
        self.counts["peers_seen"] += 1
        return peer

    def receive(self) -> list[tuple[Peer, object]]:
        """Messages that arrived (a bounded number of datagrams), with the peer to answer."""
        out: list[tuple[Peer, object]] = []
        now = time.monotonic()
        if self.spec.kind == "tcpin":
            while len(self.clients) < MAX_TCP_CLIENTS:
                try:
                    conn, _ = self.sock.accept()
                except (BlockingIOError, OSError):
                    break
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, MAX_TCP_BACKLOG)   # the kernel's queue too
                self._tcp_peer(conn)
            for conn, peer in list(self.clients.items()):
                self.outs[conn].flush()
                for _ in range(MAX_DATAGRAMS_PER_SERVICE):
                    try:
                        data = conn.recv(MAX_DATAGRAM)
                    except BlockingIOError:
                        break
                    except OSError:
                        data = b""
                    if not data:
                        self._drop_client(conn)
                        break
                    msgs = peer.codec.parse_stream(data)
                    self._note(peer, msgs, len(data), now)
                    out += [(peer, m) for m in msgs]
            return out
        for _ in range(MAX_DATAGRAMS_PER_SERVICE):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, OSError):
                break
            if self.spec.kind == "udpout" and addr != self.spec.addr:
                self.counts["datagrams_from_strangers"] += 1      # only the ground station we send to
                continue
            msgs = self.reader.parse(data)
            if not msgs:
                self.stats.bytes_in += len(data)
                continue
            if addr not in self.peers and not self._room_for_a_udp_peer(now):
                self.counts["peers_refused"] += 1
                continue
            peer = self._udp_peer(addr)
            self._note(peer, msgs, len(data), now)
            out += [(peer, m) for m in msgs]
        return out

    def _note(self, peer: Peer, msgs: list, nbytes: int, now: float) -> None:
        self.stats.observe(msgs, nbytes)
        peer.messages_in += len(msgs)
        if msgs:
            peer.last_heard = now
        if self.tlog:
            for m in msgs:
                self.tlog.write(m.get_msgbuf())

    def _drop_client(self, conn: socket.socket) -> None:
        conn.close()
        self.clients.pop(conn, None)
        self.outs.pop(conn, None)

    def all_peers(self) -> list[Peer]:
        return list(self.peers.values()) + list(self.clients.values())

    def rejected(self) -> int:
        """Everything this link's parsers threw away."""
        return self.reader.rejected + sum(p.codec.rejected for p in self.all_peers())

    def send(self, peer: Peer, msg) -> None:
        try:
            buf = peer.codec.pack(msg)
        except (struct.error, OverflowError, ValueError, TypeError) as exc:
            # a value no MAVLink field holds: the message is not sent, and says why once in a while
            self.counts["pack_errors"] += 1
            if self.counts["pack_errors"] in (1, 10, 100, 1000):
                log.warning("%s not packed (%s: %s)", msg.get_type(), type(exc).__name__, exc)
            return
        if not peer.send_raw(buf):
            self.counts["sent_dropped"] += 1
        if self.tlog:
            self.tlog.write(buf)

    def close(self) -> None:
        for conn in list(self.clients):
            self._drop_client(conn)
        if self.sock:
            self.sock.close()
        if self.tlog:
            self.tlog.close()
