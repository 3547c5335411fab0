"""core/bundle.py: the solver's bookkeeping on small exact windows (free points, a held window, repeated
observations, the stopping rule), each against what the exact observations determine."""
import numpy as np
import pytest

from fpc_ros.core.bundle import BundleOptions, BundleProblem, StereoCamera, bundle_adjust
from fpc_ros.core.geometry import make_T

CAM = StereoCamera(500.0, 500.0, 320.0, 240.0, 0.1)


def _window(n_poses=3, n_pts=30, stereo=lambda k, j: True, seed=0):
    """Keyframes 0.3 m apart along x, points 4-12 m ahead, every point seen exactly by every keyframe; the
    right x only where stereo(k, j)."""
    rng = np.random.default_rng(seed)
    T = np.stack([make_T(np.eye(3), [0.3 * k, 0.0, 0.0]) for k in range(n_poses)])
    pts = np.c_[rng.uniform(-2, 2, n_pts), rng.uniform(-1.5, 1.5, n_pts), rng.uniform(4, 12, n_pts)]
    ip, ix, xy, xr = [], [], [], []
    for k in range(n_poses):
        for j, X in enumerate(pts - T[k][:3, 3]):
            u, v = CAM.fx_px * X[0] / X[2] + CAM.cx_px, CAM.fy_px * X[1] / X[2] + CAM.cy_px
            ip.append(k), ix.append(j), xy.append((u, v))
            xr.append(u - CAM.fx_px * CAM.baseline_m / X[2] if stereo(k, j) else np.nan)
    return T, pts, np.array(ip), np.array(ix), np.array(xy), np.array(xr)


def test_a_point_seen_twice_without_stereo_is_free_and_triangulated():
    """Two mono observations fix a point (the keyframes' baseline): it is optimised, and ends where it is."""
    T, pts, ip, ix, xy, xr = _window(n_poses=2, stereo=lambda k, j: j >= 5)   # points 0-4: mono in both
    start = pts.copy()
    start[:5] += [0.05, -0.04, 0.3]
    res = bundle_adjust(BundleProblem(T, start, ip, ix, xy, xr, n_fixed=2), CAM, BundleOptions(iterations=20))
    assert res.n_free_points == len(pts)
    assert np.allclose(res.points_world, pts, atol=1e-6), res.points_world[:5] - pts[:5]


def test_a_window_with_every_pose_held_moves_only_its_points():
    T, pts, ip, ix, xy, xr = _window()
    start = pts + np.random.default_rng(1).normal(0, 0.05, pts.shape)
    res = bundle_adjust(BundleProblem(T, start, ip, ix, xy, xr, n_fixed=3), CAM, BundleOptions(iterations=20))
    assert res.n_free_poses == 0 and np.array_equal(res.T_world_cam, T)
    assert np.allclose(res.points_world, pts, atol=1e-6)
    assert res.cost_final < 1e-12 < res.cost_initial


def test_repeated_observations_count_twice_and_give_the_same_solution():
    """Every observation listed twice: the same minimiser, the cost doubled at any state."""
    T, pts, ip, ix, xy, xr = _window(seed=2)
    start_T = T.copy()
    start_T[2] = make_T(np.eye(3), [0.62, 0.03, -0.02])
    start = pts + np.random.default_rng(3).normal(0, 0.03, pts.shape)
    opts = BundleOptions(iterations=15)
    once = bundle_adjust(BundleProblem(start_T, start, ip, ix, xy, xr), CAM, opts)
    twice = bundle_adjust(BundleProblem(start_T, start, np.r_[ip, ip], np.r_[ix, ix], np.r_[xy, xy], np.r_[xr, xr]),
                          CAM, opts)
    assert twice.cost_initial == pytest.approx(2 * once.cost_initial, rel=1e-12)
    assert np.allclose(twice.T_world_cam, T, atol=1e-6) and np.allclose(once.T_world_cam, T, atol=1e-6)
    assert np.allclose(twice.points_world, pts, atol=1e-6)


def test_at_the_exact_minimum_every_step_is_refused_until_the_damping_gives_up():
    """No step lowers a zero cost: each try raises the damping tenfold from 1e-4, and past 1e8 (13 tries) the
    solver stops, converged (no descent direction is left)."""
    T, pts, ip, ix, xy, xr = _window(seed=4)
    res = bundle_adjust(BundleProblem(T, pts, ip, ix, xy, xr), CAM, BundleOptions(iterations=40))
    assert res.cost_initial == pytest.approx(0.0, abs=1e-16)
    assert res.converged and res.iterations == 13
    res = bundle_adjust(BundleProblem(T, pts, ip, ix, xy, xr), CAM, BundleOptions(iterations=5))
    assert not res.converged and res.iterations == 5


def test_index_columns_are_read_as_flat_lists():
    T, pts, ip, ix, xy, xr = _window(seed=5)
    pb = BundleProblem(T, pts, ip[:, None], ix[:, None], xy, xr[:, None])
    assert pb.obs_pose.shape == pb.obs_point.shape == pb.obs_x_right.shape == (len(ip),)
    res = bundle_adjust(pb, CAM, BundleOptions(iterations=3))
    assert res.cost_final < 1e-12 and res.residual_px.shape == (len(ip),)
