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


def _numeric_jacobian(resid, n: int) -> np.ndarray:
    """Central-difference Jacobian (len(resid(0)), n) of resid at 0, steps of 1e-6."""
    cols = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1e-6
        cols.append((resid(e) - resid(-e)) / 2e-6)
    return np.stack(cols, axis=1)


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


# --- every refusal's full text ------------------------------------------------------------------------
def _text(fn):
    from fpc_ros.errors import InputError
    with pytest.raises(InputError) as e:
        fn()
    return str(e.value)


def test_camera_and_options_refusals_name_the_field_the_value_and_the_rule():
    from fpc_ros.core.bundle import RightCxEstimate
    base = dict(fx_px=500.0, fy_px=500.0, cx_px=320.0, cy_px=240.0, baseline_m=0.1, right_cx_offset_px=0.0)
    for name in base:
        for v in (float("nan"), "1"):
            assert _text(lambda: StereoCamera(**{**base, name: v})) == \
                f"StereoCamera.{name}: expected a finite number, got {v!r}"
    for name in ("fx_px", "fy_px", "baseline_m"):
        for v in (0.0, -1.0):
            assert _text(lambda: StereoCamera(**{**base, name: v})) == f"StereoCamera.{name}: must be > 0, got {v}"
    StereoCamera(**{**base, "cx_px": -5.0, "cy_px": 0.0, "right_cx_offset_px": -0.3})
    assert _text(lambda: StereoCamera.from_K(np.eye(4), 0.1)) == "StereoCamera.from_K: K_rect must be (3, 3), got (4, 4)"
    cam = StereoCamera.from_K([[510.0, 0, 300.0], [0, 490.0, 200.0], [0, 0, 1]], 0.2, 0.4)
    assert (cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px, cam.baseline_m, cam.right_cx_offset_px) == \
        (510.0, 490.0, 300.0, 200.0, 0.2, 0.4)
    assert StereoCamera.from_K(np.eye(3), 0.2).right_cx_offset_px == 0.0       # an exact rectification by default
    for v in (True, 1.5, -1):
        assert _text(lambda: BundleOptions(iterations=v)) == f"BundleOptions.iterations: expected an integer >= 0, got {v!r}"
    BundleOptions(iterations=0), BundleOptions(iterations=np.int64(3))
    assert _text(lambda: BundleOptions(measure_right_cx=1)) == "BundleOptions.measure_right_cx: expected a bool, got 1"
    assert _text(lambda: BundleOptions(loss="l2")) == "BundleOptions.loss: expected one of ('huber', 'cauchy'), got 'l2'"
    for name in ("robust_scale_px", "min_depth_m", "initial_damping", "relative_tolerance"):
        for v in (0.0, -1.0, float("inf"), "1"):
            assert _text(lambda: BundleOptions(**{name: v})) == \
                f"BundleOptions.{name}: expected a finite number > 0, got {v!r}"
    for name, v in (("prior_sigma_px", 0.0), ("prior_sigma_px", True), ("deadband_px", -0.1),
                    ("overlap", float("nan")), ("overlap", 0), ("deadband_px", "0")):
        rule = ">= 0" if name == "deadband_px" else "> 0"
        assert _text(lambda: RightCxEstimate(**{name: v})) == f"RightCxEstimate.{name}: expected a finite number {rule}, got {v!r}"
    RightCxEstimate(deadband_px=0.0)
    for args, what in (((None, CAM), "problem must be a BundleProblem, got NoneType"),
                       ((BundleProblem(*_window(n_poses=1, n_pts=3)), "cam"), "camera must be a StereoCamera, got str"),
                       ((BundleProblem(*_window(n_poses=1, n_pts=3)), CAM, {}), "options must be BundleOptions, got dict")):
        assert _text(lambda: bundle_adjust(*args)) == f"bundle_adjust: {what}"


def test_problem_refusals_name_the_field_the_value_and_the_rule():
    T, pts, ip, ix, xy, xr = _window(n_poses=2, n_pts=3)
    ok = dict(T_world_cam=T, points_world=pts, obs_pose=ip, obs_point=ix, obs_xy=xy, obs_x_right=xr)
    bad = lambda **kw: _text(lambda: BundleProblem(**{**ok, **kw}))
    for shape in ((0, 4, 4), (2, 3, 4), (4, 4)):
        assert bad(T_world_cam=np.zeros(shape)) == f"BundleProblem.T_world_cam: expected (K >= 1, 4, 4), got {shape}"
    assert bad(points_world=np.zeros((3, 2))) == "BundleProblem.points_world: expected (P, 3), got (3, 2)"
    m = len(ip)
    assert bad(obs_xy=xy[:-1]) == (f"BundleProblem: obs_pose ({m},), obs_point ({m},), obs_xy ({m - 1}, 2) and obs_x_right "
                                   f"({m},) must describe the same M observations ((M,), (M,), (M, 2), (M,))")
    for kw in (dict(obs_point=ix[:-1]), dict(obs_x_right=xr[:-1]), dict(obs_xy=xy.ravel())):
        assert bad(**kw).startswith("BundleProblem: obs_pose ")
    assert bad(obs_pose=ip.astype(float)) == "BundleProblem.obs_pose: expected integers, got dtype float64"
    assert bad(obs_point=ix.astype(float)) == "BundleProblem.obs_point: expected integers, got dtype float64"
    for name, n, lo, hi in (("obs_pose", 2, 0, 2), ("obs_pose", 2, -1, 1), ("obs_point", 3, 0, 3), ("obs_point", 3, -1, 2)):
        idx = (ip if name == "obs_pose" else ix).copy()
        idx[0], idx[1] = lo, hi
        idx = np.clip(idx, lo, hi)
        assert bad(**{name: idx}) == f"BundleProblem.{name}: indices must lie in [0, {n}), got [{lo}, {hi}]"
    for name, a in (("T_world_cam", T), ("points_world", pts), ("obs_xy", xy)):
        a = a.copy()
        a.reshape(-1)[0] = np.nan
        assert bad(**{name: a}) == f"BundleProblem.{name}: holds NaN or inf"
    assert bad(obs_x_right=np.where(np.arange(m) == 0, np.inf, xr)) == \
        "BundleProblem.obs_x_right: holds inf (NaN marks a missing right match)"
    rigid = "BundleProblem.T_world_cam: every pose must be a rigid transform (orthonormal R, last row 0 0 0 1)"
    T2 = T.copy()
    T2[1, 3, 0] = 0.5
    assert bad(T_world_cam=T2) == rigid
    T2 = T.copy()
    T2[1, :3, :3] *= 1.01
    assert bad(T_world_cam=T2) == rigid
    for v in (True, 1.0, 0, 3):
        assert bad(n_fixed=v) == f"BundleProblem.n_fixed: expected an integer in [1, 2], got {v!r}"
    assert BundleProblem(**ok, n_fixed=np.int64(2)).n_fixed == 2


def test_an_empty_window_is_accepted_and_comes_back_as_it_was():
    T = _window(n_poses=2, n_pts=1)[0]
    pb = BundleProblem(T, [], np.zeros(0, np.int64), np.zeros(0, np.int64), [], [])
    assert pb.points_world.shape == (0, 3) and pb.obs_xy.shape == (0, 2)
    res = bundle_adjust(pb, CAM)
    assert np.array_equal(res.T_world_cam, T) and res.iterations == 0 and res.converged and res.cost_final == 0.0


def test_a_point_with_one_valid_stereo_observation_is_free():
    """Seen in stereo by the first keyframe and again by a second one it lies behind (left out): the one valid
    stereo observation still fixes it, and it moves to where that observation puts it."""
    T = np.stack([np.eye(4), make_T(np.eye(3), [0.0, 0.0, 10.0])])    # the second keyframe 10 m ahead
    X = np.array([[0.4, -0.2, 5.0]])
    u, v = CAM.fx_px * 0.4 / 5 + CAM.cx_px, CAM.fy_px * -0.2 / 5 + CAM.cy_px
    xy = np.array([[u, v], [300.0, 200.0]])
    xr = np.array([u - CAM.fx_px * CAM.baseline_m / 5, np.nan])
    pb = BundleProblem(T, X + [0.05, 0.05, 0.4], np.array([0, 1]), np.array([0, 0]), xy, xr, n_fixed=2)
    res = bundle_adjust(pb, CAM, BundleOptions(iterations=20))
    assert res.weights[1] == 0.0 and res.n_free_points == 1
    assert np.allclose(res.points_world, X, atol=1e-6)


def test_the_solver_stops_once_a_step_gains_less_than_the_tolerance():
    """Noisy observations (a minimum above zero): a few accepted steps, then one that gains under 1e-6 of the
    cost ends the search, converged; far fewer than the 13 refusals that end it at an exact minimum."""
    T, pts, ip, ix, xy, xr = _window(seed=6)
    rng = np.random.default_rng(7)
    xy = xy + rng.normal(0, 0.3, xy.shape)
    xr = xr + rng.normal(0, 0.3, xr.shape)
    pb = BundleProblem(T, pts + rng.normal(0, 0.02, pts.shape), ip, ix, xy, xr)
    res = bundle_adjust(pb, CAM, BundleOptions(iterations=100))
    assert res.converged and res.iterations <= 8, res.iterations
    more = bundle_adjust(pb, CAM, BundleOptions(iterations=100, relative_tolerance=1e-12))
    assert more.iterations > res.iterations and more.cost_final <= res.cost_final
    assert res.cost_final == pytest.approx(more.cost_final, rel=1e-5)


@pytest.mark.parametrize("loss, k", [("cauchy", 2.0), ("cauchy", 0.5), ("huber", 2.0), ("huber", 0.5)])
def test_robust_costs_at_known_residuals(loss, k):
    """One held keyframe, points whose observations are off by known pixels in x: the cost is the loss's sum."""
    X = np.array([[0.0, 0.0, 5.0], [1.0, 0.5, 8.0], [-1.0, 0.2, 6.0]])
    off = np.array([0.3, 1.5, 4.0])
    u = CAM.fx_px * X[:, 0] / X[:, 2] + CAM.cx_px
    v = CAM.fy_px * X[:, 1] / X[:, 2] + CAM.cy_px
    pb = BundleProblem(np.eye(4)[None], X, np.zeros(3, np.int64), np.arange(3), np.c_[u + off, v], np.full(3, np.nan))
    res = bundle_adjust(pb, CAM, BundleOptions(iterations=0, loss=loss, robust_scale_px=k))
    s = off
    rho = 0.5 * k * k * np.log1p((s / k) ** 2) if loss == "cauchy" else np.where(s <= k, 0.5 * s * s, k * (s - k / 2))
    assert res.cost_initial == pytest.approx(rho.sum(), rel=1e-12)
    assert np.allclose(res.residual_px, s, atol=1e-9)
    w = 1 / (1 + (s / k) ** 2) if loss == "cauchy" else np.minimum(1.0, k / s)
    assert np.allclose(res.weights, w, rtol=1e-12)


def test_the_birge_ratio_scales_three_measurements_that_scatter_too_much():
    from fpc_ros.core.bundle import RightCxEstimate
    e = RightCxEstimate(prior_sigma_px=0.5, deadband_px=0.0, overlap=3)
    x, w = np.array([0.0, 1.0, 2.0]), 100.0
    for xi in x:
        e.add(float(xi), w)
    m = x.mean()
    birge = max(1.0, w * np.sum((x - m) ** 2) / (len(x) - 1))      # 100
    info = 3 * w / (birge * 3) + 0.5 ** -2
    assert e.sigma_px == pytest.approx(np.sqrt(1 / info), rel=1e-12)
    assert e.mean_px == pytest.approx((3 * w / (birge * 3)) * m / info, rel=1e-12)


# --- the offset's measurement against a numeric Jacobian of the window's residuals -------------------------
def _exp_left(T_cw, d):
    """Exp(d) T_cw, d = (translation, rotation vector): any parametrisation of a pose gives the offset the
    same marginal information, this one is independent of the solver's."""
    import cv2
    out = T_cw.copy()
    R = cv2.Rodrigues(np.asarray(d[3:], np.float64))[0]
    out[:3, :3] = R @ T_cw[:3, :3]
    out[:3, 3] = R @ T_cw[:3, 3] + d[:3]
    return out


def _offset_reference(res, T_cw0, ip, ix, xy, xr, n_fixed):
    """(offset step, information) of the window at the solver's solution: numeric Jacobian J of every residual
    (left x, y, right x where measured) on (free poses, points, offset), H = J^T J, the step's offset part
    -(H^-1 J^T r)_c and its information 1 / (H^-1)_cc over the residual variance sum r^2 / (dims - unknowns)."""
    from fpc_ros.core.geometry import se3_inverse
    K, P = len(T_cw0), len(res.points_world)
    nf = K - n_fixed
    T_cw = se3_inverse(res.T_world_cam)

    def resid(theta):
        poses = [T_cw[k] if k < n_fixed else _exp_left(T_cw[k], theta[6 * (k - n_fixed):6 * (k - n_fixed) + 6])
                 for k in range(K)]
        X = res.points_world + theta[6 * nf:6 * nf + 3 * P].reshape(P, 3)
        c = CAM.right_cx_offset_px + theta[-1]
        out = []
        for m in range(len(ip)):
            Xc = poses[ip[m]][:3, :3] @ X[ix[m]] + poses[ip[m]][:3, 3]
            u = CAM.fx_px * Xc[0] / Xc[2] + CAM.cx_px
            v = CAM.fy_px * Xc[1] / Xc[2] + CAM.cy_px
            out += [u - xy[m, 0], v - xy[m, 1]]
            if not np.isnan(xr[m]):
                out.append(u - CAM.fx_px * CAM.baseline_m / Xc[2] + c - xr[m])
        return np.array(out)

    n = 6 * nf + 3 * P + 1
    r0, J = resid(np.zeros(n)), _numeric_jacobian(resid, n)
    Hinv = np.linalg.inv(J.T @ J)
    var = float(r0 @ r0) / (len(r0) - n)
    return float(-(Hinv @ (J.T @ r0))[-1]), 1.0 / Hinv[-1, -1] / var


@pytest.mark.parametrize("n_fixed", [3, 1])
def test_the_measured_offset_is_the_gauss_newton_step_of_the_whole_window(n_fixed):
    """Three keyframes along the view (the offset observable), noisy pixels, every point in stereo in each: the
    measured offset and its information are the offset part of one Gauss-Newton step of the window with the
    offset an unknown (points and free poses eliminated), the information scaled by the residual variance over
    the degrees of freedom left. Also with every pose held (no pose in the reduced system but the offset)."""
    rng = np.random.default_rng(21)
    n_pts = 10
    T = np.stack([make_T(np.eye(3), [0.05 * k, 0.0, 0.6 * k]) for k in range(3)])
    pts = np.c_[rng.uniform(-2, 2, n_pts), rng.uniform(-1.5, 1.5, n_pts), rng.uniform(4, 9, n_pts)]
    ip, ix, xy, xr = [], [], [], []
    for k in range(3):
        for j, X in enumerate(pts - T[k][:3, 3]):
            u, v = CAM.fx_px * X[0] / X[2] + CAM.cx_px, CAM.fy_px * X[1] / X[2] + CAM.cy_px
            ip.append(k), ix.append(j), xy.append((u, v)), xr.append(u - CAM.fx_px * CAM.baseline_m / X[2] + 0.2)
    ip, ix = np.array(ip), np.array(ix)
    xy = np.array(xy) + rng.normal(0, 0.2, (len(ip), 2))
    xr = np.array(xr) + rng.normal(0, 0.2, len(ip))
    pb = BundleProblem(T, pts, ip, ix, xy, xr, n_fixed=n_fixed)
    # a loss scale far above every residual: all weights 1, the plain least-squares problem
    res = bundle_adjust(pb, CAM, BundleOptions(iterations=30, robust_scale_px=100.0, measure_right_cx=True,
                                               relative_tolerance=1e-14))
    assert np.all(res.weights == 1.0) and res.n_free_poses == 3 - n_fixed and res.n_free_points == n_pts
    from fpc_ros.core.geometry import se3_inverse
    step, info = _offset_reference(res, se3_inverse(T), ip, ix, xy, xr, n_fixed)
    assert abs(step) > 0.02                                   # the data want some of the 0.2 px put in
    assert res.right_cx_measured_px == pytest.approx(CAM.right_cx_offset_px + step, rel=1e-4)
    assert res.right_cx_measured_info == pytest.approx(info, rel=1e-4)


def test_an_offset_without_finite_information_is_not_measured():
    """One observation a wild 1e306 px off: its residual's norm overflows, and so does the residual variance; the
    offset is then not measured (NaN, information 0), never an offset with an information that is no number."""
    T, pts, ip, ix, xy, xr = _window(seed=8)
    xy = xy.copy()
    xy[0, 0] = 1e306
    with np.errstate(over="ignore", invalid="ignore"):
        res = bundle_adjust(BundleProblem(T, pts, ip, ix, xy, xr), CAM,
                            BundleOptions(iterations=2, measure_right_cx=True))
    assert np.isnan(res.right_cx_measured_px) and res.right_cx_measured_info == 0.0


@pytest.mark.parametrize("noise", [1.0, 10.0])
def test_the_measured_offset_of_a_window_with_one_degree_of_freedom_left(noise):
    """Two held keyframes 0.8 m apart along the view, one point in stereo in the first and without a right match
    in the second: five residuals, four unknowns (the point and the offset), so the variance is the residual sum
    over one degree of freedom, as the numeric-Jacobian reference has it. Pixels 10x noisier: an information
    under 1 / px^2 (a sigma over 1 px), still a measurement."""
    T = np.stack([np.eye(4), make_T(np.eye(3), [0.0, 0.0, 0.8])])
    X = np.array([1.5, -0.8, 5.0])
    xy, xr = [], []
    for k in range(2):
        Xc = X - T[k][:3, 3]
        u, v = CAM.fx_px * Xc[0] / Xc[2] + CAM.cx_px, CAM.fy_px * Xc[1] / Xc[2] + CAM.cy_px
        xy.append((u, v)), xr.append(u - CAM.fx_px * CAM.baseline_m / Xc[2] + 0.3 if k == 0 else np.nan)
    xy = np.array(xy) + noise * np.array([[0.4, -0.3], [-0.5, 0.2]])
    ip, ix, xr = np.array([0, 1]), np.array([0, 0]), np.array(xr)
    res = bundle_adjust(BundleProblem(T, X[None] + 0.02, ip, ix, xy, xr, n_fixed=2), CAM,
                        BundleOptions(iterations=30, robust_scale_px=100.0, measure_right_cx=True,
                                      relative_tolerance=1e-14))
    assert res.n_free_poses == 0 and res.n_free_points == 1 and res.cost_final > 1e-4
    from fpc_ros.core.geometry import se3_inverse
    step, info = _offset_reference(res, se3_inverse(T), ip, ix, xy, xr, 2)
    assert res.right_cx_measured_px == pytest.approx(CAM.right_cx_offset_px + step, rel=1e-4)
    assert res.right_cx_measured_info == pytest.approx(info, rel=1e-4)
    assert (res.right_cx_measured_info < 1.0) == (noise > 1.0)


@pytest.mark.parametrize("phi", [(4e-13, -2e-13, 3e-13), (1e-3, -2e-3, 0.5e-3), (0.3, 0.1, -0.2)])
def test_a_pose_update_turns_the_pose_by_its_rotation_vector(phi):
    """Exp(d) T for a rotation vector under the 1e-12 rad the closed form is skipped at, and above it: against
    OpenCV's Rodrigues (I + [phi]x to first order), the translation R t + rho."""
    import cv2

    from fpc_ros.core.bundle import _exp_update
    T = make_T(cv2.Rodrigues(np.array([0.2, -0.1, 0.4]))[0], [1.0, -2.0, 3.0])
    d = np.r_[[0.01, 0.02, -0.03], phi]
    R = cv2.Rodrigues(np.array(phi, np.float64))[0]
    got = _exp_update(T[None], d[None])[0]
    np.testing.assert_allclose(got[:3, :3], R @ T[:3, :3], rtol=0, atol=1e-15)
    np.testing.assert_allclose(got[:3, 3], R @ T[:3, 3] + d[:3], rtol=0, atol=1e-14)


def test_one_step_is_the_marquardt_damped_gauss_newton_step_of_the_whole_window():
    """iterations=1 from a perturbed start, damping 0.5: the poses and points move by
    -(H + 0.5 diag(H))^-1 J^T r, H = J^T J over every free pose and point (numeric Jacobian, the poses perturbed
    as Exp(d) T_cam_world), which the Schur elimination solves exactly."""
    from fpc_ros.core.geometry import se3_inverse
    T, pts, ip, ix, xy, xr = _window(n_poses=3, n_pts=8, seed=11)
    rng = np.random.default_rng(12)
    T0 = T.copy()
    T0[1] = make_T(np.eye(3), [0.32, 0.01, -0.02])
    T0[2] = make_T(np.eye(3), [0.58, -0.02, 0.03])
    X0 = pts + rng.normal(0, 0.05, pts.shape)
    res = bundle_adjust(BundleProblem(T0, X0, ip, ix, xy, xr), CAM,
                        BundleOptions(iterations=1, robust_scale_px=1e4, initial_damping=0.5))
    assert res.iterations == 1 and res.cost_final < res.cost_initial
    T_cw = se3_inverse(T0)
    K, P = len(T0), len(pts)

    def resid(theta):
        poses = [T_cw[0]] + [_exp_left(T_cw[k], theta[6 * (k - 1):6 * k]) for k in range(1, K)]
        X = X0 + theta[6 * (K - 1):].reshape(P, 3)
        out = []
        for m in range(len(ip)):
            Xc = poses[ip[m]][:3, :3] @ X[ix[m]] + poses[ip[m]][:3, 3]
            u = CAM.fx_px * Xc[0] / Xc[2] + CAM.cx_px
            out += [u - xy[m, 0], CAM.fy_px * Xc[1] / Xc[2] + CAM.cy_px - xy[m, 1],
                    u - CAM.fx_px * CAM.baseline_m / Xc[2] - xr[m]]
        return np.array(out)
    n = 6 * (K - 1) + 3 * P
    r0, J = resid(np.zeros(n)), _numeric_jacobian(resid, n)
    H = J.T @ J
    step = -np.linalg.solve(H + 0.5 * np.diag(np.diag(H)), J.T @ r0)
    np.testing.assert_allclose(res.points_world, X0 + step[6 * (K - 1):].reshape(P, 3), rtol=0, atol=1e-6)
    for k in range(1, K):
        want = se3_inverse(_exp_left(T_cw[k], step[6 * (k - 1):6 * k]))
        np.testing.assert_allclose(res.T_world_cam[k], want, rtol=0, atol=1e-7)


def test_a_single_stereo_observation_at_exactly_the_minimum_depth_is_left_out():
    """Depth exactly min_depth_m (0.05 m): left out (weight 0) like every observation at that depth, so the point
    stays where it was instead of being re-triangulated from its observation (which says 0.06 m)."""
    X = np.array([[0.01, 0.0, 0.05]])
    z_obs = 0.06
    u, v = CAM.fx_px * 0.01 / z_obs + CAM.cx_px, CAM.cy_px
    pb = BundleProblem(np.eye(4)[None], X, np.array([0]), np.array([0]), np.array([[u, v]]),
                       np.array([u - CAM.fx_px * CAM.baseline_m / z_obs]))
    res = bundle_adjust(pb, CAM, BundleOptions(iterations=5))
    assert res.weights[0] == 0.0 and np.array_equal(res.points_world, X)


def test_the_time_taken_is_reported_in_milliseconds(monkeypatch):
    """A clock that reads 10 s at the start and 10.25 s at the end: 250 ms (no timing, a stand-in clock)."""
    import time
    reads = iter([10.0, 10.25])
    monkeypatch.setattr(time, "perf_counter", lambda: next(reads))
    res = bundle_adjust(BundleProblem(*_window(n_poses=2, n_pts=4)), CAM, BundleOptions(iterations=1))
    assert res.timings_ms == {"bundle": pytest.approx(250.0, rel=1e-12)}


def test_integer_and_float32_poses_are_read_as_float64():
    """Integer poses (an identity and a whole-metre step) and a float32-rounded rotation (orthonormal to ~1e-7,
    inside the 1e-6 the check allows): stored as float64, and the adjusted pose is not truncated to integers."""
    import cv2
    T, pts, ip, ix, xy, xr = _window(n_poses=2, n_pts=10, seed=13)
    Ti = np.stack([np.eye(4, dtype=np.int64), np.eye(4, dtype=np.int64)])
    Ti[1, 0, 3] = 1                                       # 1 m, the truth is 0.3 m
    pb = BundleProblem(Ti, pts, ip, ix, xy, xr)
    assert pb.T_world_cam.dtype == np.float64 and pb.T_world_cam[1, 0, 3] == 1.0
    res = bundle_adjust(pb, CAM, BundleOptions(iterations=20))
    assert res.T_world_cam.dtype == np.float64 and res.T_world_cam[1, 0, 3] == pytest.approx(0.3, abs=1e-6)
    R32 = cv2.Rodrigues(np.array([0.3, -0.2, 0.5]))[0].astype(np.float32)
    assert np.abs(R32.astype(np.float64) @ R32.T.astype(np.float64) - np.eye(3)).max() > 1e-8
    T32 = np.stack([np.eye(4), make_T(R32.astype(np.float64), [0.3, 0.0, 0.0])]).astype(np.float32)
    assert BundleProblem(T32, pts, ip, ix, xy, xr).T_world_cam.dtype == np.float64
