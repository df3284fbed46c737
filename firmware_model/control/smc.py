"""The paper's sliding-mode controller, eqs (13)-(30) as corrected (docs/paper.md), written once: a plain function
over floats (``smc_wrench``) and its typed parameter record (``SmcLaw``: the gains and the controller's model).

``firmware_model.control.controllers.SlidingModeController`` calls it each tick; the batch kernel compiles this
very function with numba (``hexlink.flight.kernel``).
"""

from __future__ import annotations

from typing import NamedTuple

from firmware_model.control.gains import SmcGains
from firmware_model.control.model import ModelConstants, tilt_cosine
from hexlink.link.kinematics import wrap_pi


class SmcLaw(NamedTuple):
    """Per axis (z, roll, pitch, yaw) the sliding surface's lambda, k_D and the boundary layer delta, and the
    controller's model of the vehicle."""

    lam: tuple[float, float, float, float]
    k_d: tuple[float, float, float, float]
    delta: tuple[float, float, float, float]
    model: ModelConstants

    @classmethod
    def of(cls, gains: SmcGains, model: ModelConstants) -> SmcLaw:
        axes = (gains.z, gains.roll, gains.pitch, gains.yaw)
        return cls(tuple(a.lam for a in axes), tuple(a.k_d for a in axes), tuple(a.delta for a in axes), model)


def smc_wrench(L: SmcLaw, meas, sp, rotor_omega: float) -> tuple[float, float, float, float]:
    """U = u_eq + k_D s / (|s| + delta) with s = e_dot + lambda e, per axis, for the measurement ``meas`` (the paper's
    state s), the setpoint ``sp`` (z, roll, pitch, yaw, their rates, their accelerations: ``Setpoint``'s order) and
    the rotor speed of eq (12)."""
    mdl = L.model
    m, g, ix, iy, iz, l, jr = mdl.m, mdl.g, mdl.ix, mdl.iy, mdl.iz, mdl.l, mdl.jr
    z, vz, phi, theta, psi = meas[2], meas[5], meas[6], meas[7], meas[8]
    dphi, dtheta, dpsi = meas[9], meas[10], meas[11]
    z_d, roll_d, pitch_d, yaw_d = sp[0], sp[1], sp[2], sp[3]
    z_rate, roll_rate, pitch_rate, yaw_rate = sp[4], sp[5], sp[6], sp[7]
    z_acc, roll_acc, pitch_acc, yaw_acc = sp[8], sp[9], sp[10], sp[11]
    w = rotor_omega
    lam, kd, dl = L.lam, L.k_d, L.delta

    de = z_rate - vz
    s = de + lam[0] * (z_d - z)                                                               # eq (15)
    u1 = (z_acc + g + lam[0] * de) * m / tilt_cosine(phi, theta) + kd[0] * s / (abs(s) + dl[0])  # eq (27)

    de = roll_rate - dphi
    s = de + lam[1] * (roll_d - phi)
    u2 = ((roll_acc - (jr / ix) * dtheta * w - dtheta * dpsi * (iy - iz) / ix + lam[1] * de) * ix / l
          + kd[1] * s / (abs(s) + dl[1]))                                                      # eq (28), corr. 3

    de = pitch_rate - dtheta
    s = de + lam[2] * (pitch_d - theta)
    u3 = ((pitch_acc + (jr / iy) * dphi * w - dphi * dpsi * (iz - ix) / iy + lam[2] * de) * iy / l
          + kd[2] * s / (abs(s) + dl[2]))                                                      # eq (29)

    de = yaw_rate - dpsi
    s = de + lam[3] * wrap_pi(yaw_d - psi)
    u4 = ((yaw_acc - dphi * dtheta * (ix - iy) / iz + lam[3] * de) * iz
          + kd[3] * s / (abs(s) + dl[3]))                                                      # eq (30), corr. 6
    return (u1, u2, u3, u4)
