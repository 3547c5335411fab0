"""fpc_ros.eval.sequence_drift: every whole-trajectory figure against a reference written from the docstring.

The trajectories are non-degenerate on purpose: a first pose off the origin with a rotation that is not its
own transpose, a path that goes out and partly comes back (the largest distance from the start is neither
the last one nor the path length), per-frame errors with distinct sizes, scale errors of both signs, and an
estimate expressed in another world frame than the ground truth.
"""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fpc_ros.eval import sequence_drift as sd


def _T(rotvec, t):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _gt(n=14):
    """Out and partly back: distance from the start peaks mid-way; orientation turns about a skew axis."""
    T0 = _T([0.3, -0.2, 0.5], [4.0, -1.0, 2.5])
    out = []
    for k in range(n):
        a = 0.8 * np.pi * k / (n - 1)
        p = np.array([6.0 * np.sin(a), np.sin(a) + 0.3 * np.sin(3 * a), 0.05 * k])
        out.append(T0 @ _T(np.array([0.02, 0.05, -0.03]) * k, p))
    return np.array(out)


def _est(gt, seed=0):
    """The ground truth from its first pose, positions scaled by factors of both signs, a different small
    error on every frame, then placed in another world frame (W)."""
    rng = np.random.default_rng(seed)
    rel = np.linalg.inv(gt[0]) @ gt
    out = []
    for k, T in enumerate(rel):
        T = T.copy()
        T[:3, 3] *= 1.0 + (0.03 if k % 2 else -0.04) * (k > 0)
        D = _T(rng.normal(0, 0.004, 3), rng.normal(0, 0.05, 3)) if k > 0 else np.eye(4)
        out.append(T @ D)
    W = _T([-0.7, 0.4, 0.9], [10.0, 3.0, -5.0])
    return W @ np.array(out)


def _angle_deg(R):
    return np.degrees(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def _reference(est, gt, frac=sd.MIN_PATH_FRACTION):
    """The figures as trajectory_errors' docstring defines them, by plain loops."""
    inv = np.linalg.inv
    g = [inv(gt[0]) @ T for T in gt]
    e = [inv(est[0]) @ T for T in est]
    n = len(g)
    L = [0.0]
    for k in range(1, n):
        L.append(L[-1] + np.linalg.norm(g[k][:3, 3] - g[k - 1][:3, 3]))
    errs = [inv(g[k]) @ e[k] for k in range(n)]
    t_err = [np.linalg.norm(E[:3, 3]) for E in errs]
    r_err = [_angle_deg(E[:3, :3]) for E in errs]
    judged = [k for k in range(1, n) if L[k] >= frac * L[-1]]
    d_gt = [np.linalg.norm(T[:3, 3]) for T in g]
    d_est = [np.linalg.norm(T[:3, 3]) for T in e]
    sk = [k for k in range(1, n) if d_gt[k] >= frac * max(d_gt)]
    sc = [abs(d_est[k] / d_gt[k] - 1.0) for k in sk]
    rpe = [inv(inv(g[k]) @ g[k + 1]) @ (inv(e[k]) @ e[k + 1]) for k in range(n - 1)]
    last = errs[-1]
    end_d = np.linalg.norm(est[-1][:3, 3] - est[0][:3, 3]) / np.linalg.norm(gt[-1][:3, 3] - gt[0][:3, 3])
    return {"trans_max_pct": 100 * max(t_err[k] / L[k] for k in judged),
            "trans_mean_pct": 100 * np.mean([t_err[k] / L[k] for k in judged]),
            "rot_max_deg_per_m": max(r_err[k] / L[k] for k in judged),
            "scale_max_pct": 100 * max(sc), "scale_mean_pct": 100 * np.mean(sc),
            "rpe_trans_m": np.sqrt(np.mean([np.sum(r[:3, 3] ** 2) for r in rpe])),
            "rpe_rot_deg": np.sqrt(np.mean([_angle_deg(r[:3, :3]) ** 2 for r in rpe])),
            "ate_m": np.sqrt(np.mean(np.square(t_err))),
            "trans_pct": 100 * np.linalg.norm(last[:3, 3]) / L[-1],
            "rot_deg_per_m": _angle_deg(last[:3, :3]) / L[-1], "path_m": L[-1],
            "scale_pct": 100 * abs(end_d - 1.0)}


def test_the_test_trajectory_is_not_degenerate():
    gt = _gt()
    d = np.linalg.norm(gt[:, :3, 3] - gt[0, :3, 3], axis=1)
    L = sd._path_so_far(gt)
    assert d.max() > 1.3 * d[-1] and L[-1] > 1.3 * d.max()
    assert not np.allclose(gt[0, :3, :3], gt[0, :3, :3].T)


@pytest.mark.parametrize("seed", [0, 1])
def test_every_figure_matches_the_docstring_definition(seed):
    gt, est = _gt(), _est(_gt(), seed)
    got, ref = sd.trajectory_errors(est, gt), _reference(est, gt)
    assert sorted(got) == sorted(ref)
    for name in ref:
        assert got[name] == pytest.approx(ref[name], rel=1e-6, abs=1e-9), name
    # the figures are not all alike, so a max for a mean (or the like) shows
    assert got["trans_max_pct"] > 1.2 * got["trans_mean_pct"]
    assert got["scale_max_pct"] > 1.1 * got["scale_mean_pct"]


def test_a_different_min_path_fraction_judges_other_frames():
    gt, est = _gt(), _est(_gt(), 2)
    for frac in (0.05, 0.3, 0.6):
        got, ref = sd.trajectory_errors(est, gt, frac), _reference(est, gt, frac)
        for name in ref:
            assert got[name] == pytest.approx(ref[name], rel=1e-6, abs=1e-9), (frac, name)


def test_frame_zero_is_never_judged_even_with_a_zero_fraction():
    gt, est = _gt(), _est(_gt(), 3)
    got = sd.trajectory_errors(est, gt, 0.0)
    assert all(np.isfinite(v) for v in got.values())
    ref = _reference(est, gt, 0.0)
    for name in ("trans_max_pct", "trans_mean_pct", "rot_max_deg_per_m", "scale_max_pct", "scale_mean_pct"):
        assert got[name] == pytest.approx(ref[name], rel=1e-6), name


def test_a_frame_exactly_at_the_fraction_is_judged():
    # 10 steps of 1 m along x: frame 1 is at exactly 10 % of the path and carries the largest error
    gt = np.array([_T([0.0, 0.01 * k, 0.0], [float(k), 0.0, 0.0]) for k in range(11)])
    est = gt.copy()
    est[1, :3, 3] += [0.0, 0.05, 0.0]
    est[5, :3, 3] += [0.0, 0.05, 0.0]
    f = sd.trajectory_errors(est, gt)
    assert f["trans_max_pct"] == pytest.approx(100 * 0.05 / 1.0, rel=1e-9)


def test_a_shrinking_estimate_has_a_positive_scale_error():
    gt = _gt()
    est = gt.copy()
    est[:, :3, 3] = gt[0, :3, 3] + 0.95 * (gt[:, :3, 3] - gt[0, :3, 3])
    f = sd.trajectory_errors(est, gt)
    assert f["scale_pct"] == pytest.approx(5.0, rel=1e-9)
    assert f["scale_mean_pct"] == pytest.approx(5.0, rel=1e-9)
    assert f["scale_max_pct"] == pytest.approx(5.0, rel=1e-9)
    assert sd.scale_error(est, gt) == pytest.approx(0.05, rel=1e-9)


def test_drift_is_the_last_error_in_the_frame_of_the_true_last_pose():
    gt = _gt()
    D = _T([0.0, 0.0, np.radians(0.3)], [0.1, -0.2, 0.05])
    est = gt.copy()
    est[-1] = gt[-1] @ D
    W = _T([0.2, -0.9, 0.4], [-3.0, 7.0, 1.0])
    path = sd._path_so_far(gt)[-1]
    for e in (est, W @ est):
        t, r, p = sd.drift(e, gt)
        assert p == pytest.approx(path, rel=1e-12)
        assert t == pytest.approx(np.linalg.norm(D[:3, 3]) / path, rel=1e-6)
        assert r == pytest.approx(0.3 / path, rel=1e-6)      # degrees per metre, not radians


def test_one_frame_rpe_is_the_step_error_of_each_frame():
    # only the step into frame 3 is wrong, by a known relative motion: the RPE RMSE is that over n - 1 steps
    gt = _gt(8)
    rel = np.linalg.inv(gt[0]) @ gt
    D = _T([np.radians(0.5), 0.0, 0.0], [0.0, 0.3, 0.0])
    est_rel = [rel[0]]
    for k in range(1, len(rel)):
        step = np.linalg.inv(rel[k - 1]) @ rel[k]
        est_rel.append(est_rel[-1] @ (step @ D if k == 3 else step))
    est = np.array(est_rel)
    f = sd.trajectory_errors(est, gt)
    assert f["rpe_trans_m"] == pytest.approx(0.3 / np.sqrt(7), rel=1e-6)
    assert f["rpe_rot_deg"] == pytest.approx(0.5 / np.sqrt(7), rel=1e-6)


def test_judge_uses_the_bounds_it_is_given():
    gt, est = _gt(), _est(_gt(), 0)
    fig, miss = sd.judge(est, gt, {"ate_m": 1e-9})
    assert miss == [f"ate_m {fig['ate_m']:.4g} >= 1e-09"]
    assert sd.judge(est, gt, {"ate_m": 1e9})[1] == []
