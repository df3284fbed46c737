"""ArduPilot's JSON physics backend, transport-free: the servo packet, the motor map, the JSON state and the
physics behind them (``JsonPhysics``). ``sim.links.ardupilot_json`` puts it on UDP (``hexlink sim --protocol
ardupilot-json``), so a real ArduCopter SITL (``arducopter --model JSON``) flies hexlink's physics, disturbances
and noise.

The protocol as implemented (docs/ardupilot.md has it field by field):

- ArduPilot -> here, one UDP datagram per physics frame, little-endian: ``uint16 magic, uint16 frame_rate [Hz],
  uint32 frame_count, uint16 pwm[16]`` (magic 18458, 40 bytes) or ``pwm[32]`` (magic 29569, 72 bytes, with
  SERVO_32_ENABLE). PWMs in microseconds, 0 = no pulse. Anything else is malformed: counted by reason, dropped.
- here -> ArduPilot, to the sender's address: one JSON object framed by newlines (``"\\n{...}\\n"``: ArduPilot
  parses the text between the last two newlines it holds), floats always written with a decimal point or an
  exponent (ArduPilot refused integers): ``timestamp`` [s, physics time], ``imu.gyro`` [rad/s, body FRD],
  ``imu.accel_body`` [m/s^2, body FRD, the specific force of ``sim.imu``], ``position`` [m, NED from home],
  ``velocity`` [m/s, NED], ``quaternion`` [w, x, y, z, body FRD -> NED], ``battery.voltage`` [V] and
  ``battery.current`` [A] of the simulated pack (``sim.battery``).

Lockstep on ``frame_count``: a new frame applies its motor PWMs and steps the physics by 1 / frame_rate
(``--physics-substeps`` RK4 steps, default 1), then answers the new state. ArduPilot advances its clock by the
difference of our timestamps, so time is the count of frames stepped, whatever the wall clock does. A packet
with the frame_count of the last one is ArduPilot's resend (it resends after 1 s without an answer): it is
answered again with the same bytes, and the physics does not move. A frame_count that jumps ahead is a gap
(counted; the physics still steps one frame, since ArduPilot's time follows ours). A frame_count of 0 after a
higher one, or any lower frame_count from a new sender, is ArduPilot restarted: a **reset**, a fresh vehicle at
t = 0 (the previous flight's state log is kept as ``sim_states.reset<N>.f64``). A lower frame_count from the same
sender is a late copy: counted, ignored.

The sender of the first valid packet is the peer; while it is heard from (``PEER_RELEASE_S``), valid packets from
anyone else are counted as foreign and dropped; after that silence, the next valid sender takes over.

Motors: ArduCopter's outputs (SERVO1..6) are mapped to the simulator's rotors explicitly, by geometry: each
output's arm angle and propeller direction in ArduCopter's hexa table for the frame type (``ARDUCOPTER_HEXA``)
is matched to the rotor at that azimuth spinning that way (``motor_map``). The shipped vehicle's rotors are
ArduCopter's HEXA PLUS (FRAME_TYPE 0) rotor for rotor; a vehicle file with rotors at +-30, +-90, +-150 degrees
maps to HEXA X (FRAME_TYPE 1).
"""

from __future__ import annotations

import logging
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from hexlink.link.airframe import Rotors
from hexlink.link.endpoints import format_addr
from hexlink.link.frames import quat_nwu_to_ned
from hexlink.link.kinematics import euler_to_quat
from hexlink.link.logs import StateLog, close_aside
from hexlink.link.stats import Histogram, percentiles_ms
from hexlink.link.udp import PeerLock
from hexlink.link.wire import PWM_VALID_US
from sim.disturbances import DisturbanceSpec
from sim.imu import Imu, ImuNoiseSpec, gyro_frd
from sim.noise import NoiseSpec
from sim.params import VehicleParams
from sim.simulator import Simulator

link_log = logging.getLogger("hexlink.sim.link")

MAGIC_16, MAGIC_32 = 18458, 29569
_HEADER = struct.Struct("<HHI")
_PWM = {MAGIC_16: struct.Struct("<16H"), MAGIC_32: struct.Struct("<32H")}
PACKET_BYTES = {MAGIC_16: _HEADER.size + 32, MAGIC_32: _HEADER.size + 64}     # 40 and 72
FRAME_RATE_HZ = (10, 20000)        # what a frame_rate may be (ArduPilot's SIM_RATE_HZ; 1200 by default)
DEFAULT_FRAME_RATE_HZ = 1200
PEER_RELEASE_S = 1.5               # a peer silent this long may be replaced (ArduPilot resends every 1 s)
N_ROTORS = 6

CW, CCW = -1, 1                    # propeller direction seen from above, as the rotor table's ``spin``
# ArduCopter's hexa frames (FRAME_CLASS 2; AP_MotorsMatrix): for outputs SERVO1..SERVO6, the arm's angle
# clockwise from the nose [deg] and the propeller's direction. Facts of ArduCopter's mixer, written as data.
ARDUCOPTER_HEXA: dict[int, tuple[str, tuple[tuple[float, int], ...]]] = {
    0: ("PLUS", ((0.0, CW), (180.0, CCW), (-120.0, CW), (60.0, CCW), (-60.0, CCW), (120.0, CW))),
    1: ("X", ((90.0, CW), (-90.0, CCW), (-30.0, CW), (150.0, CCW), (30.0, CCW), (-150.0, CW))),
}
ANGLE_TOLERANCE_DEG = 0.5


# --- ArduPilot -> physics: the servo packet -------------------------------------------------------------------

class MalformedPacket(ValueError):
    """A datagram that is not one of ArduPilot's servo packets; ``reason`` names the first thing wrong."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class ServoPacket(NamedTuple):
    frame_rate: int               # Hz: the step ArduPilot asks for is 1 / frame_rate
    frame_count: int              # increments each frame, restarts with ArduPilot
    pwm: tuple[int, ...]          # 16 or 32 pulse widths [us], 0 = no pulse


def parse_servo_packet(data: bytes) -> ServoPacket:
    """One servo packet, or ``MalformedPacket`` (reasons: short, magic, length, frame_rate)."""
    if len(data) < _HEADER.size:
        raise MalformedPacket("short", f"{len(data)} bytes")
    magic, rate, count = _HEADER.unpack_from(data)
    pwm_struct = _PWM.get(magic)
    if pwm_struct is None:
        raise MalformedPacket("magic", str(magic))
    if len(data) != PACKET_BYTES[magic]:
        raise MalformedPacket("length", f"{len(data)} bytes for magic {magic}")
    if not FRAME_RATE_HZ[0] <= rate <= FRAME_RATE_HZ[1]:
        raise MalformedPacket("frame_rate", f"{rate} Hz")
    return ServoPacket(rate, count, pwm_struct.unpack_from(data, _HEADER.size))


def encode_servo_packet(frame_rate: int, frame_count: int, pwm: tuple[int, ...] | list[int]) -> bytes:
    """A servo packet as ArduPilot sends it (16 or 32 channels): for tests and benchmarks."""
    magic = MAGIC_16 if len(pwm) == 16 else MAGIC_32
    if len(pwm) not in (16, 32):
        raise ValueError("a servo packet has 16 or 32 channels")
    return _HEADER.pack(magic, frame_rate, frame_count) + _PWM[magic].pack(*pwm)


# --- the motor map -------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MotorMap:
    """Which simulator rotor each of ArduCopter's motor outputs drives: output k (SERVO k+1) -> ``rotor_of[k]``."""

    frame_type: int
    name: str
    rotor_of: tuple[int, ...]

    def rotor_pwm(self, pwm: tuple[int, ...]) -> list[int]:
        """The six rotors' pulse widths, in the simulator's rotor order, from ArduPilot's output channels."""
        out = [0] * N_ROTORS
        for k, i in enumerate(self.rotor_of):
            out[i] = pwm[k]
        return out

    def describe(self) -> str:
        return f"HEXA {self.name} (FRAME_TYPE {self.frame_type}): " + ", ".join(
            f"SERVO{k + 1}->rotor {i + 1}" for k, i in enumerate(self.rotor_of))


def _angle_diff_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def motor_map(rotors: Rotors, frame_type: int | None = None) -> MotorMap:
    """Match ArduCopter's hexa layout to the rotor table (azimuth counter-clockwise from the nose seen from
    above, ``spin`` +1 counter-clockwise): output k at angle a clockwise is the rotor at azimuth -a with the same
    propeller direction. ``frame_type`` None takes the layout that fits; ValueError if none (or not that) does."""
    types = [frame_type] if frame_type is not None else sorted(ARDUCOPTER_HEXA)
    problems = []
    for ft in types:
        if ft not in ARDUCOPTER_HEXA:
            raise ValueError(f"FRAME_TYPE {ft} is not one of ArduCopter's hexa layouts mapped here "
                             f"({', '.join(f'{k} {v[0]}' for k, v in ARDUCOPTER_HEXA.items())})")
        name, outputs = ARDUCOPTER_HEXA[ft]
        rotor_of = []
        for k, (angle_cw, direction) in enumerate(outputs):
            match = [i for i, (az, s) in enumerate(zip(rotors.azimuth_deg, rotors.spin))
                     if _angle_diff_deg(az, -angle_cw) <= ANGLE_TOLERANCE_DEG and s == direction]
            if len(match) != 1:
                problems.append(f"{name}: no rotor at {-angle_cw:g} deg spinning "
                                f"{'CW' if direction == CW else 'CCW'} for SERVO{k + 1}")
                break
            rotor_of.append(match[0])
        else:
            if len(set(rotor_of)) == N_ROTORS:
                return MotorMap(ft, name, tuple(rotor_of))
            problems.append(f"{name}: two outputs on one rotor")
    raise ValueError("the vehicle's rotors match no ArduCopter hexa layout: " + "; ".join(problems))


# --- physics -> ArduPilot: the JSON state -----------------------------------------------------------------------

_STATE_FORMAT = ('\n{"timestamp":%r,"imu":{"gyro":[%r,%r,%r],"accel_body":[%r,%r,%r]},'
                 '"position":[%r,%r,%r],"velocity":[%r,%r,%r],"quaternion":[%r,%r,%r,%r],'
                 '"battery":{"voltage":%r,"current":%r}}\n')


def encode_state(t: float, gyro: tuple, accel: tuple, pos_ned: tuple, vel_ned: tuple, quat_ned: tuple,
                 battery: tuple[float, float] = (16.8, 0.0)) -> bytes:
    """The JSON answer. Python's float repr always has a '.' or an exponent (never '0'), and round-trips.
    ``battery`` is the pack's (voltage [V], current [A]): ArduPilot's JSON backend reads ``battery.voltage`` and
    ``battery.current`` (SIM_JSON's key table) into its simulated power monitor; a build without them ignores
    the keys."""
    values = (float(t), *map(float, gyro), *map(float, accel), *map(float, pos_ned), *map(float, vel_ned),
              *map(float, quat_ned), *map(float, battery))
    for v in values:
        if v - v != 0.0:                         # NaN or infinite: not JSON, and not a state
            raise ValueError("the physics state is not finite")
    return (_STATE_FORMAT % values).encode("ascii")


# --- the physics behind the link ------------------------------------------------------------------------------

class JsonPhysics:
    """The vehicle side of the JSON link without a socket: ``handle(datagram, sender)`` returns the answer to
    send back (or None), and counts everything. ``sim.links.ardupilot_json`` puts it on UDP; the tests drive it.
    The first sender of a valid packet is the peer (``PeerLock``); after ``PEER_RELEASE_S`` of its silence the
    next one takes over."""

    def __init__(self, vehicle: VehicleParams, fidelity: str = "rigid_body",
                 disturbances: DisturbanceSpec | None = None, noise: NoiseSpec | None = None,
                 imu_noise: ImuNoiseSpec | None = None, substeps: int = 1, state_log: Path | None = None,
                 clock=time.monotonic):
        if not 1 <= substeps <= 100:
            raise ValueError(f"physics substeps must be in 1..100, got {substeps}")
        self.vehicle, self.fidelity, self.substeps = vehicle, fidelity, substeps
        self.disturbances, self.noise, self.imu_noise = disturbances, noise, imu_noise
        self.map = motor_map(vehicle.rotors)
        self.clock = clock
        self.pwm_lo, self.pwm_hi = PWM_VALID_US
        self.state_log_path = state_log
        self.states: StateLog | None = None
        self.frame_rate = DEFAULT_FRAME_RATE_HZ
        self.counts = dict(frames=0, duplicates=0, gaps=0, frames_missed=0, late=0, resets=0, malformed=0,
                           rejected=0, foreign=0, peer_changes=0, rate_changes=0)
        self.malformed_reasons: dict[str, int] = {}
        self.lock = PeerLock(PEER_RELEASE_S)
        self.last_count: int | None = None
        self.answer: bytes | None = None
        self.linked_at: float | None = None
        self.arrivals = Histogram()           # wall time between servo packets that stepped the physics
        self.compute = Histogram()            # wall time from a packet's receipt to its answer (bounded: 33 KiB)
        self._last_arrival: float | None = None
        self._new_vehicle()

    @property
    def peer(self) -> tuple[str, int] | None:
        return self.lock.peer

    @property
    def peer_heard(self) -> float:
        """When the peer last sent a valid packet (``clock`` time)."""
        return self.lock.last_heard

    # --- the vehicle -------------------------------------------------------------------------------------------
    def _new_vehicle(self) -> None:
        dt = 1.0 / (self.frame_rate * self.substeps)
        self.sim = Simulator(self.vehicle, self.fidelity, dt, self.disturbances, self.noise)
        self.imu = Imu(self.vehicle.body.gravity_mps2, self.imu_noise)
        self._seg_t0, self._seg_k = 0.0, 0          # time and frames since the frame rate last changed
        if self.state_log_path is not None:
            self.states = StateLog(self.state_log_path)
            self.states.append(self.sim.t, self.sim.euler_state())

    def _reset(self) -> None:
        """ArduPilot restarted: a fresh vehicle at t = 0; the state log so far is kept under another name."""
        self.counts["resets"] += 1
        if self.states is not None:
            close_aside(self.states, self.counts["resets"])
        clipped = self.imu.clipped
        self._new_vehicle()
        self.imu.clipped += clipped
        self.last_count = None
        self.answer = None
        link_log.warning("ArduPilot restarted (frame_count back to the start): the physics is reset to t = 0")

    def _valid_pwm(self, pwm: tuple[int, ...]) -> bool:
        lo, hi = self.pwm_lo, self.pwm_hi
        return all(p == 0 or lo <= p <= hi for p in pwm[:N_ROTORS])

    # --- one datagram ----------------------------------------------------------------------------------------
    def handle(self, data: bytes, sender: tuple[str, int]) -> bytes | None:
        """The answer to one datagram from ``sender`` (None: nothing to send back)."""
        received = self.clock()
        c = self.counts
        try:
            pkt = parse_servo_packet(data)
        except MalformedPacket as exc:
            c["malformed"] += 1
            self.malformed_reasons[exc.reason] = self.malformed_reasons.get(exc.reason, 0) + 1
            return None
        if not self._valid_pwm(pkt.pwm):
            c["rejected"] += 1
            return None
        lock = self.lock
        if not lock.admits(sender, received):
            c["foreign"] += 1
            return None
        new_peer = lock.peer is not None and sender != lock.peer
        lock.heard(sender, received)
        if new_peer:
            c["peer_changes"] += 1
        last = self.last_count
        if last is not None:
            if pkt.frame_count == last:
                c["duplicates"] += 1
                return self.answer
            if pkt.frame_count < last:
                if pkt.frame_count != 0 and not new_peer:
                    c["late"] += 1
                    return None
                self._reset()
            elif pkt.frame_count > last + 1:
                c["gaps"] += 1
                c["frames_missed"] += pkt.frame_count - last - 1
        if self.linked_at is None:
            self.linked_at = received
        if self._last_arrival is not None:
            self.arrivals.add(received - self._last_arrival)
        self._last_arrival = received
        self.answer = self._step(pkt)
        self.last_count = pkt.frame_count
        c["frames"] += 1
        self.compute.add(self.clock() - received)
        return self.answer

    def _step(self, pkt: ServoPacket) -> bytes:
        """Apply the PWMs and step 1 / frame_rate. Time runs on exact multiples of the frame's step since the last
        change of rate (ArduPilot measures its rate from our timestamps, so they must not wander)."""
        sim, states, n = self.sim, self.states, self.substeps
        if pkt.frame_rate != self.frame_rate:
            if self.counts["frames"]:
                self.counts["rate_changes"] += 1
            self.frame_rate = pkt.frame_rate
            self._seg_t0, self._seg_k = sim.t, 0
        frame_dt = 1.0 / self.frame_rate
        h = frame_dt / n
        sim.dt = h
        sim.set_pwm(self.map.rotor_pwm(pkt.pwm))
        v0 = sim.velocity()
        if states is None:
            sim.advance_by(h, n)
            self._seg_k += 1
            sim.t = self._seg_t0 + self._seg_k * frame_dt
        else:
            for i in range(n):
                sim.advance_by(h)
                if i == n - 1:
                    self._seg_k += 1
                    sim.t = self._seg_t0 + self._seg_k * frame_dt
                states.append(sim.t, sim.euler_state())
        sim.discharge(frame_dt)
        return self.state_answer(v0, frame_dt)

    def state_answer(self, v_before: tuple[float, float, float], frame_dt: float) -> bytes:
        """The JSON state after a frame of ``frame_dt`` that started at velocity ``v_before`` (sensor noise drawn once
        here, so a resend repeats it)."""
        sim = self.sim
        q = sim.quaternion()
        accel = self.imu.step_reading(v_before, sim.velocity(), frame_dt, q)
        f = sim.sensor_frame()                  # with the sensor frame's noise if there is any
        if sim.noise is not None:
            q = euler_to_quat(f.roll, f.pitch, f.yaw)
        return encode_state(sim.t, gyro_frd(f.p, f.q, f.r), accel, (f.x, -f.y, -f.z), (f.vx, -f.vy, -f.vz),
                            quat_nwu_to_ned(q), (sim.battery.voltage_v, sim.battery.current_a))

    def flush(self) -> None:
        if self.states is not None:
            self.states.maybe_flush()

    def close(self) -> None:
        if self.states is not None:
            self.states.close()

    def link_summary(self) -> dict:
        return {**self.counts, "malformed_reasons": dict(sorted(self.malformed_reasons.items())),
                "accel_clipped": self.imu.clipped, "frame_rate_hz": self.frame_rate,
                "peer": format_addr(self.peer) if self.peer else None,
                "inter_arrival_ms": percentiles_ms(self.arrivals), "compute_ms": percentiles_ms(self.compute)}
