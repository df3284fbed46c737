"""The IMU (sim/imu.py): the accelerometer reads specific force (acceleration minus gravity) in body FRD, the gyro
body rates in FRD; against hand-worked cases, against the rigid body's own thrust, and its seeded noise and range."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hexlink.link.config import apply_overrides
from hexlink.link.kinematics import euler_to_quat
from sim.imu import STANDARD_G, Imu, ImuNoiseSpec, gyro_frd
from sim.noise import NoiseSpec, NoiseStream, SensorNoise
from sim.params import load_vehicle
from sim.simulator import Simulator

G = 9.8
LEVEL = (1.0, 0.0, 0.0, 0.0)


def test_at_rest_level_it_reads_minus_g_on_the_down_axis():
    assert Imu(G).specific_force((0.0, 0.0, 0.0), LEVEL) == pytest.approx((0.0, 0.0, -G))


def test_in_free_fall_it_reads_nothing():
    assert Imu(G).specific_force((0.0, 0.0, -G), LEVEL) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_accelerating_up_reads_more_than_g_and_north_reads_forward():
    imu = Imu(G)
    assert imu.specific_force((0.0, 0.0, 2.0), LEVEL) == pytest.approx((0.0, 0.0, -(G + 2.0)))
    assert imu.specific_force((1.5, 0.0, 0.0), LEVEL) == pytest.approx((1.5, 0.0, -G))
    # west in NWU is left in FLU, which is -y in FRD
    assert imu.specific_force((0.0, 1.5, 0.0), LEVEL) == pytest.approx((0.0, -1.5, -G))


def test_the_reading_turns_with_the_body():
    imu = Imu(G)
    # Rolled 90 degrees right wing down, at rest: the ground's push is along the body's -right axis.
    assert imu.specific_force((0.0, 0.0, 0.0), euler_to_quat(math.pi / 2, 0.0, 0.0)) == pytest.approx(
        (0.0, -G, 0.0), abs=1e-9)
    # Nose up 30 degrees (pitch is negative about FLU's y, positive in NED): gravity's reaction leans backwards in
    # the body, i.e. the accelerometer reads +g sin(30) forward.
    theta = math.radians(30)
    f = imu.specific_force((0.0, 0.0, 0.0), euler_to_quat(0.0, -theta, 0.0))
    assert f == pytest.approx((G * math.sin(theta), 0.0, -G * math.cos(theta)), abs=1e-9)
    # Yaw does not change a reading of gravity alone.
    assert imu.specific_force((0.0, 0.0, 0.0), euler_to_quat(0.0, 0.0, 1.0)) == pytest.approx((0.0, 0.0, -G))


def test_on_the_rigid_body_it_measures_thrust_over_mass_and_nothing_of_gravity():
    """Full thrust with instant motors and no drag: the accelerometer reads T / m along -z (FRD) whatever gravity does,
    and the velocity the plant integrates agrees with it."""
    v = apply_overrides(load_vehicle(), ["rotors.motor_time_constant_s=0", "drag.linear_N_per_mps=[0, 0, 0]"],
                        "vehicle")
    sim = Simulator(v, "rigid_body", 1.0 / 800)
    sim.set_pwm([2000] * 6)
    imu = Imu(v.body.gravity_mps2)
    for _ in range(40):
        v0 = sim.velocity()
        sim.advance(1)
        f = imu.step_reading(v0, sim.velocity(), sim.dt, sim.quaternion())
    full = 6 * v.rotors.thrust_coeff * v.rotors.omega_max_radps ** 2
    assert sim.x[2] > 0.01                                   # it flies
    assert f == pytest.approx((0.0, 0.0, -full / v.body.mass_kg), abs=1e-9)


def test_resting_on_the_ground_under_low_thrust_it_still_reads_minus_g():
    v = load_vehicle()
    sim = Simulator(v, "rigid_body", 1.0 / 800)
    sim.set_pwm([1300] * 6)                                  # well below hover: the ground carries the rest
    imu = Imu(v.body.gravity_mps2)
    for _ in range(200):
        v0 = sim.velocity()
        sim.advance(1)
        f = imu.step_reading(v0, sim.velocity(), sim.dt, sim.quaternion())
    assert f == pytest.approx((0.0, 0.0, -v.body.gravity_mps2), abs=1e-9)


def test_the_gyro_is_frd():
    assert gyro_frd(0.1, 0.2, 0.3) == (0.1, -0.2, -0.3)


def test_the_range_clips_and_counts():
    imu = Imu(G, range_g=16.0)
    f = imu.specific_force((0.0, 0.0, -500.0), LEVEL)        # a hard touchdown's impulse
    assert f[2] == pytest.approx(16.0 * STANDARD_G) and imu.clipped == 1
    imu.specific_force((0.0, 0.0, 0.0), LEVEL)
    assert imu.clipped == 1


def test_noise_is_seeded_independent_of_the_sensor_frame_and_has_its_sigma():
    spec = ImuNoiseSpec(accel_sigma_mps2=(0.05, 0.1, 0.2), seed=7)
    a, b = Imu(G, spec), Imu(G, spec)
    ra = np.array([a.specific_force((0.0, 0.0, 0.0), LEVEL) for _ in range(20000)])
    rb = np.array([b.specific_force((0.0, 0.0, 0.0), LEVEL) for _ in range(20000)])
    assert np.array_equal(ra, rb)                            # the same seed, the same draws
    err = ra - np.array([0.0, 0.0, -G])
    assert np.std(err, axis=0) == pytest.approx([0.05, 0.1, 0.2], rel=0.05)
    assert np.abs(np.mean(err, axis=0)).max() < 0.01
    other = np.array([Imu(G, ImuNoiseSpec(seed=8)).specific_force((0.0, 0.0, 0.0), LEVEL) for _ in range(5)])
    assert not np.array_equal(other, ra[:5])
    # stream 1 of a seed is not the sensor frame's stream (default_rng(seed)): no correlated noise
    frame = np.array([SensorNoise(NoiseSpec(seed=7)).draw()[:3] for _ in range(1)])
    stream = np.array([NoiseStream((1.0, 1.0, 1.0), seed=7).draw()])
    assert not np.allclose(frame / np.array(NoiseSpec().sigmas[:3]), stream)


def test_bad_imu_settings_are_refused():
    with pytest.raises(ValueError):
        Imu(0.0)
    with pytest.raises(ValueError):
        Imu(G, range_g=0.0)
    with pytest.raises(ValueError):
        ImuNoiseSpec(accel_sigma_mps2=(0.1, -0.1, 0.1))
