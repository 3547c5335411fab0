"""core/geometry.py: the rotation and quaternion checks accept a deviation equal to their tolerance and refuse a
larger one; a short quaternion is 'not unit' (with its norm), only a zero or NaN one has 'no norm'."""
import numpy as np

from fpc_ros.core.geometry import quat_problem, rotation_problem


def test_rotation_check_accepts_its_tolerance_and_refuses_more():
    R = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(0.3), -np.sin(0.3)], [0.0, np.sin(0.3), np.cos(0.3)]])
    R = R @ np.diag([1.0, 1.0, 1.0004])          # a slightly stretched rotation
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    assert 5e-4 < err < 1e-3
    assert rotation_problem(R, tol=err) is None
    assert "orthonormal" in rotation_problem(R, tol=err * 0.999)
    assert rotation_problem(R) is None             # within the default 1e-3
    assert "reflection" in rotation_problem(R @ np.diag([1.0, -1.0, 1.0]))


def test_quaternion_check_accepts_its_tolerance_and_names_a_short_norm():
    q = np.array([0.5, 0.5, 0.5, 0.5]) * 1.0007
    n = float(np.linalg.norm(q))
    assert quat_problem(q, tol=abs(n - 1.0)) is None
    assert "not unit" in quat_problem(q, tol=abs(n - 1.0) * 0.999)
    assert quat_problem(q) is None
    short = quat_problem([0.3, 0.0, 0.0, 0.0])
    assert "not unit" in short and "0.3" in short
    assert "zero or non-finite" in quat_problem([0.0, 0.0, 0.0, 0.0])
    assert "zero or non-finite" in quat_problem([np.nan, 0.0, 0.0, 1.0])
