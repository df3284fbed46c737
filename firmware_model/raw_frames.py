"""The flight controller's side of the raw-sensor sim link (``--sensors raw``): HIL messages in, the estimator's
state out, as the sensor frames the autopilot flies on.

A datagram is one frame (``sim.links.raw_sensors``) when it holds a SYSTEM_TIME and at least one HIL message (valid
or not): its SYSTEM_TIME gives the frame's time (the answer echoes it),
its HIL_SENSORs and HIL_GPSes feed the estimator (``firmware_model.estimator``) in their own time order, and the
frame is the estimate after them. Before the estimator has aligned, the frame is a vehicle at rest at the origin
(the autopilot will not arm: its pre-arm asks the estimator). HIL_STATE_QUATERNION, the simulator's truth, is kept
for the logs (``truth``) and never flown on. A HIL message that no sensor would send (not finite, out of range) is
counted in ``rejected`` and dropped; the frame goes on without it.

Same interface as ``hexlink.link.wire.FrameAssembler``: ``feed(msgs) -> (frames, others)`` and ``ignored``.
"""

from __future__ import annotations

from collections.abc import Iterable

from firmware_model.estimator.estimator import Estimator
from firmware_model.estimator.readings import BaroReading, GpsReading, ImuReading, MagReading
from hexlink.link.airframe import Home
from hexlink.link.frames import frd_to_flu
from hexlink.link.raw_sensors import (
    ACCEL,
    BARO,
    GYRO,
    MAG,
    TruthSample,
    decode_hil_gps,
    decode_hil_sensor,
    decode_hil_state_quaternion,
)
from hexlink.link.state import SensorFrame
from hexlink.link.wire import StampedFrame

AT_REST = SensorFrame(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
IMU = ACCEL | GYRO


class RawFrameAssembler:
    """HIL_SENSOR / HIL_GPS datagrams into estimated sensor frames."""

    def __init__(self, home: Home, estimator: Estimator | None = None):
        self.home = home
        self.estimator = estimator or Estimator(origin=home)
        self.truth: TruthSample | None = None
        self.ignored = 0              # datagrams with a SYSTEM_TIME or HIL messages, not both: no frame to answer
        self.rejected = 0             # HIL messages with values no sensor reads
        self.readings = dict(imu=0, mag=0, baro=0, gps=0)

    def reset(self) -> None:
        """A new simulator run: the estimator starts again."""
        self.estimator = Estimator(self.estimator.cfg, self.home)
        self.truth = None

    def feed(self, msgs: Iterable) -> tuple[list[StampedFrame], list]:
        t_us, others, sensors = None, [], False
        est, n = self.estimator, self.readings
        for m in msgs:
            kind = m.get_type()
            if kind == "SYSTEM_TIME":
                t_us = m.time_unix_usec
            elif kind == "HIL_SENSOR":
                sensors = True
                s = decode_hil_sensor(m)
                if s is None:
                    self.rejected += 1
                    continue
                u = s.updated
                if u & IMU == IMU:
                    est.imu(ImuReading(s.t_us, frd_to_flu(s.accel), frd_to_flu(s.gyro)))
                    n["imu"] += 1
                if u & MAG:
                    est.mag(MagReading(s.t_us, frd_to_flu(s.mag)))
                    n["mag"] += 1
                if u & BARO:
                    est.baro(BaroReading(s.t_us, s.pressure_alt_m))
                    n["baro"] += 1
            elif kind == "HIL_GPS":
                sensors = True
                g = decode_hil_gps(m)
                if g is None:
                    self.rejected += 1
                elif g.fix_type >= 2:
                    est.gps(GpsReading(g.t_us, g.fix_type, g.lat_deg, g.lon_deg, g.alt_m, *g.vel_ned,
                                       g.eph_m, g.epv_m, satellites=g.satellites))
                    n["gps"] += 1
            elif kind == "HIL_STATE_QUATERNION":
                sensors = True
                truth = decode_hil_state_quaternion(m)
                if truth is None:
                    self.rejected += 1
                else:
                    self.truth = truth
            else:
                others.append(m)
        if t_us is None or not sensors:       # a frame is its time and its sensors (a SYSTEM_TIME alone is not)
            self.ignored += (t_us is not None) + sensors
            return [], others
        estimate = est.estimate()
        return [StampedFrame(t_us, AT_REST if estimate is None else estimate.frame())], others
