"""Metrics against evo (the reference tool), the KITTI devkit's published numbers, and bad inputs."""
import copy
import os

import numpy as np
import pytest

from fpc_ros.core.geometry import Trajectory, make_T
from fpc_ros.errors import DatasetError, InputError
from fpc_ros.eval import metrics as m

evo_metrics = pytest.importorskip("evo.core.metrics")
from evo.core import sync  # noqa: E402
from evo.tools import file_interface  # noqa: E402

#: agreement with evo claimed in the README; measured worst case 3.4e-13 (KITTI 00, ATE Sim3 median)
REL = 1e-12


def _rotvec(v):
    v = np.asarray(v, float)
    th = np.linalg.norm(v)
    if th < 1e-15:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def _generated(seed=0, n=300, noise=0.02):
    """A smooth curvy ground truth at 10 Hz and a drifting, noisy estimate of it."""
    rng = np.random.default_rng(seed)
    stamps = (1_500_000_000 * 10 ** 9 + np.arange(n) * 100_000_000 + rng.integers(0, 1000, n)).astype(np.int64)
    gt, est = [], []
    T, Te = np.eye(4), np.eye(4)
    for _ in range(n):
        step = make_T(_rotvec([0.0, 0.03 * np.sin(len(gt) / 20), 0.0]), [0.0, 0.0, 1.0])
        T = T @ step
        noisy = make_T(step[:3, :3] @ _rotvec(rng.normal(0, noise / 10, 3)), step[:3, 3] * 1.02 + rng.normal(0, noise, 3))
        Te = Te @ noisy
        gt.append(T.copy())
        est.append(Te.copy())
    off = make_T(_rotvec([0.1, -0.2, 0.3]), [5.0, -2.0, 1.0])
    return Trajectory(stamps, np.array([off @ x for x in est])), Trajectory(stamps, np.array(gt))


def _evo_ape(ref, est, scale):
    e = copy.deepcopy(est)
    e.align(ref, correct_scale=scale)
    a = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    a.process_data((ref, e))
    return a.get_all_statistics()


def _evo_rpe(ref, est, rel, delta, unit, all_pairs):
    u = evo_metrics.Unit.frames if unit == "frames" else evo_metrics.Unit.meters
    r = evo_metrics.RPE(rel, delta, u, all_pairs=all_pairs)
    r.process_data((ref, est))
    return r.get_statistic(evo_metrics.StatisticsType.rmse), len(r.error)


RPE_CASES = [(1, "frames", False), (10, "frames", True), (100, "m", False), (100, "m", True)]


def _check_against_evo(est, gt, ref_evo, est_evo, rpe_cases):
    for align, scale in (("se3", False), ("sim3", True)):
        ours, theirs = m.ate(est, gt, align), _evo_ape(ref_evo, est_evo, scale)
        assert ours["n"] == len(gt)
        for key in ("rmse", "mean", "median", "max"):
            assert ours[key + "_m"] == pytest.approx(theirs[key], rel=REL), (align, key)
    for delta, unit, all_pairs in rpe_cases:
        ours = m.rpe(est, gt, delta, unit, all_pairs)
        t, n = _evo_rpe(ref_evo, est_evo, evo_metrics.PoseRelation.translation_part, delta, unit, all_pairs)
        r, _ = _evo_rpe(ref_evo, est_evo, evo_metrics.PoseRelation.rotation_angle_deg, delta, unit, all_pairs)
        assert ours["n"] == n, (delta, unit, all_pairs)
        assert ours["trans_rmse_m"] == pytest.approx(t, rel=REL), (delta, unit, all_pairs)
        assert ours["rot_rmse_deg"] == pytest.approx(r, rel=REL), (delta, unit, all_pairs)


def test_kitti00_orbslam_matches_evo(shared_data):
    d = shared_data / "trajectories"
    est, gt = m.read_kitti_poses(d / "KITTI_00_ORB.txt"), m.read_kitti_poses(d / "KITTI_00_gt.txt")
    assert len(est) == len(gt) == 4541
    ref_evo = file_interface.read_kitti_poses_file(str(d / "KITTI_00_gt.txt"))
    est_evo = file_interface.read_kitti_poses_file(str(d / "KITTI_00_ORB.txt"))
    _check_against_evo(est, gt, ref_evo, est_evo, RPE_CASES)


def test_kitti00_devkit_gives_orbslam2_published_figures(shared_data):
    # ORB-SLAM2 stereo, KITTI 00 (Mur-Artal & Tardos 2017, Table II): 0.70 %, 0.25 deg/100 m.
    d = shared_data / "trajectories"
    k = m.kitti_devkit(m.read_kitti_poses(d / "KITTI_00_ORB.txt"), m.read_kitti_poses(d / "KITTI_00_gt.txt"))
    assert round(k["trans_pct"], 2) == 0.70
    assert round(k["rot_deg_per_100m"], 2) == 0.25
    assert k["n_segments"] > 3000 and set(k["per_length"]) == {str(x) for x in range(100, 900, 100)}


def test_generated_trajectories_match_evo_through_tum_files(tmp_path):
    est, gt = _generated()
    pe, pg = m.write_tum(tmp_path / "est.tum", est), m.write_tum(tmp_path / "gt.tum", gt)
    ref_evo, est_evo = file_interface.read_tum_trajectory_file(str(pg)), file_interface.read_tum_trajectory_file(str(pe))
    ref_evo, est_evo = sync.associate_trajectories(ref_evo, est_evo, max_diff=0.01)
    assert est_evo.num_poses == len(est)
    e2, g2 = m.read_tum(pe), m.read_tum(pg)
    np.testing.assert_array_equal(e2.stamps_ns, est.stamps_ns)
    np.testing.assert_allclose(e2.T_world_cam, est.T_world_cam, atol=1e-8)
    _check_against_evo(e2, g2, ref_evo, est_evo, [(1, "frames", False), (5, "frames", True), (20, "m", False),
                                                  (20, "m", True)])


def test_umeyama_recovers_known_sim3():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, 3))
    R, t, s = _rotvec([0.3, -0.5, 1.0]), np.array([1.0, 2.0, -3.0]), 2.5
    y = s * x @ R.T + t
    R2, t2, s2 = m.align_umeyama(x, y, with_scale=True)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)
    assert s2 == pytest.approx(s)
    assert m.align_umeyama(x, y)[2] == 1.0


def test_errors_vanish_for_rigidly_moved_and_scaled_copies():
    _, gt = _generated(n=60)
    off = make_T(_rotvec([0.0, 1.0, 0.2]), [3.0, 0.0, -1.0])
    moved = Trajectory(gt.stamps_ns, off @ gt.T_world_cam)
    assert m.ate(moved, gt, "se3")["rmse_m"] < 1e-9
    assert m.ate(moved, gt, "none")["rmse_m"] > 1.0
    scaled_T = gt.T_world_cam.copy()
    scaled_T[:, :3, 3] *= 0.5
    scaled = Trajectory(gt.stamps_ns, scaled_T)
    a = m.ate(scaled, gt, "sim3")
    assert a["rmse_m"] < 1e-9 and a["scale"] == pytest.approx(2.0)
    assert m.ate(scaled, gt, "se3")["rmse_m"] > 0.1
    r = m.rpe(moved, gt, 1)
    assert r["trans_rmse_m"] < 1e-9 and r["rot_rmse_deg"] < 1e-6 and r["n"] == 59


def test_kitti_devkit_on_a_straight_line_with_two_percent_scale_error():
    n = 700  # 0.5 m steps along z: 349.5 m
    gt = Trajectory(np.arange(n), np.array([make_T(np.eye(3), [0, 0, 0.5 * i]) for i in range(n)]))
    est = Trajectory(np.arange(n), np.array([make_T(np.eye(3), [0, 0, 0.51 * i]) for i in range(n)]))
    k = m.kitti_devkit(est, gt)
    # the devkit's segment ends at the first frame strictly beyond the length: 0.5 m past it here
    expected = [0.02 * (L + 0.5) / L for f in range(0, n, 10) for L in (100, 200, 300) if 0.5 * f + L < 0.5 * (n - 1)]
    assert k["n_segments"] == len(expected)
    assert k["trans_pct"] == pytest.approx(100 * np.mean(expected))
    assert k["rot_deg_per_100m"] == pytest.approx(0.0, abs=1e-6)
    assert set(k["per_length"]) == {"100", "200", "300"}
    assert m.kitti_devkit(Trajectory(gt.stamps_ns[:150], gt.T_world_cam[:150]),
                          Trajectory(est.stamps_ns[:150], est.T_world_cam[:150])) is None


def test_rotation_angle_matches_known_angles():
    for th in (0.0, 1e-8, 1e-3, 0.5, 2.0, 3.1, np.pi):
        assert m.rotation_angle_rad(_rotvec([0, th, 0])) == pytest.approx(th, abs=1e-9)


def test_associate_pairs_nearest_stamps_within_tolerance():
    est, gt = _generated(n=40)
    shifted = Trajectory(gt.stamps_ns[::2] + 3_000, gt.T_world_cam[::2])
    e, g = m.associate(est, shifted, max_dt_ns=10_000)
    assert len(e) == len(g) == 20
    assert np.all(np.abs(e.stamps_ns - g.stamps_ns) <= 10_000)
    with pytest.raises(InputError, match="no stamps match within 10 ns"):
        m.associate(est, Trajectory(gt.stamps_ns + 1000, gt.T_world_cam), max_dt_ns=10)


def test_bad_inputs_name_the_problem(tmp_path):
    est, gt = _generated(n=30)
    short = Trajectory(gt.stamps_ns[:10], gt.T_world_cam[:10])
    with pytest.raises(InputError, match="estimate has 30 poses but ground truth has 10"):
        m.ate(est, short)
    with pytest.raises(InputError, match="align must be 'se3', 'sim3' or 'none'"):
        m.ate(est, gt, "affine")
    with pytest.raises(InputError, match="unit must be 'frames' or 'm'"):
        m.rpe(est, gt, 1, unit="s")
    with pytest.raises(InputError, match="gives no pairs"):
        m.rpe(est, gt, 1000.0, unit="m")
    with pytest.raises(InputError, match="positive integer"):
        m.rpe(est, gt, 1.5)
    line = Trajectory(gt.stamps_ns, np.array([make_T(np.eye(3), [i, 0, 0]) for i in range(30)]))
    with pytest.raises(InputError, match="collinear"):
        m.ate(line, line)
    with pytest.raises(InputError, match="not strictly increasing"):
        m.associate(Trajectory(gt.stamps_ns[::-1], gt.T_world_cam), gt, 10)


@pytest.mark.parametrize("text, message", [
    ("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n", r"bad\.tum:2: expected 8 numbers"),
    ("1.0 0 0 0 0 0 0 1\n2.0 0 0 x 0 0 0 1\n", r"bad\.tum:2: not a number"),
    ("# c\n2.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n", r"bad\.tum:3: timestamp 1\.0 is not after"),
    ("1.0 0 0 0 0 0 0 0\n", r"bad\.tum:1: quaternion .* zero"),
    ("1.0 0 0 nan 0 0 0 1\n", r"bad\.tum:1: NaN or inf"),
    ("# only a comment\n", r"bad\.tum: no poses"),
])
def test_bad_tum_files(tmp_path, text, message):
    p = tmp_path / "bad.tum"
    p.write_text(text)
    with pytest.raises(DatasetError, match=message):
        m.read_tum(p)


def test_bad_kitti_files_and_missing_files(tmp_path):
    p = tmp_path / "bad.txt"
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match=r"bad\.txt:2: expected 12 numbers"):
        m.read_kitti_poses(p)
    p.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(DatasetError, match=r"1 poses but 3 stamps"):
        m.read_kitti_poses(p, stamps_ns=[1, 2, 3])
    with pytest.raises(DatasetError, match=r"nope\.txt: trajectory file not found"):
        m.read_tum(tmp_path / "nope.txt")


def test_kitti_roundtrip_and_atomic_write(tmp_path, monkeypatch):
    est, _ = _generated(n=20)
    p = m.write_kitti_poses(tmp_path / "est.txt", est)
    back = m.read_kitti_poses(p, est.stamps_ns)
    np.testing.assert_allclose(back.T_world_cam, est.T_world_cam, rtol=1e-8, atol=1e-8)
    assert file_interface.read_kitti_poses_file(str(p)).num_poses == 20

    def boom(*a):
        raise OSError("disk full")
    monkeypatch.setattr(os, "replace", boom)  # the atomic writer (fpc_ros.core.fileio) renames with os.replace
    with pytest.raises(OSError):
        m.write_tum(tmp_path / "new.tum", est)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["est.txt"]


def test_umeyama_never_returns_a_reflection():
    """Points mirrored in a plane: the best orthogonal map is a reflection (det -1); Umeyama's guard
    must return the best proper rotation instead (checked against scipy's Kabsch solver)."""
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(4)
    x = rng.normal(size=(40, 3)) * [3.0, 2.0, 0.5]
    y = x * [1.0, 1.0, -1.0] + [0.5, -1.0, 2.0]               # a reflection of x, moved
    ref, _ = Rotation.align_vectors(y - y.mean(0), x - x.mean(0))
    for with_scale in (False, True):
        R, t, s = m.align_umeyama(x, y, with_scale=with_scale)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(R, ref.as_matrix(), atol=1e-9)
        np.testing.assert_allclose(t, y.mean(0) - s * R @ x.mean(0), atol=1e-9)
    # through ate(): a mirrored trajectory keeps its error (the reflection would align it to zero)
    T = np.repeat(np.eye(4)[None], len(x), axis=0)
    T[:, :3, 3] = x
    Tm = T.copy()
    Tm[:, :3, 3] = y
    a = m.ate(Trajectory(np.arange(len(x)), T), Trajectory(np.arange(len(x)), Tm), "se3")
    R = ref.as_matrix()
    res = np.linalg.norm(x @ R.T + (y.mean(0) - R @ x.mean(0)) - y, axis=1)
    assert a["rmse_m"] == pytest.approx(np.sqrt(np.mean(res ** 2)), rel=1e-9) and a["rmse_m"] > 0.3


def test_drift_figures_are_in_degrees():
    """A known rotation error: 1 degree per 100 m on the devkit, degrees in RPE, deg/m in the
    sequence drift (a radian reported as a degree is 57x off)."""
    from fpc_ros.eval.sequence_drift import drift
    n = 401  # 0.5 m steps: 200 m along z, yawing 0.01 deg per metre more than the truth
    gt = Trajectory(np.arange(n), np.array([make_T(np.eye(3), [0, 0, 0.5 * i]) for i in range(n)]))
    est = Trajectory(np.arange(n), np.array([make_T(_rotvec([0, np.radians(0.005 * i), 0]), [0, 0, 0.5 * i])
                                             for i in range(n)]))
    k = m.kitti_devkit(est, gt, lengths_m=(100.0,), step_frames=10)
    # a 100 m segment ends 0.5 m past 100 m: 201 steps of 0.005 deg over a 100 m length
    assert k["rot_deg_per_100m"] == pytest.approx(100 * 201 * 0.005 / 100, rel=1e-6)
    r = m.rpe(est, gt, 1)
    assert r["rot_rmse_deg"] == pytest.approx(0.005, rel=1e-6)
    t_frac, r_deg_m, path = drift(est.T_world_cam, gt.T_world_cam)
    assert path == pytest.approx(200.0)
    assert r_deg_m == pytest.approx(400 * 0.005 / 200.0, rel=1e-9)
    assert m.rotation_angle_rad(_rotvec([0, np.radians(30), 0])) == pytest.approx(np.pi / 6)
