"""The flight controller's MAVLink parameters: every gain of the paper, the controller choice, the rate and
the flight settings, with units and ranges; validated sets; ``.parm`` files (``NAME VALUE`` lines, as
MAVProxy's ``param save`` / ``param load`` write and read them), saved atomically.

Names follow ArduCopter where ArduCopter has the setting (LAND_SPEED, RTL_ALT, WPNAV_SPEED_UP, ANGLE_MAX,
DISARM_DELAY, ... in ArduCopter's units: cm, cm/s, centidegrees), ``SMC_*`` / ``PID_*`` for the paper's
gains and ``HX_*`` for hexlink's own.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import fields, replace
from pathlib import Path

from firmware_model.control.gains import ControllerPreset, PidAxis, PidGains, SmcAxis, SmcGains
from firmware_model.control.loader import is_plugin_spec
from firmware_model.estimator.params import ESTIMATOR_PARAMS
from firmware_model.options import FcOptions
from firmware_model.param_def import ParamDef
from firmware_model.settings import FlightSettings, load_flight_settings
from hexlink.link.logs import write_atomically

AXIS_CODES = (("z", "Z"), ("roll", "RLL"), ("pitch", "PIT"), ("yaw", "YAW"))
CONTROLLERS = ("smc", "pid")


# flight settings: (param name, field, scale from the field's SI unit to the parameter's, units, lo, hi, text)
FLIGHT_PARAMS = (
    ("WPNAV_SPEED_UP", "takeoff_speed_mps", 100.0, "cm/s", 10, 1000, "climb rate of takeoff and altitude changes"),
    ("WPNAV_SPEED_DN", "descent_speed_mps", 100.0, "cm/s", 10, 500, "descent rate of altitude changes"),
    ("LAND_SPEED", "land_speed_mps", 100.0, "cm/s", 10, 200, "final descent rate of LAND and RTL"),
    ("PILOT_ACCEL_Z", "vertical_accel_mps2", 100.0, "cm/s/s", 50, 1000, "largest acceleration of the altitude "
                                                                         "reference"),
    ("WPNAV_SPEED", "horizontal_speed_mps", 100.0, "cm/s", 10, 2000, "horizontal speed towards targets"),
    ("RTL_ALT", "rtl_alt_m", 100.0, "cm", 0, 30000, "RTL climbs to at least this height first"),
    ("PILOT_TKOFF_ALT", "takeoff_alt_m", 100.0, "cm", 0, 100000, "minimum takeoff altitude"),
    ("DISARM_DELAY", "disarm_delay_s", 1.0, "s", 0, 127, "auto-disarm when armed on the ground this long (0: off)"),
    ("HX_LAND_DET_S", "land_detect_s", 1.0, "s", 0.1, 10, "still on the ground this long = touchdown"),
    ("ANGLE_MAX", "angle_max_deg", 100.0, "cdeg", 500, 6000, "largest tilt the position loop or the sticks ask "
                                                              "for"),
    ("HX_POS_P", "pos_p", 1.0, "1/s", 0, 10, "position loop: velocity demand per metre of error"),
    ("HX_VEL_P", "vel_p", 1.0, "1/s", 0, 20, "position loop: acceleration demand per m/s of error"),
    ("HX_VEL_I", "vel_i", 1.0, "1/s^2", 0, 10, "position loop: integral of the velocity error (wind)"),
    ("HX_ARM_TILT", "arm_max_tilt_deg", 1.0, "deg", 1, 90, "pre-arm: refuse to arm when leaning more"),
    ("MOT_SPIN_ARM", "spin_armed", 1.0, "", 0, 0.3, "throttle of the motors when armed on the ground"),
    ("HX_SIM_TIMEOUT", "sim_timeout_s", 1.0, "s", 0.05, 10, "no sensor frame this long: simulator link down"),
    ("HX_BLEND_S", "blend_s", 1.0, "s", 0, 5, "SMC <-> PID switch cross-fade time"),
    ("HX_FS_SENS_S", "sensor_fs_s", 1.0, "s", 0.05, 10, "realtime: no sensor frame this long = LAND failsafe"),
    ("HX_FS_SENS_THR", "sensor_fs_throttle", 1.0, "", 0.5, 1.0, "blind descent thrust / hover thrust"),
    ("FS_GCS_ENABLE", "gcs_fs_enable", 1.0, "", 0, 7, "GCS failsafe: 0 off, 1 RTL, 5 LAND (2, 3, 6: RTL; 4, 7: "
                                                       "LAND)"),
    ("FS_GCS_TIMEOUT", "gcs_fs_timeout_s", 1.0, "s", 1, 120, "seconds without a GCS heartbeat = GCS lost"),
    ("FS_CRASH_CHECK", "crash_check", 1.0, "", 0, 1, "1: disarm after 2 s tilted 30 deg off the demand, not climbing"),
    ("FS_THR_ENABLE", "thr_fs_enable", 1.0, "", 0, 7, "RC failsafe: 0 off, 1 RTL, 3 LAND (2, 4, 6: RTL; 5, 7: LAND)"),
    ("RC_OVERRIDE_TIME", "rc_override_time_s", 1.0, "s", 0, 120, "sticks older than this are no longer used (0: "
                                                                  "pilot input ignored)"),
    ("RC_FS_TIMEOUT", "rc_fs_timeout_s", 1.0, "s", 0.5, 10, "RC failsafe this long after the last pilot input"),
    ("PILOT_SPEED_UP", "pilot_speed_up_mps", 100.0, "cm/s", 50, 500, "throttle stick: largest climb rate"),
    ("PILOT_SPEED_DN", "pilot_speed_dn_mps", 100.0, "cm/s", 0, 500, "throttle stick: largest descent rate (0: "
                                                                     "PILOT_SPEED_UP)"),
    ("THR_DZ", "thr_dz_us", 1.0, "PWM", 0, 300, "throttle dead zone around mid stick (ALT_HOLD, LOITER)"),
    ("LOIT_SPEED", "loiter_speed_mps", 100.0, "cm/s", 20, 3500, "LOITER: horizontal speed at full stick"),
    ("PILOT_Y_RATE", "pilot_yaw_rate_dps", 1.0, "deg/s", 1, 360, "yaw stick: largest turn rate"),
    ("WPNAV_RADIUS", "wp_radius_m", 100.0, "cm", 5, 1000, "AUTO: a waypoint is reached this close (ArduCopter "
                                                           "5..1000)"),
    ("CIRCLE_RADIUS", "circle_radius_m", 100.0, "cm", 0, 200000, "AUTO: LOITER_TURNS radius when its param3 is 0"),
    ("CIRCLE_RATE", "circle_rate_dps", 1.0, "deg/s", 0, 90, "AUTO: LOITER_TURNS turn rate, at most WPNAV_SPEED "
                                                             "along it (its param3's sign: the direction)"),
)


# The battery monitor and its failsafes (firmware_model/battery.py): ArduCopter's names, units and action numbers.
# ArduCopter's defaults (every battery failsafe off) but the capacity, the simulated pack's: docs/autopilot.md.
BATT_ACTIONS = "0 none, 1 LAND, 2 RTL, 3 SmartRTL/RTL, 4 SmartRTL/LAND, 5 terminate, 6 RTL, 7 LAND"
BATTERY_PARAMS = (
    ParamDef("BATT_MONITOR", 4, 0, 30, "", "0: no monitor (pack unknown); else the sim link's BATTERY_STATUS",
             integer=True),
    ParamDef("BATT_CAPACITY", 5000, 0, 1_000_000, "mAh", "capacity of the full pack"),
    ParamDef("BATT_LOW_VOLT", 10.5, 0, 100, "V", "below this for BATT_LOW_TIMER: low failsafe (0: off)"),
    ParamDef("BATT_LOW_MAH", 0, 0, 1_000_000, "mAh", "remaining below this: low failsafe (0: off)"),
    ParamDef("BATT_CRT_VOLT", 0, 0, 100, "V", "below this for BATT_LOW_TIMER: critical failsafe (0: off)"),
    ParamDef("BATT_CRT_MAH", 0, 0, 1_000_000, "mAh", "remaining below this: critical failsafe (0: off)"),
    ParamDef("BATT_FS_LOW_ACT", 0, 0, 7, "", f"low failsafe action: {BATT_ACTIONS}", integer=True),
    ParamDef("BATT_FS_CRT_ACT", 0, 0, 7, "", f"critical failsafe action: {BATT_ACTIONS}", integer=True),
    ParamDef("BATT_LOW_TIMER", 10, 0, 120, "s", "seconds below a voltage threshold before it fires (0: voltage "
                                                "failsafes off)", integer=True),
)


# AUTO, the geofence and rally points: ArduCopter's names, units, ranges and defaults (ArduCopter 4.5's
# AP_Mission, ModeAuto, AC_Fence and AP_Rally parameter tables).
FENCE_ACTIONS = "0 report only, 1 RTL or LAND, 2 always LAND, 3 SmartRTL or RTL or LAND, 4 Brake or LAND, 5 " \
                "SmartRTL or LAND (SmartRTL and Brake: not flown here, their fallbacks are)"
PLAN_PARAMS = (
    ParamDef("AUTO_OPTIONS", 0, 0, 255, "", "AUTO bitmask: 1 allow arming in AUTO; 2 takeoff without raising the "
                                            "throttle, 4 ignore pilot yaw (both always so here: AUTO reads no "
                                            "sticks)", integer=True),
    ParamDef("MIS_RESTART", 0, 0, 1, "", "entering AUTO: 0 resume the mission where it was, 1 restart it",
             integer=True),
    ParamDef("WP_YAW_BEHAVIOR", 2, 0, 3, "", "AUTO's heading: 0 never change it, 1 face the next waypoint (RTL: "
                                              "home), 2 face the next waypoint but hold it in RTL, 3 along the "
                                              "ground course (above 1 m/s)", integer=True),
    ParamDef("FENCE_ENABLE", 0, 0, 1, "", "geofence: 0 off, 1 on (DO_FENCE_ENABLE changes it until a reboot)",
             integer=True),
    ParamDef("FENCE_TYPE", 7, 0, 15, "", "fences: 1 max altitude, 2 circle around home, 4 the FENCE plan's "
                                         "polygons and circles, 8 min altitude (in force once FENCE_MARGIN above "
                                         "it; off while landing)", integer=True),
    ParamDef("FENCE_ACTION", 1, 0, 5, "", f"on a breach: {FENCE_ACTIONS}", integer=True),
    ParamDef("FENCE_ALT_MAX", 100, 10, 1000, "m", "max altitude fence, above home"),
    ParamDef("FENCE_ALT_MIN", -10, -1000, 100, "m", "min altitude fence (FENCE_TYPE 8), above home; below -100 "
                                                   "fails the pre-arm check, as ArduCopter"),
    ParamDef("FENCE_RADIUS", 300, 30, 10000, "m", "circle fence radius around home"),
    ParamDef("FENCE_MARGIN", 2, 1, 10, "m", "RTL stays this far below FENCE_ALT_MAX; pre-arm: margin < radius"),
    ParamDef("RALLY_LIMIT_KM", 0.3, 0, 1000, "km", "nearest rally point farther than this, home closer: RTL goes "
                                                   "home (0: no limit)"),
    ParamDef("RALLY_INCL_HOME", 1, 0, 1, "", "1: RTL goes home when it is nearer than every rally point",
             integer=True),
)


def parameter_table(smc: SmcGains, pid: PidGains, settings: FlightSettings, controller: str, rate_hz: float,
                    system_id: int) -> list[ParamDef]:
    defs = [
        ParamDef("SYSID_THISMAV", system_id, 1, 255, "", "MAVLink system id (set by --instance)", integer=True,
                 read_only=True),
        ParamDef("FRAME_CLASS", 2, 2, 2, "", "2 = hexacopter", integer=True, read_only=True),
        ParamDef("FRAME_TYPE", 1, 1, 1, "", "1 = X", integer=True, read_only=True),
        ParamDef("ARMING_CHECK", 1, 0, 1, "", "1: pre-arm checks on; 0: off", integer=True,
                 target=("arming_check",)),
        ParamDef("HX_CTRL", CONTROLLERS.index(controller), 0, 1, "", "controller: 0 = SMC, 1 = PID (bumpless switch)",
                 integer=True, target=("controller",)),
        ParamDef("HX_RATE_HZ", rate_hz, 1, 10000, "Hz", "controller rate (set with --rate on both processes)",
                 read_only=True),
        ParamDef("HX_PID_FF", int(pid.hover_feedforward), 0, 1, "", "PID hover feed-forward on U1", integer=True,
                 target=("pid_flag", "hover_feedforward")),
        ParamDef("HX_PID_AW", int(pid.anti_windup), 0, 1, "", "PID anti-windup (conditional integration)",
                 integer=True, target=("pid_flag", "anti_windup")),
    ]
    for axis, code in AXIS_CODES:
        s, p = smc.axis(axis), pid.axis(axis)
        u = "N m" if axis == "yaw" else "N"
        e = "m" if axis == "z" else "rad"
        defs += [
            ParamDef(f"SMC_{code}_LAMBDA", s.lam, 0.01, 1000, "1/s", f"SMC {axis}: sliding-surface slope (eq 13)",
                     target=("smc", axis, "lam")),
            ParamDef(f"SMC_{code}_KD", s.k_d, 0, 10000, u, f"SMC {axis}: switching gain k_D (eq 26)",
                     target=("smc", axis, "k_d")),
            ParamDef(f"SMC_{code}_DELTA", s.delta, 1e-4, 1000, f"{e}/s", f"SMC {axis}: boundary layer (eq 26)",
                     target=("smc", axis, "delta")),
            ParamDef(f"PID_{code}_KP", p.kp, 0, 10000, f"{u}/{e}", f"PID {axis}: proportional gain",
                     target=("pid", axis, "kp")),
            ParamDef(f"PID_{code}_KI", p.ki, 0, 10000, f"{u}/({e} s)", f"PID {axis}: integral gain",
                     target=("pid", axis, "ki")),
            ParamDef(f"PID_{code}_KD", p.kd, 0, 10000, f"{u} s/{e}", f"PID {axis}: derivative gain",
                     target=("pid", axis, "kd")),
            ParamDef(f"PID_{code}_N", p.n, 0.1, 10000, "1/s", f"PID {axis}: derivative filter coefficient",
                     target=("pid", axis, "n")),
        ]
    for name, field_name, scale, units, lo, hi, text in FLIGHT_PARAMS:
        defs.append(ParamDef(name, getattr(settings, field_name) * scale, lo, hi, units, text,
                             target=("flight", field_name, str(scale))))
    defs += BATTERY_PARAMS
    defs += PLAN_PARAMS
    defs += ESTIMATOR_PARAMS
    return defs


class ParamError(ValueError):
    pass


class ParamStore:
    """Values by name, in a fixed order (the MAVLink index). ``set`` validates and keeps the old value on refusal."""

    def __init__(self, defs: list[ParamDef], path: str | Path | None = None):
        self.defs = {d.name: d for d in defs}
        self.names = [d.name for d in defs]
        self.values = {d.name: float(d.default) for d in defs}
        self.path = Path(path) if path else None
        self.listeners: list[Callable[[str, float], None]] = []

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def get(self, name: str) -> float:
        return self.values[name]

    def check(self, name: str, value: float) -> float:
        """The value as it would be stored, or ParamError saying why not."""
        d = self.defs.get(name)
        if d is None:
            raise ParamError(f"no parameter {name!r}")
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParamError(f"{name}: {value!r} is not a finite number")
        if d.integer:
            value = float(round(value))
        if not d.lo <= value <= d.hi:
            raise ParamError(f"{name}: {value:g} out of range [{d.lo:g}, {d.hi:g}] {d.units}".rstrip())
        if d.read_only and value != self.values[name]:
            raise ParamError(f"{name} is read-only")
        return float(value)

    def set(self, name: str, value: float, save: bool = True) -> float:
        v = self.check(name, value)
        old = self.values[name]
        self.values[name] = v
        try:
            for listener in self.listeners:
                listener(name, v)
        except (ValueError, ParamError):
            self.values[name] = old          # e.g. a gain the controller's own validation refuses
            raise
        if save and self.path is not None:
            self.save(self.path)
        return v

    # --- files ---------------------------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        write_atomically(path, "".join(f"{name:<16} {_fmt(self.values[name])}\n" for name in self.names))

    def load(self, path: str | Path) -> list[str]:
        """Apply a .parm file; returns warnings (unknown names are skipped). A bad value raises ParamError."""
        warnings = []
        for lineno, raw in enumerate(Path(path).read_text().splitlines(), 1):
            line = raw.split("#", 1)[0].strip()
            if not line:
                continue
            parts = line.replace(",", " ").split()
            if len(parts) < 2:
                raise ParamError(f"{path}:{lineno}: expected NAME VALUE, got {raw!r}")
            name = parts[0]
            try:
                value = float(parts[1])
            except ValueError:
                raise ParamError(f"{path}:{lineno}: {parts[1]!r} is not a number") from None
            if name not in self.defs:
                warnings.append(f"{path}:{lineno}: unknown parameter {name} skipped")
                continue
            if self.defs[name].read_only:
                continue
            try:
                self.set(name, value, save=False)
            except ParamError as exc:
                raise ParamError(f"{path}:{lineno}: {exc}") from None
        return warnings


def _fmt(v: float) -> str:
    return str(int(v)) if v == int(v) and abs(v) < 1e15 else repr(v)


# --- from parameters back to the typed configuration ------------------------------------------------------

def gains_from(store: ParamStore, smc: SmcGains, pid: PidGains) -> tuple[SmcGains, PidGains]:
    smc_axes = {}
    pid_axes = {}
    for axis, code in AXIS_CODES:
        smc_axes[axis] = SmcAxis(store.get(f"SMC_{code}_LAMBDA"), store.get(f"SMC_{code}_KD"),
                                 store.get(f"SMC_{code}_DELTA"))
        base: PidAxis = pid.axis(axis)
        pid_axes[axis] = replace(base, kp=store.get(f"PID_{code}_KP"), ki=store.get(f"PID_{code}_KI"),
                                 kd=store.get(f"PID_{code}_KD"), n=store.get(f"PID_{code}_N"))
    new_pid = replace(pid, **pid_axes, hover_feedforward=bool(store.get("HX_PID_FF")),
                      anti_windup=bool(store.get("HX_PID_AW")))
    return SmcGains(**smc_axes), new_pid


def settings_from(store: ParamStore) -> FlightSettings:
    values = {}
    for name, field_name, scale, *_ in FLIGHT_PARAMS:
        values[field_name] = store.get(name) / scale
    known = {f.name for f in fields(FlightSettings)}
    return FlightSettings(**{k: v for k, v in values.items() if k in known})


def gain_channel(name: str) -> tuple[str, str] | None:
    """("smc" | "pid", axis) of a gain parameter (``SMC_RLL_DELTA`` -> ("smc", "roll")); None for any other."""
    parts = name.split("_")
    if len(parts) != 3 or parts[0] not in ("SMC", "PID"):
        return None
    axis = {code: axis for axis, code in AXIS_CODES}.get(parts[1])
    return None if axis is None else (parts[0].lower(), axis)


def controller_kind(store: ParamStore) -> str:
    return CONTROLLERS[int(store.get("HX_CTRL"))]


# --- the parameters a flight controller starts with ----------------------------------------------------------

def start_parameters(opts: FcOptions, preset: ControllerPreset, rate_hz: float, system_id: int
                     ) -> tuple[ParamStore, list[str], str]:
    """The parameters the controller starts with, the warnings loading them gave, and what flies (the ready line's
    words): the preset's gains (HX_PID_FF as --feedforward says), then --params FILE, then --params-save FILE if
    it exists. Nothing is written here."""
    builtin = opts.controller if opts.controller in CONTROLLERS else "smc"   # HX_CTRL's value; inert with a plug-in
    settings = load_flight_settings()
    ff = opts.feedforward
    pid0 = preset.pid if ff is None else replace(preset.pid, hover_feedforward=ff)
    store = ParamStore(parameter_table(preset.smc, pid0, settings, builtin, rate_hz, system_id))
    baseline = ParamStore(parameter_table(preset.smc, preset.pid, settings, builtin, rate_hz, system_id)).values
    origin = {"HX_PID_FF": f"--feedforward {'on' if ff else 'off'}"}    # what last changed each parameter
    files = [opts.params] if opts.params else []
    if opts.params and not Path(opts.params).is_file():
        raise ParamError(f"--params {opts.params}: no such file")
    if opts.params_save and Path(opts.params_save).exists():
        files.append(opts.params_save)
    warnings: list[str] = []
    for path in files:
        before = dict(store.values)
        warnings += store.load(path)
        origin.update({name: path for name, v in store.values.items() if v != before[name]})
    kind = opts.controller if is_plugin_spec(opts.controller) else controller_kind(store)
    changed = {name: origin[name] for name in law_gains(kind, store) if store.get(name) != baseline[name]}
    return store, warnings, describe_controller(kind, opts.preset, changed)


def law_gains(kind: str, store: ParamStore) -> list[str]:
    """The parameters that hold built-in law ``kind``'s gains (a plug-in has none)."""
    flags = ("HX_PID_FF", "HX_PID_AW") if kind == "pid" else ()
    return [name for name in store.names if name in flags or (gain_channel(name) or ("",))[0] == kind]


def describe_controller(kind: str, preset: str, changed: dict[str, str]) -> str:
    """What flies, for the ready line: a plug-in by its class path; a built-in law by its preset, and how many of
    the law's gains differ from the preset's and what set them (``changed``: gain parameter -> file or option)."""
    if is_plugin_spec(kind):
        return f"plug-in {kind}"
    if not changed:
        return f"{kind} (preset {preset})"
    n = len(changed)
    return f"{kind} (preset {preset} with {n} gain{'s' * (n != 1)} from {', '.join(dict.fromkeys(changed.values()))})"
