"""NWU/FLU <-> NED/FRD: round trips and agreement with the rotation matrices."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexlink.link.frames import euler_ned_to_zup, euler_zup_to_ned, frame_from_ned, frame_to_ned, nwu_to_ned
from hexlink.link.kinematics import euler_to_quat, rotation_matrix

FLIP = np.diag([1.0, -1.0, -1.0])
angle = st.floats(min_value=-1.5, max_value=1.5)
yaw = st.floats(min_value=-math.pi, max_value=math.pi - 1e-9)
num = st.floats(min_value=-100, max_value=100)


def _r(roll, pitch, yaw_):
    return np.array(rotation_matrix(*euler_to_quat(roll, pitch, yaw_))).reshape(3, 3)


@settings(max_examples=200, deadline=None)
@given(angle, angle, yaw)
def test_euler_conversion_is_the_conjugated_rotation(roll, pitch, yaw_):
    r_ned = FLIP @ _r(roll, pitch, yaw_) @ FLIP      # body FRD -> world NED
    np.testing.assert_allclose(_r(*euler_zup_to_ned(roll, pitch, yaw_)), r_ned, atol=1e-12)
    back = euler_ned_to_zup(*euler_zup_to_ned(roll, pitch, yaw_))
    np.testing.assert_allclose(back, (roll, pitch, yaw_), atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.lists(num, min_size=6, max_size=6), angle, angle, yaw, st.lists(num, min_size=3, max_size=3))
def test_frame_round_trip(posvel, roll, pitch, yaw_, rates):
    frame = (*posvel, roll, pitch, yaw_, *rates)
    np.testing.assert_allclose(frame_from_ned(frame_to_ned(frame)), frame, atol=1e-12)


def test_known_directions():
    # 5 m up is -5 m down; flying west is negative east; a nose-up pitch in NED is negative about y-left
    assert nwu_to_ned((1.0, 2.0, 5.0)) == (1.0, -2.0, -5.0)
    ned = frame_to_ned((0, 0, 5, 0, 1, 0, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03))
    assert ned[2] == -5 and ned[4] == -1
    assert ned[6:9] == pytest.approx((0.1, 0.2, -0.3), abs=1e-15)
    assert ned[9:12] == (0.01, -0.02, -0.03)
    # yaw of +pi/2 (nose towards west, counter-clockwise from above) is -pi/2 in NED (west)
    assert euler_zup_to_ned(0.0, 0.0, math.pi / 2)[2] == -math.pi / 2
