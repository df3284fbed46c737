"""The sampled closed loop in-process, written once: a simulated vehicle, a flight controller ticking at a fixed rate,
and the two directions of the sim link between them, without sockets.

Per controller tick (the SITL pair's scheme, in simulated time): the simulator's sensor frame goes down the sensor
path (``Frames``: every frame at once, or the frames the link's fault model delivers, the newest held); the flight
controller (a ``FlightSide``: a control law on a scripted reference, the flight-controller core through the sim
link's codec, or the autopilot) answers the frame it flies on with a ``Command``; the command goes up the answer path
(``Answers``: at once, held back by whole physics steps, or through the link's fault model in time); then the
physics runs ``substeps`` RK4 steps. ``hexlink.flight.closed_loop.run`` and the missions of ``hexlink.flight.mission``
fly this loop; the batch kernel (``hexlink.flight.kernel``) flies the same scheme compiled, for many vehicles.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from typing import NamedTuple, Protocol

import numpy as np

from firmware_model.control.control_law import ControlLaw
from firmware_model.flight import FlightCore, frame_time_s
from firmware_model.reference import Reference
from hexlink.flight.metrics import IaeAccumulator
from hexlink.flight.sensor_link import READY_SLACK_S
from hexlink.link.faults import FaultModel
from hexlink.link.state import SensorFrame
from hexlink.link.wire import (
    FC_COMPONENT_ID,
    SIM_COMPONENT_ID,
    Codec,
    FrameAssembler,
    decode_motor_answer,
    encode_sensor_frame,
    encode_servo_output,
    frame_time_us,
)
from sim.simulator import Simulator

LIFT_OFF_M = 0.05          # a flight lifted off when the vehicle rose above this once


class Command(NamedTuple):
    """What a flight controller sends the simulator for one tick: squared rotor speeds (a control law's output in
    the simulator's units) or six ESC pulse widths [us] (what crosses the sim link), and the wrench U1..U4 it
    commanded (for the traces)."""

    omega_sq: Sequence[float] | None
    pwm: Sequence[int] | None
    wrench: tuple[float, float, float, float]

    def apply(self, sim: Simulator) -> None:
        if self.pwm is None:
            sim.set_command(self.omega_sq)
        else:
            sim.set_pwm(self.pwm)


class FlightSide(Protocol):
    """The flight controller of an in-process flight."""

    def tick(self, tick: int, t_us: int, frame: SensorFrame, sim_t: float) -> Command:
        """Tick ``tick`` of the loop, on the frame of time ``t_us`` (the newest the sensor path delivered);
        ``sim_t`` is the simulator's time now."""
        ...


class LawSide:
    """A control law flying a scripted reference: the frame's time picks the setpoint. ``detections``: (time,
    motor) at which the law is told a motor died, so it mixes without it (a real autopilot's motor-loss handling)."""

    def __init__(self, law: ControlLaw, reference: Reference, rate_hz: float,
                 detections: Sequence[tuple[float, int]] = ()):
        self.law, self.reference, self.period = law, reference, 1.0 / rate_hz
        self.detections = list(detections)

    def lose_motors(self, sim_t: float) -> None:
        while self.detections and self.detections[0][0] <= sim_t + 1e-12:
            self.law.lose_motor(self.detections.pop(0)[1])

    def tick(self, tick: int, t_us: int, frame: SensorFrame, sim_t: float) -> Command:
        self.lose_motors(sim_t)
        t = frame_time_s(t_us)
        w2 = self.law.tick(frame, self.reference.at(t), self.period, t)
        return Command(w2, None, self.law.last_wrench)


class WireSide(LawSide):
    """The lockstep sim link without sockets: the frame packed into the sim link's MAVLink messages and parsed back,
    the flight controller's core (``FlightCore``) answering with whole-microsecond PWMs in a SERVO_OUTPUT_RAW, parsed
    back by the simulator. A lockstep SITL flight gives the same numbers bit for bit."""

    def __init__(self, law: ControlLaw, reference: Reference, rate_hz: float,
                 detections: Sequence[tuple[float, int]] = ()):
        super().__init__(law, reference, rate_hz, detections)
        self.sim_codec = Codec(1, SIM_COMPONENT_ID)
        self.fc_codec = Codec(1, FC_COMPONENT_ID)
        self.assembler = FrameAssembler()
        self.core = FlightCore(law, rate_hz, reference)
        esc = law.model.esc
        self.pwm_range = (esc.pwm_min_us, esc.pwm_max_us)

    def tick(self, tick: int, t_us: int, frame: SensorFrame, sim_t: float) -> Command:
        self.lose_motors(sim_t)
        datagram = b"".join(encode_sensor_frame(self.sim_codec, t_us, frame))
        (got,), _ = self.assembler.feed(self.fc_codec.parse(datagram))
        answer = encode_servo_output(self.fc_codec, got.t_us, self.core.step(got.t_us, got.frame))
        (msg,) = self.sim_codec.parse(answer)
        return Command(None, decode_motor_answer(msg, *self.pwm_range).pwm_us, self.law.last_wrench)


class Frames:
    """The sensor path: with ``sources`` (for each tick, the tick whose frame the controller flies on, -1 before the
    first arrives: ``hexlink.flight.sensor_link.frame_sources``) the frames the link's faults deliver, the newest
    held while none newer arrives; without, every frame at once."""

    def __init__(self, rate_hz: float, sources: np.ndarray | None = None):
        self.rate_hz = rate_hz
        self.sources = sources
        self._sent: dict[int, SensorFrame] = {}

    def deliver(self, tick: int, t_us: int, frame: SensorFrame) -> tuple[int, SensorFrame] | None:
        """(time [us], frame) the controller flies on at this tick, or None (no frame has arrived yet)."""
        if self.sources is None:
            return t_us, frame
        self._sent[tick] = frame
        src = int(self.sources[tick])
        if src < 0:
            return None
        for old in [k for k in self._sent if k < src]:
            del self._sent[old]
        return frame_time_us(src, self.rate_hz), self._sent[src]


class Answers:
    """The answer path. With ``faults`` (the link's fault model of this direction) each answer arrives after its
    fate's delay, in time, and the newest one due by a tick is applied at that tick (the realtime SITL's simulator
    applies the newest answer it has); else each is applied ``delay_steps`` physics steps after it was computed
    (0: at once), at the step it falls due."""

    def __init__(self, delay_steps: int = 0, faults: FaultModel | None = None):
        self.delay_steps, self.faults = delay_steps, faults
        self._by_step: deque[tuple[int, Command]] = deque()
        self._by_time: list[tuple[float, Command]] = []

    def send(self, now: float, t_us: int, steps: int, command: Command) -> None:
        if self.faults is None:
            self._by_step.append((steps + self.delay_steps, command))
            return
        for delay, _ in self.faults.decide(b"", now, now, t_us).copies:
            self._by_time.append((now + delay, command))

    def due_at_tick(self, now: float) -> Command | None:
        if not self._by_time:
            return None
        due = [a for a in self._by_time if a[0] <= now + READY_SLACK_S]
        if not due:
            return None
        self._by_time = [a for a in self._by_time if a[0] > now + READY_SLACK_S]
        return due[-1][1]

    def due_at_step(self, steps: int) -> Command | None:
        pending, command = self._by_step, None
        while pending and pending[0][0] <= steps:
            command = pending.popleft()[1]
        return command


class LoopClock:
    """The wall clock of an in-process flight: tick x period, set by the loop at the start of each tick (a flight
    controller that reads a wall clock, such as the autopilot's link-health checks, is given this one)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class SampledLoop:
    """One vehicle, one flight controller and the link between them, ticking at ``rate_hz`` with ``substeps``
    physics steps per tick. ``reference``: integrate eq (31)'s IAE against it; ``record_every``: keep every n-th
    physics step's true state and wrench in force (0: none); ``clock``: the flight's wall clock, kept at the tick's
    time."""

    def __init__(self, sim: Simulator, rate_hz: float, substeps: int, side: FlightSide, frames: Frames | None = None,
                 answers: Answers | None = None, reference: Reference | None = None, record_every: int = 0,
                 clock: LoopClock | None = None):
        self.sim, self.rate_hz, self.substeps, self.side = sim, rate_hz, substeps, side
        self.clock = clock or LoopClock()
        self.frames = frames or Frames(rate_hz)
        self.answers = answers or Answers()
        self.iae = IaeAccumulator(reference.at, sim.t, *sim.truth()[:4]) if reference is not None else None
        self.record_every = record_every
        self.rec_t: list[float] = []
        self.rec_y: list[tuple[float, ...]] = []
        self.rec_u: list[tuple[float, ...]] = []
        self.in_force: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self.lifted_off = False
        self.tick = 0

    def fly(self, ticks: int, after_tick: Callable[[SampledLoop], bool] | None = None) -> None:
        """Fly ``ticks`` ticks, or until ``after_tick`` (called after each) says to stop."""
        sim, sub, period, every = self.sim, self.substeps, 1.0 / self.rate_hz, self.record_every
        frames, answers, iae, clock = self.frames, self.answers, self.iae, self.clock
        for tick in range(self.tick, self.tick + ticks):
            self.tick = tick + 1
            now = clock.now = tick * period
            t_us = frame_time_us(tick, self.rate_hz)
            got = frames.deliver(tick, t_us, sim.sensor_frame())
            if got is not None:
                answers.send(now, t_us, sim.steps, self.side.tick(tick, got[0], got[1], sim.t))
            command = answers.due_at_tick(now)
            if command is not None:
                command.apply(sim)
                self.in_force = command.wrench
            for j in range(sub):
                command = answers.due_at_step(sim.steps)
                if command is not None:
                    command.apply(sim)
                    self.in_force = command.wrench
                if every and (tick * sub + j) % every == 0:
                    self.record()
                sim.advance(1)
                if iae is not None:
                    truth = sim.truth()
                    iae.add(sim.t, truth[0], truth[1], truth[2], truth[3])
                if sim.x[2] > LIFT_OFF_M:
                    self.lifted_off = True
            if after_tick is not None and after_tick(self):
                return

    def record(self) -> None:
        self.rec_t.append(self.sim.t)
        self.rec_y.append(self.sim.truth())
        self.rec_u.append(self.in_force)
