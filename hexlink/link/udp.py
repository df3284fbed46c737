"""A UDP endpoint: one bound socket, blocking receive with a timeout, or a non-blocking drain."""

from __future__ import annotations

import errno
import socket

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
        self._timeout: float | None = -1.0
        self.datagrams_in = self.datagrams_out = self.bytes_in = self.bytes_out = 0
        self.send_errors = 0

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
        """One datagram, waiting at most ``timeout`` seconds (None: forever); None on timeout."""
        if timeout != self._timeout:
            self.sock.settimeout(timeout)
            self._timeout = timeout
        try:
            data, addr = self.sock.recvfrom(MAX_DATAGRAM)
        except (TimeoutError, BlockingIOError):
            return None
        except ConnectionRefusedError:
            return None
        self.last_sender = addr
        self.datagrams_in += 1
        self.bytes_in += len(data)
        return data

    def drain(self) -> list[bytes]:
        """Every datagram already waiting, oldest first, without blocking."""
        out = []
        while True:
            data = self.recv(0.0)
            if data is None:
                return out
            out.append(data)

    def close(self) -> None:
        self.sock.close()
