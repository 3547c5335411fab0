"""Depth-aware pose refinement (issue 15): pose.refine_pose_depth_weighted and pose.depth_weighting."""
import numpy as np
import pytest

from fpc_ros.core.config import OdometryConfig, PoseConfig
from fpc_ros.core.pose import _T, refine_pose, refine_pose_depth_weighted
from fpc_ros.errors import InputError

K = np.array([[400.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])
F_B = 400.0 * 0.5  # fx * baseline, px m


def _scene(seed=0, n=300):
    rng = np.random.default_rng(seed)
    P = np.c_[rng.uniform(-12, 12, n), rng.uniform(-3, 3, n), rng.uniform(4, 120, n)]
    T_true = _T([0.01, -0.04, 0.005], [0.2, -0.05, 2.5])  # T_cam_world: forward 2.5 m, a turn
    pc = P @ T_true[:3, :3].T + T_true[:3, 3]
    xy = np.c_[K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2], K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]]
    ray = P / np.linalg.norm(P, axis=1, keepdims=True)  # triangulated from the origin
    return rng, P, xy, T_true, ray


def test_converges_to_the_true_pose_without_noise():
    _, P, xy, T_true, ray = _scene()
    sigma = P[:, 2] ** 2 * 0.2 / F_B
    T = refine_pose_depth_weighted(P, xy, K, _T([0, 0, 0], [0, 0, 1.5]), ray, sigma, 0.5)
    assert np.abs(T - T_true).max() < 1e-9


def test_zero_depth_sigma_is_plain_least_squares():
    rng, P, xy, _, ray = _scene(1)
    xy = xy + rng.normal(0, 0.3, xy.shape)
    T0 = _T([0, 0, 0], [0, 0, 2.0])
    a = refine_pose_depth_weighted(P, xy, K, T0, ray, np.zeros(len(P)), 0.5)
    b = refine_pose(P, xy, K, T0)
    assert np.abs(a - b).max() < 1e-6


def test_far_landmarks_with_depth_error_pull_the_translation_less():
    """Landmarks triangulated from noisy disparities (sigma 0.3 px): the weighted refinement's
    translation error is below plain least squares' over eight draws (measured 4.8 vs 5.7 mm)."""
    err_plain, err_weighted = [], []
    for seed in range(8):
        rng, P, xy, T_true, ray = _scene(seed)
        d = F_B / P[:, 2] + rng.normal(0, 0.3, len(P))
        keep = d > 1.0
        P_est = P * ((F_B / d) / P[:, 2])[:, None]  # slid along the ray to the measured depth
        P_est, xyk, rayk = P_est[keep], xy[keep] + rng.normal(0, 0.3, (keep.sum(), 2)), ray[keep]
        sigma = P_est[:, 2] ** 2 * 0.3 / F_B
        T0 = _T([0, 0, 0], [0, 0, 2.0])
        t_true = T_true[:3, 3]
        err_plain.append(np.linalg.norm(refine_pose(P_est, xyk, K, T0)[:3, 3] - t_true))
        err_weighted.append(np.linalg.norm(
            refine_pose_depth_weighted(P_est, xyk, K, T0, rayk, sigma, 0.3)[:3, 3] - t_true))
    assert np.mean(err_weighted) < 0.9 * np.mean(err_plain), (np.mean(err_weighted), np.mean(err_plain))


def test_depth_weighting_config_is_validated():
    assert OdometryConfig().pose.depth_weighting is False
    with pytest.raises(InputError, match=r"pose.disparity_sigma_px: must be > 0, got 0"):
        PoseConfig(disparity_sigma_px=0.0)
    with pytest.raises(InputError, match=r"pose.measurement_sigma_px: must be > 0, got -1"):
        PoseConfig(measurement_sigma_px=-1.0)
