"""The IMU as a MEMS part measures: the true specific force and body rates (``sim.imu``) with a scale error, a
turn-on bias and its random walk, white noise, the rotors' vibration, and saturation. Body FRD, SI units.

Per axis, at each sample:  reading = clamp((1 + s) x + b0 + b(t) + step + k sigma n + vibration, +-range)
with x the true value, s the scale error and b0 the turn-on bias (drawn once), b(t) a random walk
(b += walk sqrt(dt) n per sample), step an ``imu_bias_step`` fault, k the ``imu_noise_x`` factor, and
sigma = density sqrt(rate / 2), the white noise of the density over the band up to the Nyquist frequency.
Vibration: rotor i's imbalance at its shaft angle theta_i (integrated from its speed), amplitude growing with
(omega_i / hover)^2, a random phase per rotor and axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim.imu import STANDARD_G, Imu, gyro_frd
from sim.params import ImuParams
from sim.sensors.base import Truth, Vec3, streams
from sim.sensors.faults import SensorFaultSpec, active


@dataclass(frozen=True)
class ImuReading:
    t_s: float                # sample time [s]
    accel_mps2: Vec3          # specific force, body FRD
    gyro_radps: Vec3          # body rates, body FRD


class ImuModel:
    def __init__(self, params: ImuParams, gravity_mps2: float, hover_radps: float, seed: int = 0,
                 faults: SensorFaultSpec | None = None):
        self.p = params
        self.faults = faults or SensorFaultSpec()
        self._force = Imu(gravity_mps2, None, math.inf)      # the clean specific force of sim.imu, no range
        self.hover_sq = hover_radps * hover_radps
        self.noise, once = streams(seed, "imu", 12)
        half = math.sqrt(params.rate_hz / 2.0)
        self.sigma = (params.accel_noise_density_mps2_rthz * half, params.gyro_noise_density_radps_rthz * half)
        self.scale = tuple(1.0 + params.accel_scale_sigma * v for v in once.standard_normal(3).tolist()) + \
            tuple(1.0 + params.gyro_scale_sigma * v for v in once.standard_normal(3).tolist())
        self.bias = [params.accel_bias_sigma_mps2 * v for v in once.standard_normal(3).tolist()] + \
            [params.gyro_bias_sigma_radps * v for v in once.standard_normal(3).tolist()]
        self.phases = once.uniform(0.0, 2.0 * math.pi, size=(6, 6)).tolist()    # rotor x (accel xyz, gyro xyz)
        self.theta = [0.0] * 6
        self.limit = (params.accel_range_g * STANDARD_G, params.gyro_range_radps)
        self.clipped = 0
        self._t: float | None = None

    def sample(self, truth: Truth) -> ImuReading:
        p, t = self.p, truth.t_s
        n = self.noise.draw()
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        rw = (p.accel_bias_walk_mps3_rthz * math.sqrt(dt), p.gyro_bias_walk_radps2_rthz * math.sqrt(dt))
        bias = self.bias
        for i in range(6):
            bias[i] += rw[i // 3] * n[6 + i]
        true = (*self._force.specific_force(truth.accel_mps2, truth.quat), *gyro_frd(*truth.rates_radps))
        k = 1.0
        for ev in active(self.faults.imu_noise_x, t):
            k *= ev.factor
        step = [0.0] * 6
        for ev in active(self.faults.imu_bias_step, t):
            for i, v in enumerate((*ev.accel_mps2, *ev.gyro_radps)):
                step[i] += v
        vib = self._vibration(truth.rotor_radps, dt)
        out = []
        for i in range(6):
            v = self.scale[i] * true[i] + bias[i] + step[i] + k * self.sigma[i // 3] * n[i] + vib[i]
            lim = self.limit[i // 3]
            if v > lim or v < -lim:
                v = lim if v > 0 else -lim
                self.clipped += 1
            out.append(v)
        return ImuReading(t, (out[0], out[1], out[2]), (out[3], out[4], out[5]))

    def _vibration(self, rotors: tuple[float, ...] | None, dt: float) -> list[float]:
        p = self.p
        if rotors is None or not (p.vibration_accel_mps2 or p.vibration_gyro_radps):
            return [0.0] * 6
        vib = [0.0] * 6
        amp = (p.vibration_accel_mps2, p.vibration_gyro_radps)
        for r, w in enumerate(rotors):
            self.theta[r] = (self.theta[r] + w * dt) % (2.0 * math.pi)
            gain = w * w / self.hover_sq
            ph = self.phases[r]
            for i in range(6):
                vib[i] += amp[i // 3] * gain * math.sin(self.theta[r] + ph[i])
        return vib
