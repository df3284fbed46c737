"""``hexlink.link.kinematics`` compiled with numba for the vectorised flight kernel (``hexlink.campaign.kernel``).

The same formulas in the same operation order as the plain-float functions, so a compiled loop and the per-vehicle
path give the same floats. Only the batch modules import this (the SITL processes never load numba).
"""

from __future__ import annotations

import math

from numba import njit

TWO_PI = 2.0 * math.pi


@njit(cache=True, fastmath=False)
def wrap_pi(angle: float) -> float:
    wrapped = (angle + math.pi) % TWO_PI - math.pi
    return -math.pi if wrapped >= math.pi else wrapped


@njit(cache=True, fastmath=False)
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


@njit(cache=True, fastmath=False)
def quat_to_euler(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (qw * qy - qz * qx)
    pitch = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


@njit(cache=True, fastmath=False)
def euler_rates_to_body_rates(roll: float, pitch: float, droll: float, dpitch: float,
                              dyaw: float) -> tuple[float, float, float]:
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return (droll - sp * dyaw, cr * dpitch + sr * cp * dyaw, -sr * dpitch + cr * cp * dyaw)


@njit(cache=True, fastmath=False)
def body_rates_to_euler_rates(roll: float, pitch: float, p: float, q: float,
                              r: float) -> tuple[float, float, float]:
    sr, cr = math.sin(roll), math.cos(roll)
    cp = math.cos(pitch)
    if abs(cp) < 1e-9:
        cp = 1e-9 if cp >= 0 else -1e-9
    tp = math.sin(pitch) / cp
    return (p + (sr * q + cr * r) * tp, cr * q - sr * r, (sr * q + cr * r) / cp)
