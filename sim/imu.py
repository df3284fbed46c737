"""The IMU: what an accelerometer and a gyroscope bolted to the airframe measure, in the body FRD frame.

ArduPilot (its JSON physics backend, ``sim.ardupilot_json``) flies on an IMU, not on the state: its EKF integrates
the accelerometer and the gyro and corrects them with the GPS, the barometer and the compass it simulates from
the position and attitude. So the simulator has to say what an accelerometer reads, which is not the
acceleration but the **specific force**: the non-gravitational force per unit mass,

    f = a - g          (world frame; g = (0, 0, -g) in NWU, pointing down)

rotated into the body frame. A vehicle resting level on the ground accelerates by nothing and reads
(0, 0, -g) in FRD (the ground pushes up, which FRD's z axis calls negative); in free fall it reads zero; in a
level hover (thrust = weight) it reads (0, 0, -g) again; climbing at 2 m/s^2 it reads (0, 0, -(g + 2)).

The acceleration is the mean over the last physics step, (v_after - v_before) / dt, from the rigid body's own
velocity: it is what a MEMS accelerometer's delta-velocity output gives, and it stays consistent with the
velocity the simulator reports (integrating the specific force plus gravity gives back the velocity exactly).
It includes everything the plant feels: thrust, drag and wind, the disturbances, and ground contact (the
support force and a touchdown's impulse). Like a real part, the accelerometer saturates at ``range_g``
(16 g, an ICM-20602's largest range); a saturated sample is counted in ``clipped`` (ArduPilot counts them too).

The gyroscope measures the body rates (p, q, r), which the plant keeps in FLU: FRD is (p, -q, -r).

Noise: with a ``NoiseSpec`` the simulator's sensor frame (``sim.noise.SensorNoise``, the paper's sigmas) already
carries the rate noise; the accelerometer adds its own white noise, ``accel_sigma_mps2`` per axis, from a
separate seeded stream (``sim.noise.NoiseStream``, stream 1 of the same seed), drawn once per sample.
"""

from __future__ import annotations

from dataclasses import dataclass

from sim.noise import NoiseStream

STANDARD_G = 9.80665           # the unit of ``range_g`` (a datasheet's g, not the vehicle's local gravity)


@dataclass(frozen=True)
class ImuNoiseSpec:
    """The accelerometer's white noise [m/s^2] per body axis; 0.05 is a consumer MEMS part (about 200 ug/sqrt(Hz)
    over a 600 Hz bandwidth). The gyro's noise is the sensor frame's (``sim.noise.NoiseSpec``)."""

    accel_sigma_mps2: tuple[float, float, float] = (0.05, 0.05, 0.05)
    seed: int = 0

    def __post_init__(self) -> None:
        if len(self.accel_sigma_mps2) != 3 or any(not (s >= 0) for s in self.accel_sigma_mps2):
            raise ValueError("the accelerometer noise needs 3 non-negative standard deviations")


class Imu:
    """Specific force and body rates in FRD from the plant's velocities, attitude and rates (NWU / FLU)."""

    def __init__(self, gravity_mps2: float, noise: ImuNoiseSpec | None = None, range_g: float = 16.0):
        if not gravity_mps2 > 0:
            raise ValueError("gravity must be positive")
        if not range_g > 0:
            raise ValueError("the accelerometer's range must be positive")
        self.g = gravity_mps2
        self.limit = range_g * STANDARD_G
        self.noise = NoiseStream(noise.accel_sigma_mps2, noise.seed, stream=1) if noise is not None else None
        self.clipped = 0

    def specific_force(self, accel_nwu: tuple[float, float, float],
                       quat: tuple[float, float, float, float]) -> tuple[float, float, float]:
        """The accelerometer's reading [m/s^2, body FRD] for a world acceleration (NWU) at attitude ``quat``
        (w, x, y, z; body FLU -> world NWU): R^T (a - g), then FLU -> FRD, plus noise, then the range."""
        qw, qx, qy, qz = quat
        fx, fy, fz = accel_nwu[0], accel_nwu[1], accel_nwu[2] + self.g
        # R^T f with R the body -> world rotation of the quaternion (the columns of R dotted with f).
        bx = ((1.0 - 2.0 * (qy * qy + qz * qz)) * fx + 2.0 * (qx * qy + qw * qz) * fy
              + 2.0 * (qx * qz - qw * qy) * fz)
        by = (2.0 * (qx * qy - qw * qz) * fx + (1.0 - 2.0 * (qx * qx + qz * qz)) * fy
              + 2.0 * (qy * qz + qw * qx) * fz)
        bz = (2.0 * (qx * qz + qw * qy) * fx + 2.0 * (qy * qz - qw * qx) * fy
              + (1.0 - 2.0 * (qx * qx + qy * qy)) * fz)
        out = [bx, -by, -bz]                       # FLU -> FRD
        if self.noise is not None:
            n = self.noise.draw()
            out = [out[0] + n[0], out[1] + n[1], out[2] + n[2]]
        lim = self.limit
        for i in range(3):
            v = out[i]
            if v > lim or v < -lim:
                out[i] = lim if v > 0 else -lim
                self.clipped += 1
        return out[0], out[1], out[2]

    def step_reading(self, v_before: tuple[float, float, float], v_after: tuple[float, float, float], dt: float,
                     quat: tuple[float, float, float, float]) -> tuple[float, float, float]:
        """The accelerometer over one physics step of ``dt``: the mean acceleration (v_after - v_before) / dt."""
        k = 1.0 / dt
        return self.specific_force(((v_after[0] - v_before[0]) * k, (v_after[1] - v_before[1]) * k,
                                    (v_after[2] - v_before[2]) * k), quat)


def gyro_frd(p: float, q: float, r: float) -> tuple[float, float, float]:
    """Body rates FLU -> the gyroscope's FRD reading."""
    return p, -q, -r
