"""Windowed stereo bundle adjustment on generated windows: exact poses/points, noisy stereo
observations, outliers, a perturbed start (as the odometry hands it: drifted poses, landmarks
triangulated once at their first keyframe)."""
import numpy as np
import pytest

from fpc_ros.core.bundle import (BundleOptions, BundleProblem, StereoCamera, bundle_adjust, stereo_residuals)
from fpc_ros.core.geometry import make_T, rotation_angle, se3_inverse
from fpc_ros.errors import FpcError, InputError

CAM = StereoCamera(fx_px=450.0, fy_px=450.0, cx_px=310.0, cy_px=94.0, baseline_m=0.54)
SIZE = (620, 188)


def _rot(rv):
    import cv2
    return cv2.Rodrigues(np.asarray(rv, np.float64))[0]


def make_window(n_kf=6, n_pts=600, noise_px=0.3, outlier_frac=0.05, pose_noise=(0.05, 0.3), seed=0,
                mono_frac=0.2):
    """A car-like window: keyframes 1.5 m apart along z with a slow yaw, points 4-60 m ahead.

    Returns (start problem, true T_world_cam (K, 4, 4), true points (P, 3), outlier mask (M,)).
    """
    rng = np.random.default_rng(seed)
    T_true = np.stack([make_T(_rot([0, 0.02 * k, 0]), [0.05 * k, 0.0, 1.5 * k]) for k in range(n_kf)])
    pts = np.stack([rng.uniform(-15, 15, n_pts), rng.uniform(-2.5, 1.5, n_pts),
                    rng.uniform(4, 60, n_pts) + 1.5 * rng.integers(0, n_kf, n_pts)], axis=1)
    ip, ix, xy, xr = [], [], [], []
    for k in range(n_kf):
        Xc = (pts - T_true[k, :3, 3]) @ T_true[k, :3, :3]
        r = stereo_residuals(CAM, Xc, np.zeros((n_pts, 2)), np.zeros(n_pts))
        ok = (Xc[:, 2] > 2.0) & (r[:, 0] > 0) & (r[:, 0] < SIZE[0]) & (r[:, 1] > 0) & (r[:, 1] < SIZE[1]) \
            & (r[:, 2] > 0)
        sel = np.nonzero(ok)[0]
        ip.append(np.full(len(sel), k))
        ix.append(sel)
        xy.append(r[sel, :2] + rng.normal(0, noise_px, (len(sel), 2)))
        right = r[sel, 2] + rng.normal(0, noise_px, len(sel))
        right[rng.random(len(sel)) < mono_frac] = np.nan
        xr.append(right)
    ip, ix, xy, xr = map(np.concatenate, (ip, ix, xy, xr))
    bad = rng.random(len(ip)) < outlier_frac
    xy[bad] += rng.choice([-1, 1], (bad.sum(), 2)) * rng.uniform(8, 30, (bad.sum(), 2))
    # start: every pose after the first drifted, each point triangulated at its first stereo observation
    T0 = T_true.copy()
    for k in range(1, n_kf):
        dT = make_T(_rot(rng.normal(0, np.radians(pose_noise[1]), 3)), rng.normal(0, pose_noise[0], 3))
        T0[k] = T_true[k] @ dT
    X0 = pts.copy()
    seen = np.zeros(n_pts, bool)
    for m in np.argsort(ip, kind="stable"):
        p = ix[m]
        if seen[p] or np.isnan(xr[m]) or bad[m]:
            continue
        d = max(xy[m, 0] - xr[m], 0.5)
        z = CAM.fx_px * CAM.baseline_m / d
        xc = np.array([(xy[m, 0] - CAM.cx_px) * z / CAM.fx_px, (xy[m, 1] - CAM.cy_px) * z / CAM.fy_px, z])
        X0[p] = T0[ip[m], :3, :3] @ xc + T0[ip[m], :3, 3]
        seen[p] = True
    keep = seen  # points never triangulated would not be landmarks
    remap = np.full(n_pts, -1)
    remap[keep] = np.arange(keep.sum())
    om = keep[ix]
    prob = BundleProblem(T0, X0[keep], ip[om], remap[ix[om]], xy[om], xr[om])
    return prob, T_true, pts[keep], bad[om]


def _pose_err(Ta, Tb):
    """Mean translation (m) and rotation (deg) difference over poses (K, 4, 4)."""
    d = se3_inverse(Ta) @ Tb
    return (float(np.mean(np.linalg.norm(d[:, :3, 3], axis=1))),
            float(np.mean([np.degrees(rotation_angle(R)) for R in d[:, :3, :3]])))


def test_lowers_pose_and_point_error_and_keeps_the_gauge():
    prob, T_true, X_true, _bad = make_window(seed=1)
    assert 2000 < len(prob.obs_pose) < 5000 and 300 < len(prob.points_world) < 800
    res = bundle_adjust(prob, CAM, BundleOptions(iterations=15))
    t0, r0 = _pose_err(prob.T_world_cam[1:], T_true[1:])
    t1, r1 = _pose_err(res.T_world_cam[1:], T_true[1:])
    assert t1 < 0.25 * t0 and r1 < 0.25 * r0, (t0, t1, r0, r1)
    assert t1 < 0.02 and r1 < 0.03
    e0 = np.median(np.linalg.norm(prob.points_world - X_true, axis=1))
    e1 = np.median(np.linalg.norm(res.points_world - X_true, axis=1))
    assert e1 < 0.5 * e0, (e0, e1)
    assert np.array_equal(res.T_world_cam[0], prob.T_world_cam[0])
    assert res.cost_final < res.cost_initial
    assert res.n_free_poses == len(T_true) - 1


def test_outliers_are_down_weighted():
    prob, _T, _X, bad = make_window(seed=2, outlier_frac=0.08)
    for loss in ("huber", "cauchy"):
        res = bundle_adjust(prob, CAM, BundleOptions(iterations=15, loss=loss, robust_scale_px=1.0))
        assert np.median(res.weights[bad]) < 0.15, loss
        assert np.median(res.weights[~bad]) > 0.8, loss
        assert np.median(res.residual_px[~bad]) < 1.0


def test_robust_loss_beats_plain_least_squares_with_outliers():
    prob, T_true, _X, _bad = make_window(seed=3, outlier_frac=0.1)
    robust = bundle_adjust(prob, CAM, BundleOptions(iterations=15, robust_scale_px=1.0))
    # a Huber scale far above every residual is plain least squares
    plain = bundle_adjust(prob, CAM, BundleOptions(iterations=15, robust_scale_px=1e4))
    assert _pose_err(robust.T_world_cam, T_true)[0] < 0.5 * _pose_err(plain.T_world_cam, T_true)[0]


def test_more_fixed_poses_stay_put():
    prob, _T, _X, _bad = make_window(seed=4)
    prob2 = BundleProblem(prob.T_world_cam, prob.points_world, prob.obs_pose, prob.obs_point, prob.obs_xy,
                          prob.obs_x_right, n_fixed=2)
    res = bundle_adjust(prob2, CAM)
    assert np.array_equal(res.T_world_cam[:2], prob.T_world_cam[:2])
    assert not np.allclose(res.T_world_cam[2:], prob.T_world_cam[2:])


def test_exact_window_does_not_move():
    prob, T_true, X_true, _bad = make_window(seed=5, noise_px=0.0, outlier_frac=0.0, pose_noise=(0.0, 0.0))
    res = bundle_adjust(prob, CAM)
    assert res.cost_initial < 1e-12
    assert np.allclose(res.T_world_cam, T_true, atol=1e-9) and np.allclose(res.points_world, X_true, atol=1e-7)


def test_degenerate_windows_return_unchanged():
    T = np.stack([np.eye(4)])
    empty = BundleProblem(T, np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)),
                          np.zeros(0))
    res = bundle_adjust(empty, CAM)
    assert res.iterations == 0 and res.converged and np.array_equal(res.T_world_cam, T)
    assert res.points_world.shape == (0, 3) and res.weights.shape == (0,)
    # one keyframe with points: the pose is the gauge, each point pinned by its single stereo view
    prob, _T, _X, _bad = make_window(n_kf=1, n_pts=50, noise_px=0.0, outlier_frac=0.0, mono_frac=0.0)
    res = bundle_adjust(prob, CAM)
    assert res.n_free_poses == 0
    assert np.array_equal(res.T_world_cam, prob.T_world_cam)
    assert np.allclose(res.points_world, prob.points_world, atol=1e-6)


def test_single_mono_observation_leaves_the_point_alone():
    prob, _T, _X, _bad = make_window(seed=6, outlier_frac=0.0)
    # point 0 keeps only one observation, without its right match: its depth is unobservable
    m0 = np.nonzero(prob.obs_point == 0)[0]
    keep = np.ones(len(prob.obs_point), bool)
    keep[m0[1:]] = False
    xr = prob.obs_x_right.copy()
    xr[m0[0]] = np.nan
    p = BundleProblem(prob.T_world_cam, prob.points_world, prob.obs_pose[keep], prob.obs_point[keep],
                      prob.obs_xy[keep], xr[keep])
    res = bundle_adjust(p, CAM)
    assert np.array_equal(res.points_world[0], prob.points_world[0])
    assert res.n_free_points == len(prob.points_world) - 1


def test_behind_camera_observation_gets_zero_weight():
    prob, _T, _X, _bad = make_window(seed=7, outlier_frac=0.0)
    X = prob.points_world.copy()
    p0 = prob.obs_point[0]
    X[p0] = prob.T_world_cam[prob.obs_pose[0], :3, 3] - 5.0 * prob.T_world_cam[prob.obs_pose[0], :3, 2]
    p = BundleProblem(prob.T_world_cam, X, prob.obs_pose, prob.obs_point, prob.obs_xy, prob.obs_x_right)
    res = bundle_adjust(p, CAM)
    assert res.weights[0] == 0.0 and np.isfinite(res.T_world_cam).all()


@pytest.mark.parametrize("change, text", [
    (dict(T_world_cam=np.zeros((0, 4, 4))), "T_world_cam: expected (K >= 1, 4, 4)"),
    (dict(points_world=np.zeros((5, 2))), "points_world: expected (P, 3)"),
    (dict(obs_xy=np.zeros((3, 2))), "must describe the same M observations"),
    (dict(obs_pose=np.full(4, 9)), "obs_pose: indices must lie in [0, 2)"),
    (dict(obs_point=np.array([0, 1, 2, 5])), "obs_point: indices must lie in [0, 3)"),
    (dict(obs_point=np.zeros(4)), "obs_point: expected integers"),
    (dict(points_world=np.full((3, 3), np.nan)), "points_world: holds NaN or inf"),
    (dict(obs_x_right=np.full(4, np.inf)), "obs_x_right: holds inf"),
    (dict(T_world_cam=np.stack([np.eye(4), 2 * np.eye(4)])), "must be a rigid transform"),
    (dict(n_fixed=0), "n_fixed: expected an integer in [1, 2]"),
    (dict(n_fixed=3), "n_fixed: expected an integer in [1, 2]"),
])
def test_bad_problem_names_the_field(change, text):
    args = dict(T_world_cam=np.stack([np.eye(4), np.eye(4)]), points_world=np.ones((3, 3)),
                obs_pose=np.array([0, 0, 1, 1]), obs_point=np.array([0, 1, 1, 2]), obs_xy=np.zeros((4, 2)),
                obs_x_right=np.full(4, np.nan), n_fixed=1)
    args.update(change)
    with pytest.raises(InputError) as e:
        BundleProblem(**args)
    assert text in str(e.value)


@pytest.mark.parametrize("make, text", [
    (lambda: StereoCamera(450.0, 450.0, 310.0, 94.0, 0.0), "StereoCamera.baseline_m: must be > 0"),
    (lambda: StereoCamera(float("nan"), 450.0, 310.0, 94.0, 0.5), "StereoCamera.fx_px: expected a finite"),
    (lambda: StereoCamera.from_K(np.eye(2), 0.5), "K_rect must be (3, 3)"),
    (lambda: BundleOptions(loss="l2"), "BundleOptions.loss: expected one of"),
    (lambda: BundleOptions(iterations=-1), "BundleOptions.iterations: expected an integer >= 0"),
    (lambda: BundleOptions(robust_scale_px=0.0), "BundleOptions.robust_scale_px: expected a finite number > 0"),
    (lambda: bundle_adjust("window", CAM), "problem must be a BundleProblem"),
])
def test_bad_arguments_name_what_was_wrong(make, text):
    with pytest.raises(FpcError) as e:
        make()
    assert text in str(e.value)


def test_config_offers_the_losses_the_solver_knows():
    from fpc_ros.core.bundle import LOSSES
    from fpc_ros.core.config import BUNDLE_LOSSES, BundleConfig
    assert BUNDLE_LOSSES == LOSSES
    with pytest.raises(InputError, match=r"bundle.window_keyframes: must be in \[2, 50\], got 1"):
        BundleConfig(window_keyframes=1)
    with pytest.raises(InputError, match=r"bundle.right_x: must be one of \('birth', 'all'\)"):
        BundleConfig(right_x="none")


def test_points_seen_once_in_stereo_follow_their_adjusted_keyframe():
    prob, _T, _X, _bad = make_window(seed=8)
    # 30 points seen only by the newest keyframe, in stereo, placed 5 cm off their triangulation
    rng = np.random.default_rng(8)
    k = len(prob.T_world_cam) - 1
    xy = rng.uniform([20, 20], [600, 170], (30, 2))
    xr = xy[:, 0] - rng.uniform(3, 40, 30)
    z = CAM.fx_px * CAM.baseline_m / (xy[:, 0] - xr)
    xc = np.stack([(xy[:, 0] - CAM.cx_px) * z / CAM.fx_px, (xy[:, 1] - CAM.cy_px) * z / CAM.fy_px, z], axis=1)
    T = prob.T_world_cam[k]
    X_new = xc @ T[:3, :3].T + T[:3, 3] + rng.normal(0, 0.05, (30, 3))
    n = len(prob.points_world)
    p = BundleProblem(prob.T_world_cam, np.vstack([prob.points_world, X_new]),
                      np.r_[prob.obs_pose, np.full(30, k)], np.r_[prob.obs_point, n + np.arange(30)],
                      np.vstack([prob.obs_xy, xy]), np.r_[prob.obs_x_right, xr])
    res = bundle_adjust(p, CAM)
    once = np.arange(len(p.obs_pose)) >= len(prob.obs_pose)
    # re-triangulated at the adjusted pose: their three residuals vanish, and they moved with it
    assert np.max(res.residual_px[once]) < 1e-6
    T1 = res.T_world_cam[k]
    assert np.allclose(res.points_world[n:], xc @ T1[:3, :3].T + T1[:3, 3], atol=1e-9)
    assert not np.allclose(T1, T)
    assert res.n_free_points == len(p.points_world)


def _box_run(bundle_enabled: bool, n=14, estimate_right_cx: bool = True, prepare=None):
    """StereoOdometry on the box scene (test/core/vo_scene.py) with or without BA: results and the VO."""
    import dataclasses

    import vo_scene as scene  # test/core is on sys.path (pytest prepend import mode)

    from fpc_ros.core.calibration import StereoCalibration
    from fpc_ros.core.config import BundleConfig, OdometryConfig
    from fpc_ros.core.odometry import StereoOdometry

    W, H, FX, B = 480, 300, 340.0, 0.12
    cal = StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B)
    tex = scene.textures(0)
    base = OdometryConfig(frontend="classical")
    # keyframes more often than the default (every few frames here), so that BA runs several times
    cfg = dataclasses.replace(base, tracking=dataclasses.replace(base.tracking, keyframe_fraction=0.9),
                              bundle=BundleConfig(enabled=bundle_enabled, window_keyframes=3,
                                                  estimate_right_cx=estimate_right_cx))
    vo = StereoOdometry(cal, cfg)
    if prepare is not None:
        prepare(vo)
    out, gt = [], []
    for k, T in enumerate(scene.trajectory(n, speed_m=0.25)):
        out.append(vo.step(k * 50_000_000, *scene.stereo_pair(T, cal.K_rect, (W, H), B, tex)))
        gt.append(T)
    return out, np.array(gt), vo


def test_odometry_with_bundle_adjustment_tracks_and_writes_the_window_back():
    same = []   # at every step that ran BA: is the current pose the adjusted newest keyframe's?

    def watch(vo):
        step = vo.step

        def checked(*a):
            r = step(*a)
            if "bundle" in r.timings_ms:
                same.append(np.allclose(vo.map.keyframe(vo.map.keyframe_ids[-1]).T_world_rect, vo._T_world_rect))
            return r
        vo.step = checked

    res, gt, vo = _box_run(True, prepare=watch)
    assert all(r.status.name != "LOST" for r in res)
    ran = [r for r in res if "bundle" in r.timings_ms]
    # BA runs at tracking keyframes once the map holds two keyframes, never on other frames
    assert len(ran) >= 2 and all(r.is_keyframe for r in ran)
    # the current pose of a keyframe step is the adjusted newest keyframe's
    assert len(same) == len(ran) and all(same), same
    # and it stays on the track: end-point error within a few cm over 3 m
    est = np.array([r.T_world_cam for r in res])
    err = np.linalg.norm((se3_inverse(gt[0]) @ gt[-1])[:3, 3] - (se3_inverse(est[0]) @ est[-1])[:3, 3])
    assert err < 0.05, err


def test_odometry_without_bundle_adjustment_never_runs_it():
    res, _gt, _vo = _box_run(False, n=8)
    assert not any("bundle" in r.timings_ms for r in res)


# --- the right camera's principal-point offset ------------------------------------------------------
def _with_offset(prob: BundleProblem, c: float) -> BundleProblem:
    """The same window seen by a rig whose right camera's principal point sits c px right of the left's."""
    import dataclasses
    return dataclasses.replace(prob, obs_x_right=prob.obs_x_right + c)


@pytest.mark.parametrize("c_true", [0.0, 0.3, -0.25])
def test_measured_offset_finds_the_rigs_offset(c_true):
    prob, _T, _X, _bad = make_window(n_kf=6, seed=1)
    res = bundle_adjust(_with_offset(prob, c_true), CAM, BundleOptions(iterations=15, measure_right_cx=True))
    sigma = res.right_cx_measured_info ** -0.5
    assert 0.005 < sigma < 0.1, sigma
    assert abs(res.right_cx_measured_px - c_true) < max(3 * sigma, 0.03), (res.right_cx_measured_px, sigma)


def test_measured_offset_is_where_the_held_one_is_when_it_is_right():
    import dataclasses
    prob, _T, _X, _bad = make_window(n_kf=6, seed=2)
    cam = dataclasses.replace(CAM, right_cx_offset_px=0.3)
    res = bundle_adjust(_with_offset(prob, 0.3), cam, BundleOptions(iterations=15, measure_right_cx=True))
    assert abs(res.right_cx_measured_px - 0.3) < 3 * res.right_cx_measured_info ** -0.5
    # holding the right offset fits the window as well as an exact rig without one
    res0 = bundle_adjust(prob, CAM, BundleOptions(iterations=15))
    assert res.cost_final == pytest.approx(res0.cost_final, rel=0.05)


def test_a_held_offset_corrects_the_depths_and_an_ignored_one_does_not():
    import dataclasses
    prob, T_true, X_true, bad = make_window(n_kf=6, seed=3, outlier_frac=0.0)
    seen = _with_offset(prob, 0.4)
    held = bundle_adjust(seen, dataclasses.replace(CAM, right_cx_offset_px=0.4), BundleOptions(iterations=15))
    ignored = bundle_adjust(seen, CAM, BundleOptions(iterations=15))
    err = [_pose_err(r.T_world_cam, T_true)[0] for r in (held, ignored)]
    assert err[0] < 0.5 * err[1], err


def test_offset_is_not_measured_without_right_x_or_unless_asked():
    prob, _T, _X, _bad = make_window(n_kf=3, seed=4)
    assert np.isnan(bundle_adjust(prob, CAM).right_cx_measured_px)
    import dataclasses
    mono = dataclasses.replace(prob, obs_x_right=np.full(len(prob.obs_x_right), np.nan))
    res = bundle_adjust(mono, CAM, BundleOptions(measure_right_cx=True))
    assert np.isnan(res.right_cx_measured_px) and res.right_cx_measured_info == 0.0


def test_measuring_changes_nothing_else():
    prob, _T, _X, _bad = make_window(seed=5)
    a = bundle_adjust(prob, CAM, BundleOptions(iterations=8))
    b = bundle_adjust(prob, CAM, BundleOptions(iterations=8, measure_right_cx=True))
    assert np.array_equal(a.T_world_cam, b.T_world_cam) and np.array_equal(a.points_world, b.points_world)


def test_offset_camera_and_options_check_their_fields():
    with pytest.raises(InputError, match="StereoCamera.right_cx_offset_px"):
        StereoCamera(450.0, 450.0, 310.0, 94.0, 0.54, right_cx_offset_px=float("nan"))
    with pytest.raises(InputError, match="BundleOptions.measure_right_cx"):
        BundleOptions(measure_right_cx="yes")


def test_right_cx_estimate_applies_a_clear_offset_in_full():
    from fpc_ros.core.bundle import RightCxEstimate
    rng = np.random.default_rng(0)
    e = RightCxEstimate(prior_sigma_px=0.5, deadband_px=0.06, overlap=3)
    assert e.applied_px == 0.0 and e.sigma_px == 0.5
    applied = []
    for _ in range(12):
        e.add(0.14 + rng.normal(0, 0.05), 400.0)   # formal sigma 0.05 px, the scatter as large
        applied.append(e.applied_px)
    assert applied[0] == 0.0                      # one window: 2 sigma is over the estimate
    assert abs(e.mean_px - 0.14) < 0.04 and e.applied_px == e.mean_px
    # Birge: a scatter 4x the formal sigma widens the estimate's sigma
    f, g = RightCxEstimate(), RightCxEstimate()
    for k in range(12):
        f.add(0.1 + 0.05 * (-1) ** k, 400.0)
        g.add(0.1 + 0.2 * (-1) ** k, 400.0)
    assert g.sigma_px > 3 * f.sigma_px


def test_right_cx_estimate_holds_an_offset_within_the_dead_band_at_zero():
    from fpc_ros.core.bundle import RightCxEstimate
    rng = np.random.default_rng(1)
    e = RightCxEstimate(deadband_px=0.06)
    for _ in range(200):
        e.add(-0.045 + rng.normal(0, 0.03), 2000.0)
        assert e.applied_px == 0.0
    assert abs(e.mean_px + 0.045) < 0.01


def test_right_cx_estimate_hysteresis_and_bad_input():
    from fpc_ros.core.bundle import RightCxEstimate
    e = RightCxEstimate(deadband_px=0.06)
    for _ in range(10):
        e.add(0.1, 1e4)
    assert e.applied_px == pytest.approx(0.1, abs=1e-3)
    for _ in range(10):   # the mean falls to 0.05: under tau, over tau / 2: still applied
        e.add(0.0, 1e4)
    assert 0.03 < e.mean_px < 0.06 and e.applied_px == e.mean_px
    for _ in range(40):   # under tau / 2: off
        e.add(0.0, 1e4)
    assert e.applied_px == 0.0
    n = e.n
    e.add(float("nan"), 1.0)
    e.add(0.2, 0.0)
    assert e.n == n
    with pytest.raises(InputError, match="RightCxEstimate.deadband_px"):
        RightCxEstimate(deadband_px=-1.0)
    with pytest.raises(InputError, match="RightCxEstimate.prior_sigma_px"):
        RightCxEstimate(prior_sigma_px=0.0)


def test_odometry_measures_the_offset_at_keyframes_and_keeps_it_across_reset():
    res, _gt, vo = _box_run(True)
    measured = [r for r in res if "right_cx" in r.timings_ms]
    assert measured and all(r.is_keyframe and "bundle" in r.timings_ms for r in measured)
    n = vo.right_cx.n
    assert n == len(measured) and res[-1].right_cx_sigma_px < vo.cfg.bundle.right_cx_sigma_px
    assert res[-1].right_cx_estimate_px == vo.right_cx.mean_px
    vo.reset()
    assert vo.right_cx.n == n                     # the same rig: the estimate is kept
    vo.set_calibration(vo.calib)
    assert vo.right_cx.n == 0 and vo.right_cx_offset_px == 0.0   # another calibration: start again


def test_odometry_without_the_estimate_never_measures_it():
    import dataclasses

    from fpc_ros.core.config import OdometryConfig
    res, _gt, vo = _box_run(True, estimate_right_cx=False)
    assert any("bundle" in r.timings_ms for r in res)
    assert not any("right_cx" in r.timings_ms for r in res) and vo.right_cx.n == 0
    assert all(r.right_cx_offset_px == 0.0 for r in res)
    assert OdometryConfig().bundle.estimate_right_cx   # on by default
    # switched off at run time: nothing is applied any more
    res, _gt, vo = _box_run(True, n=8)
    vo.reconfigure(dataclasses.replace(vo.cfg, bundle=dataclasses.replace(vo.cfg.bundle, estimate_right_cx=False)))
    assert vo.right_cx_offset_px == 0.0


def test_an_applied_offset_never_births_a_landmark_behind_the_camera_or_outside_the_depth_gates():
    from fpc_ros.core.geometry import se3_inverse as inv

    def huge_offset(vo):   # a large offset, held: the box scene's disparities are 1-9 px, so many fall under 1 px
        vo.right_cx.applied_px = -2.0
        vo.right_cx.add = lambda *a: None
    res, _gt, vo = _box_run(True, prepare=huge_offset)
    assert all(r.right_cx_offset_px == -2.0 for r in res)   # (tracking may well suffer from it: not the point)
    lm, sc = vo.map, vo.cfg.stereo
    assert len(lm.ids) > 0
    checked = 0
    for k in lm.keyframe_ids:
        rows = np.nonzero(lm.birth_kf == k)[0]
        T = inv(lm.keyframe(k).T_world_rect)
        z = (lm.xyz_world[rows] @ T[:3, :3].T + T[:3, 3])[:, 2]
        assert np.all(z > 0), z.min()
        if k == lm.keyframe_ids[0]:   # not adjusted since birth when it is the window's held keyframe
            assert np.all((z >= sc.min_depth_m * 0.999) & (z <= sc.max_depth_m * 1.001))
        checked += len(rows)
    assert checked > 0
