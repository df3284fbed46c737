"""The one place where the simulator's frames meet MAVLink's.

Inside the code: world NWU (x north, y west, z up), body FLU (x forward, y left, z up), ZYX Euler angles
(docs/paper.md, conventions). On the wire: MAVLink's local NED and body FRD.

NWU -> NED is a rotation by pi about north: (x, y, z) -> (x, -y, -z), for positions, velocities and
forces alike, and FLU -> FRD is the same flip of the body axes, so body rates map (p, q, r) -> (p, -q, -r).
Conjugating R = Rz(psi) Ry(theta) Rx(phi) by that flip gives Rz(-psi) Ry(-theta) Rx(phi): the Euler
angles map (roll, pitch, yaw) -> (roll, -pitch, -yaw). Yaw in NED is wrapped to [-pi, pi).
"""

from __future__ import annotations

from collections.abc import Sequence

from hexlink.link.kinematics import wrap_pi
from hexlink.link.state import SensorFrame, new_record

Vec3 = tuple[float, float, float]


def nwu_to_ned(v: Vec3) -> Vec3:
    return (v[0], -v[1], -v[2])


ned_to_nwu = nwu_to_ned  # the flip is its own inverse


def flu_to_frd(v: Vec3) -> Vec3:
    return (v[0], -v[1], -v[2])


frd_to_flu = flu_to_frd


def quat_nwu_to_ned(q: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """An attitude quaternion (w, x, y, z) body FLU -> world NWU into body FRD -> world NED: both flips are a half
    turn about x, so (w, x, y, z) -> (w, x, -y, -z)."""
    return q[0], q[1], -q[2], -q[3]


def euler_zup_to_ned(roll: float, pitch: float, yaw: float) -> Vec3:
    return (roll, -pitch, wrap_pi(-yaw))


euler_ned_to_zup = euler_zup_to_ned


def frame_to_ned(frame: SensorFrame | Sequence[float]) -> SensorFrame:
    """A sensor frame from NWU/FLU into NED/FRD: the same record, its fields in MAVLink's frames."""
    x, y, z, vx, vy, vz, roll, pitch, yaw, p, q, r = frame
    return new_record(SensorFrame, (x, -y, -z, vx, -vy, -vz, roll, -pitch, wrap_pi(-yaw), p, -q, -r))


frame_from_ned = frame_to_ned  # the inverse, since the flip is its own inverse
