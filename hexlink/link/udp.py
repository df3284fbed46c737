"""A UDP endpoint: one bound socket, blocking receive with a timeout, or a non-blocking drain; and the peer
lock that keeps a link talking to the one program it is linked with."""

from __future__ import annotations

import errno
import socket

from hexlink.link.spin import SpinWait

MAX_DATAGRAM = 65535


class LinkError(RuntimeError):
    """A socket could not be opened (address in use, bad address)."""


class UdpLink:
    def __init__(self, bind: tuple[str, int], peer: tuple[str, int] | None = None, what: str = "link"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(bind)
        except OSError as exc:
            self.sock.close()
            hint = " (another hexlink instance? try --instance N)" if exc.errno == errno.EADDRINUSE else ""
            raise LinkError(f"{what}: cannot bind {bind[0]}:{bind[1]}: {exc.strerror}{hint}") from None
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.local = self.sock.getsockname()
        self.peer = peer
        self.last_sender: tuple[str, int] | None = None
        self.datagrams_in = self.datagrams_out = self.bytes_in = self.bytes_out = 0
        self.send_errors = 0
        self.spin: SpinWait | None = None      # lockstep: poll a while before sleeping (hexlink.link.spin)

    def send(self, data: bytes, addr: tuple[str, int] | None = None) -> None:
        target = addr or self.peer
        if target is None:
            return
        try:
            self.sock.sendto(data, target)
        except OSError:
            # ECONNREFUSED from an earlier datagram to a closed port, or a full buffer: the datagram is lost,
            # as it would be on a radio link; the counters say so.
            self.send_errors += 1
            return
        self.datagrams_out += 1
        self.bytes_out += len(data)

    def recv(self, timeout: float | None) -> bytes | None:
        """One datagram, waiting at most ``timeout`` seconds (None: forever); None on timeout. With ``spin`` set
        the wait polls first for the spin's budget, then sleeps for the rest."""
        try:
            got = None
            if self.spin is not None and timeout != 0.0:
                got, timeout = self.spin.poll_socket(self.sock, MAX_DATAGRAM, timeout)
                if got is None and timeout is not None and timeout <= 0.0:
                    return None
            if got is None:
                if timeout != self.sock.gettimeout():
                    self.sock.settimeout(timeout)
                got = self.sock.recvfrom(MAX_DATAGRAM)
        except (TimeoutError, BlockingIOError):
            return None
        except ConnectionRefusedError:
            return None
        data, addr = got
        self.last_sender = addr
        self.datagrams_in += 1
        self.bytes_in += len(data)
        return data

    def drain(self) -> list[tuple[bytes, tuple[str, int]]]:
        """Every datagram already waiting, with its sender, oldest first, without blocking."""
        out = []
        while True:
            data = self.recv(0.0)
            if data is None:
                return out
            out.append((data, self.last_sender))

    def close(self) -> None:
        self.sock.close()


class PeerLock:
    """The one address a sim link listens and answers to.

    With ``fixed`` (the simulator, which knows its controller's address) only that address is ever read.
    Otherwise (the controller) the first sender of a valid frame becomes the peer; while it is heard from,
    datagrams from anyone else are dropped unread, however well formed; once it has been silent for
    ``release_s`` (it died, or was restarted elsewhere), the next sender of a valid frame takes its place.
    """

    def __init__(self, release_s: float, fixed: tuple[str, int] | None = None):
        self.release_s = release_s
        self.fixed = fixed
        self.peer: tuple[str, int] | None = fixed
        self.last_heard = -float("inf")
        self.changes = 0                     # how often a new peer took over

    def admits(self, addr: tuple[str, int] | None, now: float) -> bool:
        """Whether a datagram from ``addr`` is worth reading at all."""
        if self.fixed is not None:
            return addr == self.fixed
        if self.peer is None or addr == self.peer:
            return True
        return now - self.last_heard > self.release_s

    def heard(self, addr: tuple[str, int], now: float) -> None:
        """``addr`` sent something valid: it is the peer (a new one if the old one was released)."""
        if addr != self.peer:
            if self.fixed is not None:
                return
            if self.peer is not None:
                self.changes += 1
            self.peer = addr
        self.last_heard = now
