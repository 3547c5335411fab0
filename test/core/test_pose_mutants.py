"""pose.py against values computed here, independently of its own code (issue 18, mutation benchmark).

Residuals from hand-computed projections, the reprojection Jacobian against central differences,
the covariance as sigma^2 (J^T J)^-1 with a numeric J, and the depth-weighted refinement by its
optimality condition: the weighted cost (weights built here from a numeric pixel motion along each
landmark's ray) is stationary at the returned pose. Small inputs: this file is in the mutation
benchmark's list for pose.py, run once per mutant.
"""
import cv2
import numpy as np
import pytest

from fpc_ros.core.config import PoseConfig
from fpc_ros.core.geometry import make_T
from fpc_ros.core.pose import (_pose_jacobian, estimate_pose, pose_covariance, refine_pose,
                               refine_pose_depth_weighted, reprojection_residuals)

# fx != fy and cx != cy on purpose: a swapped intrinsic changes every number below
K = np.array([[500.0, 0, 310.0], [0, 600.0, 220.0], [0, 0, 1]])


def _proj(P, T, K=K):
    """Pinhole projection written out here (not tracking.project): (N, 3) world -> (N, 2) pixels."""
    pc = P @ T[:3, :3].T + T[:3, 3]
    return np.stack([K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2], K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]], axis=1)


def _T(w, t):
    return make_T(cv2.Rodrigues(np.asarray(w, np.float64))[0], t)


def _points(n, seed):
    return np.random.default_rng(seed).uniform([-4, -3, 4], [4, 3, 25], (n, 3))


T0 = _T([0.03, -0.04, 0.02], [0.2, -0.1, 0.5])


def test_residuals_hand_computed():
    T = make_T(np.eye(3), [0.5, -1.0, 2.0])
    P = np.array([[1.5, 3.0, 8.0],      # camera (2, 2, 10): (500*0.2 + 310, 600*0.2 + 220) = (410, 340)
                  [-0.5, 1.0, 2.0],     # camera (0, 0, 4): the principal point
                  [0.0, 0.0, -3.0]])    # camera z = -1: behind
    xy = np.array([[400.0, 345.0], [300.0, 230.0], [310.0, 220.0]])
    r = reprojection_residuals(P, xy, T, K)
    np.testing.assert_array_equal(r[:2], [[10.0, -5.0], [10.0, -10.0]])
    assert np.all(r[2] == np.inf)


def test_residuals_rotation_and_depth_threshold():
    # rotation by 90 deg about z: camera x = -world y, camera y = world x
    T = make_T(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), [0, 0, 0])
    r = reprojection_residuals(np.array([[1.0, 2.0, 5.0]]), np.zeros((1, 2)), T, K)
    np.testing.assert_allclose(r, [[500 * -2 / 5 + 310, 600 * 1 / 5 + 220]], rtol=1e-14)
    # depth exactly at the 1e-6 m threshold is not in front; just above it is
    I = np.eye(4)
    r = reprojection_residuals(np.array([[0.0, 0.0, 1e-6], [0.0, 0.0, 2e-6], [0, 0, 0.0]]), np.zeros((3, 2)) + 1, I, K)
    assert np.all(np.isinf(r[[0, 2]])) and np.all(np.isfinite(r[1]))
    np.testing.assert_array_equal(r[1], [309.0, 219.0])


def _numeric_reproj_jacobian(P, T_cam_world, K=K, h=1e-6):
    """d(residual)/d(delta) for T_world_cam <- T_world_cam exp(delta), delta = (rho, omega), numerically."""
    T_wc = np.linalg.inv(T_cam_world)
    J = np.zeros((len(P), 2, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        up = _proj(P, np.linalg.inv(T_wc @ _T(d[3:], d[:3])), K)
        dn = _proj(P, np.linalg.inv(T_wc @ _T(-d[3:], -d[:3])), K)
        J[:, :, k] = (up - dn) / (2 * h)
    return J


def test_pose_jacobian_matches_central_differences():
    P = _points(7, 1)
    pc = P @ T0[:3, :3].T + T0[:3, 3]
    Jp, J = _pose_jacobian(pc, K)
    assert Jp.shape == (7, 2, 3) and J.shape == (7, 2, 6)
    np.testing.assert_allclose(J, _numeric_reproj_jacobian(P, T0), rtol=1e-5, atol=1e-6)
    # projection Jacobian d(u, v)/d(p_cam), numerically
    h = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        up, dn = _proj(pc + e, np.eye(4)), _proj(pc - e, np.eye(4))
        np.testing.assert_allclose(Jp[:, :, k], (up - dn) / (2 * h), rtol=1e-6, atol=1e-7)


def test_covariance_is_sigma2_inverse_normal_matrix():
    P = _points(4, 2)  # n = 4: 2 n - 6 = 2 degrees of freedom
    rng = np.random.default_rng(3)
    xy = _proj(P, T0) + rng.normal(0, 0.7, (4, 2))
    c = pose_covariance(P, xy, T0, K)
    J = _numeric_reproj_jacobian(P, T0).reshape(-1, 6)
    r = (_proj(P, T0) - xy).reshape(-1)
    ref = np.linalg.inv(J.T @ J) * (r @ r) / 2.0
    np.testing.assert_allclose(c, ref, rtol=1e-4)
    # more points: the dof is 2 n - 6
    P = _points(30, 4)
    xy = _proj(P, T0) + rng.normal(0, 0.7, (30, 2))
    J = _numeric_reproj_jacobian(P, T0).reshape(-1, 6)
    r = (_proj(P, T0) - xy).reshape(-1)
    np.testing.assert_allclose(pose_covariance(P, xy, T0, K), np.linalg.inv(J.T @ J) * (r @ r) / 54.0, rtol=1e-4)


def test_covariance_undefined_for_three_points_or_a_singular_system():
    P = _points(3, 5)
    c = pose_covariance(P, _proj(P, T0) + 0.5, T0, K)
    assert c.shape == (6, 6) and np.all(np.isnan(c))
    # one point repeated: J^T J has rank 2 exactly (a point at the optical axis, identity pose)
    P = np.zeros((5, 3)) + [0.0, 0.0, 5.0]
    c = pose_covariance(P, np.zeros((5, 2)) + [311.0, 219.0], np.eye(4), K)
    assert c.shape == (6, 6) and np.all(np.isnan(c))


def test_refine_pose_converges_from_a_perturbed_start():
    P = _points(20, 6)
    xy = _proj(P, T0)
    start = _T([0.01, 0.0, -0.01], [0.05, 0.02, -0.03]) @ T0
    np.testing.assert_allclose(refine_pose(P, xy, K, start), T0, atol=1e-8)


def _weighted_cost_terms(P, ray, sig_d, T, sigma_px):
    """Per-landmark inverse covariances W (N, 2, 2) at pose T, built here: s = numeric pixel motion of a
    sig_d slide along the ray; C = sigma_px^2 I + s s^T."""
    h = 1e-5
    s = (_proj(P + h * ray, T) - _proj(P - h * ray, T)) / (2 * h) * sig_d[:, None]
    C = sigma_px ** 2 * np.eye(2)[None] + s[:, :, None] * s[:, None, :]
    return np.linalg.inv(C)


def _weighted_gradient(P, xy, T, W, h=1e-7):
    """Numeric gradient of sum r^T W r over delta (T_cam_world <- exp(-delta) T), W held fixed."""
    def cost(d):
        Tp = np.linalg.inv(_T(d[3:], d[:3])) @ T
        r = _proj(P, Tp) - xy
        return float(np.einsum("ni,nij,nj->", r, W, r))
    g = np.zeros(6)
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        g[k] = (cost(d) - cost(-d)) / (2 * h)
    return g


def _weighted_problem(seed=8, n=40):
    rng = np.random.default_rng(seed)
    P = _points(n, seed)
    xy = _proj(P, T0) + rng.normal(0, 0.8, (n, 2))
    # rays from a camera 1 m behind the world origin; depth sigma grows with range (and is large)
    origin = np.array([0.0, 0.0, -1.0])
    ray = (P - origin) / np.linalg.norm(P - origin, axis=1, keepdims=True)
    sig_d = 0.02 * np.linalg.norm(P - origin, axis=1) ** 2
    return P, xy, ray, sig_d


@pytest.mark.parametrize("sigma_px", [None, 0.7])
def test_depth_weighted_refinement_is_stationary_for_its_weighted_cost(sigma_px):
    P, xy, ray, sig_d = _weighted_problem()
    kw = {} if sigma_px is None else {"sigma_px": sigma_px}
    s_px = 1.0 if sigma_px is None else sigma_px
    start = _T([0.004, -0.003, 0.002], [0.03, -0.02, 0.04]) @ T0
    T = refine_pose_depth_weighted(P, xy, K, start, ray, sig_d, iterations=30, **kw)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    g = _weighted_gradient(P, xy, T, _weighted_cost_terms(P, ray, sig_d, T, s_px))
    # the plain least-squares pose is not stationary for the weighted cost: the test can tell them apart
    T_ls = refine_pose(P, xy, K, start)
    g_ls = _weighted_gradient(P, xy, T_ls, _weighted_cost_terms(P, ray, sig_d, T_ls, s_px))
    assert np.linalg.norm(g_ls) > 1.0, g_ls
    assert np.linalg.norm(g) < 1e-3 * np.linalg.norm(g_ls), (g, g_ls)


def test_depth_weighted_refinement_without_depth_noise_is_least_squares():
    P, xy, ray, _ = _weighted_problem(seed=9)
    start = _T([0.01, 0.0, -0.01], [0.05, 0.02, -0.03]) @ T0
    T = refine_pose_depth_weighted(P, xy, K, start, ray, np.zeros(len(P)))
    np.testing.assert_allclose(T, refine_pose(P, xy, K, start), atol=1e-7)
    # noise-free matches: the true pose, whatever the depth sigmas
    T = refine_pose_depth_weighted(P, _proj(P, T0), K, start, ray, np.full(len(P), 3.0))
    np.testing.assert_allclose(T, T0, atol=1e-9)


def test_depth_weighted_refinement_iterations():
    P, _, ray, sig_d = _weighted_problem(seed=10)
    xy = _proj(P, T0)
    start = _T([0.02, -0.01, 0.01], [0.2, -0.1, 0.3]) @ T0
    np.testing.assert_array_equal(refine_pose_depth_weighted(P, xy, K, start, ray, sig_d, iterations=0), start)
    one = refine_pose_depth_weighted(P, xy, K, start, ray, sig_d, iterations=1)
    two = refine_pose_depth_weighted(P, xy, K, start, ray, sig_d, iterations=2)
    e0, e1, e2 = (np.abs(X - T0).max() for X in (start, one, two))
    # Gauss-Newton from 0.3 m / 1.3 deg off: each step cuts the error by a large factor
    assert e1 < 0.1 * e0 and e2 < 0.1 * e1 and e2 > 0, (e0, e1, e2)
    # the default (10 iterations) is converged
    np.testing.assert_allclose(refine_pose_depth_weighted(P, xy, K, start, ray, sig_d), T0, atol=1e-9)


def test_depth_weighted_refinement_stops_on_a_point_not_in_front():
    P, xy, ray, sig_d = _weighted_problem(seed=11, n=10)
    P[3] = [0.0, 0.0, 1e-6]  # camera depth exactly at the threshold (identity pose)
    start = np.eye(4)
    out = refine_pose_depth_weighted(P, xy, K, start, ray, sig_d)
    np.testing.assert_array_equal(out, start)


def test_estimate_pose_passes_its_ransac_settings():
    """Matches 4 px off are outliers at the default 2 px and inliers with ransac_reproj_px 6."""
    P = _points(60, 12)
    xy = _proj(P, T0)
    off = np.zeros(60, bool)
    off[::6] = True
    a = np.random.default_rng(12).uniform(0, 2 * np.pi, off.sum())
    xy[off] += 4.0 * np.stack([np.cos(a), np.sin(a)], axis=1)  # 4 px, random directions
    e = estimate_pose(P, xy, K)  # default 2 px: the shifted sixth are outliers
    assert e.ok and np.array_equal(e.inliers, ~off), e.inliers
    np.testing.assert_allclose(e.T_cam_world, T0, atol=1e-8)
    e6 = estimate_pose(P, xy, K, PoseConfig(ransac_reproj_px=6.0))
    assert e6.ok and e6.inliers.all()
    assert e.reproj_error_px < 1e-6 < 1.0 < e6.reproj_error_px < 4.0


def test_estimate_pose_rejects_non_finite_and_too_few():
    P = _points(20, 13)
    xy = _proj(P, T0)
    bad = xy.copy()
    bad[4, 1] = np.nan
    e = estimate_pose(P, bad, K)
    assert not e.ok and e.reason == "non-finite matches" and e.inliers.shape == (20,) and not e.inliers.any()
    assert e.reproj_error_px == np.inf and np.array_equal(e.T_cam_world, np.eye(4))
    Pb = P.copy()
    Pb[0, 0] = np.inf
    assert estimate_pose(Pb, xy, K).reason == "non-finite matches"
    e = estimate_pose(P[:5], xy[:5], K, PoseConfig(min_inliers=6))
    assert not e.ok and e.reason == "too few temporal matches (5 < 6)"
    e = estimate_pose(P[:11], xy[:11], K)
    assert e.reason == "too few temporal matches (11 < 12)"
    e = estimate_pose(P[:12], xy[:12], K)
    assert e.ok and e.inliers.all() and e.reason == ""
    np.testing.assert_allclose(e.T_cam_world, T0, atol=1e-8)


def test_failures_carry_a_typed_result_and_the_exact_reason():
    # random pixels: RANSAC finds nothing (OpenCV: not ok, no inlier array) or only its 4-point sample
    for seed, found in ((16, 0), (14, 4)):
        rng = np.random.default_rng(seed)
        e = estimate_pose(_points(100, seed), rng.uniform(0, 640, (100, 2)), K)
        assert e.ok is False and e.reason == f"too few P3P-RANSAC inliers ({found} < 12)"
        assert e.inliers.dtype == bool and e.inliers.shape == (100,) and not e.inliers.any()
        assert e.reproj_error_px == np.inf and np.array_equal(e.T_cam_world, np.eye(4))
    # RANSAC finds exactly 12 consistent matches; 13 are required
    P = _points(40, 15)
    xy = _proj(P, T0)
    xy[12:] += rng.uniform(150, 250, (28, 2))
    e = estimate_pose(P, xy, K, PoseConfig(min_inliers=13))
    assert e.ok is False and e.reason == "too few P3P-RANSAC inliers (12 < 13)"
    e = estimate_pose(P, xy, K, PoseConfig(min_inliers=12))
    assert e.ok is True and e.inliers.sum() == 12 and e.reason == ""


def test_ransac_iterations_are_passed_to_opencv():
    """60 % outliers: one RANSAC iteration (a single 4-point sample) finds no pose on any of these
    scenes; the default 200 find every one."""
    for seed in range(6):
        rng = np.random.default_rng(20 + seed)
        P = _points(100, 20 + seed)
        xy = _proj(P, T0) + rng.normal(0, 0.2, (100, 2))
        bad = rng.random(100) < 0.6
        xy[bad] = rng.uniform(0, 640, (bad.sum(), 2))
        assert estimate_pose(P, xy, K).ok
        assert not estimate_pose(P, xy, K, PoseConfig(ransac_iterations=1)).ok, seed


def test_depth_weighted_refinement_edge_cases():
    P, xy, ray, sig_d = _weighted_problem(seed=16, n=12)
    # a landmark 0.5 m in front of the camera is fine (only depth <= 1e-6 m stops the refinement)
    Pn = P.copy()
    Pn[0] = np.linalg.inv(T0)[:3, :3] @ [0.1, 0.0, 0.5] + np.linalg.inv(T0)[:3, 3]
    xyn = _proj(Pn, T0)
    start = _T([0.01, 0.0, -0.01], [0.05, 0.02, -0.03]) @ T0
    np.testing.assert_allclose(refine_pose_depth_weighted(Pn, xyn, K, start, ray, sig_d), T0, atol=1e-9)
    # integer inputs: the pose comes back as float64 even without an iteration
    out = refine_pose_depth_weighted(np.round(P).astype(int), xy, K, np.eye(4, dtype=int), ray, sig_d, iterations=0)
    assert out.dtype == np.float64 and np.array_equal(out, np.eye(4))
    # one landmark seen five times: the normal matrix is singular, the start comes back unchanged
    Ps = np.zeros((5, 3)) + [0.0, 0.0, 5.0]
    out = refine_pose_depth_weighted(Ps, np.zeros((5, 2)) + [311.0, 219.0], K, np.eye(4),
                                     np.zeros((5, 3)) + [0, 0, 1.0], np.full(5, 0.1))
    assert out is not None and np.array_equal(out, np.eye(4))


def test_depth_weighted_refinement_default_is_ten_iterations():
    """From 2-4 m and 20 deg off, with noise, the iteratively reweighted problem converges linearly:
    iterations 10 and 11 still differ (by ~1e-11), and the default is 10."""
    P, _, ray, sig_d = _weighted_problem(seed=10)
    xy = _proj(P, T0) + np.random.default_rng(1).normal(0, 0.8, (len(P), 2))
    start = _T([0.3, -0.2, 0.2], [2.0, -1.0, 3.0]) @ T0
    it10 = refine_pose_depth_weighted(P, xy, K, start, ray, sig_d, iterations=10)
    it11 = refine_pose_depth_weighted(P, xy, K, start, ray, sig_d, iterations=11)
    assert not np.array_equal(it10, it11)
    np.testing.assert_array_equal(refine_pose_depth_weighted(P, xy, K, start, ray, sig_d), it10)
