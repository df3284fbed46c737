"""The sensor suite: each sensor sampled on its own grid in simulated time, its readings delivered after its latency.

Call ``update(truth)`` with the true state at each step, time never going back. Sensor s samples at the first
update at or after each time k / rate_s (k = 0, 1, ...), with the truth of that update; if updates come slower than
its rate, it samples once per update and counts the grid points it skipped in ``missed``. A sample taken at t_s is
delivered by the first update at or after t_s + latency_s, in the order the readings fell due (IMU, magnetometer,
barometer, GPS among equals). With updates on a grid that divides each period and latency (the defaults and
1 / 400 s or 1 / 800 s steps) both times are exact.
"""

from __future__ import annotations

import math
from collections import deque

from hexlink.link.airframe import Home
from sim.params import SensorParams, VehicleParams
from sim.sensors.baro import BaroModel, BaroReading
from sim.sensors.base import EPS_S, Truth
from sim.sensors.faults import SensorFaultSpec
from sim.sensors.gps import GpsModel, GpsReading
from sim.sensors.imu import ImuModel, ImuReading
from sim.sensors.mag import MagModel, MagReading

Reading = ImuReading | MagReading | BaroReading | GpsReading
SENSORS = ("imu", "mag", "baro", "gps")


class Channel:
    """One sensor's schedule: its sampling grid and its latency queue."""

    def __init__(self, name: str, model, rate_hz: float, latency_s: float):
        self.name, self.model = name, model
        self.rate, self.latency = rate_hz, latency_s
        self.k = 0                                   # the next grid point, k / rate
        self.queue: deque[tuple[float, Reading]] = deque()
        self.samples = self.missed = 0

    def poll(self, truth: Truth) -> None:
        t = truth.t_s
        if t + EPS_S < self.k / self.rate:
            return
        self.queue.append((t + self.latency, self.model.sample(truth)))
        self.samples += 1
        nxt = math.floor((t + EPS_S) * self.rate) + 1
        self.missed += nxt - self.k - 1
        self.k = nxt

    def due(self, t: float) -> list[tuple[float, Reading]]:
        q, out = self.queue, []
        while q and q[0][0] <= t + EPS_S:
            out.append(q.popleft())
        return out


class SensorSuite:
    """IMU, magnetometer, barometer and GPS, each seeded from ``params.seed`` (one stream each)."""

    def __init__(self, params: SensorParams, home: Home, gravity_mps2: float, hover_radps: float,
                 faults: SensorFaultSpec | None = None):
        f, s = faults or SensorFaultSpec(), params.seed
        self.params, self.faults = params, f
        self.imu = ImuModel(params.imu, gravity_mps2, hover_radps, s, f)
        self.mag = MagModel(params.mag, s, f)
        self.baro = BaroModel(params.baro, home.altitude_amsl_m, hover_radps, s, f)
        self.gps = GpsModel(params.gps, home, s, f)
        self.channels = tuple(Channel(name, getattr(self, name), getattr(params, name).rate_hz,
                                      getattr(params, name).latency_s) for name in SENSORS)
        self.t: float | None = None

    @classmethod
    def of(cls, vehicle: VehicleParams, faults: SensorFaultSpec | None = None) -> SensorSuite:
        """The suite of a vehicle file: its ``[sensors]``, its home, its gravity and hover speed."""
        return cls(vehicle.sensors, vehicle.home, vehicle.body.gravity_mps2, vehicle.hover_omega_radps, faults)

    def update(self, truth: Truth) -> list[Reading]:
        """Sample the sensors due at ``truth.t_s``; return the readings whose latency has run out by then."""
        t = truth.t_s
        if self.t is not None and t < self.t:
            raise ValueError(f"sensor suite: time went back from {self.t!r} to {t!r}")
        self.t = t
        ready: list[tuple[float, int, Reading]] = []
        for i, ch in enumerate(self.channels):
            ch.poll(truth)
            ready += [(due, i, r) for due, r in ch.due(t)]
        ready.sort(key=lambda item: (item[0], item[1]))
        return [r for _, _, r in ready]

    def stats(self) -> dict:
        """Samples taken, grid points skipped, readings still in flight, per sensor; the IMU's clipped axes."""
        out = {ch.name: {"samples": ch.samples, "missed": ch.missed, "in_flight": len(ch.queue)}
               for ch in self.channels}
        out["imu"]["clipped"] = self.imu.clipped
        return out
