"""core/bundle.py with a camera whose axes differ (fx != fy, cx != cy, a right-camera offset), posed with
non-symmetric rotations: residuals by hand, the Jacobian against central differences, and an adjustment that
brings a disturbed window back to the exact one (points seen once in stereo re-triangulated with fy)."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.bundle import (BundleOptions, BundleProblem, StereoCamera, _jacobian_into, bundle_adjust,
                                 stereo_residuals)
from fpc_ros.core.geometry import make_T, se3_inverse

CAM = StereoCamera(520.0, 430.0, 300.0, 215.0, 0.12, right_cx_offset_px=0.4)


def test_residuals_by_hand():
    Xc = np.array([[1.0, 2.0, 10.0], [-0.5, 0.3, 4.0]])
    xy = np.array([[351.0, 302.0], [235.0, 247.0]])
    xr = np.array([345.0, np.nan])
    r = stereo_residuals(CAM, Xc, xy, xr)
    # u = 520 * 0.1 + 300 = 352, v = 430 * 0.2 + 215 = 301, right x = 352 - 520 * 0.12 / 10 + 0.4 = 346.16
    np.testing.assert_allclose(r[0], [1.0, -1.0, 1.16], atol=1e-12)
    # u = 520 * -0.125 + 300 = 235, v = 430 * 0.075 + 215 = 247.25; no right x: 0
    np.testing.assert_allclose(r[1], [0.0, 0.25, 0.0], atol=1e-12)


def _rodrigues(v):
    return cv2.Rodrigues(np.asarray(v, float))[0]


def test_jacobian_matches_central_differences_of_the_residuals():
    rng = np.random.default_rng(4)
    R_cw = np.stack([_rodrigues(rng.normal(0, 0.4, 3)) for _ in range(5)])
    Xc = np.c_[rng.uniform(-2, 2, (5, 2)), rng.uniform(3, 12, 5)]
    has_right = np.array([True, True, False, True, False])
    xy = np.zeros((5, 2))
    xr = np.where(has_right, 0.0, np.nan)
    A = np.zeros((5, 3, 10))
    _jacobian_into(A, CAM, Xc, R_cw, has_right)
    eps = 1e-6

    def res(X):
        return stereo_residuals(CAM, X, xy, xr)

    for j in range(6):   # left pose update: Xc <- Exp(rho, phi) Xc = R(phi) Xc + rho
        d = np.zeros(6)
        d[j] = eps
        plus = (Xc @ _rodrigues(d[3:]).T) + d[:3]
        d[j] = -eps
        minus = (Xc @ _rodrigues(d[3:]).T) + d[:3]
        np.testing.assert_allclose(A[:, :, j], (res(plus) - res(minus)) / (2 * eps), rtol=1e-5, atol=1e-5)
    for j in range(3):   # world point: d Xc / d X = R_cw
        dX = np.einsum("mij,j->mi", R_cw, np.eye(3)[j]) * eps
        np.testing.assert_allclose(A[:, :, 6 + j], (res(Xc + dX) - res(Xc - dX)) / (2 * eps), rtol=1e-5, atol=1e-5)


def _window(seed=0):
    """3 keyframes turned about different axes, 40 points seen at every keyframe (stereo at the first two) and
    6 seen once, in stereo, at the last; observations exact."""
    rng = np.random.default_rng(seed)
    T_wc = np.stack([make_T(_rodrigues([0.02 * k, -0.05 * k, 0.03 * k]), [0.1 * k, -0.05 * k, 0.4 * k])
                     for k in range(3)])
    T_cw = se3_inverse(T_wc)
    X = np.c_[rng.uniform(-3, 3, (46, 2)), rng.uniform(4, 15, 46)]
    ip, ix, xy, xr = [], [], [], []
    for j in range(46):
        for k in ((0, 1, 2) if j < 40 else (2,)):
            Xc = T_cw[k, :3, :3] @ X[j] + T_cw[k, :3, 3]
            r = stereo_residuals(CAM, Xc[None], np.zeros((1, 2)), np.zeros(1))[0]
            ip.append(k)
            ix.append(j)
            xy.append(r[:2])
            xr.append(r[2] if (k < 2 or j >= 40) else np.nan)
    return T_wc, X, np.array(ip), np.array(ix), np.array(xy), np.array(xr)


def test_a_disturbed_window_comes_back_to_the_exact_one():
    T_wc, X, ip, ix, xy, xr = _window()
    T0 = T_wc.copy()
    T0[1] = T0[1] @ make_T(_rodrigues([0.004, -0.003, 0.002]), [0.02, -0.015, 0.01])
    T0[2] = T0[2] @ make_T(_rodrigues([-0.003, 0.002, 0.004]), [-0.01, 0.02, 0.015])
    rng = np.random.default_rng(1)
    X0 = X + rng.normal(0, 0.03, X.shape)
    res = bundle_adjust(BundleProblem(T0, X0, ip, ix, xy, xr), CAM, BundleOptions(iterations=30))
    assert res.cost_initial > 1.0 and res.cost_final < 1e-10
    np.testing.assert_allclose(res.T_world_cam, T_wc, atol=1e-6)
    np.testing.assert_allclose(res.points_world, X, atol=1e-5)
    np.testing.assert_array_equal(res.T_world_cam[0], T0[0])     # the gauge
    assert res.n_free_poses == 2 and res.n_free_points == 46


def test_only_what_valid_observations_constrain_moves():
    """A keyframe without observations and a point whose only stereo observation lies behind its camera (one
    valid mono observation left: its depth is unobservable) are held: they come back as they went in."""
    T_wc, X, ip, ix, xy, xr = _window()
    T0 = np.concatenate([T_wc, make_T(_rodrigues([0.1, 0.2, -0.1]), [0.3, 0.1, 1.5])[None]])
    p = np.array([0.1, -0.05, 0.6])                 # in front of keyframe 1 (z 0.4), behind keyframe 2 (z 0.8)
    T_cw = se3_inverse(T_wc)
    seen = stereo_residuals(CAM, (T_cw[1, :3, :3] @ p + T_cw[1, :3, 3])[None], np.zeros((1, 2)), np.zeros(1))[0]
    X0 = np.r_[X, (p + [0.01, -0.02, 0.015])[None]]
    ip2, ix2 = np.r_[ip, 1, 2], np.r_[ix, 46, 46]
    xy2, xr2 = np.r_[xy, seen[None, :2], [[300.0, 200.0]]], np.r_[xr, np.nan, 290.0]
    res = bundle_adjust(BundleProblem(T0, X0, ip2, ix2, xy2, xr2), CAM, BundleOptions(iterations=5))
    assert res.n_free_poses == 2 and res.n_free_points == 46
    np.testing.assert_array_equal(res.T_world_cam[3], T0[3])
    np.testing.assert_array_equal(res.points_world[46], X0[46])
    assert res.weights[-1] == 0.0 and res.weights[-2] > 0


def _noisy(seed=3, sigma=0.3):
    T_wc, X, ip, ix, xy, xr = _window()
    rng = np.random.default_rng(seed)
    return T_wc, X, ip, ix, xy + rng.normal(0, sigma, xy.shape), xr + rng.normal(0, sigma, xr.shape)


def test_the_measured_offset_is_the_held_one_plus_what_the_data_want():
    T_wc, X, ip, ix, xy, xr = _window()
    opts = BundleOptions(iterations=3, measure_right_cx=True)
    res = bundle_adjust(BundleProblem(T_wc, X, ip, ix, xy, xr), CAM, opts)   # exact data, the true 0.4 px held
    assert abs(res.right_cx_measured_px - 0.4) < 1e-6 and res.right_cx_measured_info > 0
    held_wrong = StereoCamera(CAM.fx_px, CAM.fy_px, CAM.cx_px, CAM.cy_px, CAM.baseline_m, right_cx_offset_px=0.1)
    res = bundle_adjust(BundleProblem(T_wc, X, ip, ix, xy, xr), held_wrong, opts)
    assert abs(res.right_cx_measured_px - 0.4) < 0.05


def test_a_gross_outlier_barely_moves_the_measured_offset_or_its_information():
    """Cauchy loss: the outlier's weight takes it out of the normal equations and of the residual variance."""
    T_wc, X, ip, ix, xy, xr = _noisy()
    opts = BundleOptions(iterations=10, loss="cauchy", measure_right_cx=True)
    clean = bundle_adjust(BundleProblem(T_wc, X, ip, ix, xy, xr), CAM, opts)
    xr2 = xr.copy()
    xr2[np.flatnonzero(np.isfinite(xr))[5]] += 60.0
    out = bundle_adjust(BundleProblem(T_wc, X, ip, ix, xy, xr2), CAM, opts)
    assert abs(out.right_cx_measured_px - clean.right_cx_measured_px) < 0.05
    assert 0.5 < out.right_cx_measured_info / clean.right_cx_measured_info < 2.0


def test_right_cx_estimate_ignores_a_measurement_without_positive_information():
    from fpc_ros.core.bundle import RightCxEstimate
    e = RightCxEstimate(prior_sigma_px=0.5, deadband_px=0.07, overlap=3)
    for info in (0.0, -5.0):
        e.add(0.3, info)
    assert (e.n, e.mean_px, e.sigma_px, e.applied_px) == (0, 0.0, 0.5, 0.0)
    e.add(0.3, 400.0)
    assert e.n == 1 and 0 < e.mean_px < 0.3


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_the_solution_is_a_stationary_point_of_the_robust_cost(loss):
    """With a gross outlier (the robust weights far from 1), the adjusted points are where the robust cost's
    gradient vanishes: central differences of the cost (an adjustment of 0 iterations evaluates it)."""
    T_wc, X, ip, ix, xy, xr = _noisy()
    xy = xy.copy()
    xy[7] += [40.0, -30.0]
    res = bundle_adjust(BundleProblem(T_wc, X, ip, ix, xy, xr), CAM,
                        BundleOptions(iterations=50, loss=loss, relative_tolerance=1e-12))

    def cost(Xp):
        return bundle_adjust(BundleProblem(res.T_world_cam, Xp, ip, ix, xy, xr), CAM,
                             BundleOptions(iterations=0, loss=loss)).cost_initial

    for j in (ix[7], 0, 20):
        for k in range(3):
            Xp, Xm = res.points_world.copy(), res.points_world.copy()
            Xp[j, k] += 1e-5
            Xm[j, k] -= 1e-5
            assert abs(cost(Xp) - cost(Xm)) / 2e-5 < 1e-3


def test_a_step_that_hides_a_badly_fitting_point_behind_the_cameras_is_refused(monkeypatch):
    """A step that pushes a point behind every camera drops its observations from the cost, so the cost falls; it
    is refused (an accepted step must keep every valid observation), and the point comes back where it went in."""
    from fpc_ros.core import bundle as B
    T_wc, X, ip, ix, xy, xr = _window()
    X0 = X.copy()
    X0[0] += [0.5, -0.4, 0.0]                       # point 0 fits its observations badly: a large robust cost
    real = B._solve_schur

    def behind(*a):
        dc, dxf = real(*a)
        dxf = np.zeros_like(dxf)
        dxf[0] = [0.0, 0.0, -50.0]                  # point 0 (the first free point) to z = -40 m: behind every camera
        return np.zeros_like(dc), dxf

    monkeypatch.setattr(B, "_solve_schur", behind)
    res = bundle_adjust(BundleProblem(T_wc, X0, ip, ix, xy, xr), CAM, BundleOptions(iterations=30))
    np.testing.assert_array_equal(res.points_world[0], X0[0])
    assert res.cost_final == pytest.approx(res.cost_initial) and res.cost_initial > 1.0
