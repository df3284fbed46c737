"""ArduPilot's side of the JSON physics link, without ArduPilot: a test peer for the simulator's JSON backend
(``hexlink sim --protocol ardupilot-json``), written from docs/ardupilot.md ("The protocol as implemented"), not
from the simulator's code, so that a test driving the simulator with it checks the simulator against the document.

- It sends servo packets from an ephemeral port of 127.0.0.1 to 127.0.0.1:9002 + 10 N, little-endian:
  ``uint16 magic, uint16 frame_rate [Hz], uint32 frame_count, uint16 pwm[16]`` (magic 18458, 40 bytes) or
  ``pwm[32]`` (magic 29569, 72 bytes). frame_count counts the frames; it starts at 0 and again at 0 on a restart.
- It resends a frame after ``RESEND_S`` without its answer, as ArduPilot does.
- It reads each answer as ArduPilot does (the text between the last two newlines) and refuses what ArduPilot refuses
  or the document rules out: no newline framing, an integer or a non-finite number, a missing key.

``ArduPilotPeer`` sends and receives one frame at a time, for tests. As a program (``python -m
hexlink.testing.ardupilot_peer``) it stands in for the arducopter binary: it takes the arguments the launcher
gives ``arducopter --model JSON -I N ...`` (``hexlink.sitl.ardupilot.ArduPilotPair``), reads SIM_RATE_HZ from the
``--defaults`` files, starts at 1200 Hz and walks its frame rate to SIM_RATE_HZ by 1 Hz a frame as ArduCopter
does, paces itself by ``--speedup``, and stops on SIGINT or SIGTERM with exit code 0 (3 if the simulator never
answers). It flies nothing: its motor outputs are a constant ``--pwm``.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import struct
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

from hexlink.link.endpoints import LOOPBACK, Instance, format_addr
from hexlink.sitl.ardupilot import read_parm
from hexlink.testing.stopping import Stopped, stop_on_signals

MAGIC = {16: 18458, 32: 29569}             # by channel count
HEADER = struct.Struct("<HHI")             # magic, frame_rate, frame_count
RESEND_S = 1.0                             # ArduPilot resends a frame after this long without an answer
START_RATE_HZ = 1200                       # ArduPilot's frame rate before SIM_RATE_HZ applies (its default too)
IDLE_PWM_US = 1000                         # the motor outputs of the program: the ESC's lowest pulse


class BadState(ValueError):
    """An answer ArduPilot would not take, or that breaks docs/ardupilot.md."""


class NoAnswer(TimeoutError):
    """The simulator did not answer a frame (resends included) within the time given."""


@dataclass(frozen=True)
class State:
    """One JSON answer as ArduPilot reads it (units and frames of docs/ardupilot.md: s, rad/s, m/s^2, m, NED, FRD)."""

    timestamp: float
    gyro: tuple[float, float, float]
    accel_body: tuple[float, float, float]
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    battery: dict[str, float] = field(default_factory=dict)     # voltage [V], current [A]; empty if not sent
    raw: bytes = b""


def servo_packet(frame_rate: int, frame_count: int, pwm: Sequence[int] = (), channels: int = 16) -> bytes:
    """A servo packet as ArduPilot sends it: ``pwm`` are the first outputs (SERVO1...), the rest 0 (no pulse)."""
    if channels not in MAGIC:
        raise ValueError(f"ArduPilot sends 16 or 32 channels, not {channels}")
    if len(pwm) > channels:
        raise ValueError(f"{len(pwm)} outputs do not fit in {channels} channels")
    outputs = list(pwm) + [0] * (channels - len(pwm))
    return HEADER.pack(MAGIC[channels], frame_rate, frame_count) + struct.pack(f"<{channels}H", *outputs)


def _refuse_integer(text: str) -> float:
    raise BadState(f"an integer in the answer ({text}): ArduPilot refuses integers")


def _refuse_constant(text: str) -> float:
    raise BadState(f"{text} in the answer: the state must be finite")


def _vector(obj: dict, key: str, n: int, where: str) -> tuple[float, ...]:
    value = obj.get(key)
    if not (isinstance(value, list) and len(value) == n and all(isinstance(v, float) for v in value)):
        raise BadState(f"{where}{key} is not {n} numbers: {value!r}")
    if not all(math.isfinite(v) for v in value):
        raise BadState(f"{where}{key} is not finite: {value!r}")
    return tuple(value)


def parse_state(data: bytes) -> State:
    """An answer read as ArduPilot reads it: the text between the last two newlines, one JSON object, every number
    written as a float; ``BadState`` says what is wrong."""
    if not (data.startswith(b"\n") and data.endswith(b"\n")):
        raise BadState(f"the answer is not framed by newlines: {data[:40]!r}...")
    body = data.rsplit(b"\n", 2)[-2]
    try:
        obj = json.loads(body, parse_int=_refuse_integer, parse_constant=_refuse_constant)
    except json.JSONDecodeError as exc:
        raise BadState(f"the answer is not JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise BadState("the answer is not a JSON object")
    t = obj.get("timestamp")
    if not isinstance(t, float) or not math.isfinite(t):
        raise BadState(f"timestamp is not a finite number: {t!r}")
    imu = obj.get("imu")
    if not isinstance(imu, dict):
        raise BadState("no imu object")
    battery = obj.get("battery", {})
    if not (isinstance(battery, dict) and all(isinstance(v, float) for v in battery.values())):
        raise BadState(f"battery is not an object of numbers: {battery!r}")
    return State(t, _vector(imu, "gyro", 3, "imu."), _vector(imu, "accel_body", 3, "imu."),
                 _vector(obj, "position", 3, ""), _vector(obj, "velocity", 3, ""), _vector(obj, "quaternion", 4, ""),
                 dict(battery), data)


class ArduPilotPeer:
    """ArduPilot's end of the JSON link on a UDP socket of its own (127.0.0.1, an ephemeral port), talking to the
    simulator at ``target``. ``step`` is one frame (sent, answered, read); ``send`` and ``receive`` are the raw
    datagrams, for what ArduPilot would not send."""

    def __init__(self, target: tuple[str, int], frame_rate: int = START_RATE_HZ, channels: int = 16,
                 resend_s: float = RESEND_S):
        self.target = target
        self.frame_rate, self.channels, self.resend_s = frame_rate, channels, resend_s
        self.frame_count = 0                   # the next frame's
        self.last_packet: bytes | None = None
        self.sent = self.resent = self.answers = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, 0))

    @classmethod
    def for_instance(cls, instance: int, **kw) -> ArduPilotPeer:
        """The peer of the simulator of ``--instance N`` (127.0.0.1:9002 + 10 N)."""
        return cls(Instance(instance).fc_sim_addr, **kw)

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def packet(self, pwm: Sequence[int] = (), frame_count: int | None = None, frame_rate: int | None = None,
               channels: int | None = None) -> bytes:
        """The servo packet of the next frame (or of ``frame_count``), at the peer's rate and channel count unless
        given."""
        return servo_packet(self.frame_rate if frame_rate is None else frame_rate,
                            self.frame_count if frame_count is None else frame_count, pwm,
                            self.channels if channels is None else channels)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.target)
        self.sent += 1

    def receive(self, timeout: float) -> bytes | None:
        """The next datagram from the simulator within ``timeout`` seconds (others are skipped), or None."""
        end = time.monotonic() + timeout
        while True:
            self.sock.settimeout(max(0.0, end - time.monotonic()))
            try:
                data, addr = self.sock.recvfrom(65535)
            except (TimeoutError, BlockingIOError):
                return None
            except ConnectionRefusedError:          # nothing bound there (yet): ArduPilot keeps waiting
                if time.monotonic() >= end:
                    return None
                time.sleep(min(0.01, max(0.0, end - time.monotonic())))
                continue
            if addr == self.target:
                return data
            if time.monotonic() >= end:
                return None

    def step(self, pwm: Sequence[int] = (), timeout: float | None = None) -> State:
        """Frame ``frame_count``: sent, resent every ``resend_s`` until answered (within ``timeout``, default one
        resend period: no resend), the answer read; the next frame is ``frame_count + 1``."""
        data = self.packet(pwm)
        end = time.monotonic() + (self.resend_s if timeout is None else timeout)
        self.send(data)
        self.last_packet = data
        while True:
            answer = self.receive(min(self.resend_s, max(0.0, end - time.monotonic())))
            if answer is not None:
                break
            if time.monotonic() >= end:
                raise NoAnswer(f"no answer from {format_addr(self.target)} to frame {self.frame_count} "
                               f"({self.resent} resends so far)")
            self.send(data)
            self.resent += 1
        self.answers += 1
        self.frame_count += 1
        return parse_state(answer)

    def resend(self, timeout: float = RESEND_S) -> bytes | None:
        """The last frame sent again (ArduPilot's resend after a lost answer); the raw answer, or None."""
        if self.last_packet is None:
            raise RuntimeError("nothing sent yet")
        self.send(self.last_packet)
        self.resent += 1
        return self.receive(timeout)

    def restart(self) -> None:
        """ArduPilot started again on this socket: frames count from 0."""
        self.frame_count = 0
        self.last_packet = None

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> ArduPilotPeer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --- the program: a stand-in for the arducopter binary ----------------------------------------------------------

def sim_rate_hz(defaults: str) -> int | None:
    """SIM_RATE_HZ from arducopter's ``--defaults`` (comma-separated .parm files, later ones win), or None."""
    rate = None
    for path in filter(None, defaults.split(",")):
        rate = read_parm(path).get("SIM_RATE_HZ", rate)
    return None if rate is None else int(rate)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hexlink.testing.ardupilot_peer", allow_abbrev=False,
                                description="ArduPilot's side of the JSON physics link (a stand-in for arducopter "
                                            "--model JSON): sends servo packets to 127.0.0.1:9002 + 10 N and reads "
                                            "the answers. Other arducopter options are accepted and ignored.")
    p.add_argument("--model", default="JSON", help="must be JSON (the only physics backend it plays)")
    p.add_argument("-I", "--instance", type=int, default=0, help="ports + 10 N, as arducopter's -I")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated seconds per wall second (pacing)")
    p.add_argument("--defaults", default="", help="arducopter's .parm files, comma-separated: SIM_RATE_HZ is read")
    p.add_argument("--frame-rate", type=int, default=None,
                   help="the frame rate to walk to [Hz] (default: SIM_RATE_HZ of --defaults, else 1200)")
    p.add_argument("--channels", type=int, choices=sorted(MAGIC), default=16)
    p.add_argument("--pwm", type=int, default=IDLE_PWM_US, help="every motor output's pulse [us] (SERVO1..6)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    p.add_argument("--give-up", type=float, default=30.0,
                   help="exit 3 when a frame is not answered within this many seconds, resends included")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args, _ignored = build_parser().parse_known_args(argv)
    if args.model != "JSON":
        print(f"ardupilot_peer: --model {args.model}: only the JSON physics backend is played", file=sys.stderr)
        return 2
    target_rate = args.frame_rate or sim_rate_hz(args.defaults) or START_RATE_HZ
    stop_on_signals()
    peer = ArduPilotPeer.for_instance(args.instance, frame_rate=START_RATE_HZ, channels=args.channels)
    pwm = [args.pwm] * 6
    wall0 = time.monotonic()
    state: State | None = None
    reason = "duration reached"
    try:
        while args.duration is None or state is None or state.timestamp < args.duration:
            state = peer.step(pwm, timeout=args.give_up)
            if peer.answers == 1:
                print(f"ardupilot_peer linked: {format_addr(peer.address)} -> {format_addr(peer.target)}", flush=True)
            elif int(state.timestamp) != int(state.timestamp - 1.0 / peer.frame_rate):
                print(f"ardupilot_peer: {int(state.timestamp)} s simulated, frame {peer.frame_count - 1}, "
                      f"{peer.frame_rate} Hz", flush=True)
            if peer.frame_rate != target_rate:
                peer.frame_rate += 1 if target_rate > peer.frame_rate else -1
            ahead = state.timestamp / args.speedup - (time.monotonic() - wall0) if args.speedup > 0 else 0.0
            if ahead > 0.001:
                time.sleep(ahead)
    except Stopped as exc:
        reason = f"signal {exc}"
    except NoAnswer as exc:
        print(f"ardupilot_peer: error: {exc}", file=sys.stderr, flush=True)
        return 3
    except BadState as exc:
        print(f"ardupilot_peer: error: an answer ArduPilot would refuse: {exc}", file=sys.stderr, flush=True)
        return 1
    finally:
        peer.close()
    t = state.timestamp if state is not None else 0.0
    print(f"ardupilot_peer done: {peer.answers} frames answered, {peer.resent} resent, {t:.3f} s simulated "
          f"({reason})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
