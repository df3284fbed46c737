"""PX4's side of its simulator link, without PX4: a test peer for ``hexlink sim --protocol px4``, written from
docs/px4.md ("The link as PX4 runs it"), not from the simulator's code, so a test that drives the simulator with
it checks the simulator against the document.

- It connects to the simulator's TCP server (127.0.0.1:4560 + N) as PX4's ``simulator_mavlink`` does: it retries
  until the server accepts, sets TCP_NODELAY, and sends a HEARTBEAT first.
- It reads HIL_SENSOR (its ``time_usec`` is the peer's clock), HIL_GPS and HIL_STATE_QUATERNION, and checks what
  PX4 relies on: the sensor ``id`` 0 drives the clock, times never go back, ``fields_updated`` holds whole groups
  (accelerometer, gyro, magnetometer, barometer), the values are finite.
- It answers with HIL_ACTUATOR_CONTROLS: ``time_usec`` the clock, ``controls[0..5]`` the motors (0..1),
  ``mode`` with bit 128 when armed, ``flags`` 1 (lockstep).

``Px4Peer`` is for tests. As a program (``python -m hexlink.testing.px4_peer -i N``) it climbs to ``--hover``
metres on the barometer with all six motors alike and holds there, printing a line per simulated second. It takes
px4's own arguments (``-d -i N -w DIR ROMFS``), so a script that runs it stands in for the px4 binary behind
``hexlink sitl --firmware px4``: it changes to ``-w``, refuses a ROMFS that is not a directory, reads
``px4-rc.params`` from PATH as PX4's rcS does and says what it found; ``--telemetry`` sends a little of what PX4's
onboard link sends (HEARTBEAT, GLOBAL_POSITION_INT) to the MAVSDK port.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hexlink.link.endpoints import LOOPBACK, format_addr
from hexlink.link.raw_sensors import (
    ACCEL,
    BARO,
    GYRO,
    MAG,
    GpsSample,
    ImuSample,
    TruthSample,
    decode_hil_gps,
    decode_hil_sensor,
    decode_hil_state_quaternion,
)
from hexlink.link.wire import Codec
from hexlink.testing.stopping import Stopped, stop_on_signals

PX4_SIM_PORT = 4560
GROUPS = (ACCEL, GYRO, MAG, BARO)
PX4_SYSTEM, PX4_COMPONENT = 1, 1            # PX4's MAV_SYS_ID and MAV_COMP_ID defaults
CONNECT_RETRY_S = 0.01


class BadSensors(ValueError):
    """Sensor data PX4 would not take, or that breaks docs/px4.md."""


class NoSensors(TimeoutError):
    """No HIL_SENSOR within the time given."""


@dataclass
class Step:
    """What arrived up to and with one HIL_SENSOR of id 0."""

    imu: ImuSample
    gps: list[GpsSample] = field(default_factory=list)
    truth: TruthSample | None = None
    other: list[str] = field(default_factory=list)        # other message types


class Px4Peer:
    def __init__(self, target: tuple[str, int], connect_timeout_s: float = 10.0):
        self.target = target
        self.codec = Codec(PX4_SYSTEM, PX4_COMPONENT)
        end = time.monotonic() + connect_timeout_s
        while True:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                sock.connect(target)
                break
            except OSError:
                sock.close()
                if time.monotonic() >= end:
                    raise
                time.sleep(CONNECT_RETRY_S)
        self.sock = sock
        self.clock_us: int | None = None
        self.steps = 0
        self._pending: list = []
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                                                    mavlink.MAV_STATE_STANDBY, 3))

    @classmethod
    def for_instance(cls, instance: int, **kw) -> Px4Peer:
        return cls((LOOPBACK, PX4_SIM_PORT + instance), **kw)

    def send(self, msg) -> None:
        self.sock.sendall(self.codec.pack(msg))

    def send_raw(self, data: bytes) -> None:
        self.sock.sendall(data)

    def answer(self, controls: Sequence[float] = (0.0,) * 6, armed: bool = False) -> None:
        """HIL_ACTUATOR_CONTROLS at the peer's clock: the six motors, the armed bit, the lockstep flag."""
        c = [float(v) for v in controls] + [0.0] * (16 - len(controls))
        mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        self.send(mavlink.MAVLink_hil_actuator_controls_message(self.clock_us or 0, c, mode,
                                                                mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP))

    def _messages(self, timeout_s: float) -> list:
        self.sock.settimeout(max(0.0, timeout_s))
        try:
            data = self.sock.recv(65536)
        except (TimeoutError, BlockingIOError):
            return []
        if not data:
            raise ConnectionError("the simulator closed the connection")
        return self.codec.parse_stream(data)

    def next_step(self, timeout_s: float = 5.0) -> Step:
        """Everything up to the next HIL_SENSOR of id 0; its time becomes the clock."""
        end = time.monotonic() + timeout_s
        step_gps, truth, other = [], None, []
        while True:
            while not self._pending:
                left = end - time.monotonic()
                if left <= 0:
                    raise NoSensors(f"no HIL_SENSOR from {format_addr(self.target)} within {timeout_s:g} s")
                self._pending = self._messages(left)
            m = self._pending.pop(0)
            kind = m.get_type()
            if kind == "HIL_GPS":
                g = decode_hil_gps(m)
                if g is None:
                    raise BadSensors(f"HIL_GPS off the earth or not finite: {m}")
                step_gps.append(g)
            elif kind == "HIL_STATE_QUATERNION":
                truth = decode_hil_state_quaternion(m)
                if truth is None:
                    raise BadSensors(f"HIL_STATE_QUATERNION not a rotation: {m}")
            elif kind == "HIL_SENSOR":
                imu = self._check(m)
                if imu.sensor_id == 0:
                    self.clock_us = imu.t_us
                    self.steps += 1
                    return Step(imu, step_gps, truth, other)
            else:
                other.append(kind)

    def _check(self, m) -> ImuSample:
        imu = decode_hil_sensor(m)
        if imu is None:
            raise BadSensors(f"HIL_SENSOR values no sensor reads: {m}")
        if any((imu.updated & g) not in (0, g) for g in GROUPS):
            raise BadSensors(f"HIL_SENSOR fields_updated {imu.updated:#x} has part of a group")
        if imu.sensor_id == 0 and self.clock_us is not None and imu.t_us <= self.clock_us:
            raise BadSensors(f"HIL_SENSOR time went from {self.clock_us} to {imu.t_us} us")
        return imu

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> Px4Peer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --- the program ------------------------------------------------------------------------------------------------

class BaroHover:
    """All six motors alike, from the barometer: climb to ``target_m`` above the first reading and hold."""

    def __init__(self, target_m: float, hover: float = 0.5, kp: float = 0.08, kd: float = 0.12, ki: float = 0.03):
        self.target, self.hover, self.kp, self.kd, self.ki = target_m, hover, kp, kd, ki
        self.integral = 0.0
        self.zero: float | None = None
        self.last: tuple[float, float] | None = None          # (t, alt)
        self.rate = 0.0

    def __call__(self, imu: ImuSample) -> float:
        if not imu.updated & BARO:
            alt = self.last[1] if self.last else 0.0
        else:
            if self.zero is None:
                self.zero = imu.pressure_alt_m
            alt = imu.pressure_alt_m - self.zero
            t = imu.t_us * 1e-6
            if self.last is not None and t > self.last[0]:
                dt = t - self.last[0]
                self.rate = 0.7 * self.rate + 0.3 * (alt - self.last[1]) / dt
                self.integral = min(10.0, max(-10.0, self.integral + (self.target - alt) * dt))
            self.last = (t, alt)
        u = self.hover + self.kp * (self.target - alt) - self.kd * self.rate + self.ki * self.integral
        return min(1.0, max(0.0, u))


def rc_params_on_path(path: str | None = None) -> Path | None:
    """``px4-rc.params`` as PX4's rcS finds it (``. px4-rc.params``: the first directory of PATH that has it)."""
    for d in (path if path is not None else os.environ.get("PATH", "")).split(os.pathsep):
        f = Path(d or ".") / "px4-rc.params"
        if f.is_file():
            return f
    return None


def airframe_file(romfs: str | Path, autostart: str | None) -> Path | None:
    """The airframe PX4's rcS runs for SYS_AUTOSTART ``autostart``: ``init.d-posix/airframes/<autostart>_*`` of the
    ROMFS, a name without a dot (a ``.post`` file is run later)."""
    if not autostart:
        return None
    for f in sorted((Path(romfs) / "init.d-posix" / "airframes").glob(f"{autostart}_*")):
        if "." not in f.name:
            return f
    return None


def read_rc_params(path: Path) -> dict[str, float]:
    """The ``param set`` / ``param set-default NAME VALUE`` lines of a px4 shell script (later lines win)."""
    out: dict[str, float] = {}
    for line in path.read_text().splitlines():
        words = line.split("#", 1)[0].split()
        if len(words) == 4 and words[0] == "param" and words[1] in ("set", "set-default"):
            out[words[2]] = float(words[3])
    return out


def _sourced(script: Path) -> str:
    """The file a px4 shell script sources first (``. FILE``), as written, or "nothing"."""
    for line in script.read_text().splitlines():
        if line.startswith(". "):
            return line[2:].strip()
    return "nothing"


class Telemetry:
    """What PX4's onboard link sends a MAVSDK client, in little: a HEARTBEAT and GLOBAL_POSITION_INT every
    ``every_s`` of the peer's clock, to 127.0.0.1 on the MAVSDK port (``hexlink.sitl.px4.px4_gcs_ports``)."""

    def __init__(self, instance: int, every_s: float = 0.1):
        from hexlink.sitl.px4 import px4_gcs_ports  # noqa: PLC0415 - the launcher's imports: only with --telemetry

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.target = (LOOPBACK, px4_gcs_ports(instance)["mavsdk"])
        self.codec = Codec(instance + 1, PX4_COMPONENT)
        self.every_us, self.next_us = int(every_s * 1e6), 0

    def send(self, step: Step, armed: bool) -> None:
        t_us = step.imu.t_us
        if t_us < self.next_us or step.truth is None:
            return
        self.next_us = t_us + self.every_us
        tr = step.truth
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        msgs = [mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_HEXAROTOR, mavlink.MAV_AUTOPILOT_PX4, base, 0,
                                                  mavlink.MAV_STATE_ACTIVE, 3),
                mavlink.MAVLink_global_position_int_message(
                    t_us // 1000, int(tr.lat_deg * 1e7), int(tr.lon_deg * 1e7), int(tr.alt_m * 1000), 0,
                    *(int(round(v * 100)) for v in tr.vel_ned), 65535)]
        try:
            self.sock.sendto(b"".join(self.codec.pack(m) for m in msgs), self.target)
        except OSError:
            pass

    def close(self) -> None:
        self.sock.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m hexlink.testing.px4_peer", allow_abbrev=False,
                                description="PX4's side of its simulator link (a stand-in for px4 with the 'none' "
                                            "simulator): connects to 127.0.0.1:4560 + N and answers each HIL_SENSOR. "
                                            "Takes px4's own arguments (-d, -i N, -w DIR, the ROMFS directory).")
    p.add_argument("-i", "--instance", type=int, default=0, help="PX4's instance: port 4560 + N")
    p.add_argument("-d", dest="daemon", action="store_true", help="as px4's -d (no pxh shell): accepted")
    p.add_argument("-w", dest="working_dir", default=None, metavar="DIR", help="as px4's -w: run in DIR")
    p.add_argument("rootfs", nargs="?", default=None, help="as px4's ROMFS argument: must be a directory")
    p.add_argument("--hover", type=float, default=None, metavar="M",
                   help="arm and hold this height on the barometer (default: disarmed, motors off)")
    p.add_argument("--hover-throttle", type=float, default=0.5, help="the motors' share that holds the weight")
    p.add_argument("--seconds", type=float, default=None, help="stop after this many simulated seconds")
    p.add_argument("--connect-timeout", type=float, default=30.0)
    p.add_argument("--telemetry", action="store_true",
                   help="send HEARTBEAT and GLOBAL_POSITION_INT at 10 Hz of its clock to the MAVSDK port, "
                        "127.0.0.1:14540 + N")
    return p


def _setup(args) -> int | None:
    """What px4 does with its arguments before it connects, in little: -w, the ROMFS, the airframe of
    PX4_SYS_AUTOSTART in it, px4-rc.params on PATH."""
    if args.rootfs is not None and not Path(args.rootfs).is_dir():
        print(f"px4_peer: ERROR no ROMFS directory {args.rootfs}", file=sys.stderr)
        return 1
    if args.working_dir is not None:
        try:
            os.chdir(args.working_dir)
        except OSError as exc:
            print(f"px4_peer: ERROR cannot change to {args.working_dir}: {exc.strerror}", file=sys.stderr)
            return 1
    airframe = airframe_file(args.rootfs, os.environ.get("PX4_SYS_AUTOSTART")) if args.rootfs else None
    if airframe is not None:
        p = read_rc_params(airframe)
        print(f"px4_peer: airframe {airframe.name}: CA_ROTOR_COUNT {p.get('CA_ROTOR_COUNT', 0):g}, IMU_INTEG_RATE "
              f"{p.get('IMU_INTEG_RATE', 0):g}, sources {_sourced(airframe)}", flush=True)
    found = rc_params_on_path()
    if found is not None:
        p = read_rc_params(found)
        motors = sorted(k for k, v in p.items() if k.startswith("PWM_MAIN_FUNC") and 101 <= v <= 108)
        print(f"px4_peer: {found} from PATH: CA_ROTOR_COUNT {p.get('CA_ROTOR_COUNT', 0):g}, MAV_TYPE "
              f"{p.get('MAV_TYPE', 0):g}, {len(motors)} motor outputs; airframe "
              f"{os.environ.get('PX4_SYS_AUTOSTART', '?')}", flush=True)
    return None


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    stop_on_signals()
    failed = _setup(args)
    if failed is not None:
        return failed
    try:
        peer = Px4Peer.for_instance(args.instance, connect_timeout_s=args.connect_timeout)
    except OSError as exc:
        print(f"px4_peer: error: no simulator on port {PX4_SIM_PORT + args.instance}: {exc}", file=sys.stderr)
        return 3
    hover = BaroHover(args.hover, args.hover_throttle) if args.hover is not None else None
    telemetry = Telemetry(args.instance) if args.telemetry else None
    reason, t = "duration reached", 0.0
    try:
        while args.seconds is None or t < args.seconds:
            step = peer.next_step()
            t = step.imu.t_us * 1e-6
            u = hover(step.imu) if hover else 0.0
            peer.answer((u,) * 6, armed=hover is not None)
            if telemetry is not None:
                telemetry.send(step, hover is not None)
            if math.floor(t) != math.floor(t - 1e-3) and step.truth is not None:
                print(f"px4_peer: {t:.0f} s, truth altitude {step.truth.alt_m:.2f} m AMSL", flush=True)
    except Stopped as exc:
        reason = f"signal {exc}"
    except (NoSensors, ConnectionError) as exc:
        print(f"px4_peer: error: {exc}", file=sys.stderr, flush=True)
        return 3
    except BadSensors as exc:
        print(f"px4_peer: error: sensor data PX4 would refuse: {exc}", file=sys.stderr, flush=True)
        return 1
    finally:
        peer.close()
        if telemetry is not None:
            telemetry.close()
    print(f"px4_peer done: {peer.steps} steps, {t:.3f} s simulated ({reason})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
