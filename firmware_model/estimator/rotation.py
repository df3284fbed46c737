"""Small rotation helpers on numpy arrays: quaternions (w, x, y, z), body FLU -> world NWU, as
``hexlink.link.kinematics`` (which has the Euler conversions and the rotation matrix these build on)."""

from __future__ import annotations

import math

import numpy as np

from hexlink.link.kinematics import rotation_matrix


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix [v]x: skew(a) @ b == cross(a, b)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """The quaternion of a rotation by |v| about v (the exponential map)."""
    angle = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if angle < 1e-9:
        return np.array([1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]])
    s = math.sin(0.5 * angle) / angle
    return np.array([math.cos(0.5 * angle), s * v[0], s * v[1], s * v[2]])


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """Body -> world rotation matrix."""
    return np.array(rotation_matrix(*q)).reshape(3, 3)
