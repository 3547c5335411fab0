"""fpc_ros.eval.trivial: the wrong-on-purpose estimates made from the ground truth."""
import numpy as np
import pytest

from fpc_ros.core.geometry import Trajectory, make_T, se3_inverse
from fpc_ros.errors import InputError
from fpc_ros.eval import trivial
from scipy.spatial.transform import Rotation


def _gt(n=6):
    """A curving path from a pose off the origin, steps of varying length."""
    T0 = make_T(Rotation.from_rotvec([0.1, 0.2, -0.3]).as_matrix(), [1.0, -2.0, 3.0])
    out = [T0]
    for k in range(1, n):
        step = make_T(Rotation.from_rotvec([0, 0.05 * k, 0]).as_matrix(), [0.1 * k, 0, 1.0 + 0.2 * k])
        out.append(out[-1] @ step)
    return Trajectory(np.arange(n) * 100, np.array(out))


def test_stationary_repeats_the_first_pose():
    gt = _gt()
    s = trivial.stationary(gt)
    assert isinstance(s, Trajectory) and np.array_equal(s.stamps_ns, gt.stamps_ns)
    assert np.allclose(s.T_world_cam, gt.T_world_cam[0])


def test_constant_velocity_repeats_the_first_step():
    gt = _gt()
    cv = trivial.constant_velocity(gt).T_world_cam
    step = se3_inverse(gt.T_world_cam[0]) @ gt.T_world_cam[1]
    assert np.allclose(cv[:2], gt.T_world_cam[:2])
    for k in range(1, len(cv)):
        assert np.allclose(se3_inverse(cv[k - 1]) @ cv[k], step)
    assert not np.allclose(cv[-1], gt.T_world_cam[-1])


def test_one_frame_late_shifts_by_one_frame():
    gt = _gt()
    late = trivial.one_frame_late(gt).T_world_cam
    assert np.allclose(late[0], gt.T_world_cam[0]) and np.allclose(late[1:], gt.T_world_cam[:-1])


@pytest.mark.parametrize("error", [0.02, -0.05])
def test_scaled_moves_every_position_by_the_factor_and_keeps_rotations(error):
    gt = _gt()
    sc = trivial.scaled(gt, error).T_world_cam
    p, q = gt.positions - gt.positions[0], sc[:, :3, 3] - sc[0, :3, 3]
    assert np.allclose(q, (1 + error) * p) and np.allclose(sc[0], gt.T_world_cam[0])
    assert np.allclose(sc[:, :3, :3], gt.T_world_cam[:, :3, :3])
    assert trivial.SCALE_ERROR == 0.02


def test_arrays_in_arrays_out_and_every_estimate_listed():
    gt = _gt()
    est = trivial.trivial_estimates(gt.T_world_cam)
    assert sorted(est) == ["constant_velocity", "one_frame_late", "scaled", "stationary"]
    for name, T in est.items():
        assert isinstance(T, np.ndarray) and T.shape == gt.T_world_cam.shape, name
        assert np.allclose(T, trivial.TRIVIAL[name](gt).T_world_cam), name
    assert not np.shares_memory(trivial.scaled(gt.T_world_cam), gt.T_world_cam)


@pytest.mark.parametrize("bad", [np.eye(4)[None], np.zeros((3, 3, 3))])
def test_bad_ground_truth_is_one_clear_error(bad):
    with pytest.raises(InputError, match=r"trivial estimate: ground truth must be at least 2 poses of shape"):
        trivial.stationary(bad)
