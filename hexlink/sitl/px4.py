"""`hexlink sitl --firmware px4 --px4-bin PATH`: a real PX4 SITL flying hexlink's physics.

The pair is hexlink's simulator on PX4's simulator link (``sim.links.px4``: a TCP server on 127.0.0.1:4560 + N) and
the user's ``px4`` binary (a ``px4_sitl_default`` build), run as PX4's own ``none`` simulator target runs it:
``px4 -d -i N -w RUN_DIR BUILD/etc`` with ``PX4_SYS_AUTOSTART`` (and ``PX4_SIM_MODEL``) naming a SITL hexarotor
airframe whose simulator is ``simulator_mavlink``. PX4 connects to the simulator itself and serves ground stations
itself (``px4_gcs_ports``): QGroundControl's UDP 14550, MAVSDK's UDP 14540 + N; its system id is N + 1, as hexlink's.

The vehicle reaches PX4 as an airframe: PX4's posix ``rcS`` runs the airframe file SYS_AUTOSTART names from
``init.d-posix/airframes`` of its ROMFS, so the launcher links the build's ROMFS into ``RUN_DIR/romfs`` with one
airframe more (``write_romfs``: PX4's 6011, then ``px4_vehicle_params``: the rotor geometry from
``sim.links.px4.px4_rotor_params``, the six motor outputs, the thrust curve, yaw gains for the vehicle's yaw
authority, the IMU rate, the GPS delay, the barometer for height; then the user's ``--params`` file) and runs PX4 on
it. The same lines go to ``RUN_DIR/px4-rc.params``, first on PX4's ``PATH``, for PX4 releases before 2025, which
source that file after the airframe. ``RUN_DIR`` is PX4's working directory (``eeprom/``, ``log/`` and an ``etc``
link), ``LOG_DIR/px4`` or a temporary one; the saved parameters of an earlier flight are removed first, so each
flight starts from the airframe.

``Px4Pair`` offers what ``hexlink.sitl.pair.Pair`` offers (start, ready_line, poll_dead, stop, flight, children,
a context manager). The simulator starts first (it listens), then PX4 (through ``arducopter_command``'s shim: it
dies with the launcher); the pair is ready when PX4 has connected. PX4 stops on SIGINT, then SIGKILL after
``STOP_GRACE_S``. docs/px4.md has it all.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import sys
import tempfile
from pathlib import Path

from hexlink.link.config import apply_overrides
from hexlink.link.endpoints import LOOPBACK, Instance
from hexlink.link.logs import write_json
from hexlink.link.options import to_argv
from hexlink.sitl.ardupilot import arducopter_command
from hexlink.sitl.options import PairOptions
from hexlink.sitl.processes import Child, Flight, LaunchError, Processes, refuse_options
from sim.ardupilot_json import motor_map
from sim.links.px4 import PX4_SIM_PORT, px4_rotor_params
from sim.options import SimOptions
from sim.params import load_vehicle

PX4_ENV = "HEXLINK_PX4"                       # the px4 binary, where an option does not give it
AIRFRAME = 6011                               # PX4's SITL "Typhoon H480" (Hexarotor x, simulator_mavlink)
HEXLINK_AIRFRAME = 6099                       # that airframe with the vehicle's rotors and tuning, in RUN_DIR/romfs
HEXLINK_AIRFRAME_NAME = f"{HEXLINK_AIRFRAME}_hexlink_hexa"
KM_TYPICAL = 0.05                             # a propeller's yaw moment per thrust [m], what PX4's yaw gains suit
YAWRATE_PX4 = (0.2, 0.1)                      # PX4's multicopter defaults, MC_YAWRATE_P and _I
SIM_MODEL = "gazebo-classic_typhoon_h480"     # that airframe by name, for PX4 releases that read PX4_SIM_MODEL only
PARAMS_FILE = "px4-rc.params"                 # the name PX4's rcS sources from PATH
MOTOR_FUNCTION = 101                          # PX4's output function "Motor 1" (PWM_MAIN_FUNCn in SITL)
QGC_PORT = 14550                              # PX4's GCS link sends here (from 18570 + N)
MAVSDK_PORT = 14540                           # PX4's onboard (API) link sends to 14540 + N, N <= 9; then 14549
BUILD_HINT = ("set HEXLINK_PX4 or --px4-bin to the px4 binary of your own PX4 SITL build: PX4's \"Building PX4 "
              "Software\" guide, on docs.px4.io, says how (the px4_sitl_default target); docs/px4.md")


def px4_gcs_ports(instance: int) -> dict[str, int]:
    """The UDP ports PX4 instance N sends its ground-station links to, as PX4's rcS sets them."""
    return {"qgc": QGC_PORT, "mavsdk": MAVSDK_PORT + instance if instance <= 9 else MAVSDK_PORT + 9}


def gcs_urls(instance: int) -> dict[str, str]:
    """The pymavlink URLs of a PX4 pair's ground-station links (listen where PX4 sends)."""
    return {k: f"udpin:{LOOPBACK}:{p}" for k, p in px4_gcs_ports(instance).items()}


def find_px4(given: str | None = None) -> str | None:
    """The px4 binary: ``given`` (an option), else ``$HEXLINK_PX4``, else None."""
    return given or os.environ.get(PX4_ENV) or None


def rootfs_data(binary: Path) -> Path:
    """PX4's ROMFS of a build: ``etc`` beside the binary's ``bin`` directory (``build/px4_sitl_default/etc``)."""
    return binary.parent.parent / "etc"


def px4_vehicle_params(vehicle) -> list[str]:
    """PX4 shell lines for the simulated vehicle: its rotor geometry and motor outputs, PX4's thrust curve and yaw-rate
    gains for its ESCs and propellers, and its IMU rate, GPS delay and height source. PX4's simulator scripts run
    after an airframe and ``set-default`` these last ones for their own simulators, so they are ``param set``."""
    rotors, sensors = vehicle.rotors, vehicle.sensors
    n = len(motor_map(rotors).rotor_of)
    km = abs(rotors.yaw_drag_coeff / rotors.thrust_coeff)
    scale = min(1.0, KM_TYPICAL / km) if km > 0 else 1.0       # yaw authority this many times a propeller's
    return ["# hexlink: the simulated vehicle's rotors, in the order the simulator link drives them",
            *px4_rotor_params(rotors),
            *(f"param set-default PWM_MAIN_FUNC{k + 1} {MOTOR_FUNCTION + k}" for k in range(n)),
            "# its ESC curve (thrust = (1 - e) x + e x^2 of the command x) and its yaw authority",
            f"param set-default THR_MDL_FAC {vehicle.esc.thrust_expo:g}",
            f"param set-default MC_YAWRATE_P {YAWRATE_PX4[0] * scale:.4g}",
            f"param set-default MC_YAWRATE_I {YAWRATE_PX4[1] * scale:.4g}",
            "param set-default MC_YAWRATE_D 0",
            "# its sensors: the IMU rate the link steps at, the GPS's latency, the barometer for height",
            f"param set IMU_INTEG_RATE {sensors.imu.rate_hz:g}",
            f"param set EKF2_GPS_DELAY {1000.0 * sensors.gps.latency_s:g}",
            "param set EKF2_HGT_REF 0"]


def px4_params_script(vehicle, user_params: Path | None = None) -> str:
    """``px4-rc.params``: ``px4_vehicle_params``, then the user's file."""
    lines = ["#!/bin/sh", *px4_vehicle_params(vehicle)]
    if user_params is not None:
        lines += [f"# --params {user_params}", user_params.read_text().rstrip("\n")]
    return "\n".join(lines) + "\n"


def write_romfs(build_etc: Path, run_dir: Path, script: str) -> Path:
    """``RUN_DIR/romfs``: PX4's ROMFS of the build, every entry linked, with one airframe more
    (``HEXLINK_AIRFRAME_NAME``: PX4's ``AIRFRAME``, then ``script``). PX4 runs the airframe its SYS_AUTOSTART names,
    so the vehicle's parameters come after the base airframe's defaults, in any PX4 that reads its airframes from
    ``init.d-posix/airframes`` (PX4 no longer sources ``px4-rc.params`` since 2025)."""
    romfs = run_dir / "romfs"
    if romfs.exists():
        shutil.rmtree(romfs)
    airframes = romfs / "init.d-posix" / "airframes"
    airframes.mkdir(parents=True)
    for entry in build_etc.iterdir():
        if entry.name != "init.d-posix":
            (romfs / entry.name).symlink_to(entry)
    for entry in (build_etc / "init.d-posix").iterdir():
        if entry.name != "airframes":
            (romfs / "init.d-posix" / entry.name).symlink_to(entry)
    base = None
    for entry in (build_etc / "init.d-posix" / "airframes").iterdir():
        (airframes / entry.name).symlink_to(entry)
        if entry.name.startswith(f"{AIRFRAME}_") and "." not in entry.name:
            base = entry.name
    if base is None:
        raise LaunchError(f"{build_etc}: no PX4 airframe {AIRFRAME} (the SITL hexarotor x) in init.d-posix/airframes "
                          f"({BUILD_HINT})")
    body = script.split("\n", 1)[1] if script.startswith("#!") else script
    (airframes / HEXLINK_AIRFRAME_NAME).write_text(
        f"#!/bin/sh\n# @name hexlink's simulated vehicle on PX4's {base}\n. ${{R}}etc/init.d-posix/airframes/{base}\n"
        + body)
    post = build_etc / "init.d-posix" / "airframes" / f"{base}.post"
    if post.exists():
        (airframes / f"{HEXLINK_AIRFRAME_NAME}.post").symlink_to(post)
    return romfs


class Px4Child(Child):
    """PX4 as a ``Child``: stopped with SIGINT (then SIGKILL by ``join``); PX4 prints its errors on stdout."""

    STOP_SIGNAL = signal.SIGINT

    def __init__(self, key: str, argv: list[str], echo: bool, env: dict[str, str] | None = None):
        super().__init__(key, argv, echo, env)
        self.name = "PX4"

    def last_error(self) -> str:
        for line in reversed(self.lines):
            if "ERROR" in line or "error" in line:
                return line.strip()
        return super().last_error()


class Px4Pair(Processes):
    """hexlink's simulator (PX4's simulator link) and a real PX4 SITL, started, watched and stopped."""

    # PX4 first: it owns the clock (lockstep on HIL_SENSOR), so the simulator's log ends on its last answer.
    STOP_ORDER = ("fc", "sim")
    SUMMARIES = ("sim",)

    def __init__(self, opts: PairOptions, echo: bool = False, instance_start: int | None = None):
        super().__init__(opts, echo, instance_start)
        self.run_dir: Path | None = None
        self._temp_dir: str | None = None
        self.binary: Path | None = None
        self.params_file: Path | None = None
        self.romfs: Path | None = None
        self.motor_map = None

    # --- what it runs ---------------------------------------------------------------------------------------
    def _check_options(self) -> None:
        o = self.opts
        if o.px4_bin is None:
            raise LaunchError(f"--firmware px4 needs --px4-bin PATH (the px4 binary of a PX4 SITL build): "
                              f"{BUILD_HINT}")
        binary = Path(o.px4_bin).expanduser()
        if not (binary.is_file() and os.access(binary, os.X_OK)):
            raise LaunchError(f"--px4-bin {o.px4_bin}: not an executable file ({BUILD_HINT})")
        if not rootfs_data(binary.resolve()).is_dir():
            raise LaunchError(f"--px4-bin {o.px4_bin}: no {rootfs_data(binary.resolve())} (the etc/ directory a "
                              f"PX4 SITL build has beside its bin/; {BUILD_HINT})")
        self.binary = binary.resolve()
        refuse_options(o, "px4", {
            "--clock realtime": "PX4's simulator link is lockstepped by HIL_SENSOR time",
            "--rate": "PX4's loops run at its own parameters; the link steps at the IMU rate, --set "
                      "sensors.imu.rate_hz=250 as PX4's own simulators",
            "--faults": "the sim link is PX4's TCP link, not hexlink's UDP one",
            "--gcs-faults": "PX4 opens its own ground-station ports"},
            takes="PX4 takes parameters: --params FILE of px4 shell lines")

    def sim_options(self) -> SimOptions:
        return dataclasses.replace(self.opts.sim, protocol="px4", bind=None, fc=None)

    def sim_argv(self) -> list[str]:
        return [sys.executable, "-m", "sim", *to_argv(self.sim_options()), *self.opts.extra_sim]

    def _vehicle(self):
        return apply_overrides(load_vehicle(self.opts.sim.vehicle), list(self.opts.sim.vehicle_set), "vehicle")

    def _write_params(self, run_dir: Path) -> Path:
        vehicle = self._vehicle()
        try:
            self.motor_map = motor_map(vehicle.rotors)
        except ValueError as exc:
            raise LaunchError(str(exc)) from None
        user = None
        if self.opts.fc.params:
            user = Path(self.opts.fc.params).expanduser().resolve()
            if not user.is_file():
                raise LaunchError(f"--params {self.opts.fc.params}: no such file")
        path = run_dir / PARAMS_FILE
        script = px4_params_script(vehicle, user)
        path.write_text(script)
        self.romfs = write_romfs(rootfs_data(self.binary), run_dir, script)
        for old in (run_dir / "eeprom").glob("parameters*"):
            old.unlink()
        return path

    def px4_env(self) -> dict[str, str]:
        """PX4's environment: the airframe, and RUN_DIR first in PATH (where its rcS finds px4-rc.params)."""
        return {**self.opts.env, "PX4_SYS_AUTOSTART": str(HEXLINK_AIRFRAME), "PX4_SIM_MODEL": SIM_MODEL,
                "PATH": f"{self.run_dir}{os.pathsep}{os.environ.get('PATH', os.defpath)}"}

    def px4_args(self) -> list[str]:
        return ["-d", "-i", str(self.opts.instance), "-w", str(self.run_dir), str(self.romfs), *self.opts.extra_fc]

    def px4_argv(self) -> list[str]:
        return arducopter_command(self.binary, self.run_dir, self.px4_args())

    # --- life cycle -------------------------------------------------------------------------------------------
    def _start(self, timeout: float) -> None:
        self._check_options()
        o = self.opts
        try:
            if o.log_dir:
                Path(o.log_dir).mkdir(parents=True, exist_ok=True)
                self.run_dir = Path(o.log_dir).resolve() / "px4"
                self.run_dir.mkdir(exist_ok=True)
            else:
                self._temp_dir = tempfile.mkdtemp(prefix="hexlink-px4-")
                self.run_dir = Path(self._temp_dir)
            self.params_file = self._write_params(self.run_dir)
            sim = self._launch("sim", self.sim_argv(), "sim ready", timeout)
            px4 = self._launch("fc", self.px4_argv(), None, timeout, child=Px4Child, env=self.px4_env())
            self._await_link(sim, timeout, px4)
        except BaseException:
            self.stop()
            raise

    def ready_line(self) -> str:
        o, inst = self.opts, Instance(self.opts.instance)
        ports = px4_gcs_ports(o.instance)
        clock = ("lockstep on PX4's answers, " + (f"x{o.sim.speedup:g}" if o.sim.speedup > 0 else
                                                   "as fast as possible") + " until PX4 answers")
        frame = self.motor_map.name if self.motor_map else "?"
        return (f"hexlink sitl ready: instance {o.instance} (system {inst.system_id}); "
                f"sim {LOOPBACK}:{PX4_SIM_PORT + o.instance} (TCP) <-> PX4 (simulator_mavlink, airframe "
                f"{HEXLINK_AIRFRAME}: {AIRFRAME} with the vehicle's rotors {frame}); GCS (PX4's own ports) "
                f"QGroundControl udp "
                f"{LOOPBACK}:{ports['qgc']}, MAVSDK udp {LOOPBACK}:{ports['mavsdk']}; {clock}; "
                f"pids sim {self.children['sim'].proc.pid} fc {self.children['fc'].proc.pid}"
                + (f"; logs {o.log_dir}" if o.log_dir else ""))

    def stop(self) -> None:
        super().stop()
        if self._temp_dir is not None:
            shutil.rmtree(self._temp_dir, ignore_errors=True)
            self._temp_dir = None

    def flight(self) -> Flight:
        """The summaries merged into flight.json (after the processes stopped), as ``Pair.flight`` does."""
        o = self.opts
        px4 = self.children.get("fc")
        summary = self._summary(firmware="px4", clock="lockstep", speedup=o.sim.speedup, controller="px4",
                                preset=None, reference=None)
        summary["fc"] = {"process": "px4", "binary": str(self.binary), "airframe": HEXLINK_AIRFRAME,
                         "params": str(self.params_file) if o.log_dir and self.params_file else None,
                         "run_dir": str(self.run_dir) if o.log_dir else None,
                         "motor_map": self.motor_map.describe() if self.motor_map else None,
                         "gcs_ports": px4_gcs_ports(o.instance),
                         "exit": px4.describe_exit() if px4 is not None and px4.proc.poll() is not None else None}
        flight = self._collect(summary)
        if flight.log_dir is None:
            return flight
        if self.run_dir is not None:
            summary["fc"]["ulogs"] = sorted(str(p.relative_to(flight.log_dir.resolve()))
                                            for p in (self.run_dir / "log").rglob("*.ulg"))
        write_json(flight.log_dir / "flight.json", summary)
        return flight
