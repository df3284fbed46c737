"""Ports and addresses of the pair and its ground-station links (docs/sitl.md), shifted by 10 per instance."""

from __future__ import annotations

import socket
from dataclasses import dataclass

LOOPBACK = "127.0.0.1"
FC_SIM_PORT = 9002        # the flight controller listens here for sensor frames
SIM_PORT = 9003           # the simulator binds here (and receives the motor answers)
GCS_UDP_PORT = 14550      # ground stations listen here; the controller sends to it
GCS_TCP_PORT = 5760       # the controller's TCP server for ground stations
MAX_INSTANCE = 254        # system id = instance + 1 must fit in 8 bits


@dataclass(frozen=True)
class Instance:
    number: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.number <= MAX_INSTANCE:
            raise ValueError(f"--instance must be in 0..{MAX_INSTANCE}, got {self.number}")

    @property
    def system_id(self) -> int:
        return self.number + 1

    def port(self, base: int) -> int:
        return base + 10 * self.number

    @property
    def fc_sim_addr(self) -> tuple[str, int]:
        return (LOOPBACK, self.port(FC_SIM_PORT))

    @property
    def sim_addr(self) -> tuple[str, int]:
        return (LOOPBACK, self.port(SIM_PORT))

    @property
    def gcs_udp_addr(self) -> tuple[str, int]:
        return (LOOPBACK, self.port(GCS_UDP_PORT))

    @property
    def gcs_tcp_addr(self) -> tuple[str, int]:
        return (LOOPBACK, self.port(GCS_TCP_PORT))


def parse_addr(text: str, default_host: str = LOOPBACK) -> tuple[str, int]:
    """'HOST:PORT', ':PORT' or 'PORT' -> (host, port); a clear ValueError otherwise."""
    host, sep, port_text = text.strip().rpartition(":")
    if not sep:
        host, port_text = "", text.strip()
    host = host.strip("[]") or default_host
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"not an address HOST:PORT: {text!r}") from None
    if not 0 < port < 65536:
        raise ValueError(f"port out of range in {text!r}")
    return host, port


def resolve_addr(addr: tuple[str, int]) -> tuple[str, int]:
    """The numeric form of an address ('localhost' -> '127.0.0.1'), as received datagrams name their sender."""
    try:
        return socket.gethostbyname(addr[0]), addr[1]
    except OSError:
        raise ValueError(f"cannot resolve the host of {addr[0]}:{addr[1]}") from None


def format_addr(addr: tuple[str, int]) -> str:
    return f"{addr[0]}:{addr[1]}"
