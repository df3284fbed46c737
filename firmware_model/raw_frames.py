"""The flight controller's side of the raw-sensor sim link (``--sensors raw``): HIL messages in, the estimator's
state out, as the sensor frames the autopilot flies on.

A datagram is one frame (``sim.links.raw_sensors``) when it holds a SYSTEM_TIME and at least one HIL message (valid
or not): its SYSTEM_TIME gives the frame's time (the answer echoes it), its HIL_SENSORs and HIL_GPSes feed the
estimator (``firmware_model.estimator``) in the order they arrive (the simulator sends the GPS, sampled earlier,
before the IMU; the estimator fuses each reading at its own time), and the frame is the estimate after them.
Before the estimator has aligned, the frame is a vehicle at rest at the origin (the autopilot will not arm: its
pre-arm asks the estimator). HIL_STATE_QUATERNION, the simulator's truth, is kept for the logs (``truth``) and
never flown on. A HIL message that no sensor would send (not finite, out of range, an unknown accuracy with a fix,
or stamped after its frame) is counted in ``rejected`` and dropped; the frame goes on without it.

Same interface as ``hexlink.link.wire.FrameAssembler``: ``feed(msgs) -> (frames, others)`` and ``ignored``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from firmware_model.estimator.config import config_from_params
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
from hexlink.link.state import ZERO_FRAME
from hexlink.link.wire import StampedFrame

AT_REST = ZERO_FRAME                # before the estimator aligns: at rest at home
IMU = ACCEL | GYRO
HIL_KINDS = ("HIL_SENSOR", "HIL_GPS", "HIL_STATE_QUATERNION")
FUTURE_US = 1000                   # a reading may be stamped up to 1 ms after its frame (rounding), not more


class RawFrameAssembler:
    """HIL_SENSOR / HIL_GPS datagrams into estimated sensor frames."""

    @classmethod
    def from_params(cls, get: Callable[[str], float], home: Home) -> RawFrameAssembler:
        """The assembler of a flight controller whose parameters ``get`` reads: its estimator configured from them
        (EK3_*, COMPASS_DEC), its origin home."""
        return cls(home, Estimator(config_from_params(get), origin=home))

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
        t_us, others, hil = None, [], []
        for m in msgs:
            kind = m.get_type()
            if kind == "SYSTEM_TIME":
                t_us = m.time_unix_usec
            elif kind in HIL_KINDS:
                hil.append(m)
            else:
                others.append(m)
        if t_us is None or not hil:        # a frame is its time and its sensors (a SYSTEM_TIME alone is not)
            self.ignored += (t_us is not None) + bool(hil)
            return [], others
        for m in hil:
            try:
                if not self._read(m, t_us):
                    self.rejected += 1
            except ValueError:               # a reading the estimator refuses (not finite, off the earth)
                self.rejected += 1
        estimate = self.estimator.estimate()
        return [StampedFrame(t_us, AT_REST if estimate is None else estimate.frame())], others

    def _read(self, m, t_us: int) -> bool:
        """One HIL message of the frame at ``t_us`` into the estimator; False when it is no sensor's (bad values, or
        sampled after the frame: a clock no simulator keeps)."""
        est, n = self.estimator, self.readings
        kind = m.get_type()
        if kind == "HIL_SENSOR":
            s = decode_hil_sensor(m)
            if s is None or s.t_us > t_us + FUTURE_US:
                return False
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
            g = decode_hil_gps(m)
            if g is None or g.t_us > t_us + FUTURE_US:
                return False
            # a report without a fix reaches the estimator too (it is not usable there): the receiver says so
            est.gps(GpsReading(g.t_us, g.fix_type, g.lat_deg, g.lon_deg, g.alt_m, *g.vel_ned,
                               g.eph_m, g.epv_m, satellites=g.satellites))
            n["gps"] += 1
        else:
            truth = decode_hil_state_quaternion(m)
            if truth is None:
                return False
            self.truth = truth
        return True
