"""PX4's simulator link (``--protocol px4``): the vehicle behind PX4's ``simulator_mavlink`` module, MAVLink 2 over
TCP, as Gazebo and jMAVSim serve it.

- The simulator is the TCP server, on 127.0.0.1:4560 + N (``--bind``; PX4's own instance N uses that port); PX4
  connects to it, retrying until it gets through, with TCP_NODELAY on both ends. One peer at a time: a connection
  that arrives while PX4 is connected waits, unserved, until that one goes away (a restarted PX4 may connect before
  the old connection's end is read). When PX4 goes away (its connection closes) the next connection is served, and
  the vehicle starts afresh at t = 0, as a restarted PX4 expects.
- Each step is one IMU period of the sensor suite (``[sensors.imu] rate_hz``): the simulator sends the step's
  HIL_SENSOR (``id`` 0: PX4 sets its clock from its ``time_usec`` and runs one lockstep step), any HIL_GPS due, the
  truth as HIL_STATE_QUATERNION, and a HEARTBEAT once a simulated second (``sim.links.raw_sensors``); then the
  physics runs the period in ``--physics-substeps`` steps.
- PX4 answers with HIL_ACTUATOR_CONTROLS. Once the first with the lockstep flag has arrived (PX4 has booted), every
  step waits for the one answering it (its ``time_usec`` is PX4's clock, that step's HIL_SENSOR time) before the
  physics moves: lockstep. Before it, the sensors run on ``--speedup`` x the wall clock so PX4 can boot.
  ``controls[0..5]`` drive the motors in the order of ArduCopter's hexa PLUS or X, whichever fits the vehicle's rotor
  table (``sim.ardupilot_json.motor_map``; the X order is also PX4's Hexarotor x), 0..1 of the ESC's PWM range; with
  the armed bit (``mode`` & 128) clear the motors stop. ``px4_rotor_params`` gives PX4 that geometry. A missing answer
  is waited for ``--answer-timeout`` x (``--retries`` + 1), then the step goes on with the last controls, counted.
- Everything else from PX4 (its SET_MESSAGE_INTERVAL for the truth, which is sent every step anyway, COMMAND_LONGs)
  is counted and ignored; bytes that are not MAVLink, messages from another system after the first, and controls
  that are not finite are counted and dropped.
"""

from __future__ import annotations

import errno
import logging
import math
import select
import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.clock import Pacer
from hexlink.link.endpoints import LOOPBACK, format_addr, parse_addr
from hexlink.link.logs import StateLog, TlogWriter, close_aside
from hexlink.link.wire import SIM_COMPONENT_ID, Codec
from sim.ardupilot_json import motor_map
from sim.links.raw_sensors import RawSensors
from sim.serve import Session, SummaryParts
from sim.simulator import Simulator

PX4_SIM_PORT = 4560           # + PX4's instance number
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED        # 128, in HIL_ACTUATOR_CONTROLS.mode
LOCKSTEP = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
PX4_ROTORS_FILE = "px4_rotors.params"    # with --log-dir: the vehicle's geometry for PX4 (px4_rotor_params)
SEND_STALL_S = 5.0            # PX4 reading nothing this long while the simulator sends: the connection is dropped
IDLE_S = 0.5                  # waiting for PX4 this long with nothing heard: the loop checks its silence
RECV_BYTES = 65536
log = logging.getLogger("hexlink.sim")
link_log = logging.getLogger("hexlink.sim.link")


def px4_sim_addr(instance: int) -> tuple[str, int]:
    return (LOOPBACK, PX4_SIM_PORT + instance)


def px4_rotor_params(rotors) -> list[str]:
    """PX4's control-allocation geometry for the vehicle's rotors, in the order its outputs drive them
    (``motor_map``): ``param set-default`` lines for an airframe file or the px4 shell. Body FRD (x forward, y
    right) in metres; KM, the yaw moment per thrust, positive for a counter-clockwise rotor."""
    m = motor_map(rotors)
    km = rotors.yaw_drag_coeff / rotors.thrust_coeff
    lines = ["param set-default CA_AIRFRAME 0", "param set-default MAV_TYPE 13",
             f"param set-default CA_ROTOR_COUNT {len(m.rotor_of)}"]
    for k, i in enumerate(m.rotor_of):
        az = math.radians(rotors.azimuth_deg[i])
        px, py = rotors.arm_length_m * math.cos(az), -rotors.arm_length_m * math.sin(az)
        lines += [f"param set-default CA_ROTOR{k}_PX {round(px, 4) + 0.0:.4f}",
                  f"param set-default CA_ROTOR{k}_PY {round(py, 4) + 0.0:.4f}",
                  f"param set-default CA_ROTOR{k}_KM {km * rotors.spin[i]:.4f}"]
    return lines


class Px4Link:
    """The vehicle as PX4's simulator (``sim.serve.PhysicsLink``)."""

    flush_every = 250

    def __init__(self, session: Session):
        opts = session.opts
        if opts.clock != "lockstep":
            raise ValueError("--protocol px4 is lockstepped by PX4's HIL_SENSOR time: --clock realtime does not "
                             "apply")
        self.session, self.opts, self.stop = session, opts, session.stop
        self.vehicle = session.vehicle
        params = self.vehicle.params
        self.map = motor_map(params.rotors)
        self.imu_hz = params.sensors.imu.rate_hz
        self.substeps = opts.physics_substeps or 1
        self.pwm_lo, self.pwm_hi = params.esc.pwm_min_us, params.esc.pwm_max_us
        bind = parse_addr(opts.bind) if opts.bind else px4_sim_addr(opts.instance)
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind(bind)
        except OSError as exc:
            self.server.close()
            hint = " (another simulator on that PX4 instance?)" if exc.errno == errno.EADDRINUSE else ""
            raise OSError(exc.errno, f"PX4 link: cannot listen on {format_addr(bind)}: {exc.strerror}{hint}") \
                from None
        self.server.listen(1)
        self.local = self.server.getsockname()
        self.conn: socket.socket | None = None
        self.peer: tuple[str, int] | None = None
        self.peer_system: int | None = None
        tlog = session.log_path("sim_link.tlog")
        self.tlog = TlogWriter(tlog) if tlog else None
        rotor_file = session.log_path(PX4_ROTORS_FILE)
        if rotor_file is not None:
            rotor_file.parent.mkdir(parents=True, exist_ok=True)
            rotor_file.write_text("\n".join(px4_rotor_params(params.rotors)) + "\n")
        self.states: StateLog | None = None
        self.counts = dict(sensor_steps=0, answers=0, waits_timed_out=0, late_answers=0, rejected_answers=0,
                           other_messages=0, foreign_messages=0, connections=0, resets=0,
                           bytes_in=0, bytes_out=0, send_errors=0)
        self.pacer = Pacer(opts.speedup)
        self._new_vehicle()

    # --- the vehicle -------------------------------------------------------------------------------------------
    def _new_vehicle(self) -> None:
        self._sim = self.vehicle.simulator(1.0 / (self.imu_hz * self.substeps))
        self.raw = RawSensors(self.vehicle.params, self.vehicle.sensor_faults)
        self.raw.observe(self._sim, self._sim.velocity(), self._sim.dt)
        self.codec = Codec(self.opts.instance + 1, SIM_COMPONENT_ID)
        self.k = 0                              # IMU steps so far
        self.lockstep = False                   # PX4 answering: wait for each step's answer
        self.controls: tuple[float, ...] = (0.0,) * 6
        self.armed = False
        self.last_answer_us = -1
        path = self.session.state_log_path
        if path is not None:
            if self.states is not None:
                close_aside(self.states, self.counts["resets"])
            self.states = StateLog(path)
            self.states.append(self._sim.t, self._sim.euler_state())
        self.pacer = Pacer(self.opts.speedup)

    @property
    def sim(self) -> Simulator:
        return self._sim

    @property
    def ticks(self) -> int:
        return self.k

    # --- what the serve loop asks ------------------------------------------------------------------------------
    def ready(self) -> str:
        return (f"{format_addr(self.local)} (TCP), PX4 simulator link, IMU {self.imu_hz:g} Hz x {self.substeps} "
                f"physics step(s), plant {self.opts.plant}, motors {self.map.describe()}")

    def start(self) -> None:
        pass

    def finished(self) -> bool:
        d = self.opts.duration
        return d is not None and self._sim.t >= d - 1e-9

    def linked(self, after_s: float) -> str:
        return f"PX4 connected from {format_addr(self.peer)} after {after_s:.2f} s"

    def never_heard(self, timeout_s: float) -> str:
        return (f"PX4 did not connect to {format_addr(self.local)} within {timeout_s:g} s (is px4 running with "
                f"instance {self.opts.instance} and the 'none' simulator?)")

    def fell_silent(self, silent_s: float) -> str:
        return f"PX4 has sent nothing for {silent_s:.1f} s"

    def done(self) -> str:
        c = self.counts
        return f"{c['answers']} answers, {c['waits_timed_out']} timed out, {c['resets']} resets"

    # --- the connection ----------------------------------------------------------------------------------------
    def _accept(self, timeout_s: float) -> bool:
        ready, _, _ = select.select([self.server], [], [], timeout_s)
        if not ready:
            return False
        try:
            conn, addr = self.server.accept()
        except OSError:                                # gone before it was accepted
            return False
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self.conn, self.peer = conn, addr
        self.peer_system = None                        # a restarted PX4 may have another system id
        self.counts["connections"] += 1
        if self.counts["connections"] > 1:
            self.counts["resets"] += 1
            link_log.warning("PX4 connected again from %s: the vehicle starts afresh at t = 0", format_addr(addr))
            self._new_vehicle()
        self.session.heard(time.monotonic())
        return True

    def _drop(self, why: str) -> None:
        link_log.warning("PX4 link: %s at sim time %.3f s; waiting for PX4 to connect again", why, self._sim.t)
        if self.conn is not None:
            self.conn.close()
        self.conn = None

    def _send(self, bufs: list[bytes]) -> None:
        """The step's messages onto the stream, whole: a PX4 that stops reading for SEND_STALL_S is dropped."""
        data = memoryview(b"".join(bufs))
        if self.tlog:
            self.tlog.write_many(bufs)
        deadline = time.monotonic() + SEND_STALL_S
        sent = 0
        while sent < len(data):
            try:
                sent += self.conn.send(data[sent:])
                continue
            except BlockingIOError:
                pass
            except OSError as exc:
                self.counts["send_errors"] += 1
                self._drop(f"send failed ({exc.strerror})")
                return
            left = deadline - time.monotonic()
            if left <= 0 or self.stop.stop:
                self.counts["send_errors"] += 1
                self._drop(f"PX4 read nothing for {SEND_STALL_S:g} s")
                return
            select.select([], [self.conn], [], min(left, IDLE_S))
        self.counts["bytes_out"] += sent

    def _receive(self, timeout_s: float) -> list:
        """The messages that arrive within ``timeout_s`` (at least one read if any bytes came)."""
        conn = self.conn
        ready, _, _ = select.select([conn], [], [], timeout_s)
        if not ready:
            return []
        try:
            data = conn.recv(RECV_BYTES)
        except BlockingIOError:
            return []
        except OSError as exc:
            self._drop(f"receive failed ({exc.strerror})")
            return []
        if not data:
            self._drop("PX4 closed the connection")
            return []
        self.counts["bytes_in"] += len(data)
        self.session.heard(time.monotonic())
        msgs = self.codec.parse_stream(data)
        if self.tlog:
            self.tlog.write_many([m.get_msgbuf() for m in msgs])
        return msgs

    def _handle(self, msgs: list, step_us: int) -> bool:
        """Apply PX4's answers among ``msgs``; True once the answer to the step at ``step_us`` has come."""
        c = self.counts
        answered = False
        for m in msgs:
            system = m.get_srcSystem()
            if self.peer_system is None:
                self.peer_system = system
            elif system != self.peer_system:
                c["foreign_messages"] += 1
                continue
            if m.get_type() != "HIL_ACTUATOR_CONTROLS":
                c["other_messages"] += 1
                continue
            controls = tuple(m.controls[:6])
            if not all(math.isfinite(v) for v in controls):
                c["rejected_answers"] += 1
                continue
            if m.time_usec < self.last_answer_us:
                c["late_answers"] += 1
                continue
            if self.lockstep and m.time_usec > step_us:     # a clock ahead of the simulator's: no PX4 keeps one
                c["rejected_answers"] += 1
                continue
            self.last_answer_us = m.time_usec
            c["answers"] += 1
            self.controls, self.armed = controls, bool(m.mode & ARMED)
            if not self.lockstep and m.flags & LOCKSTEP:
                self.lockstep = True
                link_log.info("PX4 answering (lockstep) from sim time %.3f s", self._sim.t)
            if m.time_usec >= step_us:
                answered = True
        return answered

    def _apply(self) -> None:
        lo, hi = self.pwm_lo, self.pwm_hi
        if self.armed:
            pwm = tuple(int(round(lo + (hi - lo) * min(1.0, max(0.0, v)))) for v in self.controls)
        else:
            pwm = (lo,) * 6
        self._sim.set_pwm(self.map.rotor_pwm(pwm))

    # --- one step ------------------------------------------------------------------------------------------------
    def step(self) -> bool:
        stop = self.stop
        if self.conn is None:
            stop.blocking = True
            try:
                return self._accept(IDLE_S)
            finally:
                stop.blocking = False
        sim = self._sim
        bufs = self.raw.messages(self.codec)
        step_us = self.raw.last_imu_us if self.raw.last_imu_us is not None else -1
        if self.k % max(1, int(round(self.imu_hz))) == 0:
            bufs.append(self.codec.pack(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3)))
        self._send(bufs)
        self.counts["sensor_steps"] += 1
        if self.conn is None:
            return False
        stop.blocking = True
        try:
            if self.lockstep and step_us >= 0:
                deadline = time.monotonic() + self.opts.answer_timeout * (self.opts.retries + 1)
                while self.conn is not None and not self._handle(self._receive(
                        min(IDLE_S, max(0.0, deadline - time.monotonic()))), step_us):
                    if stop.stop:
                        break
                    if time.monotonic() >= deadline:
                        self.counts["waits_timed_out"] += 1
                        link_log.warning("PX4 did not answer the step at %.3f s: it goes on with the last controls",
                                         sim.t)
                        break
            else:
                self._handle(self._receive(0.0), step_us)
        finally:
            stop.blocking = False
        if self.conn is None:
            return False
        self._apply()
        for _ in range(self.substeps):
            v0 = sim.velocity()
            sim.advance(1)
            self.raw.observe(sim, v0, sim.dt)
            if self.states is not None:
                self.states.append(sim.t, sim.euler_state())
        self.k += 1
        if not self.lockstep:
            self.pacer.wait(sim.t)
        return True

    # --- end -----------------------------------------------------------------------------------------------------
    def summary(self, wall_s: float) -> SummaryParts:
        head = {"protocol": "px4", "clock": "lockstep", "plant": self.opts.plant, "imu_hz": self.imu_hz,
                "physics_substeps": self.substeps,
                "sim_link": {"bind": format_addr(self.local), "peer": format_addr(self.peer) if self.peer else None}}
        counts = {**self.counts, **self.raw.sent, "bad_data": self.codec.bad_data,
                  "motor_map": self.map.describe(), "lockstep": self.lockstep}
        return SummaryParts(head, counts, {})

    def flush(self) -> None:
        if self.tlog:
            self.tlog.maybe_flush()

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
        self.server.close()
        if self.tlog:
            self.tlog.close()
        if self.states is not None:
            self.states.close()
