"""The raw-sensor frames of hexlink's sim link (``--sensors raw``): the sensor suite (``sim.sensors``) sampled on every
physics step, its readings sent as MAVLink's HIL messages (``hexlink.link.raw_sensors``).

Per controller tick, one datagram: SYSTEM_TIME (the frame's time, which the answer echoes, as in the state link),
a HIL_GPS per GPS reading delivered since the last frame, one HIL_STATE_QUATERNION (the ground truth at the frame's
time: logged and compared, a controller never flies on it), then a HIL_SENSOR per IMU reading delivered (each with
the newest magnetometer and barometer values; ``fields_updated`` flags the ones new since the HIL_SENSOR before).
The IMU comes last: on PX4's link its HIL_SENSOR is what runs the step, with the rest already in. A magnetometer
or barometer reading delivered in a tick without an IMU reading goes out in a HIL_SENSOR of its own (accelerometer
and gyro not flagged).
"""

from __future__ import annotations

import math

from hexlink.link.frames import nwu_to_ned, quat_nwu_to_ned
from hexlink.link.raw_sensors import (
    ACCEL,
    BARO,
    GYRO,
    MAG,
    GpsSample,
    ImuSample,
    TruthSample,
    encode_hil_gps,
    encode_hil_sensor,
    encode_hil_state_quaternion,
)
from hexlink.link.wire import Codec, encode_system_time
from sim.imu import Imu, gyro_frd
from sim.params import VehicleParams
from sim.sensors.baro import BaroReading, pressure_altitude
from sim.sensors.base import Truth
from sim.sensors.faults import SensorFaultSpec
from sim.sensors.gps import GpsReading, local_to_wgs84
from sim.sensors.imu import ImuReading
from sim.sensors.mag import MagReading
from sim.sensors.suite import SensorSuite
from sim.simulator import Simulator

GAUSS_PER_TESLA = 1.0e4
KELVIN_0C = 273.15


def _us(t_s: float) -> int:
    return int(round(t_s * 1e6))


def _no_fix(g: GpsReading) -> bool:
    return not all(math.isfinite(v) for v in (g.latitude_deg, g.longitude_deg, g.altitude_amsl_m))


class RawSensors:
    """The sensor suite behind the sim link: ``observe`` after each physics step, ``messages`` once per frame."""

    def __init__(self, vehicle: VehicleParams, faults: SensorFaultSpec | None = None):
        self.home = vehicle.home
        self._ideal_imu = Imu(vehicle.body.gravity_mps2, None, math.inf)     # the truth's specific force
        self.suite = SensorSuite.of(vehicle, faults)
        self._imu: list[ImuReading] = []
        self._gps: list[GpsReading] = []
        self._mag = (0.0, 0.0, 0.0)
        self._baro = (0.0, 0.0, 0.0)           # pressure [hPa], pressure altitude [m], temperature [degC]
        self._fresh = 0                        # MAG | BARO bits new since the last HIL_SENSOR
        self.truth: Truth | None = None
        self.last_imu_us: int | None = None    # the newest IMU sample sent (PX4 sets its clock from it)
        self.sent = dict(hil_sensor=0, hil_gps=0)

    def observe(self, sim: Simulator, v_before: tuple[float, float, float], dt: float) -> None:
        """The state after a physics step of ``dt`` that started at ``v_before``: every sensor due samples it."""
        truth = self.truth = Truth.of(sim, v_before, dt)
        for r in self.suite.update(truth):
            if isinstance(r, ImuReading):
                self._imu.append(r)
            elif isinstance(r, MagReading):
                self._mag = tuple(v * GAUSS_PER_TESLA for v in r.field_T)
                self._fresh |= MAG
            elif isinstance(r, BaroReading):
                self._baro = (r.pressure_pa / 100.0, pressure_altitude(r.pressure_pa), r.temperature_k - KELVIN_0C)
                self._fresh |= BARO
            elif isinstance(r, GpsReading):
                self._gps.append(r)

    def frame(self, codec: Codec, t_us: int) -> list[bytes]:
        """The frame of time ``t_us`` on hexlink's sim link: its SYSTEM_TIME, then ``messages``."""
        return [encode_system_time(codec, t_us), *self.messages(codec)]

    def messages(self, codec: Codec) -> list[bytes]:
        """The HIL messages of the readings delivered since the last call, and the truth now."""
        out = []
        for g in self._gps:
            if _no_fix(g):
                out.append(encode_hil_gps(codec, GpsSample(_us(g.t_s), 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), 99.99, 99.99,
                                                           g.fix_type, g.satellites)))
            else:
                out.append(encode_hil_gps(codec, GpsSample(_us(g.t_s), g.latitude_deg, g.longitude_deg,
                                                           g.altitude_amsl_m, g.velocity_ned_mps, g.eph_m, g.epv_m,
                                                           g.fix_type, g.satellites)))
        if self.truth is not None:
            out.append(encode_hil_state_quaternion(codec, self._truth_sample(self.truth)))
        n_before = len(out)
        pressure, alt, temperature = self._baro
        for r in self._imu:
            self.last_imu_us = _us(r.t_s)
            out.append(encode_hil_sensor(codec, ImuSample(_us(r.t_s), r.accel_mps2, r.gyro_radps, self._mag,
                                                          pressure, alt, temperature, ACCEL | GYRO | self._fresh)))
            self._fresh = 0
        if self._fresh:
            last = self._imu[-1] if self._imu else None
            t = self.truth.t_s if self.truth is not None else 0.0
            out.append(encode_hil_sensor(codec, ImuSample(
                _us(t), last.accel_mps2 if last else (0.0,) * 3, last.gyro_radps if last else (0.0,) * 3,
                self._mag, pressure, alt, temperature, self._fresh)))
            self._fresh = 0
        self.sent["hil_sensor"] += len(out) - n_before
        self.sent["hil_gps"] += len(self._gps)
        self._imu.clear()
        self._gps.clear()
        return out

    def _truth_sample(self, t: Truth) -> TruthSample:
        x, y, z = t.position_m
        lat, lon, alt = local_to_wgs84(self.home, x, y, z)
        p, q, r = t.rates_radps
        return TruthSample(_us(t.t_s), quat_nwu_to_ned(t.quat), gyro_frd(p, q, r), lat, lon, alt,
                           nwu_to_ned(t.velocity_mps), self._ideal_imu.specific_force(t.accel_mps2, t.quat))

