"""core/geometry.py: pose interpolation at and between its stamps, quaternions of rotations by pi, the
rotation and quaternion checks' texts, slerp's two regimes, Trajectory's dtypes."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.geometry import (Trajectory, interpolate_poses, make_T, quat_from_R, quat_problem,
                                   rotation_angle, rotation_problem, slerp)
from fpc_ros.errors import InputError


def _rz(deg):
    return cv2.Rodrigues(np.array([0.0, 0.0, np.radians(deg)]))[0]


def test_interpolation_at_and_between_the_stamps():
    stamps = np.array([100, 200, 400])
    T = np.stack([make_T(_rz(0), [0, 0, 0]), make_T(_rz(40), [2, 4, 6]), make_T(_rz(60), [4, 4, 4])])
    out = interpolate_poses(stamps, T, np.array([100, 150, 200, 300, 400]))
    np.testing.assert_allclose(out[0], T[0], atol=1e-12)
    np.testing.assert_allclose(out[2], T[1], atol=1e-12)
    np.testing.assert_allclose(out[4], T[2], atol=1e-12)          # the last stamp itself is inside
    np.testing.assert_allclose(out[1][:3, 3], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(out[3][:3, 3], [3, 4, 5], atol=1e-12)
    assert np.degrees(rotation_angle(out[1][:3, :3])) == pytest.approx(20.0, abs=1e-9)
    np.testing.assert_allclose(out[1][:3, :3], _rz(20), atol=1e-12)
    np.testing.assert_allclose(out[3][:3, :3], _rz(50), atol=1e-12)
    np.testing.assert_allclose(interpolate_poses(stamps, T, np.array([400]))[0], T[2], atol=1e-12)
    for q in ([99], [401], [100, 401]):
        with pytest.raises(InputError, match=r"fall outside the trajectory \[100, 400\] ns"):
            interpolate_poses(stamps, T, np.array(q))
    with pytest.raises(InputError, match="cannot interpolate an empty trajectory"):
        interpolate_poses(np.zeros(0, np.int64), np.zeros((0, 4, 4)), np.array([1]))


@pytest.mark.parametrize("R, q", [(np.diag([1.0, -1.0, -1.0]), [0, 1, 0, 0]),
                                  (np.diag([-1.0, 1.0, -1.0]), [0, 0, 1, 0]),
                                  (np.diag([-1.0, -1.0, 1.0]), [0, 0, 0, 1])])
def test_a_rotation_by_pi_keeps_its_axis_positive(R, q):
    np.testing.assert_array_equal(quat_from_R(R), q)


def test_quaternions_of_rotations_of_every_branch():
    rng = np.random.default_rng(1)
    for _ in range(300):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        th = rng.uniform(0, np.pi)
        q = quat_from_R(cv2.Rodrigues(axis * th)[0])
        want = np.r_[np.cos(th / 2), np.sin(th / 2) * axis]
        np.testing.assert_allclose(q, want, atol=1e-9)


def test_rotation_and_quaternion_checks():
    assert rotation_problem(np.eye(3)) is None and rotation_problem(_rz(30)) is None
    assert rotation_problem(2 * np.eye(3)) == ("rotation is not orthonormal: R^T R differs from I by 3 "
                                               "(tolerance 0.001)")
    assert rotation_problem(np.diag([1.0, 1.0, -1.0])) == "rotation is a reflection (det R = -1)"
    assert quat_problem([1, 0, 0, 0]) is None and quat_problem([0, 0.6, 0.8, 0]) is None
    assert quat_problem([2, 0, 0, 0]) == "quaternion [2.0, 0.0, 0.0, 0.0] is not unit: norm 2 (tolerance 0.001)"
    assert quat_problem([1.002, 0, 0, 0]) is not None and quat_problem([1.0009, 0, 0, 0]) is None
    assert quat_problem([0, 0, 0, 0]) == "quaternion [0.0, 0.0, 0.0, 0.0] has zero or non-finite norm"


def test_slerp_is_the_constant_speed_great_circle():
    q0 = np.array([1.0, 0, 0, 0])
    for deg in (1.0, 10.0, 120.0):
        q1 = np.array([np.cos(np.radians(deg) / 2), 0, 0, np.sin(np.radians(deg) / 2)])
        for u in (0.0, 0.25, 0.5, 1.0):
            want = np.array([np.cos(np.radians(u * deg) / 2), 0, 0, np.sin(np.radians(u * deg) / 2)])
            np.testing.assert_allclose(slerp(q0, q1, u), want, atol=2e-7 if deg < 5 else 1e-12)
        np.testing.assert_allclose(slerp(q0, -q1, 0.5), slerp(q0, q1, 0.5), atol=1e-12)   # the short way


def test_trajectory_converts_its_arrays():
    tr = Trajectory([[1], [2]], np.stack([np.eye(4, dtype=np.int32)] * 2))
    assert tr.stamps_ns.dtype == np.int64 and tr.stamps_ns.shape == (2,)
    assert tr.T_world_cam.dtype == np.float64 and len(tr) == 2
    with pytest.raises(InputError, match=r"must be \(N, 4, 4\) with N=3, got \(2, 4, 4\)"):
        Trajectory([1, 2, 3], np.stack([np.eye(4)] * 2))


def test_a_zero_quaternion_is_refused_with_its_values():
    from fpc_ros.core.geometry import R_from_quat
    for q in ([0.0, 0.0, 0.0, 0.0], [np.nan, 0.0, 0.0, 1.0]):
        with pytest.raises(InputError) as e:
            R_from_quat(q)
        assert str(e.value) == f"quaternion {q} has zero or non-finite norm"


def test_slerp_at_the_small_angle_threshold_is_still_exact():
    """At dot(q0, q1) = 0.9995 exactly slerp is used (normalised lerp only above): the angle at u is u theta to
    rounding (normalised lerp there is about 1e-6 rad off)."""
    d = 0.9995
    q0, q1 = np.array([1.0, 0, 0, 0]), np.array([d, np.sqrt(1 - d * d), 0, 0])
    th = 2 * np.arccos(d)
    for u in (0.1, 0.25, 0.3):
        q = slerp(q0, q1, u)
        assert 2 * np.arctan2(q[1], q[0]) == pytest.approx(u * th, abs=1e-12)


@pytest.mark.parametrize("phi", [1e-7, 1e-8])
def test_the_quaternion_of_a_half_turn_next_to_the_y_axis_is_accurate(phi):
    """R = 2 a a^T - I, a = (sin phi, cos phi, 0): q = (0, sin phi, cos phi, 0). Read from the largest diagonal
    entry (R[1, 1]); the x branch would divide by 4 sin phi, computed from a difference that rounding dominates."""
    a = np.array([np.sin(phi), np.cos(phi), 0.0])
    q = quat_from_R(2 * np.outer(a, a) - np.eye(3))
    np.testing.assert_allclose(q, [0.0, np.sin(phi), np.cos(phi), 0.0], rtol=0, atol=1e-13)


def test_the_angle_of_a_rotation_a_rounding_above_the_identity_is_zero():
    e = 1 + 2 ** -50
    assert rotation_angle(np.eye(3) * e) == 0.0                      # cos 1 + 2^-51 before the clip
    assert rotation_angle(np.diag([1.0, -1.0, -1.0]) * e) == np.pi   # cos -1 - 2^-51 before the clip


def test_trajectory_stamps_are_int64_and_the_path_length_sums_the_steps():
    T = np.stack([make_T(np.eye(3), p) for p in ([0, 0, 0], [3, 4, 0], [3, 4, 12])])
    tr = Trajectory([1.0, 2.0, 3.0], T)
    assert tr.stamps_ns.dtype == np.int64 and tr.stamps_ns.tolist() == [1, 2, 3]
    assert tr.path_length_m() == pytest.approx(17.0)


def test_the_inverse_of_an_integer_transform_is_float():
    from fpc_ros.core.geometry import se3_inverse
    T = np.array([[0, -1, 0, 2], [1, 0, 0, 3], [0, 0, 1, -4], [0, 0, 0, 1]])
    inv = se3_inverse(T)
    assert inv.dtype == np.float64 and np.array_equal(inv @ T, np.eye(4))
