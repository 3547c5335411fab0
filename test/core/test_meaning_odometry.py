"""What StereoOdometry's pieces mean, called one at a time on small generated state: a motion that is a
screw (its powers known exactly), NCC samples whose mean and median disagree, gates at and around their
bounds in their units, a stamp that repeats and one that goes back, images wider than high, an inlier
count on the keyframe bound, candidate poses that explain each other or not."""
import dataclasses
import types

import cv2
import numpy as np
import pytest

from fpc_ros.core import odometry
from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.frontends import DescriptorFrontend, Features, HeatmapFrontend, make_frontend
from fpc_ros.core.geometry import make_T, se3_inverse
from fpc_ros.core.heatmap import ClassicalHeatmap
from fpc_ros.core.landmarks import LandmarkMap
from fpc_ros.core.odometry import (MIN_PATCH_NCC, NCC_SAMPLE, StereoOdometry, _check_calibration, _frontend_for,
                                   _median_ncc, _ncc_rows, _scale_motion, _Track)
from fpc_ros.core.relocalise import candidate_poses
from fpc_ros.core.tracking import project
from fpc_ros.errors import CalibrationError, InputError

W, H, FX, FY, CX, CY, B = 200, 120, 180.0, 150.0, 90.0, 70.0, 0.1


def _rot(axis, deg):
    return cv2.Rodrigues(np.asarray(axis, np.float64) / np.linalg.norm(axis) * np.radians(deg))[0]


def _screw(deg=6.0, along=0.3):
    """A rotation about an axis and a translation along it: delta^s is the rotation s deg and s along."""
    a = np.array([0.3, 1.0, -0.2]) / np.linalg.norm([0.3, 1.0, -0.2])
    return make_T(_rot(a, deg), along * a)


def _cfg(**sections):
    cfg = OdometryConfig(frontend="classical")
    return dataclasses.replace(cfg, **{k: dataclasses.replace(getattr(cfg, k), **v) for k, v in sections.items()})


def _odo(cfg=None):
    cfg = cfg or _cfg()
    calib = StereoCalibration.rectified(W, H, FX, FY, CX, CY, B)
    return StereoOdometry(calib, cfg, frontend=HeatmapFrontend(ClassicalHeatmap("shi"), cfg.keypoints))


# --- module helpers ------------------------------------------------------------------------------------------
def test_scale_motion_scales_a_screw_along_itself():
    d = _screw()
    assert _scale_motion(d, 1.0) is d
    np.testing.assert_allclose(_scale_motion(d, 2.0), d @ d, atol=1e-12)
    np.testing.assert_allclose(_scale_motion(d, 3.0), d @ d @ d, atol=1e-12)
    half = _scale_motion(d, 0.5)
    np.testing.assert_allclose(half @ half, d, atol=1e-12)
    np.testing.assert_allclose(_scale_motion(d, 0.0), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(_scale_motion(d, -1.0), se3_inverse(d), atol=1e-12)


def test_median_ncc_judges_the_median_of_the_finite_values():
    ok, med = _median_ncc(np.array([0.6, np.nan, 0.6, -1.0, 0.7, np.inf * 0]))
    assert ok and med == pytest.approx(0.6)                      # the mean (0.225) would fail
    ok, med = _median_ncc(np.array([0.45, 0.9, 0.95, 0.1, 0.2]))  # the mean (0.52) would pass
    assert not ok and med == pytest.approx(0.45)
    assert _median_ncc(np.array([MIN_PATCH_NCC, MIN_PATCH_NCC])) == (True, MIN_PATCH_NCC)
    ok, med = _median_ncc(np.array([np.nan, np.nan]))
    assert not ok and np.isnan(med)
    ok, med = _median_ncc(np.zeros(0))
    assert not ok and np.isnan(med)


def test_ncc_rows_spread_over_all_rows_first_and_last_included():
    rows = np.arange(100, 400, 3)
    out = _ncc_rows(rows)
    assert len(out) == NCC_SAMPLE and out[0] == rows[0] and out[-1] == rows[-1]
    assert (np.diff(out) > 0).all()
    gaps = np.diff(np.searchsorted(rows, out))
    assert gaps.max() - gaps.min() <= 1                         # evenly spread
    few = np.array([5, 9, 2])
    assert _ncc_rows(few).tolist() == [5, 9, 2]


def test_check_calibration_refuses_what_is_not_a_stereo_calibration():
    with pytest.raises(CalibrationError, match="expected a StereoCalibration, got dict"):
        _check_calibration({})
    _check_calibration(StereoCalibration.rectified(W, H, FX, FY, CX, CY, B))


def test_frontend_for_keeps_rewraps_or_rebuilds():
    old = _cfg()
    fe = HeatmapFrontend(ClassicalHeatmap("shi"), old.keypoints)
    assert _frontend_for(fe, old, old) is fe
    kp = dataclasses.replace(old.keypoints, top_k=old.keypoints.top_k + 7)
    new = dataclasses.replace(old, keypoints=kp)
    re = _frontend_for(fe, old, new)
    assert isinstance(re, HeatmapFrontend) and re.model is fe.model and re.cfg == kp
    orb = dataclasses.replace(old, frontend="orb")
    built = _frontend_for(fe, old, orb)
    assert isinstance(built, DescriptorFrontend) and built.name == "orb"
    d = make_frontend(orb)
    d2 = _frontend_for(d, orb, dataclasses.replace(orb, keypoints=kp))
    assert isinstance(d2, DescriptorFrontend) and d2.cfg == kp and d2 is not d


# --- gates and state ---------------------------------------------------------------------------------------------
def test_plausible_gates_speed_in_m_per_s_and_turn_rate_in_deg_per_s():
    odo = _odo(_cfg(pose=dict(max_speed_mps=10.0, max_angular_deg_s=90.0)))
    T0 = make_T(_rot([1.0, 0.5, 0.2], 35.0), np.array([2.0, -1.0, 4.0]))
    odo._T_world_rect = T0
    dt = 100_000_000                                             # 0.1 s

    def moved(m, deg):
        return T0 @ make_T(_rot([0.2, 1.0, 0.1], deg) if deg else np.eye(3), np.array([0.0, 0.6, 0.8]) * m)

    assert odo._plausible(moved(0.9, 0.0), dt) == ""
    assert "9.0 m/s" not in odo._plausible(moved(1.1, 0.0), dt)
    assert "pose.max_speed_mps" in odo._plausible(moved(1.1, 0.0), dt)
    assert odo._plausible(moved(0.0, 8.5), dt) == ""
    assert "pose.max_angular_deg_s" in odo._plausible(moved(0.0, 9.5), dt)
    # the interval is in nanoseconds; none (or 0) counts as 1 ms
    assert odo._plausible(moved(0.9, 0.0), 50_000_000) != ""
    assert odo._plausible(moved(0.009, 0.0), None) == "" and odo._plausible(moved(0.011, 0.0), None) != ""
    assert odo._plausible(moved(0.011, 0.0), 0) != ""


def test_predict_extrapolates_the_last_motion_over_the_new_interval():
    odo = _odo()
    T0 = make_T(_rot([1.0, 0.5, 0.2], 35.0), np.array([2.0, -1.0, 4.0]))
    odo._T_world_rect = T0
    assert odo._predict(50_000_000) is T0                        # no motion known: hold
    d = _screw()
    odo._delta, odo._dt_prev_ns = d, 50_000_000
    np.testing.assert_allclose(odo._predict(100_000_000), T0 @ d @ d, atol=1e-12)
    np.testing.assert_allclose(odo._predict(50_000_000), T0 @ d, atol=1e-12)
    np.testing.assert_allclose(odo._predict(None), T0 @ d, atol=1e-12)
    odo._dt_prev_ns = None
    np.testing.assert_allclose(odo._predict(100_000_000), T0 @ d, atol=1e-12)


def test_reset_on_stamp_only_when_the_stamp_does_not_advance():
    odo = _odo()
    kf = odo.map.add_keyframe(np.eye(4))
    odo.map.add(kf, np.array([[0.0, 0.0, 5.0]]), np.array([[10.0, 20.0]]), np.array([0.1]))
    odo._delta, odo._dt_prev_ns, odo._last_stamp = _screw(), 5, 1000
    assert odo._reset_on_stamp(1001) == "" and len(odo.map) == 1 and odo._delta is not None
    prefix = odo._reset_on_stamp(1000)
    assert "did not advance: 1000 ns after 1000 ns" in prefix and "reset" in prefix
    assert len(odo.map) == 0 and odo._delta is None and odo._dt_prev_ns is None and odo._last_stamp is None
    odo._last_stamp = 2000
    odo.map.add(odo.map.add_keyframe(np.eye(4)), np.array([[0.0, 0.0, 5.0]]), np.array([[1.0, 2.0]]),
                np.array([0.1]))
    assert "went backwards: 1999 ns after 2000 ns" in odo._reset_on_stamp(1999) and len(odo.map) == 0
    odo._last_stamp = None
    assert odo._reset_on_stamp(-5) == ""


def test_check_input_names_the_size_as_width_x_height():
    odo = _odo()
    img = np.zeros((H, W), np.uint8)
    s, left, right = odo._check_input(np.int64(7), img, img)
    assert s == 7 and type(s) is int
    with pytest.raises(InputError, match=f"left image: is {H}x{W}, the calibration says {W}x{H}"):
        odo._check_input(7, img.T.copy(), img)
    with pytest.raises(InputError, match=f"right image: is {W}x{H + 1}, the calibration says {W}x{H}"):
        odo._check_input(7, img, np.zeros((H + 1, W), np.uint8))
    with pytest.raises(InputError, match=f"left image: is {W + 1}x{H}, the calibration says {W}x{H}"):
        odo._check_input(7, np.zeros((H, W + 1), np.uint8), img)
    with pytest.raises(InputError, match="stamp_ns: expected an integer"):
        odo._check_input("soon", img, img)


def test_keyframe_decision_on_the_fraction_of_the_first_tracked_frames_inliers():
    odo = _odo(_cfg(tracking=dict(keyframe_fraction=0.5, keyframe_min_inliers=20), bundle=dict(enabled=False)))
    made = []
    odo._new_keyframe = lambda f, kp, ids, xy: made.append((kp.tolist(), ids.tolist(), xy.tolist())) or 0
    trk = _Track(np.eye(4), np.arange(4), np.array([7, 8, 9, 10]), np.array([True, False, True, True]),
                 np.arange(8.0).reshape(4, 2))

    def frame(n):
        return types.SimpleNamespace(n_inliers=n)

    assert odo._keyframe_decision(frame(100), trk, np.array([1, 2, 3])) is False and odo._kf_ref == 100
    assert odo._keyframe_decision(frame(50), trk, np.array([1, 2, 3])) is False   # on the bound: not yet
    assert made == [] and odo._kf_ref == 100                                      # the reference stays
    assert odo._keyframe_decision(frame(49), trk, np.array([1, 2, 3])) is True
    assert made == [([7, 9, 10], [1, 2, 3], [[0.0, 1.0], [4.0, 5.0], [6.0, 7.0]])]
    odo._kf_ref = 30                                                              # 0.5 x 30 < 20: the floor
    assert odo._keyframe_decision(frame(20), trk, np.array([1])) is False
    assert odo._keyframe_decision(frame(19), trk, np.array([1])) is True


def test_update_map_observes_the_inliers_only_and_prunes_the_long_missed():
    odo = _odo(_cfg(tracking=dict(max_missed_frames=1)))
    kf = odo.map.add_keyframe(np.eye(4))
    odo.map.add(kf, np.c_[np.arange(4.0), np.zeros(4), np.full(4, 5.0)], np.c_[np.arange(4.0), np.ones(4)],
                np.full(4, 0.1))
    f = types.SimpleNamespace(feats=Features(np.zeros((6, 2), np.float32), np.zeros(6, np.float32)))
    trk = _Track(np.eye(4), np.array([3, 1, 0]), np.array([5, 4, 2]), np.array([True, False, True]),
                 np.array([[30.0, 31.0], [10.0, 11.0], [0.5, 1.5]]))
    seen = odo._update_map(f, trk)
    assert seen.tolist() == [3, 0] and odo.map.missed.tolist() == [0, 1, 1, 0]
    np.testing.assert_allclose(odo.map.last_xy[[3, 0]], [[30.0, 31.0], [0.5, 1.5]])
    np.testing.assert_allclose(odo.map.last_xy[1], [1.0, 1.0])
    trk2 = _Track(np.eye(4), np.array([0]), np.array([0]), np.array([True]), np.array([[9.0, 9.0]]))
    assert odo._update_map(f, trk2).tolist() == [0]
    assert odo.map.ids.tolist() == [0, 3]                      # missed twice > max_missed_frames 1: gone


def _map_scene(odo, n=40, seed=0):
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-2, 2, n), rng.uniform(-1, 1, n), rng.uniform(4, 9, n)]
    kf = odo.map.add_keyframe(np.eye(4))
    odo.map.add(kf, X, np.zeros((n, 2)), np.full(n, 0.1))
    return X


def test_explained_is_the_fraction_of_inliers_within_tol_of_their_measurement():
    odo = _odo()
    X = _map_scene(odo)
    T = se3_inverse(make_T(_rot([0.1, 1.0, 0.0], 5.0), np.array([0.2, 0.0, 0.3])))   # T_cam_world
    uv, _z = project(X, T, odo.K)
    xy = uv.copy()
    xy[:10, 0] += 3.0                                       # 10 measured 3 px off
    xy[10:14, 1] -= 1.9                                     # 4 measured 1.9 px off
    li = np.arange(40)
    inl = np.ones(40, bool)
    inl[30:] = False                                        # the last 10 are not inliers: not counted
    xy[30:] += 50.0
    trk = _Track(T, li, li, inl, xy)
    assert odo._explained(T, [trk], 2.0) == pytest.approx(20 / 30)
    assert odo._explained(T, [trk], 3.5) == pytest.approx(1.0)
    # several tracks: their inliers pooled
    trk_b = _Track(T, li[:5], li[:5], np.ones(5, bool), xy[:5])
    assert odo._explained(T, [trk, trk_b], 2.0) == pytest.approx(20 / 35)
    # a landmark behind the camera explains nothing
    behind = _Track(T, li[:1], li[:1], np.ones(1, bool), uv[:1])
    assert odo._explained(make_T(_rot([0, 1, 0], 180.0), np.zeros(3)) @ T, [behind], 1e6) == 0.0
    assert odo._explained(T, [_Track(T, li[:0], li[:0], np.ones(0, bool), xy[:0])], 2.0) == 0.0
    # within tol_px counts its bound: exact measurements are explained at a tolerance of 0
    assert odo._explained(T, [_Track(T, li, li, np.ones(40, bool), uv)], 0.0) == 1.0


def test_consistent_poses_agree_or_explain_each_other():
    odo = _odo()
    X = _map_scene(odo)
    Ta = se3_inverse(make_T(np.eye(3), np.array([0.0, 0.0, 0.0])))
    far = se3_inverse(make_T(np.eye(3), np.array([0.0, 0.0, 2.0])))        # 2 m > ambiguity_m
    near = se3_inverse(make_T(np.eye(3), np.array([0.0, 0.0, 0.1])))
    li = np.arange(40)

    def trk(T):
        return _Track(T, li, li, np.ones(40, bool), project(X, T, odo.K)[0])

    assert odo._consistent([trk(Ta), trk(near)])
    assert not odo._consistent([trk(Ta), trk(far)])
    assert not odo._consistent([trk(Ta), trk(near), trk(far)])                     # only the last pairs
    # far apart along a direction the measurements hardly constrain (landmarks 1 km off, 2 m along the axis):
    # each pose explains the other's inliers
    odo2 = _odo(_cfg(tracking=dict(radius_px=8.0, guided_radius_px=2.5)))
    X2 = _map_scene(odo2) * 200.0
    odo2.map.set_positions(odo2.map.ids, X2)
    t2 = [_Track(T, li, li, np.ones(40, bool), project(X2, T, odo2.K)[0]) for T in (Ta, far)]
    assert odo2._consistent(t2)
    # "explains" is within tracking.radius_px: measurements 5 px off still count
    t2[1] = _Track(far, li, li, np.ones(40, bool), project(X2, Ta, odo2.K)[0] + [5.0, 0.0])
    assert odo2._consistent(t2)
    # ... but not when one explains the other's and not the other way round
    one_way = _Track(far, li, li, np.ones(40, bool), project(X, Ta, odo.K)[0])
    assert not odo._consistent([trk(Ta), one_way])


def test_consistent_compares_the_camera_poses_in_the_world():
    """Two poses 30 m from the world origin at one place, turned 2.9 deg apart (< ambiguity_deg): one pose
    (their T_cam_world, inverted frames, lie 1.5 m apart); neither explains the other's inliers (9 px)."""
    odo = _odo(_cfg(tracking=dict(radius_px=4.0)))
    Tw_a = make_T(_rot([0.2, 1.0, 0.3], 70.0), np.array([30.0, 0.0, 0.0]))
    Tw_b = Tw_a @ make_T(_rot([0.0, 1.0, 0.0], 2.9), np.zeros(3))
    rng = np.random.default_rng(3)
    Xc = np.c_[rng.uniform(-2, 2, 40), rng.uniform(-1, 1, 40), rng.uniform(4, 9, 40)]
    X = Xc @ Tw_a[:3, :3].T + Tw_a[:3, 3]
    odo.map.add(odo.map.add_keyframe(Tw_a), X, np.zeros((40, 2)), np.full(40, 0.1))
    li = np.arange(40)
    trks = [_Track(se3_inverse(T), li, li, np.ones(40, bool), project(X, se3_inverse(T), odo.K)[0])
            for T in (Tw_a, Tw_b)]
    assert odo._explained(trks[0].T_cam_world, [trks[1]], 4.0) < 0.5
    assert odo._consistent(trks)


def test_associate_keeps_predictions_up_to_a_radius_outside_the_image_in_x_and_y():
    odo = _odo()
    r = 6.0
    # pixels (x, y): inside right of x = H; 4 px below the bottom; 4 px right of the edge; 8 px below; 8 px left
    want = np.array([[180.0, 30.0], [40.0, H + 4.0], [W + 4.0, 60.0], [60.0, H + 8.0], [-8.0, 50.0]])
    Z = 5.0
    X = np.c_[(want[:, 0] - CX) / FX * Z, (want[:, 1] - CY) / FY * Z, np.full(5, Z)]
    kf = odo.map.add_keyframe(np.eye(4))
    odo.map.add(kf, X, want, np.full(5, 0.1))
    f = types.SimpleNamespace(feats=Features(want.astype(np.float32), np.ones(5, np.float32)), left=None)
    li, kj = odo._associate(f, np.eye(4), r, None)
    assert sorted(zip(li.tolist(), kj.tolist())) == [(0, 0), (1, 1), (2, 2)]


# --- report, window, patch checks ---------------------------------------------------------------------------------
def _frame(odo, xy, left=None):
    feats = Features(np.asarray(xy, np.float32), np.ones(len(xy), np.float32))
    left = np.zeros((H, W), np.uint8) if left is None else left
    return odometry._Frame(10, None, left, lambda: None, feats, {}, np.zeros(len(xy), np.uint8))


def test_report_fills_the_rms_error_states_matches_and_camera_landmarks():
    odo = _odo()
    X = _map_scene(odo, n=12)
    odo.map.observe(np.arange(12), np.c_[np.arange(12.0), np.arange(12.0) + 100.0])   # distinct last pixels
    Tw = make_T(_rot([0.1, 1.0, 0.2], 4.0), np.array([0.1, -0.1, 0.2]))
    T = se3_inverse(Tw)
    li = np.array([5, 2, 7, 0, 9, 11])
    kj = np.array([0, 3, 4, 6, 8, 9])
    inl = np.array([True, True, False, True, True, True])
    xy = project(X[li], T, odo.K)[0]
    xy[[0, 1]] += [3.0, 4.0]                                 # 5 px off; the others exact
    f = _frame(odo, np.zeros((10, 2)))
    odo._report(f, _Track(T, li, kj, inl, xy))
    assert f.reproj_error_px == pytest.approx(np.sqrt(2 * 25.0 / 5))   # RMS over the inliers (mean: 2.0)
    assert f.n_inliers == 5 and f.n_candidates == 6
    assert f.keypoint_state.tolist() == [2, 0, 0, 2, 1, 0, 2, 0, 2, 2]
    np.testing.assert_allclose(f.matches_xy[:, 0], odo.map.last_xy[li[inl]], atol=1e-4)
    np.testing.assert_allclose(f.matches_xy[:, 1], xy[inl], atol=1e-4)
    Xc = X[li[inl]] @ T[:3, :3].T + T[:3, 3]                  # rectified calibration: raw == rectified
    np.testing.assert_allclose(f.landmarks_cam, Xc, atol=1e-5)
    assert f.cov.shape == (6, 6) and np.isfinite(f.cov).all()


@pytest.mark.parametrize("right_x", ["all", "birth"])
def test_window_problem_right_x_only_at_the_birth_keyframe_when_asked(right_x):
    odo = _odo(_cfg(bundle=dict(right_x=right_x)))
    k1 = odo.map.add_keyframe(np.eye(4))
    ids1 = odo.map.add(k1, np.array([[0.0, 0.0, 5.0], [1.0, 0.0, 6.0]]), np.array([[10.0, 20.0], [30.0, 40.0]]),
                       np.full(2, 0.1), x_right=np.array([8.0, 27.0]))
    k2 = odo.map.add_keyframe(make_T(np.eye(3), np.array([0.0, 0.0, 0.5])))
    odo.map.add_observations(k2, ids1, np.array([[11.0, 21.0], [31.0, 41.0]]), np.array([9.0, 28.0]))
    odo.map.add(k2, np.array([[0.5, 0.5, 7.0]]), np.array([[50.0, 60.0]]), np.full(1, 0.1),
                x_right=np.array([47.0]))
    win, prob = odo._window_problem(5)
    assert win.kf_ids.tolist() == [k1, k2]
    got = dict(zip(zip(win.kf_ids[prob.obs_pose].tolist(), win.lm_ids[prob.obs_point].tolist()),
                   prob.obs_x_right.tolist()))
    born = {(k1, 0): 8.0, (k1, 1): 27.0, (k2, 2): 47.0}
    later = {(k2, 0): 9.0, (k2, 1): 28.0}
    for key, v in born.items():
        assert got[key] == v
    for key, v in later.items():
        assert got[key] == v if right_x == "all" else np.isnan(got[key])
    assert odo._window_problem(1)[1] is None                  # one keyframe: nothing to adjust


def test_patches_mismatch_samples_at_the_depth_ratio_of_then_over_now(monkeypatch):
    odo = _odo()
    X = _map_scene(odo, n=6)
    odo.map.observe(np.array([0, 1, 2, 4, 5]), np.c_[np.arange(5.0) + 10, np.arange(5.0) + 50])  # row 3 missed
    T_then = make_T(_rot([0.3, 1.0, 0.1], 8.0), np.array([0.2, -0.1, -0.5]))
    T_now = make_T(_rot([-0.2, 1.0, 0.3], -6.0), np.array([0.1, 0.1, 1.0]))   # nearer: landmarks look larger
    seen = {}

    def fake(img0, xy0, img1, xy1, scale, half):
        seen.update(img0=img0, xy0=np.array(xy0), img1=img1, xy1=np.array(xy1), scale=np.array(scale), half=half)
        return np.full(len(xy0), 0.9)

    monkeypatch.setattr(odometry, "scaled_patch_ncc", fake)
    left0, left1 = np.full((H, W), 1, np.uint8), np.full((H, W), 2, np.uint8)
    kept = types.SimpleNamespace(T_world_rect=T_then, left=left0)
    li = np.array([4, 3, 0, 1])
    inl = np.array([True, True, True, False])
    meas = np.arange(8.0).reshape(4, 2) + 300
    f = _frame(odo, np.zeros((4, 2)), left=left1)
    assert odo._patches_mismatch(f, _Track(se3_inverse(T_now), li, li, inl, meas), kept) == ""
    rows = [0, 2]                                              # inliers seen in the last good frame (not row 3)
    assert seen["img0"] is left0 and seen["img1"] is left1 and seen["half"] == odometry.NCC_HALF_PX
    np.testing.assert_allclose(seen["xy0"], odo.map.last_xy[li[rows]])
    np.testing.assert_allclose(seen["xy1"], meas[rows])
    z0, z1 = project(X[li[rows]], se3_inverse(T_then), odo.K)[1], project(X[li[rows]], se3_inverse(T_now), odo.K)[1]
    assert (z0 / z1 > 1.1).all()
    np.testing.assert_allclose(seen["scale"], z0 / z1)
    monkeypatch.setattr(odometry, "scaled_patch_ncc", lambda *a: np.array([0.9, 0.1]))
    assert odo._patches_mismatch(f, _Track(se3_inverse(T_now), li, li, inl, meas), kept) == ""   # median 0.5
    monkeypatch.setattr(odometry, "scaled_patch_ncc", lambda *a: np.array([0.3, 0.1]))
    assert "median NCC 0.20" in odo._patches_mismatch(f, _Track(se3_inverse(T_now), li, li, inl, meas), kept)


def test_contradicted_compares_the_inliers_seen_in_the_previous_frame(monkeypatch):
    odo = _odo()
    _map_scene(odo, n=6)
    odo.map.observe(np.array([0, 2, 3, 4, 5]), np.c_[np.arange(5.0) + 10, np.arange(5.0) + 50])   # row 1 missed
    seen = {}

    def fake(img0, xy0, img1, xy1, half):
        seen.update(img0=img0, xy0=np.array(xy0), img1=img1, xy1=np.array(xy1))
        return np.full(len(xy0), seen.get("value", 0.9))

    monkeypatch.setattr(odometry, "patch_ncc", fake)
    prev, cur = np.full((H, W), 1, np.uint8), np.full((H, W), 2, np.uint8)
    li = np.array([1, 3, 5, 2])
    inl = np.array([True, True, False, True])
    meas = np.arange(8.0).reshape(4, 2) + 300
    trk = _Track(np.eye(4), li, li, inl, meas)
    f = _frame(odo, np.zeros((4, 2)), left=cur)
    assert odo._contradicted(f, trk) == ""                     # no previous frame: nothing to judge
    odo._prev_left = prev
    assert odo._contradicted(f, trk) == ""
    assert seen["img0"] is prev and seen["img1"] is cur
    np.testing.assert_allclose(seen["xy0"], odo.map.last_xy[[3, 2]])
    np.testing.assert_allclose(seen["xy1"], meas[[1, 3]])
    seen["value"] = 0.2
    assert "do not match the previous frame's (median NCC 0.20" in odo._contradicted(f, trk)
    only_missed = _Track(np.eye(4), np.array([1]), np.array([0]), np.array([True]), meas[:1])
    assert odo._contradicted(f, only_missed) == ""


def test_reconfigure_renews_the_right_cx_estimate_only_when_its_settings_change():
    odo = _odo()
    est = odo.right_cx
    odo.reconfigure(dataclasses.replace(odo.cfg, tracking=dataclasses.replace(odo.cfg.tracking, radius_px=7.0)))
    assert odo.right_cx is est
    odo.reconfigure(_cfg(bundle=dict(right_cx_deadband_px=odo.cfg.bundle.right_cx_deadband_px + 0.1)))
    assert odo.right_cx is not est
    est = odo.right_cx
    odo.reconfigure(_cfg(bundle=dict(right_cx_deadband_px=odo.cfg.bundle.right_cx_deadband_px,
                                     right_cx_window_keyframes=odo.cfg.bundle.right_cx_window_keyframes + 1)))
    assert odo.right_cx is not est
    est = odo.right_cx
    odo.reconfigure(_cfg(bundle=dict(right_cx_deadband_px=odo.cfg.bundle.right_cx_deadband_px,
                                     right_cx_window_keyframes=odo.cfg.bundle.right_cx_window_keyframes,
                                     right_cx_sigma_px=odo.cfg.bundle.right_cx_sigma_px * 2)))
    assert odo.right_cx is not est


# --- lost, relocalisation gates, window adjustment -------------------------------------------------------------
def _lost_odo(**reloc):
    odo = _odo(_cfg(relocalise=reloc, pose=dict(min_inliers=6)))
    _map_scene(odo, n=10)
    odo._T_world_rect = make_T(_rot([0.1, 1.0, 0.0], 10.0), np.array([1.0, 0.0, 2.0]))
    odo._delta, odo._dt_prev_ns, odo._last_stamp = _screw(2.0, 0.1), 100_000_000, 5_000_000_000
    odo._prev_left = np.full((H, W), 9, np.uint8)
    odo._new_keyframe = lambda f, *a: 0
    return odo


def test_on_lost_keeps_the_last_good_state_to_relocalise_against():
    odo = _lost_odo()
    T_good, d, m = odo._T_world_rect.copy(), odo._delta, odo.map
    f = _frame(odo, np.zeros((0, 2)))
    f.stamp_ns = 5_300_000_000
    status, reason, is_kf = odo._on_lost(f, np.eye(4), "no pose")
    k = odo._kept
    assert status == "LOST" and is_kf is False and "relocalising against the 10 landmarks kept" in reason
    assert k.map is m and len(odo.map) == 0 and odo.map is not m
    np.testing.assert_allclose(k.T_world_rect, T_good)
    assert k.delta is d and k.dt_prev_ns == 100_000_000 and k.left is odo._prev_left
    assert (k.stamp_ns, k.lost_since_ns) == (5_000_000_000, 5_300_000_000)
    # coasting: the last motion over 0.3 s (3 intervals)
    np.testing.assert_allclose(odo._T_world_rect, T_good @ d @ d @ d, atol=1e-12)


@pytest.mark.parametrize("motion, held", [("constant_velocity", False), ("hold", True)])
def test_on_lost_without_relocalisation_extrapolates_or_holds(motion, held):
    odo = _lost_odo(enabled=False)
    odo.cfg = dataclasses.replace(odo.cfg, pose=dataclasses.replace(odo.cfg.pose, lost_motion=motion))
    T_good, T_pred = odo._T_world_rect.copy(), make_T(np.eye(3), np.array([5.0, 5.0, 5.0]))
    status, reason, is_kf = odo._on_lost(_frame(odo, np.zeros((0, 2))), T_pred, "no pose")
    assert status == "LOST" and is_kf is True and odo._kept is None and odo._delta is None
    np.testing.assert_allclose(odo._T_world_rect, T_good if held else T_pred)
    assert len(odo.map) == 0 and "re-initialised 0 landmarks" in reason


def _relocalising(odo, stamp_ns, **kept):
    f = _frame(odo, np.zeros((0, 2)), left=_texture_img())
    f.stamp_ns = stamp_ns
    odo._on_lost(_frame(odo, np.zeros((0, 2))), np.eye(4), "no pose")
    odo._kept.left = _texture_img()
    for k, v in kept.items():
        setattr(odo._kept, k, v)
    odo._initialise = lambda fr: ("INITIALIZING", "initialised", True)
    return f


def _texture_img(seed=0):
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.uniform(0, 255, (H, W)).astype(np.float32), (0, 0), 1.0).astype(np.uint8)


@pytest.mark.parametrize("lost_s, failed, gives_up", [(2.0, 0, False), (2.01, 0, True), (1.0, 3, True),
                                                      (1.0, 2, False)])
def test_relocalise_gives_up_after_max_lost_s_or_max_failed_frames(lost_s, failed, gives_up):
    odo = _lost_odo(max_lost_s=2.0, max_failed_frames=3, min_image_std=250.0)   # no try gets past the std gate
    f = _relocalising(odo, 5_000_000_000 + int(lost_s * 1e9), failed=failed)
    k = odo._kept
    status, reason, _kf, relocalised = odo._relocalise(f)
    assert relocalised is False
    assert (odo._kept is None) == gives_up and odo.n_relocalise_given_up == int(gives_up)
    if gives_up:
        assert reason.startswith(f"relocalisation gave up after {lost_s:.2f} s lost") and status == "INITIALIZING"
    else:
        assert "no contrast" in reason and k.tries == 1 and k.failed == 0


def test_relocalise_skips_a_flat_or_blurred_frame_without_counting_it_failed():
    odo = _lost_odo(min_image_std=4.0, min_sharpness_ratio=0.4)
    f = _relocalising(odo, 5_500_000_000, failed=2)
    f.left = np.full((H, W), 100, np.uint8)
    f.left[::4, ::4] = 104                                     # std of the subsampled image: 0
    status, reason, _kf, _r = odo._relocalise(f)
    assert "no contrast" in reason and odo._kept.failed == 0 and odo._kept.tries == 1
    odo._kept.failed = 2
    f.left = cv2.blur(_texture_img(), (1, 25))                 # blurred along y only
    status, reason, _kf, _r = odo._relocalise(f)
    assert "blurred" in reason and odo._kept.failed == 0 and odo._kept.tries == 2


@pytest.mark.parametrize("n_tried, failed_after", [(6, 3), (5, 0)])
def test_relocalise_counts_a_frame_failed_only_when_it_had_enough_to_try(n_tried, failed_after):
    odo = _lost_odo(min_image_std=1.0, min_sharpness_ratio=0.01)
    f = _relocalising(odo, 5_500_000_000, failed=2)
    odo._try_candidates = lambda *a, **kw: ("nothing fits", n_tried)
    odo._voted_candidates = lambda *a: []
    status, reason, _kf, _r = odo._relocalise(f)
    assert status == "LOST" and reason == "relocalising (0.50 s lost): nothing fits"
    assert odo._kept.failed == failed_after and len(odo.map) == 0


def test_adjust_window_holds_the_oldest_keyframe_and_carries_the_motion_prior(monkeypatch):
    odo = _odo(_cfg(bundle=dict(window_keyframes=3, estimate_right_cx=False)))
    poses = [make_T(_rot([0, 1, 0], 3.0 * i), np.array([0.0, 0.0, 0.5 * i])) for i in range(3)]
    for i, T in enumerate(poses):
        kf = odo.map.add_keyframe(T)
        odo.map.add(kf, np.array([[0.0, 0.0, 6.0 + i], [1.0, 0.5, 7.0 + i]]), np.ones((2, 2)), np.full(2, 0.1))
    adjusted = [T @ make_T(_rot([1, 0, 0], 1.0), np.array([0.01, 0.02, 0.03])) for T in poses]
    pts = np.arange(18.0).reshape(6, 3)
    monkeypatch.setattr(odometry, "bundle_adjust",
                        lambda problem, cam, opts: types.SimpleNamespace(T_world_cam=np.stack(adjusted),
                                                                         points_world=pts))
    T_cur, d = poses[2], _screw(2.0, 0.2)
    T_prev = T_cur @ se3_inverse(d)
    odo._T_world_rect, odo._delta = T_cur, d
    odo._adjust_window(_frame(odo, np.zeros((0, 2))))
    kfs = odo.map.keyframe_ids
    np.testing.assert_allclose(odo.map.keyframe(kfs[0]).T_world_rect, poses[0])      # the gauge: held
    for i in (1, 2):
        np.testing.assert_allclose(odo.map.keyframe(kfs[i]).T_world_rect, adjusted[i])
    np.testing.assert_allclose(odo.map.xyz_world, pts)
    np.testing.assert_allclose(odo._T_world_rect, adjusted[2])
    np.testing.assert_allclose(odo._delta, se3_inverse(T_prev) @ adjusted[2], atol=1e-12)   # from the same previous pose


@pytest.mark.parametrize("n, kept", [(6, True), (5, False)])
def test_on_lost_keeps_a_map_of_at_least_min_inliers_landmarks(n, kept):
    odo = _lost_odo()
    odo.map.clear()
    _map_scene(odo, n=n)                                        # pose.min_inliers 6
    odo._on_lost(_frame(odo, np.zeros((0, 2))), np.eye(4), "no pose")
    assert (odo._kept is not None) == kept


# --- guided refinement, candidate acceptance -----------------------------------------------------------------
@pytest.mark.parametrize("depth_weighting", [False, True])
def test_refine_guided_refits_on_the_measurements_that_agree(depth_weighting):
    odo = _odo(_cfg(pose=dict(min_inliers=6, refine_inlier_px=1.0, depth_weighting=depth_weighting),
                    tracking=dict(refine_measurements="keypoint")))
    X = _map_scene(odo, n=30, seed=4)
    T_true = se3_inverse(make_T(_rot([0.2, 1.0, 0.1], 3.0), np.array([0.05, -0.02, 0.1])))
    xy = project(X, T_true, odo.K)[0]
    xy[:6] += [4.0, -3.0]                                     # 6 outliers
    li = np.arange(30)[::-1].copy()
    kj = np.arange(30)[::-1].copy()
    f = _frame(odo, xy)
    odo._associate = lambda fr, T, radius, klt: (li, kj)
    T_guess = T_true @ make_T(_rot([0, 1, 0], 0.05), np.array([0.002, 0.0, 0.0]))   # a fraction of a pixel off
    trk = _Track(T_guess, li, kj, np.ones(30, bool), xy[kj].astype(np.float64))
    out = odo._refine_guided(f, trk)
    assert out is not trk
    np.testing.assert_allclose(out.T_cam_world, T_true, atol=1e-6)
    assert out.inliers.tolist() == (kj >= 6).tolist()
    np.testing.assert_allclose(out.xy, xy[kj])
    # fewer agreeing measurements than half of the estimate's inliers: the estimate stands
    many = _Track(T_guess, li, kj, np.ones(30, bool), xy[kj].astype(np.float64))
    xy2 = xy.copy()
    xy2[:18] += [4.0, -3.0]                                   # 12 agree < 30 // 2
    assert odo._refine_guided(_frame(odo, xy2), many) is many


def _accepting(odo, poses):
    """odo whose _estimate gives, per call, the next pose in ``poses`` (T_world_rect) with 40 of 40 inliers."""
    it = iter(poses)

    def est(f, T_cand, tries, klt=None, dt_ns=None, rounds=None):
        T = next(it)
        f.n_candidates = 40
        return _Track(se3_inverse(T), np.arange(40), np.arange(40), np.ones(40, bool), np.zeros((40, 2))), ""

    odo._estimate = est
    odo._polish = lambda f, trk: trk
    return odo


@pytest.mark.parametrize("lost_s, dev, accepted", [(1.0, 4.9, True), (1.0, 5.1, False), (0.1, 0.45, True),
                                                   (0.1, 0.55, False)])
def test_try_candidates_accepts_within_half_a_t_squared_of_the_motion_model(lost_s, dev, accepted):
    """max_accel 10 m/s^2: 5 m after 1 s; after 0.1 s 0.05 m, so min_deviation_m 0.5 rules."""
    odo = _accepting(_odo(_cfg(relocalise=dict(max_accel_mps2=10.0, min_deviation_m=0.5, min_inlier_fraction=0.5),
                               pose=dict(min_inliers=6))), [])
    # positions compared in the world: the motion model's pose away from the origin and turned
    T_motion = make_T(_rot([0.3, 1.0, 0.2], 40.0), np.array([10.0, -4.0, 3.0]))
    odo = _accepting(odo, [T_motion @ make_T(_rot([1.0, 0.0, 0.0], 5.0), np.array([0.0, dev, 0.0]))] * 9)
    found, implausible = [], []
    odo._try_candidates(_frame(odo, np.zeros((0, 2))), None, [("motion model", T_motion)], lost_s, int(lost_s * 1e9),
                        T_motion, found, implausible, "")
    assert (len(found), len(implausible)) == ((1, 0) if accepted else (0, 1))


def test_try_candidates_skips_a_candidate_near_a_pose_found_already():
    odo = _accepting(_odo(_cfg(relocalise=dict(ambiguity_m=0.5), pose=dict(min_inliers=6))),
                     [make_T(np.eye(3), np.array([0.0, 0.0, 1.0])), make_T(np.eye(3), np.array([3.0, 0.0, 0.0]))])
    found, implausible = [], []
    cands = [("a", make_T(np.eye(3), np.array([0.0, 0.0, 0.9]))),
             ("b", make_T(np.eye(3), np.array([0.0, 0.0, 1.3]))),      # 0.3 m from a's pose: skipped
             ("c", make_T(np.eye(3), np.array([0.0, 0.0, 1.6])))]      # 0.6 m: tried
    odo._try_candidates(_frame(odo, np.zeros((0, 2))), None, cands, 0.2, 200_000_000, None, found, implausible, "")
    assert [n for n, _r, _t in found] == ["a", "c"]


def test_refine_guided_counts_the_inliers_again_at_the_refined_pose():
    odo = _odo(_cfg(pose=dict(min_inliers=6, refine_inlier_px=1.0), tracking=dict(refine_measurements="keypoint")))
    X = _map_scene(odo, n=30, seed=5)
    T_true = np.eye(4)
    xy = project(X, T_true, odo.K)[0]
    li = kj = np.arange(30)
    odo._associate = lambda fr, T, radius, klt: (li, kj)
    T_guess = make_T(_rot([0, 0, 1], np.degrees(1 / 35.0)), np.zeros(3))   # a roll: far from the centre > 1 px
    first = np.linalg.norm(project(X, T_guess, odo.K)[0] - xy, axis=1) <= 1.0
    assert 15 <= first.sum() < 30
    out = odo._refine_guided(_frame(odo, xy), _Track(T_guess, li, kj, np.ones(30, bool), xy.copy()))
    np.testing.assert_allclose(out.T_cam_world, T_true, atol=1e-6)
    assert out.inliers.all()


# --- a keyframe ------------------------------------------------------------------------------------------------
def test_new_keyframe_makes_landmarks_of_the_untracked_stereo_matches_in_the_world():
    from fpc_ros.core.stereo import StereoMatches
    odo = _odo(_cfg(pose=dict(disparity_sigma_px=0.5), tracking=dict(refine_measurements="keypoint"),
                    bundle=dict(estimate_right_cx=False)))
    xy = np.array([[20.0, 30.0], [60.0, 40.0], [100.0, 50.0], [140.0, 90.0], [170.0, 20.0]])
    disp = np.array([9.0, 6.0, 12.0, 4.5, 3.0])
    Z = FX * B / disp
    pts = np.c_[(xy[:, 0] - CX) / FX * Z, (xy[:, 1] - CY) / FY * Z, Z]
    idx = np.array([0, 1, 2, 3, 4])
    m = StereoMatches(idx, disp, pts, np.ones(5))
    odo._assoc = types.SimpleNamespace(stereo=lambda *a: m)
    T = make_T(_rot([0.2, 1.0, 0.1], 20.0), np.array([1.0, 2.0, 3.0]))
    odo._T_world_rect = T
    f = _frame(odo, np.r_[xy, [[5.0, 5.0]]])                  # a 6th keypoint without a stereo match
    odo._kf_ref = 77
    # keypoints 1 and 3 track landmarks 70, 71 (in the map already), measured 0.5 px right of the keypoint
    old = odo.map.add(odo.map.add_keyframe(np.eye(4)), np.zeros((2, 3)) + [0.0, 0.0, 5.0], np.zeros((2, 2)),
                      np.full(2, 0.1))
    n = odo._new_keyframe(f, np.array([1, 3]), old, xy[[1, 3]] + [0.5, 0.0])
    assert n == 3 and f.n_stereo == 5 and odo._kf_ref is None
    kf = odo.map.keyframe_ids[-1]
    assert odo.map.keyframe(kf).image is None                 # refine_measurements 'keypoint': no image kept
    new = odo.map.birth_kf == kf
    np.testing.assert_allclose(odo.map.xyz_world[new], pts[[0, 2, 4]] @ T[:3, :3].T + T[:3, 3])
    np.testing.assert_allclose(odo.map.birth_xy[new], xy[[0, 2, 4]])
    # the stereo depth's sigma along the ray: dZ = Z^2 / (fx b) sigma_d, times |X| / Z
    p = pts[[0, 2, 4]]
    np.testing.assert_allclose(odo.map.birth_sigma_ray[new], p[:, 2] * np.linalg.norm(p, axis=1) * 0.5 / (FX * B))
    for i, lm in zip((0, 2, 4), odo.map.ids[new]):
        assert odo.map.observations(int(lm))[kf] == (xy[i, 0], xy[i, 1], xy[i, 0] - disp[i])
    for i, lm in zip((1, 3), old):    # tracked: right x moved with the measured left x
        assert odo.map.observations(int(lm))[kf] == (xy[i, 0] + 0.5, xy[i, 1], xy[i, 0] - disp[i] + 0.5)
    # with keyframe LK the keyframe keeps its left image
    odo.cfg = dataclasses.replace(odo.cfg, tracking=dataclasses.replace(odo.cfg.tracking,
                                                                        refine_measurements="keyframe_lk"))
    odo._new_keyframe(f)
    assert odo.map.keyframe(odo.map.keyframe_ids[-1]).image is f.left


def _smooth(seed):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (H, W)).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


@pytest.mark.parametrize("lk_failed", ["drop", "keypoint"])
def test_measure_refines_the_keypoint_by_lk_of_the_birth_keyframes_patch(lk_failed):
    odo = _odo(_cfg(tracking=dict(refine_measurements="keyframe_lk", lk_failed=lk_failed, guided_radius_px=2.5)))
    shift = np.array([1.3, -0.7])
    A, Bimg = _smooth(8), _smooth(9)
    M = np.array([[1, 0, shift[0]], [0, 1, shift[1]]])
    now = cv2.warpAffine(A, M, (W, H), flags=cv2.INTER_LINEAR)
    # around (150, 60) the frame shows keyframe 2's image, moved the same
    now[30:90, 120:185] = cv2.warpAffine(Bimg, M, (W, H), flags=cv2.INTER_LINEAR)[30:90, 120:185]
    k1 = odo.map.add_keyframe(np.eye(4), A)
    k2 = odo.map.add_keyframe(np.eye(4), Bimg)
    birth = np.array([[50.0, 40.0], [150.0, 60.0], [60.0, 95.0], [90.0, 70.0]])
    odo.map.add(k1, np.c_[np.zeros(2), np.zeros(2), np.full(2, 5.0)], birth[[0, 2]], np.full(2, 0.1))
    odo.map.add(k2, np.c_[np.zeros(1), np.zeros(1), np.full(1, 5.0)], birth[[1]], np.full(1, 0.1))
    odo.map.add(k1, np.c_[np.zeros(1), np.zeros(1), np.full(1, 5.0)], birth[[3]], np.full(1, 0.1))
    birth = birth[[0, 2, 1, 3]]                                # rows: 0, 1 at k1, 2 at k2, 3 at k1
    odo.map.observe(np.arange(4), birth + 3.0)                 # last seen elsewhere: LK starts at the birth pixel
    # keypoints near where each patch went, the last 6 px off (LK lands > guided_radius_px from it)
    kp = np.r_[np.round(birth[:3] + shift), [birth[3] + shift + [6.0, 0.0]]]
    li = np.array([2, 0, 1, 3])
    kj = np.array([1, 3, 0, 2])
    xy = np.zeros((4, 2))
    xy[kj] = kp[li]
    feats = Features(xy.astype(np.float32), np.ones(4, np.float32))
    out = odo._measure(li, kj, feats, now)
    np.testing.assert_allclose(out[:3], birth[li[:3]] + shift, atol=0.05)
    if lk_failed == "drop":
        assert np.isnan(out[3]).all()
    else:
        np.testing.assert_allclose(out[3], kp[3], atol=1e-5)
    odo.cfg = dataclasses.replace(odo.cfg, tracking=dataclasses.replace(odo.cfg.tracking,
                                                                        refine_measurements="keypoint"))
    np.testing.assert_allclose(odo._measure(li, kj, feats, now), feats.xy[kj])


# --- estimate: the tries and the rounds ----------------------------------------------------------------------
def _solving(odo, results):
    """odo whose _associate_and_solve answers from ``results`` [(ok, T_world_rect)] in turn, recording its calls."""
    calls, it = [], iter(results)
    n = len(odo.map)

    def solve(f, T_cam_world, radius, klt):
        calls.append((np.array(T_cam_world), radius, klt))
        ok, Tw, *m = next(it)
        k = m[0] if m else n
        e = types.SimpleNamespace(ok=ok, reason="too few", T_cam_world=se3_inverse(Tw), inliers=np.ones(k, bool))
        return e, np.arange(k), np.arange(k)

    odo._associate_and_solve = solve
    return calls


def test_estimate_tries_the_prediction_then_the_last_pose_under_the_wide_radius():
    odo = _odo(_cfg(tracking=dict(radius_px=8.0, fallback_radius_px=30.0, iterations=1, bootstrap_klt=True),
                    pose=dict(max_speed_mps=100.0)))
    _map_scene(odo, n=10)
    T_last = make_T(_rot([0, 1, 0], 5.0), np.array([1.0, 0.0, 0.0]))
    T_pred = T_last @ make_T(np.eye(3), np.array([0.0, 0.0, 0.3]))
    odo._T_world_rect, odo._delta = T_last, _screw()
    f = _frame(odo, np.zeros((10, 2)))
    f.dt_ns = 100_000_000
    found = T_last @ make_T(np.eye(3), np.array([0.0, 0.0, 0.1]))
    calls = _solving(odo, [(False, np.eye(4)), (True, found)])
    trk, why = odo._estimate(f, T_pred)
    assert why == "" and len(calls) == 2
    np.testing.assert_allclose(calls[0][0], se3_inverse(T_pred))
    np.testing.assert_allclose(calls[1][0], se3_inverse(T_last))
    assert [c[1] for c in calls] == [8.0, 30.0] and [c[2] for c in calls] == [False, False]   # a prior: no LK
    np.testing.assert_allclose(trk.T_cam_world, se3_inverse(found))
    # no motion prior: LK-bootstrapped; a fallback radius no wider than radius_px adds no second try
    odo2 = _odo(_cfg(tracking=dict(radius_px=8.0, fallback_radius_px=8.0, iterations=1, bootstrap_klt=True)))
    _map_scene(odo2, n=10)
    calls = _solving(odo2, [(False, np.eye(4))])
    trk, why = odo2._estimate(f, np.eye(4))
    assert trk is None and why == "too few" and len(calls) == 1 and calls[0][2] is True
    # no motion prior, a wider fallback: the last pose under it, both LK-bootstrapped; the candidates counted
    # are the most any try had
    odo3 = _odo(_cfg(tracking=dict(radius_px=8.0, fallback_radius_px=30.0, iterations=2, bootstrap_klt=True)))
    _map_scene(odo3, n=10)
    f3 = _frame(odo3, np.zeros((10, 2)))
    calls = _solving(odo3, [(False, np.eye(4), 9), (True, np.eye(4), 4), (True, np.eye(4), 3)])
    trk, why = odo3._estimate(f3, np.eye(4))
    assert [c[1:] for c in calls] == [(8.0, True), (30.0, True), (8.0, False)]   # the round: no LK
    assert f3.n_candidates == 9


def test_estimate_refuses_an_implausible_pose_and_tries_on():
    odo = _odo(_cfg(tracking=dict(radius_px=8.0, fallback_radius_px=30.0, iterations=1),
                    pose=dict(max_speed_mps=10.0)))
    _map_scene(odo, n=10)
    odo._delta = _screw()
    f = _frame(odo, np.zeros((10, 2)))
    f.dt_ns = 100_000_000
    jump = make_T(np.eye(3), np.array([0.0, 0.0, 5.0]))        # 50 m/s
    near = make_T(np.eye(3), np.array([0.0, 0.0, 0.5]))
    calls = _solving(odo, [(True, jump), (True, near)])
    trk, why = odo._estimate(f, np.eye(4))
    assert len(calls) == 2 and why == ""
    np.testing.assert_allclose(trk.T_cam_world, se3_inverse(near))
    calls = _solving(odo, [(True, jump), (True, jump)])
    trk, why = odo._estimate(f, np.eye(4))
    assert trk is None and "pose jump rejected" in why
    # the speed gate's interval: the one passed (relocalisation: since the last good frame), else the frame's
    calls = _solving(odo, [(True, jump)])
    trk, why = odo._estimate(f, np.eye(4), tries=[(np.eye(4), 8.0)], dt_ns=1_000_000_000)
    assert why == "" and len(calls) == 1


def test_estimate_rounds_reassociate_around_the_new_pose_until_it_stops_moving():
    odo = _odo(_cfg(tracking=dict(radius_px=8.0, iterations=4, converged_px=0.2), pose=dict(max_speed_mps=50.0)))
    _map_scene(odo, n=10)
    odo._delta = _screw()
    f = _frame(odo, np.zeros((10, 2)))
    f.dt_ns = 100_000_000
    poses = [make_T(np.eye(3), np.array([0.0, 0.0, z])) for z in (0.3, 0.2, 0.2005, 9.0)]
    calls = _solving(odo, [(True, T) for T in poses])
    trk, why = odo._estimate(f, np.eye(4))
    # the first round moves the pose (> 0.2 px), the second hardly: stop there, its pose kept
    assert len(calls) == 3
    for c, T in zip(calls[1:], poses[:2]):
        np.testing.assert_allclose(c[0], se3_inverse(T))
        assert c[1] == 8.0 and c[2] is False
    np.testing.assert_allclose(trk.T_cam_world, se3_inverse(poses[2]))
    # a round that fails keeps the pose before it
    calls = _solving(odo, [(True, poses[0]), (False, poses[3])])
    trk, why = odo._estimate(f, np.eye(4))
    assert len(calls) == 2
    np.testing.assert_allclose(trk.T_cam_world, se3_inverse(poses[0]))
    # a round whose pose the speed gate refuses keeps the pose before it
    calls = _solving(odo, [(True, poses[0]), (True, poses[3])])
    trk, why = odo._estimate(f, np.eye(4))
    assert len(calls) == 2 and why == ""
    np.testing.assert_allclose(trk.T_cam_world, se3_inverse(poses[0]))
    # relocalisation's fewer rounds
    calls = _solving(odo, [(True, poses[0]), (True, poses[1]), (True, poses[3])])
    odo._estimate(f, np.eye(4), rounds=1)
    assert len(calls) == 2


# --- polish, track, relocalised -------------------------------------------------------------------------------
def _trk_at(Tw, n_inl, n=40):
    inl = np.zeros(n, bool)
    inl[:n_inl] = True
    return _Track(se3_inverse(Tw), np.arange(n), np.arange(n), inl, np.zeros((n, 2)))


def test_polish_repeats_the_refinement_until_the_pose_stops_moving():
    odo = _odo(_cfg(relocalise=dict(polish_rounds=3)))
    seq = [_trk_at(make_T(np.eye(3), np.array([0.0, 0.0, z])), k)
           for z, k in ((0.5, 20), (0.505, 20), (0.5053, 20), (0.7, 30), (0.8, 31))]
    calls = []

    def refine(f, trk):
        calls.append(trk)
        return seq[len(calls) - 1]

    odo._refine_guided = refine
    out = odo._polish(None, _trk_at(np.eye(4), 10))
    assert out is seq[2] and len(calls) == 3               # 5 mm: on; 0.3 mm, same inliers: stopped
    assert calls[1] is seq[0] and calls[2] is seq[1]       # each from the previous result
    # still gaining inliers: on, up to polish_rounds + 1 refinements
    seq[2] = _trk_at(make_T(np.eye(3), np.array([0.0, 0.0, 0.5053])), 28)
    calls.clear()
    assert odo._polish(None, _trk_at(np.eye(4), 10)) is seq[3] and len(calls) == 4
    # the refinement keeping its input: done
    calls.clear()
    odo._refine_guided = lambda f, trk: calls.append(trk) or (seq[0] if len(calls) == 1 else trk)
    assert odo._polish(None, _trk_at(np.eye(4), 10)) is seq[0] and len(calls) == 2


def test_track_takes_the_refined_pose_and_its_motion_from_the_previous_pose():
    odo = _odo()
    _map_scene(odo, n=10)
    T_prev = make_T(_rot([0.2, 1.0, 0.0], 12.0), np.array([3.0, 1.0, -2.0]))
    odo._T_world_rect, odo._delta, odo._dt_prev_ns = T_prev, _screw(), 50_000_000
    T_new = T_prev @ make_T(_rot([0.0, 1.0, 0.3], 2.0), np.array([0.1, 0.0, 0.4]))
    rough, fine = _trk_at(T_new @ make_T(np.eye(3), np.array([0.01, 0.0, 0.0])), 10, 10), _trk_at(T_new, 10, 10)
    seen = {}
    odo._estimate = lambda f, T_pred: (seen.setdefault("pred", T_pred), (rough, ""))[1]
    odo._refine_guided = lambda f, trk: fine if trk is rough else None
    odo._blurred = odo._contradicted = lambda f, trk: ""
    odo._report = lambda f, trk: None
    odo._update_map = lambda f, trk: np.array([1, 2])
    odo._keyframe_decision = lambda f, trk, ids: seen.setdefault("kf", (trk, ids.tolist())) and False
    f = _frame(odo, np.zeros((10, 2)))
    f.dt_ns = 100_000_000
    status, reason, is_kf = odo._track(f)
    assert status == "TRACKING"
    np.testing.assert_allclose(seen["pred"], T_prev @ _screw() @ _screw(), atol=1e-12)
    np.testing.assert_allclose(odo._T_world_rect, T_new, atol=1e-12)
    np.testing.assert_allclose(odo._delta, se3_inverse(T_prev) @ T_new, atol=1e-12)
    assert seen["kf"][0] is fine and seen["kf"][1] == [1, 2]


def test_relocalised_frame_tracks_from_the_found_pose_without_a_motion_prior():
    odo = _lost_odo(min_image_std=1.0, min_sharpness_ratio=0.01)
    f = _relocalising(odo, 5_400_000_000)
    T_found = make_T(_rot([0, 1, 0], 7.0), np.array([1.5, 0.0, 2.5]))

    def found_one(f, k, cands, lost_s, dt_ns, T_motion, found, implausible, why, voted=False):
        found.append(("motion model", 8.0, _trk_at(T_found, 10, 10)))
        return "", 10

    odo._try_candidates = found_one
    seen = {}
    odo._report = lambda f, trk: setattr(f, "n_inliers", 10)
    odo._update_map = lambda f, trk: np.array([3])
    odo._keyframe_decision = lambda f, trk, ids, adjust=True: seen.setdefault("adjust", adjust) and False
    odo._kf_ref = 55
    status, reason, is_kf, relocalised = odo._relocalise(f)
    assert status == "TRACKING" and relocalised and reason.startswith("relocalised after 0.40 s lost (motion model")
    assert odo._kept is None and odo.n_relocalised == 1 and odo._delta is None and odo._kf_ref is None
    np.testing.assert_allclose(odo._T_world_rect, T_found, atol=1e-12)
    assert seen["adjust"] is False


# --- raw calibrations, associations ---------------------------------------------------------------------------
def _raw_odo():
    from fpc_ros.core.geometry import R_from_quat
    Kr = np.array([[170.0, 0, 96.0], [0, 160.0, 62.0], [0, 0, 1]])
    D = np.array([-0.2, 0.05, 0.001, -0.001, 0.0])
    T_rl = make_T(R_from_quat([1, 0.02, -0.03, 0.01]), [-0.11, 0.001, -0.0005])
    calib = StereoCalibration.from_raw(W, H, Kr, D, Kr * [[1.01], [1.01], [1]], D * 0.5, T_rl)
    cfg = _cfg()
    return StereoOdometry(calib, cfg, frontend=HeatmapFrontend(ClassicalHeatmap("shi"), cfg.keypoints)), calib


def test_rectify_uses_each_sides_own_maps_and_poses_are_of_the_raw_camera():
    odo, calib = _raw_odo()
    assert not calib.is_rectified and not np.allclose(calib.left.R, calib.left.R.T)
    img = _smooth(3)
    maps = calib.rectification_maps()
    np.testing.assert_array_equal(odo._rectify(img, 0), cv2.remap(img, maps[0], maps[1], cv2.INTER_LINEAR))
    np.testing.assert_array_equal(odo._rectify(img, 1), cv2.remap(img, maps[2], maps[3], cv2.INTER_LINEAR))
    # x_rect = R_left x_raw: the world (the raw left camera at the start) has the pose identity
    np.testing.assert_allclose(odo.T_world_cam, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(odo.T_rect_raw[:3, :3], calib.left.R)
    X_raw = np.array([0.3, -0.2, 4.0])
    np.testing.assert_allclose(odo.T_rect_raw[:3, :3] @ X_raw, calib.left.R @ X_raw)
    np.testing.assert_allclose(odo.K, calib.K_rect) and odo.baseline_m == calib.baseline_m
    # a rectified pose T_world_rect is reported as the raw camera's: T_world_rect @ T_rect_raw
    T = make_T(_rot([0.3, 1.0, 0.2], 15.0), np.array([1.0, 2.0, 3.0]))
    odo._T_world_rect = T
    np.testing.assert_allclose(odo.T_world_cam, T @ odo.T_rect_raw, atol=1e-12)


def test_right_cx_offset_is_the_estimates_only_while_estimated():
    odo = _odo(_cfg(bundle=dict(estimate_right_cx=True)))
    odo.right_cx = types.SimpleNamespace(applied_px=0.7, mean_px=0.6, sigma_px=0.1)
    assert odo.right_cx_offset_px == 0.7
    odo.cfg = _cfg(bundle=dict(estimate_right_cx=False))
    assert odo.right_cx_offset_px == 0.0


def test_associations_pass_their_radius_images_and_the_maps_last_pixels(monkeypatch):
    od = odometry
    cfg = _cfg(tracking=dict(descriptor_radius_px=40.0, klt_window_px=13, klt_levels=2, klt_max_shift_px=25.0))
    lm = LandmarkMap()
    lm.add(lm.add_keyframe(np.eye(4)), np.c_[np.zeros(3), np.zeros(3), np.full(3, 5.0)],
           np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]), np.full(3, 0.1), desc=np.zeros((3, 32), np.uint8))
    lm.observe(np.arange(3), np.array([[7.0, 8.0], [9.0, 10.0], [11.0, 12.0]]))   # last seen off the birth pixel
    feats = Features(np.zeros((4, 2), np.float32), np.ones(4, np.float32), np.zeros((4, 32), np.uint8))
    pred, valid = np.array([[10.0, 20.0], [30.0, 40.0], [50.0, 60.0]]), np.ones(3, bool)
    got = {}
    monkeypatch.setattr(od, "associate_descriptors",
                        lambda p, d, xy, dk, norm, radius, ratio, v: got.update(radius=radius) or ("d", radius))
    monkeypatch.setattr(od, "associate_proximity", lambda p, xy, radius, v: ("p", radius, np.array(p)))
    monkeypatch.setattr(od, "refine_klt", lambda a, b, p0, p1, win, lev, mx: (
        got.update(prev=a, cur=b, p0=np.array(p0), win=win, lev=lev, mx=mx) or (np.array(p1) + 1.0, None)))
    desc = od._DescriptorAssociation(types.SimpleNamespace(norm=cv2.NORM_HAMMING), cfg)
    assert desc.temporal(pred, valid, feats, 8.0, lm, None, None, False) == ("d", 40.0)
    assert desc.temporal(pred, valid, feats, 60.0, lm, None, None, False) == ("d", 60.0)
    assert desc.guided(pred, valid, feats, 2.5, lm) == ("d", 2.5) and desc.rounds == 0
    prox = od._ProximityAssociation(None, cfg)
    prev, cur = np.zeros((H, W), np.uint8), np.ones((H, W), np.uint8)
    kind, radius, p = prox.temporal(pred, valid, feats, 8.0, lm, prev, cur, True)
    assert radius == 8.0 and got["prev"] is prev and got["cur"] is cur
    np.testing.assert_allclose(got["p0"], lm.last_xy)
    assert (got["win"], got["lev"], got["mx"]) == (13, 2, 25.0)
    np.testing.assert_allclose(p, pred + 1.0)                 # associated around the LK-refined predictions
    got.clear()
    kind, radius, p = prox.temporal(pred, valid, feats, 8.0, lm, prev, cur, False)
    assert got == {} and np.array_equal(p, pred)
    kind, radius, p = prox.temporal(pred, valid, feats, 8.0, lm, None, cur, True)   # no previous image: no LK
    assert got == {} and np.array_equal(p, pred)
    assert prox.guided(pred, valid, feats, 2.5, lm)[1] == 2.5


def test_relocalise_refuses_ambiguous_poses_and_votes_only_when_nothing_was_found():
    odo = _lost_odo(min_image_std=1.0, min_sharpness_ratio=0.01, ambiguity_m=0.5)
    f = _relocalising(odo, 5_400_000_000)
    A = make_T(np.eye(3), np.array([0.0, 0.0, 1.0]))
    Bp = make_T(np.eye(3), np.array([3.0, 0.0, 1.0]))
    voted = []
    odo._voted_candidates = lambda fr, T, lost: voted.append(T) or []

    def two(f, k, cands, lost_s, dt_ns, T_motion, found, implausible, why, voted=False):
        found.append(("a", 8.0, _trk_at(A, 10, 10)))
        implausible.append(("b", 8.0, _trk_at(Bp, 10, 10)))
        return "", 10

    odo._try_candidates = two
    odo._consistent = lambda trks: len(trks) < 2
    status, reason, _kf, relocalised = odo._relocalise(f)
    assert status == "LOST" and not relocalised and "ambiguous: a at 8 px, b at 8 px give different poses" in reason
    assert voted == [] and odo._kept is not None
    # a pose only refused by the motion gate: no votes either
    f = _relocalising(odo, 5_450_000_000)

    def refused(f, k, cands, lost_s, dt_ns, T_motion, found, implausible, why, voted=False):
        implausible.append(("b", 8.0, _trk_at(Bp, 10, 10)))
        return "too far", 10

    odo._try_candidates = refused
    status, reason, _kf, relocalised = odo._relocalise(f)
    assert status == "LOST" and voted == []
    # nothing found, nothing refused: the motion model turned by the votes
    f = _relocalising(odo, 5_500_000_000)
    odo._try_candidates = lambda *a, **kw: ("none", 0)
    odo._relocalise(f)
    assert len(voted) == 1
    np.testing.assert_allclose(voted[0], candidate_poses(odo._kept, 5_500_000_000, odo.reloc, _scale_motion)[0][1])


def test_relocalise_keeps_of_the_poses_found_the_one_that_explains_them_best():
    odo = _lost_odo(min_image_std=1.0, min_sharpness_ratio=0.01)
    f = _relocalising(odo, 5_400_000_000)
    A = make_T(np.eye(3), np.array([0.0, 0.0, 1.0]))
    Bp = make_T(np.eye(3), np.array([0.1, 0.0, 1.0]))

    def two(f, k, cands, lost_s, dt_ns, T_motion, found, implausible, why, voted=False):
        found.extend([("a", 8.0, _trk_at(A, 10, 10)), ("b", 16.0, _trk_at(Bp, 8, 10))])
        return "", 10

    odo._try_candidates = two
    odo._consistent = lambda trks: True
    odo._explained = lambda T, trks, tol: 0.9 if np.allclose(T, se3_inverse(Bp)) else 0.5
    odo._report = lambda f, trk: None
    odo._update_map = lambda f, trk: np.array([1])
    odo._keyframe_decision = lambda f, trk, ids, adjust=True: False
    status, reason, _kf, relocalised = odo._relocalise(f)
    assert relocalised and "(b, 16 px)" in reason
    np.testing.assert_allclose(odo._T_world_rect, Bp, atol=1e-12)


def test_blurred_judges_only_a_pose_with_few_inliers_against_the_previous_image():
    odo = _odo(_cfg(relocalise=dict(min_inlier_fraction=0.5, min_sharpness_ratio=0.4)))
    sharp = _smooth(1)
    blurred = cv2.blur(sharp, (1, 31))
    f = _frame(odo, np.zeros((10, 2)), left=blurred)
    f.n_candidates = 10
    assert odo._blurred(f, _trk_at(np.eye(4), 3, 10)) == ""             # no previous image
    odo._prev_left = sharp
    assert odo._blurred(f, _trk_at(np.eye(4), 5, 10)) == ""             # half the candidates: not judged
    why = odo._blurred(f, _trk_at(np.eye(4), 4, 10))
    assert why.startswith("the left image is blurred") and "4 inliers of 10 candidates" in why
    f.left = sharp
    assert odo._blurred(f, _trk_at(np.eye(4), 4, 10)) == ""


def test_initialise_needs_min_inliers_landmarks():
    odo = _odo(_cfg(pose=dict(min_inliers=6)))
    f = _frame(odo, np.zeros((10, 2)))

    def new_kf(n):
        def make(fr, *a):
            _map_scene(odo, n=n)
            return n
        return make

    odo._new_keyframe = new_kf(6)
    status, reason, is_kf = odo._initialise(f)
    assert status == "INITIALIZING" and is_kf and len(odo.map) == 6 and reason == "initialised 6 landmarks from stereo"
    odo.map.clear()
    odo._new_keyframe = new_kf(5)
    status, reason, is_kf = odo._initialise(f)
    assert status == "LOST" and len(odo.map) == 0 and "(need 6)" in reason


def test_lazy_computes_once_and_times_it():
    timings, calls = {}, []
    lazy = odometry._Lazy(lambda: calls.append(1) or np.ones(3), timings, "rectify_right")
    assert timings == {}
    a = lazy()
    assert lazy() is a and calls == [1] and "rectify_right" in timings


def test_step_picks_the_stage_and_carries_the_state_to_the_next_frame():
    odo = _odo()
    img = _smooth(2)
    order = []

    def init(f):
        order.append("init")
        _map_scene(odo, n=10)
        return odometry.TrackingStatus.INITIALIZING, "init", True

    odo._initialise = init
    odo._track = lambda f: order.append(("track", f.dt_ns)) or (odometry.TrackingStatus.TRACKING, "track", False)
    r0 = odo.step(1_000, img, img)
    assert order == ["init"] and r0.status == "INITIALIZING" and odo._dt_prev_ns is None
    r1 = odo.step(1_500, img, img)
    assert order[-1] == ("track", 500) and odo._dt_prev_ns == 500 and odo._last_stamp == 1_500
    assert odo._prev_left is odo.left_rect and r1.lost_s == 0.0 and r1.relocalised is False
    # lost with a kept map: the relocaliser runs; lost_s from the last good frame's stamp
    odo._kept = types.SimpleNamespace(stamp_ns=1_500)
    odo._relocalise = lambda f: order.append("reloc") or (odometry.TrackingStatus.LOST, "reloc", False, False)
    r2 = odo.step(301_500, img, img)
    assert order[-1] == "reloc" and r2.lost_s == pytest.approx(0.0003) and odo._dt_prev_ns == 500
    # a repeated stamp: the reason says so, and the stages run on a reset odometry (no map: initialise)
    odo._kept = None
    r3 = odo.step(301_500, img, img)
    assert order[-1] == "init" and r3.reason.startswith("stamp did not advance") and r3.reason.endswith("; init")
    # one landmark is a map: tracked against
    odo.map.clear()
    _map_scene(odo, n=1)
    odo.step(400_000, img, img)
    assert order[-1] == ("track", 400_000 - 301_500)


def test_measure_right_cx_fuses_one_measurement_of_the_right_cx_window(monkeypatch):
    odo = _odo(_cfg(bundle=dict(right_cx_window_keyframes=2, window_keyframes=5)))
    for i in range(3):
        kf = odo.map.add_keyframe(make_T(np.eye(3), np.array([0.0, 0.0, 0.5 * i])))
        odo.map.add(kf, np.array([[0.0, 0.0, 6.0 + i]]), np.ones((1, 2)), np.full(1, 0.1), x_right=np.array([0.5]))
    got = {}

    def ba(problem, cam, opts):
        got.update(n_poses=len(problem.T_world_cam), opts=opts)
        return types.SimpleNamespace(right_cx_measured_px=0.42, right_cx_measured_info=9.0)

    monkeypatch.setattr(odometry, "bundle_adjust", ba)
    added = []
    odo.right_cx = types.SimpleNamespace(add=lambda px, info: added.append((px, info)))
    odo._measure_right_cx(_frame(odo, np.zeros((0, 2))), None)
    assert got["n_poses"] == 2 and got["opts"].iterations == 0 and got["opts"].measure_right_cx is True
    assert added == [(0.42, 9.0)]


def test_voted_candidates_of_the_odometry_use_its_map_calibration_and_gates(monkeypatch):
    odo = _odo(_cfg(pose=dict(min_inliers=9)))
    X = _map_scene(odo, n=5)
    got = {}
    monkeypatch.setattr(odometry, "voted_candidates", lambda *a: got.update(args=a) or [])
    f = _frame(odo, np.arange(8.0).reshape(4, 2))
    T = make_T(np.eye(3), np.array([1.0, 2.0, 3.0]))
    odo._voted_candidates(f, T, 1.25)
    xyz, T_m, K, size, xy, lost_s, opts, min_z, min_votes = got["args"]
    np.testing.assert_allclose(xyz, X)
    assert T_m is T and K is odo.K and size == (W, H) and lost_s == 1.25 and opts is odo.reloc
    np.testing.assert_allclose(xy, f.feats.xy)
    assert (min_z, min_votes) == (odometry.VOTE_MIN_Z, 9)


@pytest.mark.parametrize("motion", ["constant_velocity", "hold"])
def test_coast_extrapolates_the_kept_motion_or_holds(motion):
    odo = _odo(_cfg(pose=dict(lost_motion=motion)))
    T0, d = make_T(_rot([0.2, 1.0, 0.0], 12.0), np.array([3.0, 1.0, -2.0])), _screw()
    odo._kept = types.SimpleNamespace(T_world_rect=T0, delta=d, dt_prev_ns=100_000_000, stamp_ns=1_000_000_000,
                                      lost_since_ns=1_100_000_000)
    odo._coast(1_250_000_000)
    np.testing.assert_allclose(odo._T_world_rect, T0 @ _scale_motion(d, 2.5) if motion == "constant_velocity" else T0,
                               atol=1e-12)
    odo._kept.delta = None
    odo._coast(1_250_000_000)
    np.testing.assert_allclose(odo._T_world_rect, T0)
    assert odo._T_world_rect is not T0                          # a copy: the kept pose stays as it was


def test_reconfigure_uses_a_given_front_end_and_its_association_and_starts_over():
    odo = _odo()
    _map_scene(odo, n=5)
    odo._delta, odo._last_stamp = _screw(), 123
    orb = DescriptorFrontend("orb")
    odo.reconfigure(odo.cfg, frontend=orb)
    assert odo.frontend is orb and isinstance(odo._assoc, odometry._DescriptorAssociation)
    assert len(odo.map) == 0 and odo._delta is None and odo._last_stamp is None
    # the fields the front end is built from unchanged: the given one is kept
    odo.reconfigure(_cfg(tracking=dict(iterations=3)))
    assert odo.frontend is orb
    # one of them changed: the front end the config names, with its association
    odo.reconfigure(dataclasses.replace(_cfg(tracking=dict(iterations=3)), input_scale=1.5))
    assert isinstance(odo.frontend, HeatmapFrontend)
    assert isinstance(odo._assoc, odometry._ProximityAssociation) and odo._assoc.rounds == 2


def test_result_reports_the_relocalisation_counts_and_the_frames_arrays():
    odo = _odo()
    odo.n_relocalised, odo.n_relocalise_given_up = 3, 2
    f = _frame(odo, np.array([[1.0, 2.0], [3.0, 4.0]]))
    f.n_stereo, f.n_candidates, f.n_inliers, f.reproj_error_px = 7, 6, 5, 0.25
    r = odo._result(f, odometry.TrackingStatus.LOST, "why", True, False, relocalised=True, lost_s=1.5)
    assert (r.n_stereo, r.n_candidates, r.n_inliers, r.reproj_error_px) == (7, 6, 5, 0.25)
    assert (r.n_relocalised, r.n_relocalise_given_up, r.relocalised, r.lost_s) == (3, 2, True, 1.5)
    assert r.is_keyframe is True and r.reason == "why" and r.heatmap is None and r.n_keypoints == 2
    np.testing.assert_array_equal(r.keypoints_xy, [[1.0, 2.0], [3.0, 4.0]])
    assert str(r.status) == "LOST" and r.status == "LOST"
