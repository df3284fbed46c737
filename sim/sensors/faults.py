"""Sensor faults as data, each at a simulated time: what the sensor suite (``sim.sensors.suite``) applies.

A table, in the shape of the simulator's disturbances (``sim.disturbances``): a list of events per kind, each
active for t_start_s <= t < t_end_s (t_end_s left out: to the end of the flight)::

    [sensor_faults]
    gps_glitch = [{t_start_s = 30, t_end_s = 40, offset_m = [20, 0, 0]}]   # world NWU
    imu_noise_x = [{t_start_s = 10, factor = 5}]

or a string of comma-separated ``KIND@T1[-T2][=V1:V2:...]`` items, times in simulated seconds::

    gps_lost@30-40,gps_glitch@50-60=20,mag_offset@10=2e-5:0:0,imu_noise_x@5-15=10,baro_frozen@70

Kinds and values:

    gps_lost            no fix: fix type 1, no satellites, no position or velocity (NaN)
    gps_glitch=N[:W:U]  the position jumps by N metres north (or by N, W, U in world NWU), velocity unchanged
    mag_stuck           the magnetometer repeats the reading it gave last before the fault
    mag_offset=X:Y:Z    the field reads X, Y, Z tesla more (body FRD)
    imu_noise_x=F       the IMU's white noise (accelerometer and gyro) times F
    imu_bias_step=AX:AY:AZ[:GX:GY:GZ]  the accelerometer's bias steps by A [m/s^2], the gyro's by G [rad/s] (FRD)
    baro_frozen         the barometer repeats the reading it gave last before the fault

A sensor samples on its own grid; a fault acts on the samples taken while it is active, whatever their latency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from hexlink.link.config import ConfigError, from_dict
from sim.sensors.base import EPS_S, Vec3

INF = math.inf


class SensorFaultError(ConfigError):
    """A sensor fault that cannot be applied as written."""


@dataclass(frozen=True)
class FaultWindow:
    """A fault active for t_start_s <= t < t_end_s (simulated seconds)."""

    t_start_s: float
    t_end_s: float = INF

    def __post_init__(self) -> None:
        if not (math.isfinite(self.t_start_s) and self.t_start_s >= 0.0):
            raise SensorFaultError(f"t_start_s must be a simulated time >= 0, got {self.t_start_s!r}")
        if not self.t_end_s > self.t_start_s or math.isnan(self.t_end_s):
            raise SensorFaultError(f"t_end_s must be after t_start_s, got {self.t_start_s!r} .. {self.t_end_s!r}")


def _finite(name: str, values) -> None:
    if not all(math.isfinite(v) for v in values):
        raise SensorFaultError(f"{name} must be finite numbers, got {tuple(values)!r}")


@dataclass(frozen=True)
class GpsLost(FaultWindow):
    pass


@dataclass(frozen=True)
class GpsGlitch(FaultWindow):
    offset_m: Vec3 = (0.0, 0.0, 0.0)                  # world NWU

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite("gps_glitch offset_m", self.offset_m)


@dataclass(frozen=True)
class MagStuck(FaultWindow):
    pass


@dataclass(frozen=True)
class MagOffset(FaultWindow):
    offset_T: Vec3 = (0.0, 0.0, 0.0)                  # body FRD

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite("mag_offset offset_T", self.offset_T)
        if any(abs(v) > 1e-2 for v in self.offset_T):
            raise SensorFaultError(f"mag_offset offset_T is in tesla (the Earth's field is about 5e-5), got "
                                   f"{self.offset_T!r}")


@dataclass(frozen=True)
class ImuNoise(FaultWindow):
    factor: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.factor) and 0.0 <= self.factor <= 1e6):
            raise SensorFaultError(f"imu_noise_x factor must be a number in [0, 1e6], got {self.factor!r}")


@dataclass(frozen=True)
class ImuBiasStep(FaultWindow):
    accel_mps2: Vec3 = (0.0, 0.0, 0.0)                # body FRD
    gyro_radps: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        _finite("imu_bias_step accel_mps2", self.accel_mps2)
        _finite("imu_bias_step gyro_radps", self.gyro_radps)


@dataclass(frozen=True)
class BaroFrozen(FaultWindow):
    pass


@dataclass(frozen=True)
class SensorFaultSpec:
    """Every sensor fault of a flight, by kind (the module docstring)."""

    gps_lost: tuple[GpsLost, ...] = ()
    gps_glitch: tuple[GpsGlitch, ...] = ()
    mag_stuck: tuple[MagStuck, ...] = ()
    mag_offset: tuple[MagOffset, ...] = ()
    imu_noise_x: tuple[ImuNoise, ...] = ()
    imu_bias_step: tuple[ImuBiasStep, ...] = ()
    baro_frozen: tuple[BaroFrozen, ...] = ()

    @classmethod
    def from_dict(cls, data: dict, where: str = "sensor_faults") -> SensorFaultSpec:
        """From a TOML table: a list of events per kind; ``SensorFaultError`` names the key."""
        if not isinstance(data, dict):
            raise SensorFaultError(f"{where}: expected a table of fault kinds, got {data!r}")
        try:
            return from_dict(cls, data, where)
        except SensorFaultError:
            raise
        except ConfigError as exc:
            raise SensorFaultError(str(exc)) from exc

    @property
    def empty(self) -> bool:
        return self == SensorFaultSpec()

    def describe(self) -> str:
        """The string form (``parse_sensor_faults`` reads it back to an equal spec)."""
        items = []
        for f in fields(self):
            for ev in getattr(self, f.name):
                when = f"{ev.t_start_s!r}" + (f"-{ev.t_end_s!r}" if ev.t_end_s != INF else "")
                values = _VALUES[f.name][1](ev)
                items.append(f"{f.name}@{when}" + ("=" + ":".join(repr(float(v)) for v in values) if values else ""))
        return ",".join(items)


def active(events, t: float) -> list:
    """The events of one kind active at ``t``: t_start_s <= t < t_end_s."""
    return [e for e in events if e.t_start_s <= t + EPS_S and t + EPS_S < e.t_end_s]


def _glitch(window: dict, v: list[float]) -> GpsGlitch:
    if len(v) not in (1, 3):
        raise SensorFaultError("gps_glitch=N (metres north) or =N:W:U (world NWU)")
    return GpsGlitch(**window, offset_m=(v[0], 0.0, 0.0) if len(v) == 1 else (v[0], v[1], v[2]))


def _mag_offset(window: dict, v: list[float]) -> MagOffset:
    if len(v) != 3:
        raise SensorFaultError("mag_offset=X:Y:Z (tesla, body FRD)")
    return MagOffset(**window, offset_T=(v[0], v[1], v[2]))


def _noise(window: dict, v: list[float]) -> ImuNoise:
    if len(v) != 1:
        raise SensorFaultError("imu_noise_x=F (the factor on the IMU's white noise)")
    return ImuNoise(**window, factor=v[0])


def _bias(window: dict, v: list[float]) -> ImuBiasStep:
    if len(v) not in (3, 6):
        raise SensorFaultError("imu_bias_step=AX:AY:AZ (m/s^2) or =AX:AY:AZ:GX:GY:GZ (and rad/s), body FRD")
    return ImuBiasStep(**window, accel_mps2=(v[0], v[1], v[2]),
                       gyro_radps=(v[3], v[4], v[5]) if len(v) == 6 else (0.0, 0.0, 0.0))


def _plain(cls):
    def make(window: dict, v: list[float]):
        if v:
            raise SensorFaultError(f"{_NAME[cls]} takes no value")
        return cls(**window)
    return make


_NAME = {GpsLost: "gps_lost", MagStuck: "mag_stuck", BaroFrozen: "baro_frozen"}
# kind -> (make from a window and the values, the values of an event for ``describe``)
_VALUES = {
    "gps_lost": (_plain(GpsLost), lambda e: ()),
    "gps_glitch": (_glitch, lambda e: e.offset_m),
    "mag_stuck": (_plain(MagStuck), lambda e: ()),
    "mag_offset": (_mag_offset, lambda e: e.offset_T),
    "imu_noise_x": (_noise, lambda e: (e.factor,)),
    "imu_bias_step": (_bias, lambda e: (*e.accel_mps2, *e.gyro_radps)),
    "baro_frozen": (_plain(BaroFrozen), lambda e: ()),
}
KINDS = tuple(_VALUES)


def _time(item: str, text: str) -> float:
    t = text.strip().lower()
    t = t[:-1] if t.endswith("s") else t
    try:
        v = float(t)
    except ValueError:
        raise SensorFaultError(f"sensor faults: {item!r}: {text!r} is not a time in seconds (>= 0)") from None
    return v


def parse_sensor_faults(text: str) -> SensorFaultSpec:
    """``KIND@T1[-T2][=V1:V2:...]`` items, comma-separated (the module docstring), into a spec."""
    events: dict[str, list] = {k: [] for k in KINDS}
    for raw in (text or "").split(","):
        item = raw.strip()
        if not item:
            continue
        kind, at, rest = item.partition("@")
        kind = kind.strip().lower()
        if kind not in _VALUES:
            raise SensorFaultError(f"sensor faults: unknown kind {kind!r} in {item!r}; known: {', '.join(KINDS)}")
        if not at:
            raise SensorFaultError(f"sensor faults: {item!r}: expected {kind}@T1[-T2][=VALUE] (simulated seconds)")
        when, eq, value = rest.partition("=")
        start, dash, end = when.partition("-")
        window = {"t_start_s": _time(item, start)}
        if dash:
            window["t_end_s"] = _time(item, end)
        values = []
        if eq:
            for v in value.split(":"):
                try:
                    values.append(float(v))
                except ValueError:
                    raise SensorFaultError(f"sensor faults: {item!r}: {v!r} is not a number") from None
        try:
            events[kind].append(_VALUES[kind][0](window, values))
        except SensorFaultError as exc:
            raise SensorFaultError(f"sensor faults: {item!r}: {exc}") from None
    return SensorFaultSpec(**{k: tuple(v) for k, v in events.items()})
