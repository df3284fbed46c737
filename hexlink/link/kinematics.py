"""Attitude kinematics shared by the simulator and the flight controller.

Frames (docs/paper.md, section 1): world x north, y west, z up (NWU); body x forward, y left, z up (FLU);
Euler angles ZYX, R = Rz(psi) Ry(theta) Rx(phi), rotating body vectors into the world frame.
Quaternions are (w, x, y, z), body -> world. Plain floats: these run in the per-tick path.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap_pi(angle: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    wrapped = (angle + math.pi) % TWO_PI - math.pi
    return -math.pi if wrapped >= math.pi else wrapped  # rounding can land exactly on +pi


def euler_to_quat(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (qw * qy - qz * qx)
    pitch = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


def euler_rates_to_body_rates(roll: float, pitch: float, droll: float, dpitch: float,
                              dyaw: float) -> tuple[float, float, float]:
    """(p, q, r) from Euler angle rates for ZYX angles."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return (droll - sp * dyaw, cr * dpitch + sr * cp * dyaw, -sr * dpitch + cr * cp * dyaw)


def body_rates_to_euler_rates(roll: float, pitch: float, p: float, q: float,
                              r: float) -> tuple[float, float, float]:
    """Euler angle rates from body rates (singular at pitch = +-90 deg, where a ZYX set has no rates)."""
    sr, cr = math.sin(roll), math.cos(roll)
    cp = math.cos(pitch)
    if abs(cp) < 1e-9:
        cp = 1e-9 if cp >= 0 else -1e-9
    tp = math.sin(pitch) / cp
    return (p + (sr * q + cr * r) * tp, cr * q - sr * r, (sr * q + cr * r) / cp)


def rotation_matrix(qw: float, qx: float, qy: float,
                    qz: float) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Row-major body -> world rotation matrix of a unit quaternion."""
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wx, wy, wz = qw * qx, qw * qy, qw * qz
    return (
        1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
        2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
        2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy),
    )
