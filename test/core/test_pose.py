"""P3P-RANSAC + LM on analytic matches with outliers; covariance shape and scaling; degenerate input."""
import numpy as np
import pytest

from fpc_ros.core.config import PoseConfig
from fpc_ros.core.geometry import make_T, rotation_angle
from fpc_ros.core.pose import estimate_pose, pose_covariance
from fpc_ros.core.tracking import project

import cv2

K = np.array([[450.0, 0, 320], [0, 450, 240], [0, 0, 1]])


def _scene(n=300, noise=0.3, outliers=0.3, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.uniform([-6, -3, 3], [6, 3, 40], (n, 3))
    R = cv2.Rodrigues(np.array([0.02, -0.05, 0.01]))[0]
    T_cam_world = make_T(R, [0.1, -0.05, -0.8])
    xy, _ = project(P, T_cam_world, K)
    xy += rng.normal(0, noise, xy.shape)
    bad = rng.random(n) < outliers
    xy[bad] = rng.uniform(0, 640, (bad.sum(), 2))
    return P, xy, T_cam_world, bad


def test_recovers_pose_with_outliers():
    P, xy, T, bad = _scene()
    e = estimate_pose(P, xy, K)
    assert e.ok
    dT = np.linalg.inv(T) @ e.T_cam_world
    assert np.linalg.norm(dT[:3, 3]) < 0.01 and np.degrees(rotation_angle(dT[:3, :3])) < 0.05
    assert np.mean(e.inliers[~bad]) > 0.95 and np.mean(e.inliers[bad]) < 0.05
    assert e.reproj_error_px < 1.0


def test_covariance_is_positive_and_scales_with_noise():
    P, xy, T, _ = _scene(outliers=0.0, noise=0.3)
    P2, xy2, _, _ = _scene(outliers=0.0, noise=1.2)
    c1, c2 = pose_covariance(P, xy, T, K), pose_covariance(P2, xy2, T, K)
    assert c1.shape == (6, 6) and np.allclose(c1, c1.T)
    assert np.all(np.linalg.eigvalsh(c1) > 0)
    ratio = np.trace(c2) / np.trace(c1)
    assert 8 < ratio < 24  # variance ~ sigma^2: (1.2 / 0.3)^2 = 16


def test_covariance_matches_monte_carlo():
    P, _xy, T, _ = _scene(n=200, outliers=0.0, noise=0.0)
    xy0, _ = project(P, T, K)
    rng = np.random.default_rng(5)
    deltas = []
    for _ in range(150):
        e = estimate_pose(P, xy0 + rng.normal(0, 0.5, xy0.shape), K)
        # T_world_cam_est = T_world_cam_true exp(delta): exp(delta) = T_cam_world_true @ T_world_cam_est
        d = T @ np.linalg.inv(e.T_cam_world)
        deltas.append(np.r_[d[:3, 3], cv2.Rodrigues(d[:3, :3])[0].ravel()])
    emp = np.cov(np.array(deltas).T)
    pred = pose_covariance(P, xy0 + rng.normal(0, 0.5, xy0.shape), T, K)
    r = np.sqrt(np.diag(emp) / np.diag(pred))
    assert np.all((r > 0.6) & (r < 1.6)), r


def test_too_few_or_degenerate_matches_fail_with_reason():
    P, xy, _, _ = _scene(n=8, outliers=0.0)
    e = estimate_pose(P, xy, K, PoseConfig(min_inliers=12))
    assert not e.ok and "too few temporal matches (8 < 12)" in e.reason
    P, xy, _, _ = _scene(n=100, outliers=1.0)
    e = estimate_pose(P, xy, K)
    assert not e.ok and "inliers" in e.reason
    same = np.zeros((50, 3)) + [0, 0, 5.0]
    e = estimate_pose(same, np.zeros((50, 2)) + 320, K)
    assert not e.ok


def test_points_behind_the_camera_are_never_inliers():
    """Cheirality: a point mirrored through the camera centre projects onto the same pixel as the
    real one; its residual must be infinite, and no pose may be reported that counts it."""
    from fpc_ros.core.pose import reprojection_residuals
    P, xy, T, _ = _scene(n=300, noise=0.2, outliers=0.0, seed=7)
    for step in (50, 10, 4):
        behind = np.zeros(len(P), bool)
        behind[::step] = True
        # mirror those points through the camera centre, in the camera frame: same pixel, negative depth
        pc = P @ T[:3, :3].T + T[:3, 3]
        pc[behind] *= -1
        Pm = (pc - T[:3, 3]) @ T[:3, :3]
        np.testing.assert_allclose(project(Pm[behind], T, K)[0], project(P[behind], T, K)[0], atol=1e-9)
        r = reprojection_residuals(Pm, xy, T, K)
        assert np.all(np.isinf(r[behind])) and np.all(np.isfinite(r[~behind]))
        # OpenCV's sign-blind RANSAC lands on a pose tens of metres off with these (measured: 284 of
        # 300 "inliers" at step 50); re-scored with cheirality that pose must be refused, not reported
        e = estimate_pose(Pm, xy, K)
        if e.ok:
            dT = np.linalg.inv(T) @ e.T_cam_world
            assert np.linalg.norm(dT[:3, 3]) < 0.01 and not e.inliers[behind].any(), step
        else:
            assert "inliers" in e.reason


def test_pose_and_covariance_with_fx_not_fy():
    Kxy = np.array([[450.0, 0, 320], [0, 610.0, 250], [0, 0, 1]])
    rng = np.random.default_rng(3)
    P = rng.uniform([-6, -3, 3], [6, 3, 40], (300, 3))
    T = make_T(cv2.Rodrigues(np.array([0.02, -0.05, 0.01]))[0], [0.1, -0.05, -0.8])
    xy, _ = project(P, T, Kxy)
    # project() itself: x through fx, y through fy
    pc = P @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(xy, np.stack([450 * pc[:, 0] / pc[:, 2] + 320, 610 * pc[:, 1] / pc[:, 2] + 250], 1),
                               rtol=1e-12)
    e = estimate_pose(P, xy + rng.normal(0, 0.2, xy.shape), Kxy)
    assert e.ok and e.inliers.mean() > 0.98
    dT = np.linalg.inv(T) @ e.T_cam_world
    assert np.linalg.norm(dT[:3, 3]) < 0.01 and np.degrees(rotation_angle(dT[:3, :3])) < 0.05
    # the covariance's Jacobian uses fx for x and fy for y: compare with a numeric Jacobian's
    c = pose_covariance(P, xy + rng.normal(0, 0.3, xy.shape), T, Kxy)
    from fpc_ros.core.pose import reprojection_residuals
    J = np.zeros((2 * len(P), 6))
    h = 1e-6
    T_wc = np.linalg.inv(T)
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        Tp = make_T(cv2.Rodrigues(d[3:])[0], d[:3])
        rp = reprojection_residuals(P, xy, np.linalg.inv(T_wc @ Tp), Kxy).reshape(-1)
        rm = reprojection_residuals(P, xy, np.linalg.inv(T_wc @ np.linalg.inv(Tp)), Kxy).reshape(-1)
        J[:, k] = (rp - rm) / (2 * h)
    r = reprojection_residuals(P, xy + rng.normal(0, 0.3, xy.shape), T, Kxy).reshape(-1)
    ref = np.linalg.inv(J.T @ J)
    # same shape of uncertainty (the sigma^2 factors differ by the noise draw): normalise by trace
    np.testing.assert_allclose(c / np.trace(c), ref / np.trace(ref), atol=2e-3)
    assert r.shape == (600,)


def test_reported_error_is_the_rms_of_the_inlier_residuals_and_min_inliers_is_enough():
    from fpc_ros.core.pose import reprojection_residuals
    P, xy, T, bad = _scene(n=120, noise=0.4, outliers=0.2, seed=11)
    e = estimate_pose(P, xy, K)
    res = np.linalg.norm(reprojection_residuals(P, xy, e.T_cam_world, K), axis=1)
    assert np.array_equal(e.inliers, res <= PoseConfig().ransac_reproj_px)
    assert e.reproj_error_px == pytest.approx(float(np.sqrt(np.mean(res[e.inliers] ** 2))), rel=1e-12)
    # exactly min_inliers clean matches (the rest far outliers) still give a pose
    P, xy, T, _ = _scene(n=40, noise=0.0, outliers=0.0, seed=12)
    xy[12:] += 200.0
    e = estimate_pose(P, xy, K, PoseConfig(min_inliers=12))
    assert e.ok and e.inliers.sum() == 12, e.reason
    e = estimate_pose(P, xy, K, PoseConfig(min_inliers=13))
    assert not e.ok and "inliers" in e.reason


# --- the landmark-uncertainty covariance ---------------------------------------------------------------
def test_landmark_weights_hand_computed():
    from fpc_ros.core.pose import landmark_weights
    # a point on the optical axis at Z = 10 (fx 450, fy 450): Jp = [[45, 0, 0], [0, 45, 0]] (the z column is 0)
    Jp = np.array([[[45.0, 0, 0], [0, 45.0, 0]]] * 3)
    ray = np.array([[1.0, 0, 0], [0, 0, 1.0], [0.6, 0.8, 0]])
    W = landmark_weights(Jp, ray, np.array([0.02, 5.0, 0.01]), 0.5)
    # slide along x by 0.02 m: s = (0.9, 0) px -> C = diag(0.25 + 0.81, 0.25)
    np.testing.assert_allclose(W[0], np.diag([1 / 1.06, 4.0]), rtol=1e-12)
    # a slide along the line of sight does not move the pixel, however unsure the depth
    np.testing.assert_allclose(W[1], 4.0 * np.eye(2), rtol=1e-12)
    # s = (0.27, 0.36): C = 0.25 I + s s^T
    s = np.array([0.27, 0.36])
    np.testing.assert_allclose(W[2], np.linalg.inv(0.25 * np.eye(2) + np.outer(s, s)), rtol=1e-12)


def _landmark_scene(n=150, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.uniform([-6, -3, 4], [6, 3, 40], (n, 3))
    origin = np.array([0.3, -0.1, -2.0])  # the (birth) camera that triangulated them, 2 m behind
    ray = (P - origin) / np.linalg.norm(P - origin, axis=1, keepdims=True)
    sz = 0.002 * np.linalg.norm(P - origin, axis=1) ** 2  # stereo-like: grows with range squared
    T = make_T(cv2.Rodrigues(np.array([0.01, -0.03, 0.02]))[0], [0.1, -0.05, -0.4])
    return P, ray, sz, T, origin


def test_landmark_covariance_without_depth_noise_is_sigma_px_squared_j_t_j_inverse():
    P, ray, _, T, _ = _landmark_scene()
    xy, _ = project(P, T, K)
    c_res = pose_covariance(P, xy + np.random.default_rng(1).normal(0, 0.4, xy.shape), T, K)
    c0 = pose_covariance(P, xy, T, K, ray, np.zeros(len(P)), 0.4)
    # same Jacobian; the landmark model takes sigma_px as given, the residual one estimates it (0.4 drawn)
    np.testing.assert_allclose(c0 / np.trace(c0), c_res / np.trace(c_res), rtol=1e-9, atol=1e-12)
    assert 0.8 < np.trace(c_res) / np.trace(c0) < 1.25
    # and it does not read the residuals: any measurements give the same covariance
    np.testing.assert_allclose(pose_covariance(P, xy + 3.0, T, K, ray, np.zeros(len(P)), 0.4), c0, rtol=1e-12)
    # variance ~ sigma_px^2
    np.testing.assert_allclose(pose_covariance(P, xy, T, K, ray, np.zeros(len(P)), 0.8), 4 * c0, rtol=1e-9)


def test_landmark_depth_uncertainty_adds_translation_uncertainty_but_not_at_the_birth_camera():
    P, ray, sz, T, origin = _landmark_scene()
    xy, _ = project(P, T, K)
    c0 = pose_covariance(P, xy, T, K, ray, np.zeros(len(P)), 0.5)
    c = pose_covariance(P, xy, T, K, ray, sz, 0.5)
    assert np.all(np.linalg.eigvalsh(c - c0) > -1e-12) and np.trace(c[:3, :3]) > 2 * np.trace(c0[:3, :3])
    # seen from the camera that triangulated them, every slide is along a line of sight: no effect
    T_birth = make_T(np.eye(3), -origin)
    xb, _ = project(P, T_birth, K)
    np.testing.assert_allclose(pose_covariance(P, xb, T_birth, K, ray, sz, 0.5),
                               pose_covariance(P, xb, T_birth, K, ray, np.zeros(len(P)), 0.5), rtol=1e-9)
    assert np.all(np.isnan(pose_covariance(P[:3], xy[:3], T, K, ray[:3], sz[:3], 0.5)))


def test_landmark_covariance_matches_monte_carlo_of_the_weighted_estimate():
    """Landmarks slid along their rays by N(0, sz) and pixels by N(0, 0.5): the depth-weighted
    estimate's spread is (J^T W J)^-1 (the plain residual model would say millimetres)."""
    from fpc_ros.core.pose import refine_pose_depth_weighted
    P, ray, sz, T, _ = _landmark_scene(seed=2)
    xy0, _ = project(P, T, K)
    rng = np.random.default_rng(4)
    deltas = []
    for _ in range(200):
        P_est = P + ray * (sz * rng.standard_normal(len(P)))[:, None]
        xy = xy0 + rng.normal(0, 0.5, xy0.shape)
        T_est = refine_pose_depth_weighted(P_est, xy, K, T, ray, sz, 0.5)
        d = T @ np.linalg.inv(T_est)
        deltas.append(np.r_[d[:3, 3], cv2.Rodrigues(d[:3, :3])[0].ravel()])
    emp = np.cov(np.array(deltas).T)
    pred = pose_covariance(P, xy0, T, K, ray, sz, 0.5)
    r = np.sqrt(np.diag(emp) / np.diag(pred))
    assert np.all((r > 0.75) & (r < 1.33)), r
    res = pose_covariance(P, xy0 + rng.normal(0, 0.5, xy0.shape), T, K)
    assert np.trace(emp[:3, :3]) > 3 * np.trace(res[:3, :3])


def test_landmark_covariance_default_sigma_px_is_one_pixel():
    """Without sigma_px the landmark model takes 1 px: (J^T J)^-1 exactly, when no depth is unsure."""
    P, ray, _, T, _ = _landmark_scene()
    xy, _ = project(P, T, K)
    c = pose_covariance(P, xy, T, K, ray, np.zeros(len(P)))
    np.testing.assert_allclose(c, pose_covariance(P, xy, T, K, ray, np.zeros(len(P)), 1.0), rtol=0, atol=0)
    np.testing.assert_allclose(pose_covariance(P, xy, T, K, ray, np.zeros(len(P)), 0.25), c / 16, rtol=1e-9)
