"""The error-state extended Kalman filter: a nominal state integrated from the IMU, and a 15-state error with its
covariance, corrected by measurements through chi-square innovation gates.

Nominal state: position p and velocity v (world NWU), attitude q (body FLU -> world), gyro bias b_g and
accelerometer bias b_a (body). Error state, in this order: dp, dv (world), dtheta (a small rotation in the body
frame: q_true = q * exp(dtheta)), db_g, db_a. Gravity is (0, 0, -g) in NWU.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from firmware_model.estimator.rotation import quat_from_rotvec, quat_matrix, quat_multiply, skew

P_, V_, TH, BG, BA = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
N = 15
I3 = np.eye(3)
NOISY = np.arange(3, N)       # the error states the process noise drives (all but dp)
I15 = np.eye(N)


def _inverse(S: np.ndarray) -> np.ndarray:
    """S^-1. A one-row measurement's is 1 / s: the float LAPACK gives for a 1 x 1 matrix (checked on 700,000 values),
    without numpy's linear-algebra call around it (about 15 of a fusion's 55 us). Python's division, as LAPACK's, is
    silent where 1 / s overflows; a zero still raises as inv does."""
    if S.shape == (1, 1):
        s = float(S[0, 0])
        if s != 0.0:
            return np.array([[1.0 / s]])
    return np.linalg.inv(S)


class Fusion(NamedTuple):
    """One measurement's fusion: its innovation, its test ratio (y' S^-1 y / gate^2: above 1 it is rejected) and
    whether it was fused."""

    innovation: np.ndarray
    test_ratio: float
    fused: bool


class ErrorStateEkf:
    """The filter's state, its prediction and its measurement update."""

    def __init__(self, p: np.ndarray, v: np.ndarray, q: np.ndarray, sigma0: np.ndarray, gravity: float):
        self.p = np.array(p, float)
        self.v = np.array(v, float)
        self.q = np.array(q, float)
        self.bg = np.zeros(3)
        self.ba = np.zeros(3)
        self.P = np.diag(np.asarray(sigma0, float) ** 2)
        self.g = np.array([0.0, 0.0, -gravity])
        self.R = quat_matrix(self.q)

    # --- prediction ------------------------------------------------------------------------------------
    def integrate(self, accel: np.ndarray, gyro: np.ndarray, dt: float) -> None:
        """The nominal state through one IMU sample (specific force and rates, bias-corrected here)."""
        a = self.R @ (accel - self.ba) + self.g
        self.p += self.v * dt + 0.5 * dt * dt * a
        self.v += a * dt
        q = quat_multiply(self.q, quat_from_rotvec((gyro - self.bg) * dt))
        self.q = q / np.linalg.norm(q)
        self.R = quat_matrix(self.q)

    def predict_covariance(self, accel: np.ndarray, gyro: np.ndarray, dt: float, noise: np.ndarray) -> None:
        """The covariance over ``dt`` with the mean specific force and rates of the interval; ``noise``: the
        standard deviations of the accelerometer, gyro, gyro bias and accelerometer bias (EKF3's convention:
        each scaled by dt into the state's units per step)."""
        F = np.eye(N)
        F[P_, V_] = I3 * dt
        F[V_, TH] = -self.R @ skew(accel - self.ba) * dt
        F[V_, BA] = -self.R * dt
        F[TH, TH] = I3 - skew(gyro - self.bg) * dt
        F[TH, BG] = -I3 * dt
        P = F @ self.P @ F.T
        P[NOISY, NOISY] += np.repeat((noise * dt) ** 2, 3)     # dv, dtheta, db_g, db_a: three each
        self.P = 0.5 * (P + P.T)

    # --- measurement update ----------------------------------------------------------------------------
    def fuse(self, y: np.ndarray, H: np.ndarray, R: np.ndarray, gate: float, force: bool = False) -> Fusion:
        """Fuse innovation ``y`` (measured - predicted) of a measurement with Jacobian ``H`` and noise covariance
        ``R`` when its test ratio is within the gate (or ``force``)."""
        PHt = self.P @ H.T
        S = H @ PHt + R
        Sinv = _inverse(S)
        ratio = float(y @ Sinv @ y) / (gate * gate)
        if ratio > 1.0 and not force:
            return Fusion(y, ratio, False)
        K = PHt @ Sinv
        IKH = I15 - K @ H
        P = IKH @ self.P @ IKH.T + K @ R @ K.T           # Joseph form: stays positive definite
        self.P = 0.5 * (P + P.T)
        self.inject(K @ y)
        return Fusion(y, ratio, True)

    def inject(self, dx: np.ndarray) -> None:
        self.p += dx[P_]
        self.v += dx[V_]
        q = quat_multiply(self.q, quat_from_rotvec(dx[TH]))
        self.q = q / np.linalg.norm(q)
        self.R = quat_matrix(self.q)
        self.bg += dx[BG]
        self.ba += dx[BA]

    # --- resets -----------------------------------------------------------------------------------------
    def reset_block(self, block: slice, value: np.ndarray, sigma: np.ndarray, first: int = 0) -> None:
        """Set components ``first``.. of the position or velocity to a measurement: their covariance decoupled,
        their variance the measurement's."""
        target = self.p if block == P_ else self.v
        n = len(value)
        target[first:first + n] = value
        rows = np.arange(block.start + first, block.start + first + n)
        self.P[rows, :] = 0.0
        self.P[:, rows] = 0.0
        self.P[rows, rows] = np.asarray(sigma, float) ** 2
