"""`hexlink relay`: a fault-injecting MAVLink/UDP relay between two endpoints (``python -m hexlink.sitl.relay``).

    A (e.g. the simulator) --> LISTEN  [relay]  --> TARGET (e.g. the flight controller)
    A <-- (to the address A last sent from)  [relay]  <-- (from TARGET)

Each direction has its own seeded fault model (``hexlink.link.faults``). Packets are read from both sockets,
given their fate, and sent when due (a heap of deliveries). The relay counts what it did per direction,
measures how late its own deliveries were (its added latency beyond the injected delay), and writes a
JSON summary on exit (SIGTERM / Ctrl-C included). It parses MAVLink only to read the simulation time of
sim-link packets (SYSTEM_TIME, SERVO_OUTPUT_RAW, HIL_ACTUATOR_CONTROLS), for blackouts and deterministic
decisions in simulation time.
"""

from __future__ import annotations

import argparse
import heapq
import logging
import select
import socket
import sys
import time
from array import array

from hexlink.link.clock import StopFlag
from hexlink.link.console import NOTICE, process_logger
from hexlink.link.endpoints import format_addr, parse_addr
from hexlink.link.faults import FaultModel, FaultSpec, FaultSpecError, parse_faults
from hexlink.link.logs import write_json
from hexlink.link.options import check_spin_wait_us
from hexlink.link.spin import SpinWait
from hexlink.link.stats import percentiles_ms
from hexlink.link.udp import MAX_DATAGRAM, LinkError
from hexlink.link.wire import Codec

FORWARD, BACKWARD = 0, 1            # A -> target, target -> A
log = logging.getLogger("hexlink.relay")
NAMES = ("forward", "backward")


def packet_time_us(codec: Codec, data: bytes) -> int | None:
    """The simulation time a sim-link datagram carries, or None."""
    try:
        msgs = codec.mav.parse_buffer(data) or []
    except Exception:                   # a corrupt packet is forwarded all the same
        return None
    for m in msgs:
        kind = m.get_type()
        if kind == "SYSTEM_TIME":
            return int(m.time_unix_usec)
        if kind in ("SERVO_OUTPUT_RAW", "HIL_ACTUATOR_CONTROLS"):
            return int(m.time_usec)
    return None


class Relay:
    def __init__(self, listen: tuple[str, int], target: tuple[str, int], forward: FaultSpec,
                 backward: FaultSpec | None = None, sim_time: bool = True, spin_wait_s: float = 0.0):
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.a.bind(listen)
            self.b.bind((listen[0] if listen[0].startswith("127.") else "0.0.0.0", 0))
        except OSError as exc:
            self.a.close()
            self.b.close()
            raise LinkError(f"relay: cannot bind {format_addr(listen)}: {exc.strerror}") from None
        for s in (self.a, self.b):
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.listen, self.target = self.a.getsockname(), target
        self.peer_a: tuple[str, int] | None = None
        self.models = (FaultModel(forward, FORWARD), FaultModel(backward or forward, BACKWARD))
        self.sim_time = sim_time
        self.newest_t_us = 0
        self.codec = Codec(255, 0)
        self.heap: list[tuple[float, int, int, bytes]] = []
        self.n = 0
        self.t0 = time.monotonic()
        self.lateness = array("d")
        self.bytes = [0, 0]
        self.spin = SpinWait(spin_wait_s)     # a lockstep pair's relay polls for the next packet as the pair does

    def _link_time(self, data: bytes, now: float) -> tuple[float, int | None]:
        """(the link's time for blackouts, the packet's own time for keyed decisions). The link's time is the
        newest simulation time seen either way: an answer echoing an old frame during a blackout is inside it."""
        if self.sim_time:
            t_us = packet_time_us(self.codec, data)
            if t_us is not None:
                self.newest_t_us = max(self.newest_t_us, t_us)
                return self.newest_t_us / 1e6, t_us
        return now - self.t0, None

    def _receive(self, sock: socket.socket, direction: int, now: float) -> int:
        """Every datagram waiting on ``sock`` given its fate; how many there were."""
        got = 0
        while True:
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, ConnectionRefusedError, OSError):
                return got
            got += 1
            if direction == FORWARD:
                self.peer_a = addr
            self.bytes[direction] += len(data)
            t_s, t_us = self._link_time(data, now)
            fate = self.models[direction].decide(data, now, t_s, t_us)
            for delay, payload in fate.copies:
                self.n += 1
                heapq.heappush(self.heap, (now + delay, self.n, direction, payload))

    def _receive_both(self) -> int | None:
        """What waits on both sockets given its fate: how many datagrams, None if none (``SpinWait.poll``'s probe)."""
        now = time.monotonic()
        return self._receive(self.a, FORWARD, now) + self._receive(self.b, BACKWARD, now) or None

    def _deliver(self, now: float) -> None:
        while self.heap and self.heap[0][0] <= now:
            due, _, direction, payload = heapq.heappop(self.heap)
            self.lateness.append(now - due)
            try:
                if direction == FORWARD:
                    self.b.sendto(payload, self.target)
                elif self.peer_a is not None:
                    self.a.sendto(payload, self.peer_a)
            except OSError:
                pass                        # the receiver is gone: the packet is lost, as on a radio

    def run(self, stop: StopFlag, duration_s: float | None = None) -> None:
        end = None if duration_s is None else time.monotonic() + duration_s
        while not stop.stop and (end is None or time.monotonic() < end):
            now = time.monotonic()
            self._deliver(now)
            wait = 0.2 if not self.heap else max(0.0, self.heap[0][0] - time.monotonic())
            caught, left = self.spin.poll(self._receive_both, wait) if wait > 0.0 else (None, 0.0)
            if caught is None and (left > 0.0 or wait == 0.0):    # nothing came polling: sleep for the rest
                try:
                    ready, _, _ = select.select([self.a, self.b], [], [], min(left, 0.2))
                except InterruptedError:
                    continue
                now = time.monotonic()
                if self.a in ready:
                    self._receive(self.a, FORWARD, now)
                if self.b in ready:
                    self._receive(self.b, BACKWARD, now)
            self._deliver(time.monotonic())
            stop.check_parent()

    def summary(self) -> dict:
        return {
            "listen": format_addr(self.listen), "target": format_addr(self.target),
            "faults": {NAMES[i]: m.spec.describe() for i, m in enumerate(self.models)},
            **{NAMES[i]: {**m.counts, "bytes": self.bytes[i]} for i, m in enumerate(self.models)},
            "own_lateness_ms": percentiles_ms(self.lateness), "spin_wait": self.spin.summary(),
        }

    def close(self) -> None:
        self.a.close()
        self.b.close()


def add_relay_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", required=True, metavar="HOST:PORT", help="where side A sends (bound here)")
    p.add_argument("--target", required=True, metavar="HOST:PORT", help="where packets from A go")
    p.add_argument("--faults", default="", metavar="SPEC", help="faults in both directions (hexlink.link.faults)")
    p.add_argument("--back-faults", metavar="SPEC", help="faults target -> A, if different")
    p.add_argument("--wall-time", action="store_true", help="blackouts in wall time even for sim-link packets")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--spin-wait-us", type=float, default=0.0, metavar="US",
                   help="poll this long for the next packet before sleeping, as a lockstep pair does (default 0)")
    p.add_argument("--summary", metavar="FILE.json", help="write the relay's counts here on exit")
    p.add_argument("-v", "--verbose", action="store_true", help="say more (debug messages)")
    p.add_argument("--quiet", action="store_true", help="say less: warnings, errors and the ready / done lines only")


def main(argv: list[str] | None = None, prog: str = "hexlink relay") -> int:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    add_relay_arguments(p)
    return run(p.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    process_logger("relay", args.verbose, args.quiet)
    stop = StopFlag()
    try:
        fwd = parse_faults(args.faults)
        back = parse_faults(args.back_faults) if args.back_faults is not None else None
        check_spin_wait_us(args.spin_wait_us)
        relay = Relay(parse_addr(args.listen), parse_addr(args.target), fwd, back, sim_time=not args.wall_time,
                      spin_wait_s=args.spin_wait_us * 1e-6)
    except (FaultSpecError, ValueError, LinkError) as exc:
        log.error("%s", exc)
        return 2
    log.log(NOTICE, "ready: %s -> %s; forward %s; backward %s", format_addr(relay.listen), format_addr(relay.target),
            relay.models[0].spec.describe(), relay.models[1].spec.describe())
    try:
        relay.run(stop, args.duration)
    finally:
        s = relay.summary()
        if args.summary:
            write_json(args.summary, s)
        relay.close()
    f, b = s["forward"], s["backward"]
    log.log(NOTICE, "done: forward %d in, %d out; backward %d in, %d out; own lateness p99 %.2f ms", f["packets"],
            f["delivered"], b["packets"], b["delivered"], s["own_lateness_ms"]["p99"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
