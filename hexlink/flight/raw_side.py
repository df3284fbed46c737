"""The autopilot flying on its estimator in-process (``--sensors raw`` without sockets): each tick the simulator's
sensor suite is read (``sim.links.raw_sensors``), its HIL messages packed and parsed back through the sim link's
codec, and the flight controller's estimator (``firmware_model.raw_frames``) gives the frame the autopilot flies
on, as in the SITL pair. The sensors are sampled once per tick (the shipped rates all divide 400 Hz)."""

from __future__ import annotations

from dataclasses import replace

from firmware_model.autopilot import Autopilot
from firmware_model.raw_frames import RawFrameAssembler
from hexlink.flight.loop import Command, LoopClock
from hexlink.link.state import SensorFrame
from hexlink.link.wire import FC_COMPONENT_ID, SIM_COMPONENT_ID, Codec
from sim.links.raw_sensors import RawSensors
from sim.params import VehicleParams
from sim.sensors.faults import SensorFaultSpec
from sim.simulator import Simulator


def with_sensors(vehicle: VehicleParams, imu_noise_x: float = 1.0, gps_rate_hz: float | None = None,
                 gps_latency_s: float | None = None, seed: int = 0) -> VehicleParams:
    """The vehicle with its IMU's white noise times ``imu_noise_x``, its GPS rate and latency changed, its sensors'
    seed moved by ``seed``."""
    s = vehicle.sensors
    imu = replace(s.imu, accel_noise_density_mps2_rthz=s.imu.accel_noise_density_mps2_rthz * imu_noise_x,
                  gyro_noise_density_radps_rthz=s.imu.gyro_noise_density_radps_rthz * imu_noise_x)
    gps = replace(s.gps, rate_hz=s.gps.rate_hz if gps_rate_hz is None else gps_rate_hz,
                  latency_s=s.gps.latency_s if gps_latency_s is None else gps_latency_s)
    return replace(vehicle, sensors=replace(s, imu=imu, gps=gps, seed=s.seed + seed))


class RawSensorSide:
    """The autopilot on its estimate (``faults``: the sensors' faults); ``estimate_error`` is the worst |estimated z -
    true z| [m] while armed, ``estimate_z`` the altitude the autopilot last flew on, ``ekf_failsafes`` how often the
    EKF failsafe set in."""

    def __init__(self, ap: Autopilot, clock: LoopClock, sim: Simulator, vehicle: VehicleParams, home,
                 faults: SensorFaultSpec | None = None):
        self.ap, self.clock, self.sim = ap, clock, sim
        self.raw = RawSensors(vehicle, faults)
        self.ekf_failsafes = 0                  # times the EKF failsafe set in
        self.sim_codec, self.fc_codec = Codec(1, SIM_COMPONENT_ID), Codec(1, FC_COMPONENT_ID)
        self.assembler = RawFrameAssembler.from_params(ap.params.get, home)
        ap.use_estimator(self.assembler.estimator)
        self.stepped = False
        self._v0 = sim.velocity()
        self._t0 = sim.t
        self.estimate_error = 0.0
        self.estimate_z = 0.0

    def tick(self, tick: int, t_us: int, frame: SensorFrame, sim_t: float) -> Command:
        sim = self.sim
        if sim.t > self._t0:
            self.raw.observe(sim, self._v0, sim.t - self._t0)
        else:
            self.raw.observe(sim, sim.velocity(), sim.dt)
        self._v0, self._t0 = sim.velocity(), sim.t
        t_us = round(sim.t * 1e6)
        datagram = b"".join(self.raw.frame(self.sim_codec, t_us))
        (got,), _ = self.assembler.feed(self.fc_codec.parse(datagram))
        self.estimate_z = got.frame.z
        if self.ap.armed:
            self.estimate_error = max(self.estimate_error, abs(got.frame.z - sim.x[2]))
        self.stepped = True
        before = self.ap.ekf_failsafe
        pwm = self.ap.step(got.t_us, got.frame, received_wall=self.clock.now)
        self.ekf_failsafes += self.ap.ekf_failsafe and not before
        return Command(None, pwm, self.ap.law.last_wrench)
