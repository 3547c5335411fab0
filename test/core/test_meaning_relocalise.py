"""What core/relocalise.py's functions mean, on inputs where a one-line slip shows: images wider than high
with different slopes along x and y, rotations that are not symmetric, fx != fy and cx != cy, several
landmarks with distinct missed counts, radii at and around their switching points."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.geometry import make_T, se3_inverse
from fpc_ros.core.landmarks import LandmarkMap
from fpc_ros.core.odometry import _scale_motion
from fpc_ros.core.relocalise import (KeptMap, RelocaliseOptions, _followed, agree, candidate_poses, keep,
                                     pose_distance, radii_px, scaled_patch_ncc, sharpness, sharpness_ratio,
                                     shift_votes, shifted_pose, voted_candidates)
from fpc_ros.core.tracking import project


def _rot(axis, deg):
    return cv2.Rodrigues(np.asarray(axis, np.float64) / np.linalg.norm(axis) * np.radians(deg))[0]


def _ramp(w, h, ax, ay):
    """(h, w) uint8 image ax * x + ay * y (no wrap for the sizes used)."""
    y, x = np.mgrid[0:h, 0:w]
    return (ax * x + ay * y).astype(np.uint8)


def _kept(left=None, **kw):
    base = dict(map=LandmarkMap(), T_world_rect=np.eye(4), delta=None, dt_prev_ns=None, left=left, stamp_ns=0,
                lost_since_ns=0)
    base.update(kw)
    return KeptMap(**base)


# --- sharpness / sharpness_ratio ---------------------------------------------------------------------------
def test_sharpness_is_the_mean_step_along_x_then_along_y_of_the_image_subsampled_by_two():
    img = _ramp(60, 40, 3, 1)  # W != H, a different slope each way
    assert sharpness(img) == pytest.approx((6.0, 2.0))  # every other pixel: 2 x the slope
    assert sharpness(img.T.copy()) == pytest.approx((2.0, 6.0))


def test_sharpness_ratio_is_the_smaller_of_the_per_direction_ratios():
    kept = _kept(_ramp(60, 40, 3, 1))        # (6, 2)
    now = _ramp(60, 40, 1, 2)                # (2, 4): ratios 1/3 along x, 2 along y
    assert sharpness_ratio(now, kept) == pytest.approx(1.0 / 3.0)
    assert kept.sharpness == pytest.approx((6.0, 2.0))   # cached on first use
    # the cached value is what is compared (not the image again)
    kept.sharpness = (4.0, 1.0)
    assert sharpness_ratio(now, kept) == pytest.approx(0.5)
    assert sharpness_ratio(now, _kept(None)) == float("inf")


# --- keep ------------------------------------------------------------------------------------------------
def _map_with_missed(missed):
    """A map of len(missed) landmarks (one keyframe) whose missed counts are ``missed``."""
    lm = LandmarkMap()
    kf = lm.add_keyframe(np.eye(4))
    n = len(missed)
    lm.add(kf, np.c_[np.arange(n), np.zeros(n), np.full(n, 5.0)], np.c_[np.arange(n) * 10.0, np.ones(n)],
           np.full(n, 0.1))
    for k in range(max(missed)):
        rows = np.array([i for i, m in enumerate(missed) if m <= max(missed) - 1 - k], np.int64)
        lm.observe(rows, lm.last_xy[rows])
    assert lm.missed.tolist() == list(missed)
    return lm


@pytest.mark.parametrize("max_landmarks, kept_missed", [(3, [0, 1, 0]), (2, [0, 0]), (4, [0, 2, 1, 0]),
                                                        (6, [3, 0, 2, 1, 0, 5]), (5, [3, 0, 2, 1, 0])])
def test_keep_holds_the_most_recently_seen_landmarks(max_landmarks, kept_missed):
    lm = _map_with_missed([3, 0, 2, 1, 0, 5])
    ids = lm.ids.copy()
    out = keep(lm, max_landmarks)
    assert out is lm
    assert lm.missed.tolist() == kept_missed
    assert set(lm.ids.tolist()) <= set(ids.tolist())


# --- radii_px --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("lost_s, radii", [
    (0.2, [6.0, 12.0, 24.0, 40.0]),           # widened to 6 < 2 x 4: no small radius first
    (0.4, [4.0, 8.0, 16.0, 32.0, 40.0]),      # widened to exactly 2 x 4: the small one first
    (1.0, [4.0, 14.0, 28.0, 40.0]),
    (10.0, [4.0, 40.0]),                      # capped at the widest
    (-1.0, [4.0, 8.0, 16.0, 32.0, 40.0]),     # a negative time counts as none
])
def test_radii_px_by_hand(lost_s, radii):
    opts = RelocaliseOptions(radius_px=4.0, growth_px_per_s=10.0, max_radius_px=40.0)
    assert radii_px(lost_s, opts) == pytest.approx(radii)


# --- _followed / candidate_poses ----------------------------------------------------------------------------
def _delta():
    return make_T(_rot([0.2, 1.0, -0.1], 4.0), np.array([0.05, -0.02, 0.4]))


def test_followed_repeats_the_whole_steps_and_scales_only_the_fraction():
    d = _delta()
    calls = []

    def scale(delta, s):
        calls.append(s)
        return _scale_motion(delta, s)

    np.testing.assert_allclose(_followed(d, 3.0, scale), d @ d @ d, atol=1e-12)
    assert calls == []
    np.testing.assert_allclose(_followed(d, 2.5, scale), d @ d @ _scale_motion(d, 0.5), atol=1e-12)
    assert calls == [pytest.approx(0.5)]
    np.testing.assert_allclose(_followed(d, 0.25, scale), _scale_motion(d, 0.25), atol=1e-12)
    np.testing.assert_allclose(_followed(d, 0.0, scale), np.eye(4), atol=1e-12)


def test_candidate_poses_motion_model_turns_about_the_cameras_vertical_axis():
    T0 = make_T(_rot([1.0, 0.3, 0.5], 40.0), np.array([3.0, -1.0, 2.0]))   # not symmetric, not upright
    yaw_step = make_T(_rot([0, 1, 0], 2.0), np.array([0.0, 0.0, 0.5]))    # turns about the camera's y
    opts = RelocaliseOptions(turn_deg_per_s=10.0, ambiguity_deg=3.0, keyframe_candidates=2)
    lm = LandmarkMap()
    kfs = [lm.add_keyframe(make_T(np.eye(3), np.array([0.0, 0.0, float(i)]))) for i in range(4)]
    kept = _kept(map=lm, T_world_rect=T0, delta=yaw_step, dt_prev_ns=100_000_000, stamp_ns=1_000_000_000)
    out = candidate_poses(kept, 1_350_000_000, opts, _scale_motion)   # 0.35 s: s = 3.5, yaw 3.5 deg
    names = [n for n, _T in out]
    assert names == ["motion model", "motion model turned -4 deg", "motion model turned +4 deg", "last pose",
                     f"keyframe {kfs[3]}", f"keyframe {kfs[2]}"]
    Tm = out[0][1]
    np.testing.assert_allclose(Tm, T0 @ _scale_motion(yaw_step, 3.5), atol=1e-12)
    for (_n, T), sign in zip(out[1:3], (-1.0, 1.0)):
        # relative to the motion model's heading, turned by -/+ 3.5 deg about the camera's own y axis
        np.testing.assert_allclose(Tm[:3, :3].T @ T[:3, :3], _rot([0, 1, 0], sign * 3.5), atol=1e-9)
    # an arc: the turn towards +x (Ry(+a) turns the optical axis towards +x) ends further to +x of the last
    # good camera than the turn towards -x, both about as far ahead as the motion model
    side = [(T0[:3, :3].T @ (T[:3, 3] - T0[:3, 3])) for _n, T in out[1:3]]
    assert side[1][0] - side[0][0] > 0.05
    ahead = (T0[:3, :3].T @ (Tm[:3, 3] - T0[:3, 3]))[2]
    assert [s[2] for s in side] == [pytest.approx(ahead, rel=0.01)] * 2
    np.testing.assert_allclose(out[3][1], T0)
    np.testing.assert_allclose(out[4][1], lm.keyframe(kfs[3]).T_world_rect)


def test_candidate_poses_turns_from_ambiguity_deg_on_and_needs_a_motion():
    opts = RelocaliseOptions(turn_deg_per_s=10.0, ambiguity_deg=3.0)
    kept = _kept(delta=_delta(), dt_prev_ns=100_000_000, stamp_ns=0)
    assert len(candidate_poses(kept, 300_000_000, opts, _scale_motion)) == 4   # 3 deg: turned
    assert len(candidate_poses(kept, 290_000_000, opts, _scale_motion)) == 2   # 2.9 deg: not
    for k in (_kept(delta=None, dt_prev_ns=100_000_000), _kept(delta=_delta(), dt_prev_ns=None),
              _kept(delta=_delta(), dt_prev_ns=0)):
        assert [n for n, _T in candidate_poses(k, 300_000_000, opts, _scale_motion)] == ["last pose"]


# --- shifted_pose / shift_votes / voted_candidates ---------------------------------------------------------------
K = np.array([[300.0, 0, 170.0], [0, 250.0, 95.0], [0, 0, 1]])   # fx != fy, cx != cy
SIZE = (360, 200)                                                # (W, H), W != H


def _pixel_after(T_world_rect, X_world):
    uv, _z = project(np.atleast_2d(X_world), se3_inverse(T_world_rect), K)
    return uv[0]


@pytest.mark.parametrize("du, dv", [(25.0, 0.0), (0.0, -18.0), (-40.0, 0.0), (0.0, 30.0)])
def test_shifted_pose_moves_what_the_principal_point_sees_by_du_dv(du, dv):
    T = make_T(_rot([0.3, -1.0, 0.2], 25.0), np.array([1.0, 2.0, -0.5]))
    X = T[:3, :3] @ np.array([0.0, 0.0, 7.0]) + T[:3, 3]   # on the optical axis
    np.testing.assert_allclose(_pixel_after(T, X), [170.0, 95.0], atol=1e-9)
    np.testing.assert_allclose(_pixel_after(shifted_pose(T, du, dv, 0.0, K), X), [170.0 + du, 95.0 + dv],
                               atol=1e-6)


def test_shifted_pose_rolls_the_image_as_shift_votes_counts_a_roll():
    Kr = np.array([[280.0, 0, 170.0], [0, 280.0, 95.0], [0, 0, 1]])
    T = make_T(_rot([0.3, -1.0, 0.2], 25.0), np.array([1.0, 2.0, -0.5]))
    X = T[:3, :3] @ np.array([60.0 / 280.0 * 5.0, 0.0, 5.0]) + T[:3, 3]   # 60 px right of the principal point
    uv, _z = project(X[None], se3_inverse(shifted_pose(T, 0.0, 0.0, 10.0, Kr)), Kr)
    a = np.radians(10.0)
    # shift_votes rolls the predictions by p' = R(roll) (p - c) + c
    np.testing.assert_allclose(uv[0], [170.0 + 60.0 * np.cos(a), 95.0 + 60.0 * np.sin(a)], atol=1e-6)


def _pattern(n, seed, x0=30.0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(x0, SIZE[0] - 30, n), rng.uniform(25, SIZE[1] - 25, n)]


@pytest.mark.parametrize("x0", [30.0, 215.0])   # 215: only right of x = H, where (W, H) read as (H, W) sees nothing
def test_shift_votes_finds_the_shift_of_the_whole_pattern(x0):
    uv = _pattern(60, 1, x0)
    rng = np.random.default_rng(2)
    xy = np.r_[uv + [23.0, -11.0] + rng.normal(0, 0.3, uv.shape), _pattern(40, 3)]
    peaks = shift_votes(uv, xy, K, SIZE, max_shift_px=60.0, bin_px=8.0, max_roll_deg=0.0)
    z, votes, du, dv, roll = peaks[0]
    assert (du, dv) == (pytest.approx(23.0, abs=1.0), pytest.approx(-11.0, abs=1.0))
    assert roll == 0.0 and votes >= 60 and z > 6.0
    assert len(peaks) == 2 and peaks[1][0] < z


def test_shift_votes_subsamples_to_max_points_from_the_first_to_the_last():
    # 12 predictions, only the last one near the one keypoint: with max_points 11 it still votes
    uv = np.r_[np.c_[np.linspace(20.0, 80.0, 11), np.full(11, 40.0)], [[300.0, 150.0]]]
    xy = np.array([[310.0, 146.0]])
    z, votes, du, dv, roll = shift_votes(uv, xy, K, SIZE, max_shift_px=30.0, bin_px=4.0, max_roll_deg=0.0,
                                         max_points=11)[0]
    assert votes == 1 and (du, dv) == (pytest.approx(10.0), pytest.approx(-4.0))


def test_shift_votes_finds_the_roll_of_the_pattern_with_its_sign():
    uv = _pattern(80, 4)
    c = K[:2, 2]
    a = np.radians(4.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    xy = (uv - c) @ R.T + c
    z, votes, du, dv, roll = shift_votes(uv, xy, K, SIZE, max_shift_px=40.0, bin_px=6.0, max_roll_deg=8.0)[0]
    step = np.degrees(2 * 6.0 / float(np.abs(np.r_[uv - c, xy - c]).max()))
    assert abs(roll - 4.0) <= step / 2 + 1e-9
    assert votes >= 60
    # about the principal point (cx, cy): no shift left over
    assert abs(du) <= 2.0 and abs(dv) <= 2.0


def test_voted_candidates_turn_the_motion_model_onto_the_true_pose():
    rng = np.random.default_rng(5)
    T_true = make_T(_rot([0.1, 1.0, 0.05], 15.0), np.array([0.5, 0.2, 1.0]))
    X_cam = np.c_[rng.uniform(-6, 6, 150), rng.uniform(-3, 3, 150), rng.uniform(6, 20, 150)]
    X = X_cam @ T_true[:3, :3].T + T_true[:3, 3]
    uv, _z = project(X, se3_inverse(T_true), K)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < SIZE[0]) & (uv[:, 1] >= 0) & (uv[:, 1] < SIZE[1])
    # the motion model missed a turn of 6 deg to the left and a tilt: it looks elsewhere from the same place
    T_motion = T_true @ make_T(_rot([0.2, 1.0, 0.0], 6.0), np.zeros(3))
    opts = RelocaliseOptions(turn_deg_per_s=10.0, ambiguity_deg=3.0, radius_px=6.0)
    out = voted_candidates(X, T_motion, K, SIZE, uv[inside], 1.5, opts, min_z=6.0, min_votes=20)
    assert out
    dt, dr = pose_distance(out[0][1], T_true)
    assert dt < 1e-9 and dr < 0.5
    _dt, dr_motion = pose_distance(T_motion, T_true)
    assert dr_motion > 5.0
    assert voted_candidates(X, T_motion, K, SIZE, uv[inside], 1.5, opts, min_z=6.0, min_votes=10_000) == []


@pytest.mark.parametrize("lost_s, found", [(0.5, False), (1.2, True)])
def test_voted_candidates_search_a_turn_of_turn_deg_per_s_times_the_time_lost(lost_s, found):
    """fx = 2 fy: the widest shift is fx tan(turn); a 7.5 deg turn (53 px) is beyond 5 deg and within 12."""
    Kw = np.array([[400.0, 0, 180.0], [0, 200.0, 100.0], [0, 0, 1]])
    rng = np.random.default_rng(6)
    T_true = make_T(_rot([0.1, 1.0, 0.05], 15.0), np.array([0.5, 0.2, 1.0]))
    X_cam = np.c_[rng.uniform(-6, 6, 150), rng.uniform(-3, 3, 150), rng.uniform(6, 20, 150)]
    X = X_cam @ T_true[:3, :3].T + T_true[:3, 3]
    uv, _z = project(X, se3_inverse(T_true), Kw)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < SIZE[0]) & (uv[:, 1] >= 0) & (uv[:, 1] < SIZE[1])
    T_motion = T_true @ make_T(_rot([0.0, 1.0, 0.0], 7.5), np.zeros(3))
    opts = RelocaliseOptions(turn_deg_per_s=10.0, ambiguity_deg=3.0, radius_px=4.0)
    out = voted_candidates(X, T_motion, Kw, SIZE, uv[inside], lost_s, opts, min_z=6.0, min_votes=20)
    near = [T for _n, T in out if pose_distance(T, T_true)[1] < 0.5]
    assert bool(near) == found


# --- pose_distance / agree ------------------------------------------------------------------------------------
def test_pose_distance_is_metres_and_degrees_of_the_relative_motion():
    Ta = make_T(_rot([1.0, 2.0, 0.5], 50.0), np.array([1.0, -2.0, 0.3]))
    Tb = Ta @ make_T(_rot([0.0, 0.6, 0.8], 30.0), np.array([1.0, 2.0, 2.0]))
    assert pose_distance(Ta, Tb) == (pytest.approx(3.0), pytest.approx(30.0))


def test_agree_checks_every_pair_with_both_bounds_inclusive():
    opts = RelocaliseOptions(ambiguity_m=0.5, ambiguity_deg=3.0)
    T0 = make_T(_rot([1.0, 0.2, 0.1], 20.0), np.array([1.0, 1.0, 1.0]))

    def at(m, deg):
        return T0 @ make_T(_rot([0.3, 1.0, 0.0], deg) if deg else np.eye(3), np.array([m, 0.0, 0.0]))

    assert agree([T0], opts) and agree([], opts)
    assert agree([T0, at(0.3, 0.0), at(0.0, 2.0)], opts)
    assert not agree([T0, at(0.3, 0.0), at(-0.3, 0.0)], opts)       # 0-1, 0-2 within; 1-2 0.6 m apart
    assert not agree([T0, at(0.0, 2.0), at(0.0, -2.0)], opts)       # 1-2 4 deg apart
    assert not agree([T0, at(0.51, 0.0)], opts)
    assert not agree([T0, at(0.0, 3.1)], opts)                      # rotation alone, well inside ambiguity_m
    assert agree([T0, at(0.0, 2.9)], opts)
    # on the bound: exactly 0.5 m apart (no rotation, exact arithmetic) still agrees
    Ta, Tb = make_T(np.eye(3), np.array([1.0, 1.0, 1.0])), make_T(np.eye(3), np.array([1.5, 1.0, 1.0]))
    assert pose_distance(Ta, Tb)[0] == 0.5
    assert agree([Ta, Tb], opts)


# --- scaled_patch_ncc -------------------------------------------------------------------------------------------
def _texture(w, h, seed):
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0).clip(0, 255).astype(np.uint8)


def test_scaled_patch_ncc_matches_a_landmark_come_closer_at_its_scale():
    img0 = _texture(90, 60, 0)
    img1 = cv2.resize(img0, (180, 120), interpolation=cv2.INTER_LINEAR)   # everything twice as large
    xy0 = np.array([[30.0, 20.0], [55.5, 35.0], [70.0, 25.0]])
    xy1 = 2.0 * (xy0 + 0.5) - 0.5
    at2 = scaled_patch_ncc(img0, xy0, img1, xy1, np.full(3, 2.0), 4)
    at1 = scaled_patch_ncc(img0, xy0, img1, xy1, np.ones(3), 4)
    at05 = scaled_patch_ncc(img0, xy0, img1, xy1, np.full(3, 0.5), 4)
    assert (at2 > 0.97).all()
    assert (at1 < at2 - 0.1).all() and (at05 < at2 - 0.1).all()
    # the same the other way round: img1's patch half as wide
    back = scaled_patch_ncc(img1, xy1, img0, xy0, np.full(3, 0.5), 8)
    assert (back > 0.9).all()


def test_scaled_patch_ncc_is_nan_where_a_patch_leaves_its_image_or_the_input_is_bad():
    w, h, r = 90, 60, 3
    img0 = _texture(w, h, 1)
    img1 = _texture(w, h, 1)
    xy = np.array([[r, r], [w - 1 - r, h - 1 - r], [w - 1 - r, h - r], [w - r, h - 1 - r], [r - 1, 30.0],
                   [40.0, r - 0.5], [40.0, 30.0], [40.0, 30.0], [40.0, 30.0], [np.nan, 30.0]], np.float64)
    scale = np.array([1, 1, 1, 1, 1, 1, 0.0, np.inf, 1, 1], np.float64)
    out = scaled_patch_ncc(img0, xy, img1, xy, scale, r)
    np.testing.assert_allclose(out[[0, 1, 8]], 1.0, atol=1e-6)   # the same image: 1, up to the last pixel
    assert np.isnan(out[[2, 3, 4, 5, 6, 7, 9]]).all()
    # the second patch leaves its image at scale 2 only: h - 1 - 2 r < y <= h - 1 - r
    y = h - 1 - 1.5 * r
    two = scaled_patch_ncc(img0, [[40.0, y], [40.0, y]], img1, [[40.0, y], [40.0, y]], [1.0, 2.0], r)
    assert np.isfinite(two[0]) and np.isnan(two[1])
    flat = np.full((h, w), 77, np.uint8)
    assert np.isnan(scaled_patch_ncc(flat, [[40.0, 30.0]], img1, [[40.0, 30.0]], [1.0], r)).all()
    assert scaled_patch_ncc(img0, np.zeros((0, 2)), img1, np.zeros((0, 2)), np.zeros(0), r).shape == (0,)


def test_scaled_patch_ncc_compares_at_the_given_positions_in_each_image():
    img0 = _texture(120, 70, 2)
    img1 = np.zeros_like(img0)
    img1[5:, 9:] = img0[:-5, :-9]            # img0 moved by (+9, +5)
    xy0 = np.array([[40.0, 30.0], [80.0, 20.0]])
    good = scaled_patch_ncc(img0, xy0, img1, xy0 + [9.0, 5.0], np.ones(2), 4)
    swapped = scaled_patch_ncc(img0, xy0, img1, xy0 + [5.0, 9.0], np.ones(2), 4)
    np.testing.assert_allclose(good, 1.0, atol=1e-6)
    assert (swapped < 0.8).all()

