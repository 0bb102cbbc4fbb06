import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from simpact.core import geometry as geo

angles = st.floats(-np.pi, np.pi, allow_nan=False)


@given(angles, st.floats(-1.5, 1.5), angles)
@settings(max_examples=200, deadline=None)
def test_rpy_quat_matrix_round_trip(roll, pitch, yaw):
    """rpy -> quaternion -> matrix -> rpy returns the same rotation (1e-9)."""
    q = geo.rpy_to_quat(roll, pitch, yaw)
    R = geo.quat_to_matrix(q)
    np.testing.assert_allclose(R, geo.rpy_to_matrix(roll, pitch, yaw), atol=1e-9)
    np.testing.assert_allclose(geo.quat_to_matrix(geo.matrix_to_quat(R)), R, atol=1e-9)
    np.testing.assert_allclose(geo.rpy_to_matrix(*geo.matrix_to_rpy(R)), R, atol=1e-7)


def test_quaternions_are_w_x_y_z_like_mujoco():
    """A 90 degree turn about z is (cos 45, 0, 0, sin 45) and maps x to y, as MuJoCo's mju_quat2Mat does."""
    import mujoco

    q = geo.yaw_quat(np.pi / 2)
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-12)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    np.testing.assert_allclose(R.reshape(3, 3), geo.quat_to_matrix(q), atol=1e-12)
    np.testing.assert_allclose(geo.quat_to_matrix(q) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_quaternion_product_composes_rotations_right_to_left():
    """q_a * q_b applies b first, matching R_a @ R_b."""
    a, b = geo.rpy_to_quat(0.3, -0.2, 1.0), geo.rpy_to_quat(-0.7, 0.4, 0.1)
    np.testing.assert_allclose(
        geo.quat_to_matrix(geo.quat_multiply(a, b)), geo.quat_to_matrix(a) @ geo.quat_to_matrix(b), atol=1e-12
    )


def test_look_at_gives_opencv_axes_and_an_inverse_that_round_trips():
    """look_at puts the target on the +z optical axis, y pointing down in the image, and T^-1 T = I."""
    T = geo.look_at(np.array([1.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0]))
    assert geo.is_rigid_transform(T)
    p_cam = geo.transform_points(geo.invert_transform(T), np.array([[0.0, 0.0, 0.0]]))[0]
    np.testing.assert_allclose(p_cam[:2], [0, 0], atol=1e-12)
    assert p_cam[2] == pytest.approx(np.sqrt(2))
    assert T[2, 1] < 0  # camera y (image down) points down in the world
    np.testing.assert_allclose(geo.invert_transform(T) @ T, np.eye(4), atol=1e-12)


def test_tilt_of_a_body_on_its_side_is_ninety_degrees():
    """tilt_angle measures the body z axis against world z."""
    assert geo.tilt_angle(geo.rpy_to_quat(np.pi / 2, 0, 0)) == pytest.approx(np.pi / 2)
    assert geo.tilt_angle(geo.yaw_quat(2.0)) == pytest.approx(0.0, abs=1e-9)
