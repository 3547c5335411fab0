"""fpc_ros.eval.nees: each scoring function against a hand-computed or brute-force reference.

Inputs are chosen so that a transposed rotation, a swapped axis, a wrong block or a wrong frame changes the
result: rotations about skew axes (not their own transposes), anisotropic covariances with distinct
translation and rotation blocks, steps of distinct lengths and directions.
"""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fpc_ros.core.covariance import position_nees
from fpc_ros.errors import InputError
from fpc_ros.eval import nees


def _R(rotvec):
    return Rotation.from_rotvec(rotvec).as_matrix()


def _T(rotvec, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = _R(rotvec), t
    return T


def _chain(steps):
    out = [np.eye(4)]
    for s in steps:
        out.append(out[-1] @ s)
    return np.array(out)


def _trajectories(n=7, seed=0):
    """(T_est, T_gt) from identity: the estimate's steps are the true ones with errors of distinct sizes."""
    rng = np.random.default_rng(seed)
    gt_steps = [_T(rng.normal(0, 0.05, 3), [rng.normal(0, 0.2), rng.normal(0, 0.1), 1.0 + 0.3 * k])
                for k in range(n - 1)]
    est_steps = [s @ _T(rng.normal(0, 0.01, 3), rng.normal(0, 0.05, 3)) for s in gt_steps]
    return _chain(est_steps), _chain(gt_steps)


def _capture(T_est, T_gt, seed=0):
    n = len(T_est)
    rng = np.random.default_rng(seed + 10)
    C = np.array([np.diag(np.r_[rng.uniform(1, 4, 3) * 1e-4, rng.uniform(1, 4, 3) * 1e-6]) for _ in range(n)])
    return nees.Capture("t", "classical", np.array(T_est), np.array(T_gt), C, np.arange(n) % 2 == 0,
                        np.ones(n, bool), np.column_stack([np.arange(n), np.arange(n) * 0.1, np.full(n, 0.5)]),
                        np.full(n, np.nan), 350.0, (700.0, 650.0))


def _covariances(n, seed=1):
    """(N, 6, 6) symmetric positive definite, off-diagonal terms, translation block unlike the rotation one."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        A = rng.normal(size=(6, 6))
        S = A @ A.T + 6 * np.eye(6)
        S[:3, :3] *= 1e-3
        S[3:, 3:] *= 1e-5
        S[:3, 3:] *= 1e-4
        S[3:, :3] *= 1e-4
        out.append(S)
    return np.array(out)


def test_log_is_the_rotation_vector():
    for w in ([0.3, -1.2, 0.7], [1e-11, 2e-11, -3e-11], [0.0, 0.0, 0.0], [-2.0, 0.5, 1.1]):
        assert np.allclose(nees._log(_R(w)), w, atol=1e-12)


def test_gt_covariance_is_the_jacobian_of_a_turn_of_frame_zero():
    p = np.array([1.5, -2.0, 7.0])
    T = np.array([np.eye(4), _T([0.1, 0.2, 0.3], p)])
    sp, head, tilt = 0.03, 0.004, 0.0015
    P = nees.gt_covariance(T, sp, head, tilt)
    # a turn dtheta of frame 0 moves p by dtheta x p: the Jacobian's column i is e_i x p
    J = np.column_stack([np.cross(e, p) for e in np.eye(3)])
    D = np.diag([tilt ** 2, head ** 2, tilt ** 2])           # heading about camera y
    assert np.allclose(P[1], 2 * sp ** 2 * np.eye(3) + J @ D @ J.T, rtol=1e-12, atol=0)
    assert np.allclose(P[0], 2 * sp ** 2 * np.eye(3))
    # heading only: no variance along y (a turn about y does not move a point along y)
    Ph = nees.gt_covariance(T, 0.0, head, 0.0)[1]
    assert Ph[1, 1] == pytest.approx(0.0, abs=1e-18)
    assert Ph[0, 0] == pytest.approx(head ** 2 * p[2] ** 2)
    assert Ph[2, 2] == pytest.approx(head ** 2 * p[0] ** 2)


def test_nees_series_is_frames_one_on_with_the_covariance_turned_to_the_world():
    T_est, T_gt = _trajectories()
    cap = _capture(T_est, T_gt)
    S = _covariances(len(T_est))
    got = nees.nees_series(cap, S)
    assert len(got) == len(T_est) - 1
    for k in range(1, len(T_est)):
        R = T_est[k][:3, :3]
        e = T_est[k][:3, 3] - T_gt[k][:3, 3]
        ref = e @ np.linalg.inv(R @ S[k][:3, :3] @ R.T) @ e
        assert got[k - 1] == pytest.approx(ref, rel=1e-9)
    P_gt = np.array([np.diag([1e-3, 4e-3, 2e-2]) * (k + 1) for k in range(len(T_est))])
    got_gt = nees.nees_series(cap, S, P_gt)
    for k in range(1, len(T_est)):
        R = T_est[k][:3, :3]
        e = T_est[k][:3, 3] - T_gt[k][:3, 3]
        ref = e @ np.linalg.inv(R @ S[k][:3, :3] @ R.T + P_gt[k]) @ e
        assert got_gt[k - 1] == pytest.approx(ref, rel=1e-9)


def test_rotation_nees_uses_the_error_in_the_camera_and_the_rotation_block():
    n = 4
    w0 = [np.array([0.002, -0.001, 0.003]) * (k + 1) for k in range(n)]
    T_gt = np.array([_T([0.4 * k, -0.3, 0.2 * k], [k, 0, 0]) for k in range(n)])
    T_est = T_gt.copy()
    for k in range(n):
        T_est[k][:3, :3] = T_gt[k][:3, :3] @ _R(w0[k])       # the error on the right: in the camera
    S = np.tile(np.diag([1.0, 1.0, 1.0, 1e-6, 4e-6, 9e-6]), (n, 1, 1))
    got = nees.rotation_nees_series(_capture(T_est, T_gt), S)
    ref = [float(np.sum(w0[k] ** 2 / np.array([1e-6, 4e-6, 9e-6]))) for k in range(1, n)]
    assert np.allclose(got, ref, rtol=1e-6)
    S[2, 3:, 3:] = 0.0
    assert nees.rotation_nees_series(_capture(T_est, T_gt), S)[1] == float("inf")


def test_summary_mean_median_and_count():
    s = nees.summary(np.array([1.0, 2.0, 30.0, 0.1]))
    assert s == {"n": 4, "inside": 0.5, "mean": pytest.approx(33.1 / 4), "median": pytest.approx(1.5)}


def test_decompose_splits_the_end_error_exactly():
    T_est, T_gt = _trajectories(8, seed=3)
    d = nees.decompose(_capture(T_est, T_gt))
    err = T_est[-1][:3, 3] - T_gt[-1][:3, 3]
    assert np.allclose(d["end_error_xyz_m"], err, atol=1e-12)
    assert d["end_error_m"] == pytest.approx(np.linalg.norm(err))
    # reference sums written from the docstring
    rot, step = np.zeros(3), np.zeros(3)
    for k in range(len(T_est) - 1):
        te = (np.linalg.inv(T_est[k]) @ T_est[k + 1])[:3, 3]
        tg = (np.linalg.inv(T_gt[k]) @ T_gt[k + 1])[:3, 3]
        rot += (T_est[k][:3, :3] - T_gt[k][:3, :3]) @ tg
        step += T_est[k][:3, :3] @ (te - tg)
    assert np.allclose(d["rotation_part_xyz_m"], rot, atol=1e-12)
    assert np.allclose(rot + step, err, atol=1e-12)
    assert d["step_part_m"] == pytest.approx(np.linalg.norm(step))
    steps = np.linalg.norm(np.diff(T_gt[:, :3, 3], axis=0), axis=1)
    assert d["path_m"] == pytest.approx(np.sum(steps))
    dR = T_gt[-1][:3, :3].T @ T_est[-1][:3, :3]
    assert d["end_rotation_deg"] == pytest.approx(np.degrees(np.linalg.norm(Rotation.from_matrix(dR).as_rotvec())))
    assert np.allclose(d["end_rotation_cam_mrad"], 1e3 * Rotation.from_matrix(dR).as_rotvec(), atol=1e-9)


def test_decompose_scale_is_along_the_true_steps_and_the_rest_across():
    rng = np.random.default_rng(4)
    gt_steps = [_T(rng.normal(0, 0.05, 3), [rng.normal(0, 0.3), rng.normal(0, 0.2), 1.0 + 0.2 * k]) for k in range(6)]
    est_steps, lateral = [], []
    for s in gt_steps:
        tg = s[:3, 3]
        n = np.cross(tg, [0.3, 1.0, -0.2])
        n *= 0.02 / np.linalg.norm(n)                          # across the true step
        e = s.copy()
        e[:3, 3] = 1.03 * tg + n
        est_steps.append(e)
        lateral.append(n)
    T_est, T_gt = _chain(est_steps), _chain(gt_steps)
    d = nees.decompose(_capture(T_est, T_gt))
    assert d["rotation_part_m"] == pytest.approx(0.0, abs=1e-12)    # same rotations
    along = sum(T_est[k][:3, :3] @ (0.03 * gt_steps[k][:3, 3]) for k in range(6))
    rest = sum(T_est[k][:3, :3] @ lateral[k] for k in range(6))
    assert d["scale_part_m"] == pytest.approx(np.linalg.norm(along), rel=1e-9)
    assert d["step_rest_m"] == pytest.approx(np.linalg.norm(rest), rel=1e-9)


def test_per_frame_directions_and_rotations_of_each_step():
    ge = [_T([0.01, 0.02, -0.005], [0.1, -0.05, 1.0]), _T([0.0, -0.03, 0.01], [-0.2, 0.04, 1.5])]
    gg = [_T([0.012, 0.018, -0.004], [0.08, -0.06, 1.1]), _T([0.001, -0.028, 0.012], [-0.18, 0.05, 1.4])]
    T_est, T_gt = _chain(ge), _chain(gg)
    S = _covariances(3)
    rows = nees.per_frame(_capture(T_est, T_gt), S)
    assert [r["frame"] for r in rows] == [1, 2]
    for r, se, sg, k in zip(rows, ge, gg, (1, 2)):
        for who, s in (("est", se), ("gt", sg)):
            x, y, z = s[:3, 3]
            assert r[f"heading_{who}_mrad"] == pytest.approx(1e3 * np.arctan2(x, z))
            assert r[f"pitch_{who}_mrad"] == pytest.approx(1e3 * np.arctan2(y, z))
            assert np.allclose(r[f"rot_{who}_mrad"], 1e3 * Rotation.from_matrix(s[:3, :3]).as_rotvec())
        assert r["nees"] == pytest.approx(position_nees(T_est[k], S[k], T_gt[k][:3, 3]))


def test_from_frame_is_relative_to_the_pose_at_k0_and_cuts_every_array():
    T_est, T_gt = _trajectories(7, seed=5)
    cap = _capture(T_est, T_gt)
    c = nees.from_frame(cap, 2)
    for j in range(5):
        assert np.allclose(c.T_est[j], np.linalg.inv(T_est[2]) @ T_est[2 + j], atol=1e-12)
        assert np.allclose(c.T_gt[j], np.linalg.inv(T_gt[2]) @ T_gt[2 + j], atol=1e-12)
    assert np.array_equal(c.keyframe, cap.keyframe[2:]) and np.array_equal(c.right_cx, cap.right_cx[2:])
    assert np.array_equal(c.frame_cov, cap.frame_cov[2:]) and c.focal_px == cap.focal_px
    assert len(nees.from_frame(cap, 0).T_est) == 7 and len(nees.from_frame(cap, 5).T_est) == 2
    for bad in (-1, 6):
        with pytest.raises(InputError, match="--start-frame"):
            nees.from_frame(cap, bad)


def test_score_capture_reports_the_last_frame_and_the_band_in_degrees():
    T_est, T_gt = _trajectories(6, seed=6)
    cap = _capture(T_est, T_gt)
    S = nees.accumulate(cap)
    out = nees.score_capture(cap, None, gt_sigma=(0.05, 0.3))
    assert np.allclose(out["end_sigma_m"], np.sqrt(np.diag(S[-1][:3, :3])))
    assert out["right_cx_end_px"] == cap.right_cx[-1].tolist()
    a = np.radians(0.3)
    assert out["nees_gt_band"] == nees.summary(nees.nees_series(cap, S, nees.gt_covariance(cap.T_gt, 0.05, a, a)))
    assert out["nees"] == nees.summary(nees.nees_series(cap, S))
    rows = nees.per_frame(cap, S)
    assert out["mean_direction_mrad"]["gt"] == pytest.approx(
        [np.mean([r["heading_gt_mrad"] for r in rows]), np.mean([r["pitch_gt_mrad"] for r in rows])])
    assert "nees_gt_band" not in nees.score_capture(cap, None)

