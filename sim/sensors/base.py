"""What every sensor model shares: the true state it measures and its seeded random streams."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.noise import NoiseStream

Vec3 = tuple[float, float, float]
EPS_S = 1e-9            # simulated times closer than this are the same instant (k / rate against k * dt)

# One stream per sensor, apart from the sensor frame's (stream 0) and sim.imu's accelerometer (stream 1).
STREAMS = {"imu": 11, "mag": 12, "baro": 13, "gps": 14}


@dataclass(frozen=True)
class Truth:
    """The true state at simulated time ``t_s``: world NWU, body FLU (docs/model.md)."""

    t_s: float
    position_m: Vec3                         # from home
    velocity_mps: Vec3
    accel_mps2: Vec3                         # the mean acceleration over the last physics step (sim.imu)
    quat: tuple[float, float, float, float]  # (w, x, y, z), body FLU -> world NWU
    rates_radps: Vec3                        # body rates p, q, r
    rotor_radps: tuple[float, ...] | None = None   # rotor speeds (vibration, the baro's ground effect); None: unknown

    @classmethod
    def of(cls, sim, v_before: Vec3, dt: float) -> Truth:
        """The state of a ``sim.simulator.Simulator`` after a step of ``dt`` that started at velocity ``v_before``."""
        x = sim.x
        v = sim.velocity()
        k = 1.0 / dt
        f = sim.true_frame()
        rotors = tuple(math.sqrt(w) if w > 0.0 else 0.0 for w in sim.plant.rotor_speeds_sq(x, sim.omega_sq_cmd))
        return cls(sim.t, (f.x, f.y, f.z), v, ((v[0] - v_before[0]) * k, (v[1] - v_before[1]) * k,
                                                (v[2] - v_before[2]) * k), sim.quaternion(), (f.p, f.q, f.r), rotors)


def streams(seed: int, sensor: str, channels: int) -> tuple[NoiseStream, np.random.Generator]:
    """A sensor's two seeded sources: unit normal draws per sample (``channels`` of them, the same whatever
    else happens, so a fault never shifts later noise), and a generator for what is drawn once (biases, phases)."""
    stream = STREAMS[sensor]
    return NoiseStream((1.0,) * channels, seed, stream), np.random.default_rng([seed, stream, 1])

