"""Relocalisation's schedule, blur gate, options in the config, and the covariance after a relocalisation.

Small generated inputs (the box scene of vo_scene, 480x300, classical front end); the grid over the
rendered car / drone / highway sequences is ``python -m fpc_ros.eval.gaps`` (docs/vo.md)."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.config import OdometryConfig, RelocaliseConfig, load_config
from fpc_ros.core.covariance import CovarianceConfig, DriftCovariance
from fpc_ros.core.geometry import make_T
from fpc_ros.core.odometry import StereoOdometry, TrackingStatus
from fpc_ros.core.relocalise import KeptMap, RelocaliseOptions, radii_px, sharpness_ratio
from fpc_ros.errors import InputError

import vo_scene as scene  # test/core is on sys.path (pytest prepend import mode)

W, H, FX, B = 480, 300, 340.0, 0.12
DT = 50_000_000


@pytest.fixture(scope="module")
def box():
    cal = StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B)
    Ts = scene.trajectory(16, speed_m=0.25)
    tex = scene.textures(0)
    return cal, Ts, [scene.stereo_pair(T, cal.K_rect, (W, H), B, tex) for T in Ts]


def _blur(img):
    return cv2.filter2D(img, -1, np.full((1, 41), 1 / 41, np.float32), borderType=cv2.BORDER_REFLECT)


def test_radii_start_small_after_a_long_gap():
    o = RelocaliseOptions()
    assert radii_px(0.2, o) == [10.0, 20.0, 32.0]
    # widened to 28 px after 2 s: the tracking radius first (a motion model still right predicts within it)
    assert radii_px(2.0, o) == [8.0, 28.0, 32.0]
    assert radii_px(9.0, o) == [8.0, 32.0]


def test_sharpness_ratio_sees_motion_blur_not_another_view(box):
    _cal, _Ts, frames = box
    kept = KeptMap(None, np.eye(4), None, None, frames[0][0], 0, 0)
    assert sharpness_ratio(frames[8][0], kept) > 0.75
    assert sharpness_ratio(_blur(frames[8][0]), kept) < 0.4
    assert sharpness_ratio(frames[8][0], KeptMap(None, np.eye(4), None, None, None, 0, 0)) == float("inf")


def test_blurred_frames_are_not_tried_then_relocalised_when_sharp(box):
    """Black, then blurred frames while lost: no pose is fitted to the blurred ones (their keypoints are
    smeared), the first sharp frame is relocalised in the same odometry frame."""
    cal, Ts, frames = box
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"))
    black = np.zeros((H, W), np.uint8)
    seq = frames[:6] + [(black, black)] + [tuple(_blur(im) for im in frames[k]) for k in (7, 8)] + frames[9:12]
    res = [vo.step(k * DT, left, right) for k, (left, right) in enumerate(seq)]
    assert all(r.status == TrackingStatus.LOST for r in res[6:9]), [r.reason for r in res[6:9]]
    for r in res[7:9]:
        assert "the left image is blurred (sharpness 0." in r.reason and "< 0.4)" in r.reason, r.reason
    assert res[9].status == TrackingStatus.TRACKING and res[9].relocalised, res[9].reason
    gt = np.linalg.inv(Ts[0]) @ Ts[9]
    assert np.linalg.norm(res[9].T_world_cam[:3, 3] - gt[:3, 3]) < 0.05


def test_relocalise_options_come_from_the_config(tmp_path, box):
    cal, _Ts, _frames = box
    p = tmp_path / "vo.yaml"
    p.write_text("fpc_vo:\n  ros__parameters:\n    relocalise:\n      enabled: false\n      max_lost_s: 1.5\n")
    cfg = load_config(p)
    assert cfg.relocalise == RelocaliseConfig(enabled=False, max_lost_s=1.5)
    vo = StereoOdometry(cal, cfg)
    assert vo.reloc is cfg.relocalise
    given = RelocaliseOptions(max_failed_frames=2)
    assert StereoOdometry(cal, cfg, relocalise=given).reloc is given  # the argument wins
    p.write_text("fpc_vo:\n  ros__parameters:\n    relocalise:\n      polish_rounds: -1\n")
    with pytest.raises(InputError, match=r"vo.yaml: relocalise.polish_rounds: must be an integer >= 0, got -1"):
        load_config(p)
    p.write_text("fpc_vo:\n  ros__parameters:\n    relocalise:\n      min_sharpness_ratio: 1.5e+400\n")
    with pytest.raises(InputError, match=r"relocalise.min_sharpness_ratio: must be a finite number > 0, got inf"):
        load_config(p)


def test_covariance_shrinks_back_after_a_relocalisation():
    """Lost frames grow the accumulated covariance; a relocalised frame is anchored at the keyframe of
    before the loss: its covariance is that keyframe's carried to it plus its own, not the grown chain."""
    C = np.diag([1e-4] * 3 + [1e-6] * 3)
    nan = np.full((6, 6), np.nan)
    poses = [make_T(np.eye(3), [0.0, 0.0, 0.5 * k]) for k in range(12)]

    def run(relocalised):
        dc = DriftCovariance(CovarianceConfig(offset_scale=False))
        out = []
        for k, T in enumerate(poses):
            lost = 5 <= k < 9
            out.append(dc.update(T, nan if lost else C, k in (0, 2, 4), not lost,
                                 relocalised=relocalised and k == 9)[0])
        return out

    kept, grown = run(True), run(False)
    tr = [np.trace(S[:3, :3]) for S in kept]
    assert tr[8] > 3 * tr[4]                      # grown while lost
    assert tr[9] < 0.5 * tr[8]                    # shrunk back on the relocalised frame
    assert np.trace(grown[9][:3, :3]) > tr[8]     # without the flag it keeps growing
    # the anchor keyframe 4's covariance carried to frame 9 plus the frame's own (relocalised_scale * C)
    dc = DriftCovariance(CovarianceConfig(offset_scale=False))
    for k in (0, 2, 4):
        S4 = dc.update(poses[k], C, True)[0]
    from fpc_ros.core.covariance import transport
    want = transport(S4, np.linalg.inv(poses[4]) @ poses[9]) + dc.cfg.relocalised_scale * C
    assert np.allclose(kept[9], want)
    # ... and it anchors the frames after it (they track the same kept landmarks)
    assert np.allclose(kept[10], transport(want, np.linalg.inv(poses[9]) @ poses[10]) + dc.cfg.frame_scale * C)


def test_tracking_does_not_go_on_through_blur(box):
    """Blurred frames while tracking: the pose fitted to their smeared keypoints is not published as
    TRACKING nor put into the map; the first sharp frame is relocalised against the map kept before."""
    cal, Ts, frames = box
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"))
    seq = frames[:6] + [tuple(_blur(im) for im in frames[k]) for k in (6, 7)] + frames[8:11]
    res = [vo.step(k * DT, left, right) for k, (left, right) in enumerate(seq)]
    assert [r.status for r in res[6:8]] == [TrackingStatus.LOST] * 2, [r.reason for r in res[6:8]]
    assert "blurred" in res[6].reason and "blurred" in res[7].reason, [r.reason for r in res[6:8]]
    assert res[8].status == TrackingStatus.TRACKING and res[8].relocalised, res[8].reason
    gt = np.linalg.inv(Ts[0]) @ Ts[8]
    assert np.linalg.norm(res[8].T_world_cam[:3, 3] - gt[:3, 3]) < 0.05


def test_candidates_turn_with_the_time_lost():
    """After a second lost, the motion model turning left and right are candidates too (a turn begun while
    lost): its yaw rate changed by -/+ turn_deg_per_s about the camera's vertical axis and followed over the
    time lost, an arc that ends turned by turn_deg_per_s * t and off to that side; not after 0.2 s (2 deg < 3)."""
    from fpc_ros.core.geometry import rotation_angle
    from fpc_ros.core.landmarks import LandmarkMap
    from fpc_ros.core.odometry import _scale_motion
    from fpc_ros.core.relocalise import candidate_poses
    step = make_T(np.eye(3), [0.0, 0.0, 1.0])  # 1 m forward per 0.1 s
    kept = KeptMap(LandmarkMap(), np.eye(4), step, 100_000_000, None, 0, 0)
    o = RelocaliseOptions()
    names = [n for n, _T in candidate_poses(kept, 200_000_000, o, _scale_motion)]
    assert names == ["motion model", "last pose"]
    cands = dict(candidate_poses(kept, 1_000_000_000, o, _scale_motion))
    assert list(cands) == ["motion model", "motion model turned -10 deg", "motion model turned +10 deg", "last pose"]
    T0, Tl, Tr = cands["motion model"], cands["motion model turned +10 deg"], cands["motion model turned -10 deg"]
    assert np.allclose(T0[:3, 3], [0, 0, 10])
    assert np.isclose(np.degrees(rotation_angle(Tl[:3, :3])), 10.0) and Tl[0, 2] > 0  # about y
    # the arc by hand: ten 1 m steps, the k-th heading (k + 1) deg (the turn applied after each step's motion)
    h = np.radians(np.arange(10))
    arc = np.array([np.sin(h).sum(), 0.0, np.cos(h).sum()])
    np.testing.assert_allclose(Tl[:3, 3], arc, atol=1e-9)
    np.testing.assert_allclose(Tr[:3, 3], arc * [-1, 1, 1], atol=1e-9)
    assert [n for n, _T in candidate_poses(kept, 1_000_000_000, RelocaliseOptions(turn_deg_per_s=0.0),
                                           _scale_motion)] == ["motion model", "last pose"]


def test_a_relocalised_keyframe_is_not_adjusted_against_the_window(box):
    """The window adjustment does not run at a relocalised keyframe (its other keyframe is from before the
    gap; on the generated highway it pulled a relocalised pose from 0.65 to 2.98 m off); it runs at the
    keyframes after it. Every tracked frame is a keyframe here (keyframe_min_inliers above any count)."""
    import dataclasses
    cal, _Ts, frames = box
    cfg = OdometryConfig(frontend="classical")
    cfg = dataclasses.replace(cfg, tracking=dataclasses.replace(cfg.tracking, keyframe_min_inliers=100000))
    vo = StereoOdometry(cal, cfg)
    adjusted = []
    orig = vo._adjust_window
    vo._adjust_window = lambda f: (adjusted.append(f.stamp_ns), orig(f))
    black = np.zeros((H, W), np.uint8)
    seq = frames[:5] + [(black, black)] + frames[6:9]
    res = [vo.step(k * DT, left, right) for k, (left, right) in enumerate(seq)]
    assert res[6].relocalised and res[6].is_keyframe, res[6].reason
    assert 6 * DT not in adjusted and 7 * DT in adjusted and 4 * DT in adjusted, adjusted
