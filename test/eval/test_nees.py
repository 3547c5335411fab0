"""fpc_ros.eval.nees: the end error's split into rotation and steps, the ground truth's error band, the
capture's round trip, the command's refusals, and (real data) KITTI 06's figures that docs/vo.md quotes."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from fpc_ros.core.geometry import make_T
from fpc_ros.eval import nees
from fpc_ros.errors import InputError


def _ry(a):
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _capture(T_est, T_gt):
    n = len(T_est)
    C = np.tile(np.diag([1e-6] * 3 + [1e-8] * 3), (n, 1, 1))
    return nees.Capture("test", "classical", np.array(T_est), np.array(T_gt), C, np.arange(n) % 3 == 0,
                        np.ones(n, bool), np.zeros((n, 3)), np.full(n, np.nan), 350.0, (700.0, 700.0))


def _straight(n, step=1.0, yaw_per_frame=0.0, scale=1.0):
    return [_pose(k, step * scale, yaw_per_frame) for k in range(n)]


def _pose(k, step, yaw_per_frame):
    """Frame k of a path of n steps of ``step`` metres along the camera's own z, turning yaw_per_frame each."""
    T = np.eye(4)
    for _ in range(k):
        T = T @ make_T(_ry(yaw_per_frame), [0, 0, step])
    return T


def test_a_rotation_drift_shows_as_the_rotation_part_and_a_scale_error_as_the_scale_part():
    gt = _straight(30)
    turned = _straight(30, yaw_per_frame=1e-3)   # the estimate turns 1 mrad per frame, the truth goes straight
    d = nees.decompose(_capture(turned, gt))
    assert d["rotation_part_m"] == pytest.approx(d["end_error_m"], rel=1e-9) and d["step_part_m"] < 1e-12
    assert d["end_rotation_cam_mrad"][1] == pytest.approx(29.0, rel=1e-6)
    cap = _capture(turned, gt)
    rn = nees.rotation_nees_series(cap, nees.accumulate(cap))
    assert rn[0] == pytest.approx(1.0 / (0.7 * 1e-8) * 1e-6, rel=1e-6)  # 1 mrad against sigma^2 0.7e-8
    long = _straight(30, scale=1.01)
    d = nees.decompose(_capture(long, gt))
    assert d["rotation_part_m"] < 1e-12 and d["scale_part_m"] == pytest.approx(0.29, rel=1e-9)
    assert d["step_rest_m"] < 1e-12 and d["path_m"] == pytest.approx(29.0)


def test_a_ground_truth_turned_at_its_start_is_a_step_error_that_its_heading_band_covers():
    """The estimate follows the images; the ground truth's first orientation is 5 mrad off in heading, so
    every later position turns about the start: without its band the NEES is far outside, with a 5 mrad
    band inside."""
    true = _straight(30)
    gt = [make_T(_ry(5e-3), [0, 0, 0]).T @ T for T in true]   # positions seen from a start turned by 5 mrad
    cap = _capture(true, gt)
    d = nees.decompose(cap)
    assert d["end_error_m"] == pytest.approx(29 * 5e-3, rel=1e-3)
    S = nees.accumulate(cap)
    assert nees.summary(nees.nees_series(cap, S))["inside"] < 0.2
    P = nees.gt_covariance(cap.T_gt, 0.0, 5e-3, 0.0)
    assert nees.summary(nees.nees_series(cap, S, P))["inside"] == 1.0
    np.testing.assert_allclose(np.sqrt(P[-1][0, 0]), 29 * 5e-3, rtol=1e-4)
    assert nees.gt_covariance(cap.T_gt, 0.02, 0.0, 0.0)[5][1, 1] == pytest.approx(2 * 0.02 ** 2)


def test_summary_counts_the_two_sided_band():
    s = nees.summary(np.array([0.1, 1.0, 3.0, 9.0, 10.0]))
    assert s["inside"] == pytest.approx(0.6) and s["median"] == 3.0 and s["n"] == 5


def test_a_capture_round_trips_and_a_bad_file_is_refused(tmp_path):
    cap = _capture(_straight(5), _straight(5))
    back = nees.Capture.load(cap.save(tmp_path / "c.npz"))
    np.testing.assert_array_equal(back.T_est, cap.T_est)
    assert back.focal_px == (700.0, 700.0) and back.name == "test" and back.fb_px_m == 350.0
    (tmp_path / "bad.npz").write_text("no")
    with pytest.raises(InputError, match="bad.npz: not a NEES capture"):
        nees.Capture.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "part.npz", T_est=cap.T_est)
    with pytest.raises(InputError, match="part.npz: NEES capture lacks name, frontend, T_gt,"):
        nees.Capture.load(tmp_path / "part.npz")


def test_a_stored_capture_is_reused_only_with_the_same_settings(tmp_path, capsys):
    from fpc_ros.core.config import OdometryConfig
    a, b = OdometryConfig(frontend="classical"), OdometryConfig(frontend="classical", threads=2)
    assert nees.config_sha(a) == nees.config_sha(b)  # threads: speed only
    c = OdometryConfig(frontend="fpc_net")
    assert nees.config_sha(c) != nees.config_sha(a)
    cap = dataclasses.replace(_capture(_straight(5), _straight(5)), config_sha=nees.config_sha(a))
    path = cap.save(tmp_path / "kitti06_classical.npz")
    assert nees._stored(path, nees.config_sha(a)) is not None
    assert nees._stored(path, nees.config_sha(c)) is None
    assert "made with other settings" in capsys.readouterr().err
    np.savez(tmp_path / "old.npz", T_est=cap.T_est)
    assert nees._stored(tmp_path / "old.npz", nees.config_sha(a)) is None
    assert "capturing again" in capsys.readouterr().err


def test_from_frame_restarts_both_trajectories():
    cap = _capture(_straight(10, scale=1.01), _straight(10))
    c = nees.from_frame(cap, 4)
    assert len(c.T_est) == 6 and np.allclose(c.T_est[0], np.eye(4)) and np.allclose(c.T_gt[0], np.eye(4))
    with pytest.raises(InputError, match="--start-frame: 9 is not in 0..8"):
        nees.from_frame(cap, 9)


@pytest.mark.parametrize("argv, message", [
    (["--sequence", "moon"], "--sequence: 'moon' is not kitti or one of car, drone, highway"),
    (["--frontends", "fpc_net,akaze"], "--frontends: 'akaze' is not among"),
    (["--seeds", "3,x"], "--seeds: '3,x' is not a comma list of integers"),
    (["--gt-sigma", "0.02"], "--gt-sigma: '0.02' is not 'METRES,DEGREES'"),
    (["--gt-sigma=-1,0.1"], "both must be finite, >= 0"),
])
def test_the_command_refuses_bad_arguments(argv, message, capsys):
    assert nees.main(argv) == 2
    assert message in capsys.readouterr().err


def test_the_command_refuses_a_missing_kitti_folder(tmp_path, capsys):
    assert nees.main(["--kitti-root", str(tmp_path), "--frontends", "classical", "--quiet"]) == 2
    assert "KITTI sequence folder not found" in capsys.readouterr().err


# --- KITTI 06 (real data: fails when it is missing, unless the user opts out) -------------------------------
@pytest.fixture(scope="module")
def kitti_classical(shared_data):
    from fpc_ros.datasets.kitti import read_kitti
    from fpc_ros.eval.vo_eval import load_odometry_config
    root = shared_data / "kitti"
    if not (root / "sequences" / "06").is_dir():
        pytest.skip(f"{root}: KITTI 06 not found")
    seq = read_kitti(root, "06")
    cfg, _ = load_odometry_config(Path(__file__).resolve().parents[2] / "config" / "kitti.yaml", "classical")
    cfg = dataclasses.replace(cfg, threads=2)  # speed only: results are identical at any thread count
    return nees.capture_run("kitti06", seq.calib, seq.stamps_ns, seq.ground_truth.T_world_cam,
                            [(lf, rf) for _s, lf, rf in seq.frames()], cfg, progress=False)


def test_kitti06_the_error_is_the_ground_truths_first_second_and_a_direction_offset(kitti_classical):
    """What docs/vo.md "Pose covariance" says of KITTI 06: the ground truth's first 11 steps turn at one
    constant rate (to 2 %), and there the images disagree with it by >= 8 mrad of yaw; from step 14 on the
    per-step rotations agree to the VO's own ~0.2 mrad; the VO's steps keep one direction in the camera
    while the ground truth's drift by ~0.3 mrad a step; against the ground truth with its stated band
    (0.02 m, 0.1 deg) from frame 12 on most frames are inside, over the whole run few."""
    cap = kitti_classical
    S = nees.accumulate(cap)
    rows = nees.per_frame(cap, S)
    gt_rot = np.array([r["rot_gt_mrad"] for r in rows])
    assert np.all(np.linalg.norm(gt_rot[:11] - gt_rot[0], axis=1) < 0.02 * np.linalg.norm(gt_rot[0]))
    diff = np.array([np.subtract(r["rot_est_mrad"], r["rot_gt_mrad"]) for r in rows])
    assert diff[:12, 1].sum() > 8.0 and np.sqrt(np.mean(diff[13:] ** 2)) < 0.3
    k = np.arange(len(rows))
    assert abs(np.polyfit(k, [r["heading_est_mrad"] for r in rows], 1)[0]) < 0.1
    assert np.polyfit(k, [r["heading_gt_mrad"] for r in rows], 1)[0] > 0.25
    band = (0.02, np.radians(0.1), np.radians(0.1))
    assert nees.summary(nees.nees_series(cap, S))["inside"] < 0.05
    assert nees.summary(nees.nees_series(cap, S, nees.gt_covariance(cap.T_gt, *band)))["inside"] < 0.3
    c12 = nees.from_frame(cap, 12)
    S12 = nees.accumulate(c12)
    assert nees.summary(nees.nees_series(c12, S12, nees.gt_covariance(c12.T_gt, *band)))["inside"] >= 0.7
    # the offset's own uncertainty widens the along-track sigma (+0.157 px applied, sigma ~0.03 px)
    S0 = nees.accumulate(cap, nees.CovarianceConfig(offset_scale=False))
    assert S[-1][2, 2] > 4 * S0[-1][2, 2]
