"""Small rotation helpers on numpy arrays: quaternions (w, x, y, z), body FLU -> world NWU, as
``hexlink.link.kinematics`` (which has the Euler conversions and the rotation matrix these build on).

Their arithmetic is on the elements as Python floats (``tolist``): the same IEEE operations as on numpy's scalars,
so the same results, at a fraction of the cost per operation (the estimator calls them on every IMU sample)."""

from __future__ import annotations

import math

import numpy as np

from hexlink.link.kinematics import rotation_matrix


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix [v]x: skew(a) @ b == cross(a, b)."""
    x, y, z = v.tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a.tolist()
    bw, bx, by, bz = b.tolist()
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """The quaternion of a rotation by |v| about v (the exponential map)."""
    x, y, z = v.tolist()
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-9:
        return np.array([1.0, 0.5 * x, 0.5 * y, 0.5 * z])
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), s * x, s * y, s * z])


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """Body -> world rotation matrix."""
    return np.array(rotation_matrix(*q.tolist())).reshape(3, 3)
