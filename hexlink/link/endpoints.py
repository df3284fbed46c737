"""Ports and addresses of the pair and its ground-station links (docs/sitl.md), shifted by 10 per instance, and
the choice of a free instance (``--instance auto``, docs/testing.md)."""

from __future__ import annotations

import errno
import fcntl
import os
import socket
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Self

LOOPBACK = "127.0.0.1"
FC_SIM_PORT = 9002        # the flight controller listens here for sensor frames
SIM_PORT = 9003           # the simulator binds here (and receives the motor answers)
GCS_UDP_PORT = 14550      # ground stations listen here; the controller sends to it
GCS_TCP_PORT = 5760       # the controller's TCP server for ground stations
MAX_INSTANCE = 254        # system id = instance + 1 must fit in 8 bits
SIM_RELAY_PORT = 9004     # the launcher's fault relay between the simulator and the controller (--faults)
GCS_RELAY_PORT = 14551    # the launcher's fault relay in front of the ground stations' port (--gcs-faults)
GCS_TAP_PORT = 14552      # --firmware ardupilot with --log-dir: the tap of ArduCopter's UDP ground-station link
ARDUPILOT_SERIAL2_PORT = 5763   # --firmware ardupilot: ArduCopter's own TCP SERIAL2 (docs/ardupilot.md)
ARDUPILOT_RC_PORT = 5501        # --firmware ardupilot: ArduCopter's UDP RC input
# Every port an instance may use, whatever its options (faults, logs, firmware), all + 10 N. The ground
# stations' UDP port is bound by them, not by the pair, but one already bound there would share the telemetry.
UDP_PORTS = (FC_SIM_PORT, SIM_PORT, SIM_RELAY_PORT, GCS_UDP_PORT, GCS_RELAY_PORT, GCS_TAP_PORT, ARDUPILOT_RC_PORT)
TCP_PORTS = (GCS_TCP_PORT, ARDUPILOT_SERIAL2_PORT)
LOCK_DIR_ENV = "HEXLINK_LOCK_DIR"


@dataclass(frozen=True)
class Instance:
    number: int = 0

    def __post_init__(self) -> None:
        if self.number is None:
            raise ValueError("--instance auto is for hexlink sitl and the launcher, which choose a free instance; "
                             "give a process its number")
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

    def ports(self) -> dict[str, tuple[int, ...]]:
        """Every port this instance may use, by protocol: ``{"udp": (...), "tcp": (...)}``."""
        return {"udp": tuple(self.port(p) for p in UDP_PORTS), "tcp": tuple(self.port(p) for p in TCP_PORTS)}

    def busy_ports(self, host: str = LOOPBACK) -> list[str]:
        """The ports of this instance something holds on ``host`` right now ('udp 9002', ...); [] when all are free
        (``port_held``)."""
        return [f"{proto} {port}" for proto, ports in self.ports().items() for port in ports
                if port_held(proto, host, port)]


def port_held(proto: str, host: str, port: int) -> bool:
    """Whether another socket holds ``proto`` ('udp' or 'tcp') ``host:port`` now. UDP counts any socket bound there,
    with SO_REUSEADDR or not (pymavlink's udpin and QGroundControl bind with it); TCP a socket a bind with
    SO_REUSEADDR would collide with (so a closed connection in TIME_WAIT does not count)."""
    if proto == "udp":
        held = _udp_table_holds(host, port)
        if held is not None:
            return held
    kind = socket.SOCK_DGRAM if proto == "udp" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as s:
        if proto == "tcp":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            if exc.errno not in (errno.EADDRINUSE, errno.EACCES):
                raise
            return True
    return False


def _udp_table_holds(host: str, port: int) -> bool | None:
    """Linux: whether the kernel's UDP tables show a socket on ``port`` whose address overlaps ``host``; None where
    there are no such tables. Read rather than probed with a bind: a probe socket is copied into any child a thread
    of this process forks at that moment, and the copy holds the port (without SO_REUSEADDR) until the child execs,
    so a ground station binding it just after the probe would fail."""
    try:
        tables = [Path("/proc/net/udp").read_text()]
    except OSError:
        return None
    try:
        tables.append(Path("/proc/net/udp6").read_text())
    except OSError:
        pass
    wanted = socket.inet_aton(host) if host else b"\0\0\0\0"
    for table in tables:
        for line in table.splitlines()[1:]:
            local = line.split()[1]
            addr_hex, _, port_hex = local.rpartition(":")
            if int(port_hex, 16) != port:
                continue
            raw = bytes.fromhex(addr_hex)             # each 32-bit word in host (little-endian) order
            bound = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))
            if len(bound) == 16:                       # IPv6: the wildcard or a v4-mapped address counts
                if bound == bytes(16):
                    return True
                if bound[:12] != bytes(10) + b"\xff\xff":
                    continue
                bound = bound[12:]
            if bound == b"\0\0\0\0" or wanted == b"\0\0\0\0" or bound == wanted:
                return True
    return False


def lock_dir() -> Path:
    """Where launchers leave their instance locks: ``$HEXLINK_LOCK_DIR``, else a directory of this user's in the
    system's temporary directory."""
    given = os.environ.get(LOCK_DIR_ENV)
    return Path(given) if given else Path(tempfile.gettempdir()) / f"hexlink-instances-{os.getuid()}"


class InstanceClaim:
    """An instance this process holds: an exclusive ``flock`` on ``<lock dir>/<N>.lock``. Launchers that choose an
    instance skip every one another process holds, so two of them never take the same one whatever their timing.
    The kernel drops the lock when the file is closed: on ``release()``, or when the process dies in any way, so
    a crash leaves no stale claim (the file stays, unlocked, and means nothing). The holder writes its pid in the
    file, for the messages of those refused."""

    SUFFIX = ".lock"

    def __init__(self, number: int, fd: int):
        self.number = number
        self._fd: int | None = fd
        self.pair_lock: PairLock | None = None      # claim_free_instance(running=True): held with the claim

    @classmethod
    def take(cls, number: int, directory: Path | None = None) -> Self | None:
        """The lock of ``number``, or None if another process (or another lock in this one) holds it."""
        Instance(number)
        fd = os.open(cls._path(number, directory), os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return None
        stamp = f"{os.getpid()}\n".encode()
        os.pwrite(fd, stamp, 0)
        os.ftruncate(fd, len(stamp))
        return cls(number, fd)

    @classmethod
    def holder(cls, number: int, directory: Path | None = None) -> int | None:
        """The pid written by the process that holds (or last held) the lock of ``number``; None if unknown."""
        try:
            return int(cls._path(number, directory).read_text().strip())
        except (OSError, ValueError):
            return None

    @classmethod
    def _path(cls, number: int, directory: Path | None) -> Path:
        d = directory or lock_dir()
        d.mkdir(mode=0o700, parents=True, exist_ok=True)
        if d.stat().st_uid != os.getuid():      # someone else's directory could hold every lock forever
            raise PermissionError(f"the instance lock directory {d} is not this user's (set ${LOCK_DIR_ENV})")
        return d / f"{number}{cls.SUFFIX}"

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        if self.pair_lock is not None:
            self.pair_lock.release()
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self) -> None:
        try:
            self.release()
        except Exception:           # at interpreter exit the kernel closes the file anyway
            pass

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.number}, {'held' if self.held else 'released'})"


class PairLock(InstanceClaim):
    """The instance a running pair uses: ``<lock dir>/<N>.pair.lock``, held by its launcher while the pair runs, on
    ``--instance auto`` and a fixed ``--instance N`` alike, so a second pair on N is refused before it binds a
    port. It is apart from the claim because a test's ``free_instance`` claims N for the pair it then starts on
    ``--instance N`` itself: the claim keeps choosers away, this lock keeps pairs apart."""

    SUFFIX = ".pair.lock"


def claim_free_instance(start: int = 0, stop: int = MAX_INSTANCE, directory: Path | None = None,
                        skip: tuple[int, ...] = (), running: bool = False) -> InstanceClaim:
    """The first instance in ``start..stop`` (both included) that no other process claims or runs a pair on and
    whose every port (``Instance.ports``) is free on 127.0.0.1, claimed; with ``running``, its ``PairLock`` is
    held with the claim (a launcher's choice) and released with it. The claim is taken before the ports are
    probed, so of two launchers racing for one instance only one probes it and the other moves on; hold the claim
    until the pair's processes have bound their ports (the launcher holds it until the pair stops). What it cannot
    exclude: a program that does not take these locks (a ground station, anything else) binding one of the ports
    between the probe and the processes' own binds; the launcher then retries on the next free instance. A
    ``RuntimeError`` when none is free."""
    if not (0 <= start <= stop <= MAX_INSTANCE):
        raise ValueError(f"instances {start}..{stop}: must be within 0..{MAX_INSTANCE}, start <= stop")
    tried = []
    for n in range(start, stop + 1):
        if n in skip:
            continue
        claim = InstanceClaim.take(n, directory)
        if claim is None:
            tried.append(f"{n} claimed")
            continue
        pair = PairLock.take(n, directory)
        if pair is None:
            claim.release()
            tried.append(f"{n} running a pair")
            continue
        busy = Instance(n).busy_ports()
        if not busy:
            if running:
                claim.pair_lock = pair
            else:
                pair.release()
            return claim
        pair.release()
        claim.release()
        tried.append(f"{n} ({busy[0]} in use)")
    raise RuntimeError(f"no free instance in {start}..{stop}: " + ", ".join(tried[-5:]))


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
