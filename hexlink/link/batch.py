"""``hexlink.link.kinematics`` compiled with numba for the vectorised flight kernel (``hexlink.campaign.kernel``).

The very functions of ``hexlink.link.kinematics``, compiled as they stand, so a compiled loop and the per-vehicle
path run the same formulas in the same operation order and give the same floats. Only the batch modules import
this (the SITL processes never load numba).
"""

from __future__ import annotations

from numba import njit

from hexlink.link import kinematics


def _compiled(function):
    return njit(cache=True, fastmath=False)(function)


wrap_pi = _compiled(kinematics.wrap_pi)
euler_to_quat = _compiled(kinematics.euler_to_quat)
quat_to_euler = _compiled(kinematics.quat_to_euler)
euler_rates_to_body_rates = _compiled(kinematics.euler_rates_to_body_rates)
body_rates_to_euler_rates = _compiled(kinematics.body_rates_to_euler_rates)
