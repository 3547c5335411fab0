"""StereoOdometry behaviour the main odometry tests leave open (box scene, exact poses): the depth-weighted
final refinement and a descriptor front end track; the step's timings are real durations; a masked
prediction is never associated; a landmark behind the camera is never associated; a prediction a radius
outside the image is not associated; the NCC sample of the inliers; LK only where asked for; the
relocalisation's LK-refined first radius, its widening radii, its reason when refused, the frames that do
not count as failed; the polished pose is a fixed point of the guided refinement."""
import dataclasses
import re
import time
import types

import cv2
import numpy as np
import pytest

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.frontends import Features
from fpc_ros.core import odometry
from fpc_ros.core.geometry import make_T, rotation_angle, se3_inverse
from fpc_ros.core.odometry import NCC_SAMPLE, StereoOdometry, TrackingStatus, _ncc_rows, _ProximityAssociation, _Track
from fpc_ros.core.relocalise import RelocaliseOptions, pose_distance, radii_px
from fpc_ros.core.tracking import project

import vo_scene as scene  # test/core is on sys.path (pytest prepend import mode)

W, H, FX, B = 480, 300, 340.0, 0.12
DT = 50_000_000


def _count_calls(monkeypatch, name):
    """Counts the calls of core.odometry's ``name`` per frame: the list returned gets a 0 appended by the test
    before each frame, and each call adds 1 to its last entry (the real function still runs)."""
    calls, real = [], getattr(odometry, name)

    def spy(*a, **kw):
        calls[-1] += 1
        return real(*a, **kw)

    monkeypatch.setattr(odometry, name, spy)
    return calls


@pytest.fixture(scope="module")
def box12():
    """13 frames of the box scene, 0.25 m apart (the relocalisation cases need a gap and frames after it)."""
    cal = StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B)
    tex = scene.textures(0)
    Ts = scene.trajectory(13, speed_m=0.25)
    return cal, Ts, [scene.stereo_pair(T, cal.K_rect, (W, H), B, tex) for T in Ts]


@pytest.fixture(scope="module")
def box(box12):
    cal, Ts, frames = box12
    return cal, Ts[:6], frames[:6]   # scene.trajectory(6) is the first 6 poses of trajectory(13)


def _run(cal, cfg, frames):
    vo = StereoOdometry(cal, cfg)
    return vo, [vo.step(k * DT, *lr) for k, lr in enumerate(frames)]


def _errors(res, Ts):
    """Largest position (m) and rotation (deg) error of the estimate against the truth, both from frame 0."""
    gt = se3_inverse(Ts[0]) @ Ts
    est = se3_inverse(res[0].T_world_cam) @ np.array([r.T_world_cam for r in res])
    dp = max(np.linalg.norm(e[:3, 3] - g[:3, 3]) for e, g in zip(est, gt))
    dr = max(np.degrees(rotation_angle(g[:3, :3].T @ e[:3, :3])) for e, g in zip(est, gt))
    return dp, dr


def test_depth_weighted_refinement_tracks_the_box(box):
    cal, Ts, frames = box
    base = OdometryConfig(frontend="classical")
    cfg = dataclasses.replace(base, pose=dataclasses.replace(base.pose, depth_weighting=True))
    _, res = _run(cal, cfg, frames)
    assert all(r.status == TrackingStatus.TRACKING for r in res[1:]), [r.reason for r in res]
    dp, dr = _errors(res, Ts)
    assert dp < 0.02 and dr < 0.2, (dp, dr)      # 1.25 m travelled


@pytest.mark.parametrize("frontend", ["orb", "sift"])
def test_a_descriptor_front_end_tracks_the_box_with_metric_depth(box, frontend):
    cal, Ts, frames = box
    vo, res = _run(cal, OdometryConfig(frontend=frontend), frames)
    assert all(r.status == TrackingStatus.TRACKING for r in res[1:]), [r.reason for r in res]
    assert res[0].n_stereo > 30
    dp, dr = _errors(res, Ts)
    assert dp < 0.03 and dr < 0.3, (dp, dr)
    # the stereo depths are the scene's: every inlier landmark lies on one of the box's planes
    P = (Ts[-1][:3, :3] @ res[-1].landmarks_cam.T.astype(np.float64)).T + Ts[-1][:3, 3]  # the box's frame
    d = np.min([np.abs(P @ np.array(n, float) - c) for n, c in scene.PLANES], axis=0)
    assert len(P) > 20 and np.median(d) < 0.05, np.median(d)


def test_timings_are_the_step_durations_in_milliseconds(box):
    cal, _, frames = box
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical", stereo=dataclasses.replace(
        OdometryConfig().stereo, mode="keypoints")))
    for k, (left, right) in enumerate(frames[:4]):
        t0 = time.perf_counter()
        r = vo.step(k * DT, left, right)
        wall_ms = (time.perf_counter() - t0) * 1e3
        tm = r.timings_ms
        assert {"rectify", "frontend", "total"} <= set(tm), tm
        if k == 0:
            assert {"frontend_right", "stereo"} <= set(tm), tm
        if k > 0:
            assert {"tracking", "pose"} <= set(tm), tm
        for name, v in tm.items():
            assert np.isfinite(v) and 0.0 <= v <= tm["total"] <= wall_ms + 1e-6, (name, v, tm, wall_ms)
        # the stages are most of the step (milliseconds, not seconds or microseconds)
        parts = sum(v for n, v in tm.items() if n != "total")
        assert parts >= 0.3 * tm["total"], tm


def test_a_prediction_masked_invalid_is_never_associated():
    assoc = _ProximityAssociation(None, OdometryConfig(frontend="classical"))
    pred = np.array([[100.0, 100.0], [200.0, 50.0], [300.0, 250.0]])
    feats = Features(xy=pred.astype(np.float32) + 0.5, score=np.ones(3, np.float32))
    valid = np.array([True, False, True])
    for li, kj in (assoc.guided(pred, valid, feats, 3.0, None),
                   assoc.temporal(pred, valid, feats, 3.0, None, None, None, False)):
        assert sorted(zip(li.tolist(), kj.tolist())) == [(0, 0), (2, 2)]


def test_a_landmark_behind_the_camera_is_never_associated(box):
    """The map's points mirrored through the camera centre project onto the same pixels (a pinhole
    camera divides by z): none of them may be matched to the frame's keypoints."""
    cal, _, frames = box
    vo, res = _run(cal, OdometryConfig(frontend="classical"), frames[:2])
    assert res[1].status == TrackingStatus.TRACKING
    T_cw = se3_inverse(vo._T_world_rect)
    f = vo._begin(2 * DT, *frames[1])
    li, _ = vo._associate(f, T_cw, 4.0, None)
    assert len(li) > 50                                       # in front: associated
    Xc = (T_cw[:3, :3] @ vo.map.xyz_world.T).T + T_cw[:3, 3]
    T_wc = vo._T_world_rect
    mirrored = (T_wc[:3, :3] @ (-Xc).T).T + T_wc[:3, 3]
    vo.map.set_positions(vo.map.ids, mirrored)
    li, _ = vo._associate(f, T_cw, 4.0, None)
    assert len(li) == 0


def test_orb_stereo_matches_by_hamming_distance(box):
    """ORB's binary descriptors are compared by Hamming distance: the first keyframe's stereo matches
    are exactly those of match_descriptors under NORM_HAMMING on the same keypoints."""
    import cv2

    from fpc_ros.core.stereo import match_descriptors
    cal, _, frames = box
    cfg = OdometryConfig(frontend="orb")
    vo = StereoOdometry(cal, cfg)
    f = vo._begin(0, *frames[0])
    right = f.right()
    rf = vo.frontend(right)
    want = match_descriptors(f.feats.xy, f.feats.desc, rf.xy, rf.desc, cv2.NORM_HAMMING, vo.K, vo.baseline_m,
                             cfg.stereo, left=f.left, right=right)
    l2 = match_descriptors(f.feats.xy, f.feats.desc, rf.xy, rf.desc, cv2.NORM_L2, vo.K, vo.baseline_m,
                           cfg.stereo, left=f.left, right=right)
    assert len(want) != len(l2)        # the norm matters on this scene
    assert vo.step(0, *frames[0]).n_stereo == len(want)


def test_a_keyframe_observes_its_landmarks_at_the_right_image_x_of_their_disparity(box):
    """Each observation at a keyframe keeps the right image's x: left x minus the stereo disparity
    f B / z of the landmark in that keyframe (what the bundle adjustment's right residual reads)."""
    cal, _, frames = box
    vo, res = _run(cal, OdometryConfig(frontend="classical"), frames[:1])
    w = vo.map.window(1)
    assert len(w.obs_lm) > 50 and np.isfinite(w.obs_x_right).all()
    T_kw = se3_inverse(w.T_world_rect[0])
    Xc = (T_kw[:3, :3] @ w.xyz_world[w.obs_lm].T).T + T_kw[:3, 3]
    np.testing.assert_allclose(w.obs_xy[:, 0] - w.obs_x_right, FX * B / Xc[:, 2], rtol=1e-6, atol=1e-6)



class _FixedRightCx:
    """A right_cx estimate that has settled: offset applied, estimate and sigma fixed."""

    applied_px, mean_px, sigma_px = 1.5, 1.4, 0.1

    def add(self, offset_px, info):
        pass


def test_new_landmarks_use_the_applied_right_cx_offset_and_the_result_reports_it(box):
    """With an offset of 1.5 px in use, landmarks are triangulated from the measured disparity plus 1.5
    px (z = f B / (d + 1.5)), while the right x observation stays the measured one."""
    cal, _, frames = box
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"))
    vo.right_cx = _FixedRightCx()
    r = vo.step(0, *frames[0])
    assert (r.right_cx_offset_px, r.right_cx_estimate_px, r.right_cx_sigma_px) == (1.5, 1.4, 0.1)
    w = vo.map.window(1)
    assert len(w.obs_lm) > 50
    T_kw = se3_inverse(w.T_world_rect[0])
    Xc = (T_kw[:3, :3] @ w.xyz_world[w.obs_lm].T).T + T_kw[:3, 3]
    np.testing.assert_allclose(Xc[:, 2], FX * B / (w.obs_xy[:, 0] - w.obs_x_right + 1.5), rtol=1e-6)


def test_ncc_rows_are_up_to_ncc_sample_of_the_rows_spread_from_first_to_last():
    for n in (1, 2, 5, NCC_SAMPLE - 1, NCC_SAMPLE, NCC_SAMPLE + 1, 100, 1000):
        rows = 3 * np.arange(n) + 7                       # row indices, increasing
        got = _ncc_rows(rows)
        m = min(NCC_SAMPLE, n)
        assert len(got) == m and len(set(got.tolist())) == m, (n, got)
        assert got[0] == rows[0] and got[-1] == rows[-1] and set(got.tolist()) <= set(rows.tolist())
        if m > 1:   # evenly spread: every gap within one row of (n - 1) / (m - 1) rows
            gaps = np.diff(got) / 3
            assert np.all(np.abs(gaps - (n - 1) / (m - 1)) <= 1.0), (n, gaps)


@pytest.mark.parametrize("x, y, kept", [
    (-244.0, 0.0, False), (-243.5, 0.0, True),       # left edge: x = -4 is radius 4 px out, x = -3.5 is not
    (244.0, 0.0, False), (243.5, 0.0, True),         # right: x = w + 4, w + 3.5
    (0.0, -154.0, False), (0.0, -153.5, True),       # top: y = -4, -3.5
    (0.0, 154.0, False), (0.0, 153.5, True),         # bottom: y = h + 4, h + 3.5
])
def test_a_prediction_radius_or_more_outside_the_image_is_not_associated(x, y, kept):
    """A landmark at (x, y, 340) m in front of the camera at the origin projects to (240 + x, 150 + y), exactly
    (fx = 340); a keypoint 0.5 px towards the image from it is within the radius (4 px) either way."""
    vo = StereoOdometry(StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B), OdometryConfig(frontend="classical"))
    kf = vo.map.add_keyframe(np.eye(4))
    vo.map.add(kf, np.array([[x, y, 340.0]]), np.zeros((1, 2)), np.ones(1))
    u, v = 240.0 + x, 150.0 + y
    kp = np.array([[u - 0.5 * np.sign(x), v - 0.5 * np.sign(y)]], np.float32)
    f = types.SimpleNamespace(feats=Features(xy=kp, score=np.ones(1, np.float32)))
    li, kj = vo._associate(f, np.eye(4), 4.0, None)
    assert (len(li) == 1) == kept, (u, v, li)


def test_without_lk_refinement_only_the_bootstrap_frame_is_lk_refined(box, monkeypatch):
    """tracking.refine 'none' (the default): LK refines the predictions only on the first frame after the
    initialisation (bootstrap_klt, no motion prior yet), never on a frame with a motion prior, whose
    re-association rounds follow the estimated pose alone."""
    cal, _, frames = box
    calls = _count_calls(monkeypatch, "refine_klt")
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"))
    for k in range(5):
        calls.append(0)
        assert vo.step(k * DT, *frames[k]).status != TrackingStatus.LOST
    assert calls == [0, 1, 0, 0, 0], calls


def _gap(box12, opts, n_black=3, skip=1):
    """Frames 0-5, n_black black frames, then the frames 'skip' further on than the stamps say (the camera
    went on faster during the gap). Returns (odometry, results)."""
    cal, _, frames = box12
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"), relocalise=opts)
    black = np.zeros((H, W), np.uint8)
    seq = frames[:6] + [(black, black)] * n_black + frames[6 + n_black + skip:8 + n_black + skip]
    return vo, [vo.step(k * DT, *lr) for k, lr in enumerate(seq)]


def test_after_a_short_gap_each_candidate_finds_the_pose_at_its_first_lk_refined_radius(box12):
    """Lost 0.2 s (< relocalise.klt_max_lost_s): the first radius's predictions are LK-refined from the last
    good image, so even the last good pose, 1.25 m behind, leads to the pose at its first radius."""
    opts = RelocaliseOptions()
    vo, res = _gap(box12, opts)
    assert res[9].relocalised and res[9].reason.startswith("relocalised after 0.20 s lost (motion model, 10 px)")
    first = radii_px(0.2, opts)[0]
    assert [(t[0], t[1], t[5]) for t in vo.relocalise_tries] == [
        ("motion model", first, "found"), ("last pose", first, "found"), ("keyframe 1", first, "found")]


def test_without_lk_a_candidate_is_tried_under_each_widening_radius(box12):
    """klt_max_lost_s below the time lost: no LK; the last good pose (1.25 m behind) is refused at every
    radius of radii_px, and each wider radius associates more candidates; the motion model's finds the pose."""
    opts = RelocaliseOptions(klt_max_lost_s=0.01)
    vo, res = _gap(box12, opts)
    assert res[9].relocalised and res[9].reason.startswith("relocalised after 0.20 s lost (motion model, 10 px)")
    tries = vo.relocalise_tries
    assert tries[0][0] == "motion model" and tries[0][5] == "found"
    last = [t for t in tries if t[0] == "last pose"]
    assert [t[1] for t in last] == radii_px(0.2, opts)
    assert all(t[5].startswith("the patches of ") for t in last), [t[5] for t in last]
    n_cand = [t[3] for t in last]
    assert all(a < b for a, b in zip(n_cand, n_cand[1:])), n_cand


@pytest.mark.parametrize("klt_max_lost_s", [3.0, 0.01])
def test_the_frame_after_a_relocalisation_tracks(box12, klt_max_lost_s):
    """Relocalised after 0.2 s lost (the camera went 0.5 m further than the motion model says), with or
    without LK: the next frame tracks. The patch check judges only the inliers seen in the previous frame:
    the kept landmarks the relocalised frame did not see have their last position in the last good image,
    1.5 m behind (compared with the previous frame's image there, they made this frame LOST)."""
    _vo, res = _gap(box12, RelocaliseOptions(klt_max_lost_s=klt_max_lost_s), skip=2)
    assert res[9].relocalised, res[9].reason
    assert res[10].status == TrackingStatus.TRACKING, res[10].reason


def test_a_view_of_another_scene_is_not_relocalised_and_the_reason_says_why(box12):
    cal, Ts, frames = box12
    other = scene.stereo_pair(Ts[6], cal.K_rect, (W, H), B, scene.textures(3))
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"))
    black = np.zeros((H, W), np.uint8)
    res = [vo.step(k * DT, *lr) for k, lr in enumerate(frames[:6] + [(black, black), other])]
    assert res[7].status == TrackingStatus.LOST
    assert re.fullmatch(r"relocalising \(0\.10 s lost\): the patches of \d+ inliers do not match the last good "
                        r"image's at the scale the pose predicts \(median NCC -?[\d.]+ < 0\.5\)", res[7].reason), \
        res[7].reason


def test_a_frame_with_too_few_keypoints_to_try_is_not_a_failed_frame(box12):
    """relocalise.max_failed_frames counts frames whose keypoints the kept map did not fit; a sharp frame with
    only 3 keypoints (diagonal stripes, one patch of noise) gives too few candidates to judge and does not
    count: with max_failed_frames = 1 the next frame of the scene still relocalises."""
    cal, _, frames = box12
    yy, xx = np.mgrid[:H, :W]
    img = np.where(((xx + yy) // 3) % 2 == 0, 60, 200).astype(np.uint8)
    img[:16, :16] = np.random.default_rng(0).integers(0, 255, (16, 16))
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"), relocalise=RelocaliseOptions(max_failed_frames=1))
    black = np.zeros((H, W), np.uint8)
    res = [vo.step(k * DT, *lr) for k, lr in enumerate(frames[:6] + [(black, black), (img, img), frames[8]])]
    assert res[7].status == TrackingStatus.LOST and "too few temporal matches" in res[7].reason, res[7].reason
    assert res[8].relocalised and res[8].n_relocalise_given_up == 0, res[8].reason


def test_polish_ends_where_a_further_guided_refinement_changes_nothing(box):
    """A pose 2 cm off: one guided refinement (2.5 px radius) brings in part of the landmarks; _polish goes on
    until the pose stops moving, so refining its result once more adds no inlier and moves it < 3 mm."""
    cal, _, frames = box
    vo, _ = _run(cal, OdometryConfig(frontend="classical"), frames[:5])
    f = vo._begin(5 * DT, *frames[5])
    trk, why = vo._estimate(f, vo._predict(f.dt_ns))
    assert trk is not None, why
    off = _Track(make_T(np.eye(3), [0.02, 0, 0]) @ trk.T_cam_world, trk.li, trk.kj, trk.inliers, trk.xy)
    once = vo._refine_guided(f, off)
    out = vo._polish(f, off)
    again = vo._refine_guided(f, out)
    assert out.inliers.sum() > once.inliers.sum(), (out.inliers.sum(), once.inliers.sum())
    assert again.inliers.sum() <= out.inliers.sum()
    assert pose_distance(se3_inverse(again.T_cam_world), se3_inverse(out.T_cam_world))[0] < 3e-3


class _NegativeRightCx(_FixedRightCx):
    applied_px, mean_px = -1.5, -1.4


def test_new_landmarks_from_the_offset_disparities_obey_the_configured_stereo_gates(box):
    """With an offset of -1.5 px in use, each disparity shrinks by 1.5 px before the landmarks are made, and
    the configured gates apply to the shifted one: with stereo.min_disparity_px 3 no landmark is born
    further than f B / 3 (the default gate, 1 px, would let shifted disparities of 1-3 px through)."""
    cal, _, frames = box
    base = OdometryConfig(frontend="classical")
    vo = StereoOdometry(cal, dataclasses.replace(base, stereo=dataclasses.replace(base.stereo, min_disparity_px=3.0)))
    vo.right_cx = _NegativeRightCx()
    vo.step(0, *frames[0])
    T_kw = se3_inverse(vo.map.window(1).T_world_rect[0])
    Xc = (T_kw[:3, :3] @ vo.map.xyz_world.T).T + T_kw[:3, 3]
    d = FX * B / Xc[:, 2]
    assert len(d) > 50 and d.min() >= 3.0 - 1e-9, (len(d), d.min())


class _Clock:
    """A perf_counter that reads 0.25 s later at every reading (exact in binary)."""

    def __init__(self):
        self.t = 0.0

    def perf_counter(self):
        self.t += 0.25
        return self.t


@pytest.mark.parametrize("frontend", ["classical", "orb"])
def test_every_timing_is_a_clock_difference_in_milliseconds(box, monkeypatch, frontend):
    """With a clock that ticks 0.25 s per reading, every timing of every kind of step (initialising with the
    right image's front end, tracked, lost on a black frame) is a whole number of 250 ms."""
    cal, _, frames = box
    monkeypatch.setattr(odometry, "time", _Clock())
    vo = StereoOdometry(cal, OdometryConfig(frontend=frontend, stereo=dataclasses.replace(
        OdometryConfig().stereo, mode="keypoints")), relocalise=RelocaliseOptions(enabled=False))
    black = np.zeros((H, W), np.uint8)
    res = [vo.step(k * DT, *lr) for k, lr in enumerate(frames[:3] + [(black, black)])]
    assert [r.status for r in res] == [TrackingStatus.INITIALIZING, TrackingStatus.TRACKING,
                                       TrackingStatus.TRACKING, TrackingStatus.LOST], [r.reason for r in res]
    assert "frontend_right" in res[0].timings_ms and "pose" in res[3].timings_ms
    for r in res:
        for name, v in r.timings_ms.items():
            assert v > 0 and v % 250.0 == 0.0, (r.status, name, v)


def test_each_relocalisation_is_counted(box12):
    """Two gaps, each relocalised on the first frame back: n_relocalised 1, then 2."""
    cal, _, frames = box12
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"))
    black = np.zeros((H, W), np.uint8)
    seq = frames[:4] + [(black, black)] + frames[5:8] + [(black, black)] + frames[9:11]
    res = [vo.step(k * DT, *lr) for k, lr in enumerate(seq)]
    assert [k for k, r in enumerate(res) if r.relocalised] == [5, 9], [r.reason for r in res]
    assert [r.n_relocalised for r in res] == [0] * 5 + [1] * 4 + [2] * 2


def test_the_map_keeps_the_descriptor_of_each_landmarks_last_observation(box):
    """ORB, measured at the keypoints (refine_measurements 'keypoint'): a landmark seen in the last frame holds
    the descriptor of the keypoint it was seen at there (the front end is deterministic: the frame's
    keypoints and descriptors computed again)."""
    cal, _, frames = box
    base = OdometryConfig(frontend="orb")
    vo, res = _run(cal, dataclasses.replace(base, tracking=dataclasses.replace(base.tracking,
                                                                               refine_measurements="keypoint")),
                   frames[:4])
    assert res[-1].status == TrackingStatus.TRACKING and not res[-1].is_keyframe, res[-1].reason
    feats = vo.frontend(frames[3][0])
    at: dict[tuple, set] = {}  # ORB may give two keypoints (scales, orientations) at one pixel
    for p, d in zip(feats.xy.astype(np.float64).tolist(), feats.desc):
        at.setdefault(tuple(p), set()).add(d.tobytes())
    rows = np.nonzero(vo.map.missed == 0)[0]       # seen in the last frame, which is no keyframe: tracked
    assert len(rows) > 30
    held = [vo.map.desc[i].tobytes() in at[tuple(vo.map.last_xy[i].tolist())] for i in rows]
    assert all(held), f"{held.count(False)} of {len(rows)}"


@pytest.mark.parametrize("iterations", [1, 2])
def test_tracking_iterations_bounds_the_association_and_p3p_rounds_of_a_frame(box, monkeypatch, iterations):
    """tracking.iterations 1: one association + P3P solve per tracked frame; 2: at most two."""
    cal, _, frames = box
    calls = _count_calls(monkeypatch, "estimate_pose")
    base = OdometryConfig(frontend="classical")
    vo = StereoOdometry(cal, dataclasses.replace(base, tracking=dataclasses.replace(base.tracking,
                                                                                     iterations=iterations)))
    for k in range(4):
        calls.append(0)
        r = vo.step(k * DT, *frames[k])
        assert r.status != TrackingStatus.LOST, r.reason
    assert calls[0] == 0 and all(1 <= c <= iterations for c in calls[1:]), calls
    assert iterations == 1 or max(calls) == 2, calls


def test_the_residuals_covariance_is_the_gauss_newton_one_from_the_residuals(box):
    """pose.covariance 'residuals': sigma^2 (J^T J)^-1 over the inliers (landmarks taken as exact), not the
    'landmarks' one; finite, symmetric, positive definite."""
    cal, _, frames = box
    base = OdometryConfig(frontend="classical")
    covs = {}
    for mode in ("residuals", "landmarks"):
        _vo, res = _run(cal, dataclasses.replace(base, pose=dataclasses.replace(base.pose, covariance=mode)),
                        frames[:3])
        assert all(r.status == TrackingStatus.TRACKING for r in res[1:])
        covs[mode] = res[2].covariance
    C = covs["residuals"]
    assert np.all(np.isfinite(C)) and np.allclose(C, C.T) and np.all(np.linalg.eigvalsh(C) > 0)
    assert not np.allclose(C, covs["landmarks"])


def test_a_pose_fitted_to_a_blurred_frame_is_not_tracked(box12):
    """A horizontal 41-px box blur while tracking: few of the candidates fit (smeared keypoints) and the image
    is far less sharp than the previous one: LOST, saying so."""
    cal, _, frames = box12
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"))
    blur = [cv2.filter2D(im, -1, np.full((1, 41), 1 / 41, np.float32), borderType=cv2.BORDER_REFLECT)
            for im in frames[6]]
    res = [vo.step(k * DT, *lr) for k, lr in enumerate(frames[:6] + [tuple(blur)])]
    assert res[6].status == TrackingStatus.LOST and "the left image is blurred (sharpness" in res[6].reason, \
        res[6].reason


def test_a_view_shifted_past_the_widest_radius_gets_a_voted_candidate_that_shifts_the_prediction(box):
    """The next frame's left image rolled 40 px to the right (past relocalise.max_radius_px, 32), judged as
    after 1 s lost (shifts searched up to a 10 deg turn, 60 px): the votes of the landmarks the motion model
    predicts give a candidate (VOTE_MIN_Z, pose.min_inliers votes) that moves their predicted pixels about
    40 px to the right (a turn: a little more off the centre)."""
    cal, _, frames = box
    vo, res = _run(cal, OdometryConfig(frontend="classical"), frames[:5])
    left = np.roll(frames[5][0], 40, axis=1)
    f = vo._begin(5 * DT, left, frames[5][1])
    T_motion = vo._predict(f.dt_ns)
    cands = vo._voted_candidates(f, T_motion, 1.0)
    assert cands, "no voted candidate"
    P = vo.map.xyz_world
    u0 = project(P, se3_inverse(T_motion), vo.K)[0]
    u1 = project(P, se3_inverse(cands[0][1]), vo.K)[0]
    shift = np.median(u1 - u0, axis=0)
    assert abs(shift[0] - 40.0) < 5.0 and abs(shift[1]) < 3.0, (cands[0][0], shift)


def _keyframe_every_frame(frames, cal):
    """Odometry with tracking.keyframe_fraction 1 (a keyframe at the first frame whose inliers fall under the
    first tracked frame's), run on frames; returns (odometry, results)."""
    base = OdometryConfig(frontend="classical")
    cfg = dataclasses.replace(base, tracking=dataclasses.replace(base.tracking, keyframe_fraction=1.0))
    return _run(cal, cfg, frames)


def test_at_a_later_keyframe_tracked_landmarks_are_observed_at_the_right_x_of_their_disparity(box):
    """A keyframe after tracking: the landmarks tracked into it get a right-image observation there, the
    measured left x minus the disparity f B / z of their depth in that keyframe (stereo noise: < 1 px), and
    the window's bundle adjustment runs at it (its timing is reported)."""
    cal, _, frames = box
    vo, res = _keyframe_every_frame(frames[:3], cal)
    assert [r.is_keyframe for r in res] == [True, False, True], [r.reason for r in res]
    assert "bundle" in res[2].timings_ms and "bundle" not in res[1].timings_ms
    kf = max(vo.map.keyframe_ids)
    w = vo.map.window(2)
    born_here = vo.map.birth_kf[vo.map.rows(w.lm_ids)][w.obs_lm] == kf
    i = np.nonzero((w.kf_ids[w.obs_kf] == kf) & ~born_here & np.isfinite(w.obs_x_right))[0]
    assert len(i) > 100
    T_kw = se3_inverse(w.T_world_rect[list(w.kf_ids).index(kf)])
    Xc = (T_kw[:3, :3] @ w.xyz_world[w.obs_lm[i]].T).T + T_kw[:3, 3]
    np.testing.assert_allclose(w.obs_xy[i, 0] - w.obs_x_right[i], FX * B / Xc[:, 2], atol=1.0)


@pytest.mark.parametrize("offset, consistent", [
    ([0.0, 0.0, 0.6], True),     # along the optical axis: far landmarks hardly move
    ([0.0, 0.0, 1.0], False),
    ([0.6, 0.0, 0.0], False),    # sideways: every landmark moves
])
def test_poses_further_apart_than_the_ambiguity_are_one_when_each_explains_half_of_the_other(box, offset,
                                                                                           consistent):
    """Two poses from the same measurements, the second moved by offset (beyond relocalise.ambiguity_m):
    one pose when the second projects at least half of the inliers within tracking.radius_px of their
    measurements (counted here with the pinhole formula), else ambiguous."""
    cal, _, frames = box
    vo, _ = _run(cal, OdometryConfig(frontend="classical"), frames[:3])
    f = vo._begin(3 * DT, *frames[3])
    trk, why = vo._estimate(f, vo._predict(f.dt_ns))
    assert trk is not None, why
    moved = _Track(make_T(np.eye(3), offset) @ trk.T_cam_world, trk.li, trk.kj, trk.inliers, trk.xy)
    X = vo.map.xyz_world[trk.li[trk.inliers]]
    Xc = X @ moved.T_cam_world[:3, :3].T + moved.T_cam_world[:3, 3]
    uv = np.c_[FX * Xc[:, 0] / Xc[:, 2] + W / 2, FX * Xc[:, 1] / Xc[:, 2] + H / 2]
    frac = np.mean(np.linalg.norm(uv - trk.xy[trk.inliers], axis=1) <= vo.cfg.tracking.radius_px)
    assert (frac >= 0.5) == consistent and abs(frac - 0.5) > 0.05, frac
    assert vo._consistent([trk, moved]) == consistent
