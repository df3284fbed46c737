"""The estimator's shortcuts give the very floats of the operations they stand for: a trajectory on the estimate
stays bit-identical whichever way they are computed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.estimator import ekf
from firmware_model.estimator.rotation import quat_from_rotvec, quat_matrix, quat_multiply, skew
from hexlink.link.kinematics import rotation_matrix

RNG = np.random.default_rng(7)


def test_a_one_row_innovation_is_inverted_as_lapack_does_and_a_zero_still_raises():
    values = np.concatenate([RNG.uniform(1e-9, 1e3, 20000), 10 ** RNG.uniform(-30, 30, 20000),
                             -RNG.uniform(1e-6, 1e3, 1000), [np.inf, -np.inf, np.nan, 5e-324]])
    with np.errstate(all="raise"):            # 1 / 5e-324 overflows to inf, as LAPACK's does, without a word
        for s in values:
            S = np.array([[s]])
            assert ekf._inverse(S).tobytes() == np.linalg.inv(S).tobytes(), s
    S = RNG.standard_normal((3, 3)) + 3 * np.eye(3)
    assert ekf._inverse(S).tobytes() == np.linalg.inv(S).tobytes()
    with pytest.raises(np.linalg.LinAlgError):
        ekf._inverse(np.array([[0.0]]))


def _on_numpy_scalars_multiply(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def _on_numpy_scalars_rotvec(v):
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if angle < 1e-9:
        return np.array([1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]])
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), s * v[0], s * v[1], s * v[2]])


@pytest.mark.parametrize("scale", [1e-12, 1e-3, 1.0])
def test_the_rotation_helpers_on_python_floats_equal_the_same_formulas_on_numpy_scalars(scale):
    for _ in range(2000):
        a, b = RNG.standard_normal(4), RNG.standard_normal(4)
        v = RNG.standard_normal(3) * scale
        assert quat_multiply(a, b).tobytes() == _on_numpy_scalars_multiply(a, b).tobytes()
        assert quat_from_rotvec(v).tobytes() == _on_numpy_scalars_rotvec(v).tobytes()
        assert quat_matrix(a).tobytes() == np.array(rotation_matrix(*a)).reshape(3, 3).tobytes()
        assert skew(v).tobytes() == np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]]).tobytes()


def _predicted_with_the_noise_added_block_by_block(f, accel, gyro, dt, noise):
    """The covariance prediction as it was first written: the noise added to each block's diagonal in turn."""
    F = np.eye(ekf.N)
    F[ekf.P_, ekf.V_] = ekf.I3 * dt
    F[ekf.V_, ekf.TH] = -f.R @ skew(accel - f.ba) * dt
    F[ekf.V_, ekf.BA] = -f.R * dt
    F[ekf.TH, ekf.TH] = ekf.I3 - skew(gyro - f.bg) * dt
    F[ekf.TH, ekf.BG] = -ekf.I3 * dt
    P = F @ f.P @ F.T
    q = (noise * dt) ** 2
    idx = np.arange(3)
    for block, var in ((3, q[0]), (6, q[1]), (9, q[2]), (12, q[3])):
        P[block + idx, block + idx] += var
    return 0.5 * (P + P.T)


def test_the_covariance_prediction_adds_the_noise_as_block_by_block():
    q0 = RNG.standard_normal(4)
    for _ in range(200):
        f = ekf.ErrorStateEkf(RNG.standard_normal(3), RNG.standard_normal(3), q0 / np.linalg.norm(q0),
                              RNG.uniform(0.01, 2.0, 15), 9.81)
        A = RNG.standard_normal((15, 15)) * 0.1
        f.P = A @ A.T + np.diag(RNG.uniform(1e-6, 1.0, 15))
        f.bg, f.ba = RNG.standard_normal(3) * 0.01, RNG.standard_normal(3) * 0.1
        accel, gyro = RNG.standard_normal(3) * 3.0, RNG.standard_normal(3)
        noise, dt = RNG.uniform(1e-4, 1.0, 4), RNG.uniform(1e-3, 0.05)
        expected = _predicted_with_the_noise_added_block_by_block(f, accel, gyro, dt, noise)
        f.predict_covariance(accel, gyro, dt, noise)
        assert f.P.tobytes() == expected.tobytes()
