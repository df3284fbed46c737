"""`hexlink sitl --firmware ardupilot --ardupilot-bin PATH`: a real ArduCopter SITL flying hexlink's physics.

The pair is hexlink's simulator on ArduPilot's JSON physics link (``sim.ardupilot_json``, bound to
127.0.0.1:9002 + 10 N) and ``arducopter --model JSON -I N``, which sends its servo packets there and serves ground
stations itself: TCP 5760 + 10 N (SERIAL0, without waiting for a client, so the EKF warms up while you connect)
and UDP to 14550 + 10 N (SERIAL1, as hexlink's own controller sends), system id N + 1. docs/ardupilot.md has it
all: the protocol, the parameters, what a ground station sees differently.

``ArduPilotPair`` offers what ``hexlink.sitl.pair.Pair`` offers (start, ready_line, poll_dead, stop, flight,
children, a context manager), so ``run_sitl``, ``fly`` and the tests drive either. The simulator starts first
(it binds the JSON port), then ArduCopter, from a working directory of its own (``LOG_DIR/ardupilot`` or a
temporary one: it writes eeprom.bin, its DataFlash logs and terrain data there). The pair is ready when the
simulator has answered ArduCopter's first servo packet. ArduCopter stops with SIGINT, then SIGKILL after
``STOP_GRACE_S``; it is killed too if the launcher dies (PR_SET_PDEATHSIG), as hexlink's processes stop
themselves then. With ``--log-dir`` the launcher taps the UDP ground-station link into ``gcs_udp_<port>.tlog``
(ArduCopter writes no .tlog), so ``hexlink report`` reads the same files as for hexlink's own pair.
"""

from __future__ import annotations

import dataclasses
import os
import select
import shutil
import signal
import socket
import sys
import tempfile
import threading
from pathlib import Path

from hexlink.link.config import apply_overrides
from hexlink.link.endpoints import GCS_RELAY_PORT, GCS_TAP_PORT, GCS_TCP_PORT, GCS_UDP_PORT, Instance, format_addr
from hexlink.link.logs import TlogWriter, write_json
from hexlink.link.options import to_argv
from hexlink.link.udp import MAX_DATAGRAM
from hexlink.sitl.options import PairOptions
from hexlink.sitl.processes import Child, Flight, LaunchError, Processes, refuse_options
from sim.ardupilot_json import motor_map
from sim.options import SimOptions
from sim.params import load_vehicle

PARM_DIR = Path(__file__).resolve().parents[1] / "data" / "ardupilot"
PARM_FILES = ("copter.parm", "copter-hexa.parm")          # in this order; --params FILE comes after them
FAST_SPEEDUP = 1000.0                                     # --speedup 0 (as fast as possible) for ArduCopter
BUILD_HINT = ("set HEXLINK_ARDUCOPTER or --ardupilot-bin to your own arducopter SITL binary (ArduPilot's "
              "\"Building the code\" guide and its SITL setup guide, on ardupilot.org, say how to get one)")

# Started through this shim, ArduCopter runs in its own directory and dies with the launcher (PR_SET_PDEATHSIG
# survives the exec, so the pid the launcher holds and signals is ArduCopter's own). argv: dir, launcher pid, binary,
# arguments.
_EXEC_SHIM = (
    "import ctypes, os, signal, sys\n"
    "os.chdir(sys.argv[1])\n"
    "try:\n"
    "    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)\n"
    "except (OSError, AttributeError):\n"
    "    pass\n"
    "if os.getppid() != int(sys.argv[2]):\n"
    "    sys.exit('the launcher is gone')\n"
    "os.execv(sys.argv[3], sys.argv[3:])\n"
)

def arducopter_command(binary: str | Path, run_dir: str | Path, args: list[str]) -> list[str]:
    """The command line that runs ``binary args`` in ``run_dir``, killed if this process dies (the exec shim)."""
    return [sys.executable, "-I", "-c", _EXEC_SHIM, str(run_dir), str(os.getpid()), str(binary), *args]


def parm_files() -> list[Path]:
    """The shipped defaults ArduCopter needs for hexlink's vehicle, in load order."""
    return [PARM_DIR / name for name in PARM_FILES]


def read_parm(path: str | Path) -> dict[str, float]:
    """A .parm file as {NAME: value} (``NAME VALUE`` or ``NAME,VALUE`` lines, # comments); later files win."""
    out: dict[str, float] = {}
    for line in Path(path).read_text().splitlines():
        parts = line.split("#", 1)[0].replace(",", " ").split()
        if len(parts) >= 2:
            out[parts[0]] = float(parts[1])
    return out


def hover_throttle(vehicle, air_density_ratio: float = 1.0) -> float:
    """The hover throttle ArduCopter learns on this vehicle (MOT_THST_HOVER, its normalised thrust with
    MOT_SPIN_MIN 0, MOT_SPIN_MAX 1 and MOT_THST_EXPO = the ESC's expo): weight / full thrust, times the air density
    ratio ArduCopter applies from its barometer (it expects thinner air to lift less; hexlink's rotors do not)."""
    full = 6.0 * vehicle.rotors.thrust_coeff * vehicle.rotors.omega_max_radps ** 2
    return vehicle.body.mass_kg * vehicle.body.gravity_mps2 / full * air_density_ratio


def isa_density_ratio(altitude_m: float) -> float:
    """The ISA troposphere's density over sea level's (what ArduPilot's barometer library computes)."""
    return (1.0 - 2.25577e-5 * altitude_m) ** 4.2559


class ArduCopterChild(Child):
    """ArduCopter as a ``Child``: stopped with SIGINT (it has ignored SIGTERM), then SIGKILL by ``join``."""

    STOP_SIGNAL = signal.SIGINT

    def __init__(self, key: str, argv: list[str], echo: bool, env: dict[str, str] | None = None):
        super().__init__(key, argv, echo, env)
        self.name = "ArduCopter"


# --- the ground-station tap -----------------------------------------------------------------------------------

def split_mavlink(data: bytes) -> tuple[list[bytes], int]:
    """The MAVLink 1/2 frames in a datagram (by their headers, no CRC check) and the count of bytes that are not."""
    out, junk, i, n = [], 0, 0, len(data)
    while i < n:
        b = data[i]
        if b == 0xFD and i + 3 <= n:
            size = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        elif b == 0xFE and i + 2 <= n:
            size = 8 + data[i + 1]
        else:
            junk += 1
            i += 1
            continue
        if i + size > n:
            junk += n - i
            break
        out.append(data[i:i + size])
        i += size
    return out, junk


class GcsTap:
    """ArduCopter's UDP ground-station link through the launcher, written to a .tlog (both directions, message by
    message, as a ground station logs it). A thread: it forwards datagrams and writes them, nothing more."""

    def __init__(self, listen: tuple[str, int], target: tuple[str, int], tlog: Path):
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)      # ArduCopter -> a
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)      # b <-> the ground stations' port
        try:
            self.a.bind(listen)
            self.b.bind((listen[0], 0))
        except OSError as exc:
            self.a.close()
            self.b.close()
            raise LaunchError(f"GCS tap: cannot bind {format_addr(listen)}: {exc.strerror}") from None
        self.listen, self.target = self.a.getsockname(), target
        self.vehicle: tuple[str, int] | None = None
        self.tlog = TlogWriter(tlog)
        self.counts = {"to_gcs_datagrams": 0, "to_vehicle_datagrams": 0, "junk_bytes": 0, "send_errors": 0}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs-tap", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _forward(self, data: bytes, sock: socket.socket, to: tuple[str, int] | None, key: str) -> None:
        frames, junk = split_mavlink(data)
        self.counts["junk_bytes"] += junk
        self.tlog.write_many(frames)
        self.counts[key] += 1
        if to is not None:
            try:
                sock.sendto(data, to)
            except OSError:
                self.counts["send_errors"] += 1

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.a, self.b], [], [], 0.2)
            except (OSError, ValueError):
                return
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(MAX_DATAGRAM)
                except OSError:
                    continue
                if sock is self.a:
                    self.vehicle = addr
                    self._forward(data, self.b, self.target, "to_gcs_datagrams")
                else:
                    self._forward(data, self.a, self.vehicle, "to_vehicle_datagrams")
            self.tlog.maybe_flush()

    def stop(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self.tlog.close()
        self.a.close()
        self.b.close()

    def summary(self) -> dict:
        return {"listen": format_addr(self.listen), "target": format_addr(self.target), "tlog": self.tlog.path.name,
                "messages": self.tlog.messages, **self.counts}


# --- the pair -------------------------------------------------------------------------------------------------

class ArduPilotPair(Processes):
    """hexlink's simulator (ArduPilot JSON backend) and a real ArduCopter SITL, started, watched and stopped."""

    # ArduCopter first: it owns the clock (frame_count), so the simulator's log ends on its last answered frame.
    STOP_ORDER = ("fc", "sim", "gcs_relay")
    SUMMARIES = ("sim", "gcs_relay")

    def __init__(self, opts: PairOptions, echo: bool = False, instance_start: int | None = None):
        super().__init__(opts, echo, instance_start)
        self.run_dir: Path | None = None
        self._temp_dir: str | None = None
        self.tap: GcsTap | None = None
        self.defaults: list[str] = []
        self.motor_map = None
        self.binary: Path | None = None

    # --- what it runs ---------------------------------------------------------------------------------------
    def _check_options(self) -> None:
        o = self.opts
        if o.ardupilot_bin is None:
            raise LaunchError(f"--firmware ardupilot needs --ardupilot-bin PATH (the arducopter SITL binary): "
                              f"{BUILD_HINT}")
        binary = Path(o.ardupilot_bin).expanduser()
        if not (binary.is_file() and os.access(binary, os.X_OK)):
            raise LaunchError(f"--ardupilot-bin {o.ardupilot_bin}: not an executable file ({BUILD_HINT})")
        self.binary = binary.resolve()
        refuse_options(o, "ardupilot", {
            "--clock realtime": "ArduPilot's JSON link is lockstepped by its frame_count",
            "--rate": "ArduCopter's rates are its parameters SCHED_LOOP_RATE and SIM_RATE_HZ: give them in a --params "
                      "file",
            "--faults": "the sim link is ArduPilot's JSON link; --gcs-faults works"},
            takes="ArduCopter takes parameters: --params FILE.parm")

    def sim_options(self) -> SimOptions:
        return dataclasses.replace(self.opts.sim, protocol="ardupilot-json", bind=None, fc=None)

    def sim_argv(self) -> list[str]:
        o = self.opts
        return [sys.executable, "-m", "sim", *to_argv(self.sim_options()),
                *o.extra_sim]

    def _vehicle(self):
        return apply_overrides(load_vehicle(self.opts.sim.vehicle), list(self.opts.sim.vehicle_set), "vehicle")

    def _defaults(self, run_dir: Path) -> list[str]:
        """The shipped .parm files, a file for this run (the frame type of the vehicle's rotor layout), then the
        user's --params file."""
        vehicle = self._vehicle()
        try:
            self.motor_map = motor_map(vehicle.rotors)
        except ValueError as exc:
            raise LaunchError(str(exc)) from None
        files = [str(p) for p in parm_files()]
        if self.motor_map.frame_type != read_parm(PARM_DIR / "copter-hexa.parm").get("FRAME_TYPE"):
            run_parm = run_dir / "hexlink-frame.parm"
            run_parm.write_text(f"# the vehicle's rotors are ArduCopter's HEXA {self.motor_map.name}\n"
                                f"FRAME_TYPE {self.motor_map.frame_type}\n")
            files.append(str(run_parm))
        if self.opts.fc.params:
            p = Path(self.opts.fc.params).expanduser().resolve()
            if not p.is_file():
                raise LaunchError(f"--params {self.opts.fc.params}: no such file")
            files.append(str(p))
        for f in files:
            if "," in f:
                raise LaunchError(f"ArduCopter's --defaults cannot take a path with a comma: {f}")
        return files

    def gcs_udp_target(self) -> tuple[str, int]:
        """Where ArduCopter's SERIAL1 sends: the tap (with logs), the fault relay, or the ground stations' port."""
        inst = Instance(self.opts.instance)
        if self.opts.log_dir:
            return ("127.0.0.1", inst.port(GCS_TAP_PORT))
        if self.opts.gcs_faults is not None:
            return ("127.0.0.1", inst.port(GCS_RELAY_PORT))
        return inst.gcs_udp_addr

    def arducopter_args(self) -> list[str]:
        o, inst = self.opts, Instance(self.opts.instance)
        home = self._vehicle().home
        speedup = o.sim.speedup if o.sim.speedup > 0 else FAST_SPEEDUP
        host, port = self.gcs_udp_target()
        return ["--model", "JSON", "--speedup", f"{speedup:g}", "-I", str(o.instance), "--wipe",
                "--defaults", ",".join(self.defaults),
                "--home", f"{home.latitude_deg!r},{home.longitude_deg!r},{home.altitude_amsl_m!r},0",
                "--serial0", "tcp:0", "--serial1", f"udpclient:{host}:{port}", "--sysid", str(inst.system_id),
                *o.extra_fc]

    def arducopter_argv(self) -> list[str]:
        return arducopter_command(self.binary, self.run_dir, self.arducopter_args())

    # --- life cycle -------------------------------------------------------------------------------------------
    def _start(self, timeout: float) -> None:
        self._check_options()
        o = self.opts
        inst = Instance(o.instance)
        try:
            if o.log_dir:
                Path(o.log_dir).mkdir(parents=True, exist_ok=True)
                self.run_dir = Path(o.log_dir) / "ardupilot"
                self.run_dir.mkdir(exist_ok=True)
            else:
                self._temp_dir = tempfile.mkdtemp(prefix="hexlink-arducopter-")
                self.run_dir = Path(self._temp_dir)
            self.defaults = self._defaults(self.run_dir)
            if o.gcs_faults is not None:
                self._launch("gcs_relay", o.relay_argv("gcs_relay"), "relay ready", timeout)
            if o.log_dir:
                target = ("127.0.0.1", inst.port(GCS_RELAY_PORT)) if o.gcs_faults is not None else inst.gcs_udp_addr
                self.tap = GcsTap(("127.0.0.1", inst.port(GCS_TAP_PORT)), target,
                                  Path(o.log_dir) / f"gcs_udp_{target[1]}.tlog")
                self.tap.start()
            sim = self._launch("sim", self.sim_argv(), "sim ready", timeout)
            ap = self._launch("fc", self.arducopter_argv(), None, timeout, child=ArduCopterChild, env={})
            self._await_link(sim, timeout, ap)
        except BaseException:
            self.stop()
            raise

    def ready_line(self) -> str:
        o, inst = self.opts, Instance(self.opts.instance)
        gcs = [f"tcp {format_addr(inst.gcs_tcp_addr)}", f"udp {format_addr(inst.gcs_udp_addr)}"]
        clock = (f"lockstep x{o.sim.speedup:g}" if o.sim.speedup > 0 else "lockstep, as fast as possible") + \
            " (ArduCopter's frame_count)"
        frame = self.motor_map.name if self.motor_map else "?"
        return (f"hexlink sitl ready: instance {o.instance} (system {inst.system_id}); "
                f"sim {format_addr(inst.fc_sim_addr)} <-> ArduCopter (JSON physics backend, HEXA {frame}); "
                f"GCS {', '.join(gcs)}; {clock}; ArduCopter at its SCHED_LOOP_RATE, physics at its SIM_RATE_HZ; "
                f"pids sim {self.children['sim'].proc.pid} fc {self.children['fc'].proc.pid}"
                + (f"; logs {o.log_dir}" if o.log_dir else ""))

    def stop(self) -> None:
        super().stop()
        if self.tap is not None:
            self.tap.stop()
        if self._temp_dir is not None:
            shutil.rmtree(self._temp_dir, ignore_errors=True)
            self._temp_dir = None

    def flight(self) -> Flight:
        """The summaries merged into flight.json (after the processes stopped), as ``Pair.flight`` does."""
        o = self.opts
        ap = self.children.get("fc")
        summary = self._summary(firmware="ardupilot", clock="lockstep", speedup=o.sim.speedup,
                                controller="arducopter", preset=None, reference=None)
        summary["fc"] = {"process": "arducopter", "binary": str(self.binary), "defaults": self.defaults,
                         "run_dir": str(self.run_dir) if o.log_dir else None,
                         "motor_map": self.motor_map.describe() if self.motor_map else None,
                         "exit": ap.describe_exit() if ap is not None and ap.proc.poll() is not None else None}
        flight = self._collect(summary)
        if flight.log_dir is None:
            return flight
        if self.run_dir is not None:
            summary["fc"]["dataflash_logs"] = sorted(str(p.relative_to(flight.log_dir)) for p in
                                                     (self.run_dir / "logs").glob("*.BIN"))
        if self.tap is not None:
            summary["gcs_tap"] = self.tap.summary()
        write_json(flight.log_dir / "flight.json", summary)
        return flight


def gcs_urls(instance: int) -> dict[str, str]:
    """The pymavlink URLs of an ArduCopter pair's ground-station links."""
    inst = Instance(instance)
    return {"tcp": f"tcp:127.0.0.1:{inst.port(GCS_TCP_PORT)}", "udp": f"udpin:127.0.0.1:{inst.port(GCS_UDP_PORT)}"}
