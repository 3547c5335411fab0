"""metrics.py on hand-computed cases (issue 18, mutation benchmark): no evo, no real data, milliseconds.

Stamp association with its tie rules, the exact text of TUM and KITTI files, RPE pair selection in
frames and metres, statistics and RPE errors of small known trajectories, alignment outputs, the
devkit per length, and the rotation angle of off-orthonormal matrices. This file is in the mutation
benchmark's list for metrics.py (test_metrics.py's KITTI 00 evo comparison is left out there: 36 s
a mutant).
"""
import numpy as np
import pytest

from fpc_ros.core.geometry import Trajectory, make_T
from fpc_ros.errors import DatasetError, InputError
from fpc_ros.eval import metrics as m


def _rz(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def _traj(stamps, xs=None, R=None):
    stamps = np.asarray(stamps, np.int64)
    xs = stamps.astype(float) if xs is None else np.asarray(xs, float)
    T = np.repeat(np.eye(4)[None], len(stamps), axis=0)
    T[:, 0, 3] = xs
    if R is not None:
        T[:, :3, :3] = R
    return Trajectory(stamps, T)


# ------------------------------------------------------------------------------------------ associate
def test_associate_nearest_inclusive_each_ground_truth_once():
    est = _traj([0, 10, 11, 13, 20, 35, 50, 200])
    gt = _traj([1, 12, 18, 19, 40, 100], xs=[-1, -12, -18, -19, -40, -100])
    e, g = m.associate(est, gt, max_dt_ns=5)
    # 0 -> 1; 10 and 11 and 13 -> 12 (11 and 13 both 1 ns off: the first keeps it); 20 -> 19 (not 18);
    # 35 -> 40 (5 ns: inclusive); 50 (10 ns from 40) and 200 (100 ns from 100) too far
    assert e.stamps_ns.tolist() == [0, 11, 20, 35] and g.stamps_ns.tolist() == [1, 12, 19, 40]
    assert e.positions[:, 0].tolist() == [0, 11, 20, 35] and g.positions[:, 0].tolist() == [-1, -12, -19, -40]
    e, g = m.associate(est, gt, max_dt_ns=4)
    assert e.stamps_ns.tolist() == [0, 11, 20]
    # exactly midway between two ground-truth stamps: the earlier one
    e, g = m.associate(_traj([15]), _traj([12, 18]), max_dt_ns=3)
    assert g.stamps_ns.tolist() == [12]
    e, g = m.associate(_traj([16]), _traj([12, 18]), max_dt_ns=3)
    assert g.stamps_ns.tolist() == [18]
    # beyond the last and before the first stamp
    e, g = m.associate(_traj([-5, 30]), _traj([-3, 10, 28]), max_dt_ns=2)
    assert e.stamps_ns.tolist() == [-5, 30] and g.stamps_ns.tolist() == [-3, 28]


def test_associate_with_one_ground_truth_pose():
    est, gt = _traj([0, 4, 9]), _traj([5])
    e, g = m.associate(est, gt, max_dt_ns=1)
    assert e.stamps_ns.tolist() == [4] and g.stamps_ns.tolist() == [5]
    e, g = m.associate(est, gt, max_dt_ns=5)
    assert e.stamps_ns.tolist() == [4]  # 0 and 9 are 5 and 4 ns off: the nearest (4) wins the one pose


def test_associate_errors_name_the_trajectory():
    empty = Trajectory(np.zeros(0, np.int64), np.zeros((0, 4, 4)))
    with pytest.raises(InputError, match=r"^associate: estimate is empty$"):
        m.associate(empty, _traj([1]), 5)
    with pytest.raises(InputError, match=r"^associate: ground truth is empty$"):
        m.associate(_traj([1]), empty, 5)
    with pytest.raises(InputError, match=r"^associate: ground truth stamps are not strictly increasing$"):
        m.associate(_traj([1, 2]), _traj([3, 3]), 5)
    with pytest.raises(InputError, match=r"^associate: estimate stamps are not strictly increasing$"):
        m.associate(_traj([2, 2]), _traj([3, 4]), 5)
    with pytest.raises(InputError, match=r"^associate: no stamps match within 2 ns \(estimate 0\.\.1 ns, "
                                         r"ground truth 10\.\.20 ns\)$"):
        m.associate(_traj([0, 1]), _traj([10, 20]), 2)


# ------------------------------------------------------------------------------------------ files
def test_tum_text_is_exact(tmp_path):
    T = np.repeat(np.eye(4)[None], 4, axis=0)
    T[1, :3, :3] = _rz(90.0)
    T[2, :3, 3] = [1.5, -2.0, 0.123456789]
    tr = Trajectory(np.array([-1_500_000_000, -1, 1, 1_234_567_890_123_456_789]), T)
    p = m.write_tum(tmp_path / "a.tum", tr)
    lines = p.read_text().split("\n")
    z = "0.000000000"
    q0 = "0.000000000000 0.000000000000 0.000000000000 1.000000000000"
    assert lines == [
        "# timestamp tx ty tz qx qy qz qw",
        f"-1.500000000 {z} {z} {z} {q0}",
        f"-0.000000001 {z} {z} {z} 0.000000000000 0.000000000000 0.707106781187 0.707106781187",
        f"0.000000001 1.500000000 -2.000000000 0.123456789 {q0}",
        f"1234567890.123456789 {z} {z} {z} {q0}", ""]


def test_tum_reading(tmp_path):
    s = np.sqrt(0.5)
    p = tmp_path / "b.tum"
    p.write_text(f"# comment\n\n  -1.5 1 2 3 0 0 0 1\n0.25,4,5,6,{s},0,0,{s}\n1234567890.123456789 0 0 0 0 {s} 0 {s}\n")
    t = m.read_tum(p)
    assert t.stamps_ns.tolist() == [-1_500_000_000, 250_000_000, 1_234_567_890_123_456_789]
    assert t.stamps_ns.dtype == np.int64
    np.testing.assert_array_equal(t.positions, [[1, 2, 3], [4, 5, 6], [0, 0, 0]])
    np.testing.assert_array_equal(t.T_world_cam[0], np.eye(4) + np.pad(np.zeros((3, 3)), ((0, 1), (0, 1)))
                                  + np.array([[0, 0, 0, 1], [0, 0, 0, 2], [0, 0, 0, 3], [0, 0, 0, 0]]))
    # qx = sin 45: 90 deg about x (y -> z); qy: 90 deg about y (z -> x)
    np.testing.assert_allclose(t.T_world_cam[1, :3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(t.T_world_cam[2, :3, :3], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-15)
    assert t.T_world_cam[1, 3].tolist() == [0, 0, 0, 1]


def test_tum_and_kitti_errors_quote_path_line_and_text(tmp_path):
    p = tmp_path / "c.tum"
    p.write_text("1.0 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match=rf"^{p}:2: timestamp 1\.0 is not after the previous one$"):
        m.read_tum(p)
    p.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 inf 0 0 0 1\n")
    with pytest.raises(DatasetError, match=rf"^{p}:2: NaN or inf in '2\.0 0 0 inf 0 0 0 1'$"):
        m.read_tum(p)
    p.write_text("1.0 0 0 0 0 0 0 1\nx 0 0 0 0 0 0 1\n")
    with pytest.raises(DatasetError, match=rf"^{p}:2: not a number in 'x 0 0 0 0 0 0 1'$"):
        m.read_tum(p)
    p.write_text("1 2 3\n")
    with pytest.raises(DatasetError, match=rf"^{p}:1: expected 8 numbers \(timestamp tx ty tz qx qy qz qw\), got 3$"):
        m.read_tum(p)
    k = tmp_path / "d.txt"
    k.write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 y\n")
    with pytest.raises(DatasetError, match=rf"^{k}:2: not a number in '1 0 0 0 0 1 0 0 0 0 1 y'$"):
        m.read_kitti_poses(k)
    k.write_text("1 0 0 0 0 1 0 0 0 0 1 nan\n")
    with pytest.raises(DatasetError, match=rf"^{k}:1: NaN or inf in pose$"):
        m.read_kitti_poses(k)
    k.write_text("1 0 0\n")
    with pytest.raises(DatasetError, match=rf"^{k}:1: expected 12 numbers \(3x4 pose, row-major\), got 3$"):
        m.read_kitti_poses(k)
    k.write_text("# c\n\n")
    with pytest.raises(DatasetError, match=rf"^{k}: no poses in KITTI file$"):
        m.read_kitti_poses(k)
    with pytest.raises(DatasetError, match=rf"^{tmp_path / 'none.txt'}: trajectory file not found$"):
        m.read_kitti_poses(tmp_path / "none.txt")
    with pytest.raises(DatasetError, match=r"^.*e\.tum: no poses in TUM file$"):
        (tmp_path / "e.tum").write_text("")
        m.read_tum(tmp_path / "e.tum")


def test_kitti_text_is_exact_and_reads_back(tmp_path):
    T = np.repeat(np.eye(4)[None], 2, axis=0)
    T[1, :3, :3] = _rz(90.0)
    T[1, :3, 3] = [1.5, -250.0, 0.001]
    p = m.write_kitti_poses(tmp_path / "k.txt", Trajectory(np.array([0, 1]), T))
    text = p.read_text()
    one, zero = "1.000000000e+00", "0.000000000e+00"
    assert text.split("\n")[0] == " ".join([one, zero, zero, zero, zero, one, zero, zero, zero, zero, one, zero])
    assert text.split("\n")[1].split()[3::4] == ["1.500000000e+00", "-2.500000000e+02", "1.000000000e-03"]
    assert text.endswith("\n") and text.count("\n") == 2
    back = m.read_kitti_poses(p)
    assert back.stamps_ns.tolist() == [0, 1] and back.stamps_ns.dtype == np.int64
    np.testing.assert_allclose(back.T_world_cam, T, atol=1e-9)
    assert back.T_world_cam[1, 3].tolist() == [0, 0, 0, 1]
    back = m.read_kitti_poses(p, stamps_ns=[7, 9])
    assert back.stamps_ns.tolist() == [7, 9]
    (tmp_path / "comma.txt").write_text("# header\n1,0,0,5, 0,1,0,6, 0,0,1,7\n")
    np.testing.assert_array_equal(m.read_kitti_poses(tmp_path / "comma.txt").positions, [[5, 6, 7]])


# ------------------------------------------------------------------------------------------ RPE pairs
def _line(xs):
    return np.array([make_T(np.eye(3), [x, 0, 0]) for x in xs])


def test_rpe_pairs_hand_computed():
    T = _line([0, 1, 3, 4, 7, 8, 12])  # steps 1 2 1 3 1 4
    assert m.rpe_pairs(T, 2) == [(0, 2), (2, 4), (4, 6)]
    assert m.rpe_pairs(T, 2, all_pairs=True) == [(0, 2), (1, 3), (2, 4), (3, 5), (4, 6)]
    assert m.rpe_pairs(T, 1) == [(i, i + 1) for i in range(6)]
    assert m.rpe_pairs(T, 7) == []
    assert m.rpe_pairs(T, 6) == [(0, 6)]
    # metres: a pair closes as soon as the path reaches delta (inclusive), then starts again
    assert m.rpe_pairs(T, 3.0, "m") == [(0, 2), (2, 4), (4, 6)]
    assert m.rpe_pairs(T, 4.0, "m") == [(0, 3), (3, 5), (5, 6)]
    # all pairs in metres: the end whose path is nearest delta, within rel_tol * delta
    assert m.rpe_pairs(T, 3.0, "m", all_pairs=True) == [(0, 2), (1, 3), (3, 4)]
    assert m.rpe_pairs(T, 3.0, "m", all_pairs=True, rel_tol=0.34) == [(0, 2), (1, 3), (2, 4), (3, 4), (5, 6)]
    with pytest.raises(InputError, match=r"^rpe: delta in frames must be a positive integer, got 0$"):
        m.rpe_pairs(T, 0)
    with pytest.raises(InputError, match=r"^rpe: delta in metres must be > 0, got 0\.0$"):
        m.rpe_pairs(T, 0.0, "m")
    with pytest.raises(InputError, match=r"^rpe: unit must be 'frames' or 'm', got 'km'$"):
        m.rpe_pairs(T, 1.0, "km")


def test_rpe_errors_hand_computed():
    gt = Trajectory(np.arange(4), _line([0, 1, 2, 3]))
    est = Trajectory(np.arange(4), _line([0, 1, 2.5, 3]))
    r = m.rpe(est, gt, 1)
    # relative translations 1, 1.5, 0.5 against 1, 1, 1: errors 0, 0.5, 0.5
    assert r["n"] == 3 and r["delta"] == 1 and r["unit"] == "frames"
    assert r["trans_rmse_m"] == pytest.approx(np.sqrt(0.5 / 3), rel=1e-12)
    assert r["trans_mean_m"] == pytest.approx(1 / 3, rel=1e-12)
    assert r["trans_median_m"] == pytest.approx(0.5, rel=1e-12) and r["trans_max_m"] == pytest.approx(0.5, rel=1e-12)
    assert r["rot_rmse_deg"] == 0.0 and r["rot_max_deg"] == 0.0
    # frame 2 turned 3 deg about z: rotation errors 0, 3, 3; the last pair's translation error is
    # |R^T e_x - e_x| = 2 sin(1.5 deg)
    T = _line([0, 1, 2, 3])
    T[2, :3, :3] = _rz(3.0)
    r = m.rpe(Trajectory(np.arange(4), T), gt, 1)
    assert r["rot_rmse_deg"] == pytest.approx(np.sqrt(6.0), rel=1e-9)
    assert r["rot_mean_deg"] == pytest.approx(2.0, rel=1e-9) and r["rot_median_deg"] == pytest.approx(3.0, rel=1e-9)
    assert r["rot_max_deg"] == pytest.approx(3.0, rel=1e-9)
    assert r["trans_max_m"] == pytest.approx(2 * np.sin(np.radians(1.5)), rel=1e-9)
    assert r["trans_median_m"] == pytest.approx(0.0, abs=1e-15)


def test_rpe_pairs_on_the_estimate_or_the_ground_truth():
    gt = Trajectory(np.arange(4), _line([0, 1, 2, 3]))
    est = Trajectory(np.arange(4), _line([0, 2, 4, 6]))
    assert m.rpe(est, gt, 2.0, "m")["n"] == 3                      # est steps of 2 m
    r = m.rpe(est, gt, 2.0, "m", pairs_from_gt=True)               # gt: pairs (0, 2) only
    assert r["n"] == 1 and r["trans_rmse_m"] == pytest.approx(2.0) and r["unit"] == "m"
    r = m.rpe(est, gt, 2, all_pairs=True)
    assert r["n"] == 2 and r["trans_mean_m"] == pytest.approx(2.0)
    with pytest.raises(InputError, match=r"^rpe: delta = 9 frames gives no pairs on a trajectory of 4 poses "
                                         r"and 6\.00 m$"):
        m.rpe(est, gt, 9)
    with pytest.raises(InputError, match=r"^rpe: estimate has 4 poses but ground truth has 3; "
                                         r"call associate\(est, gt, max_dt_ns\) first$"):
        m.rpe(est, Trajectory(np.arange(3), _line([0, 1, 2])), 1)
    empty = Trajectory(np.zeros(0, np.int64), np.zeros((0, 4, 4)))
    with pytest.raises(InputError, match=r"^kitti_devkit: empty trajectories$"):
        m.kitti_devkit(empty, empty)


# ------------------------------------------------------------------------------------------ ATE, alignment
def test_ate_statistics_hand_computed():
    gt = Trajectory(np.arange(4), _line([0, 1, 2, 3]))
    T = _line([0, 1, 2, 3])
    T[:, :3, 3] += [[3, 0, 0], [0, 4, 0], [0, 0, 0], [0, 3, 4]]  # errors 3, 4, 0, 5
    a = m.ate(Trajectory(np.arange(4), T), gt, "none")
    assert a["rmse_m"] == pytest.approx(np.sqrt(12.5), rel=1e-15) and a["mean_m"] == 3.0
    assert a["median_m"] == 3.5 and a["max_m"] == 5.0 and a["std_m"] == pytest.approx(np.sqrt(3.5), rel=1e-15)
    assert a["n"] == 4 and a["align"] == "none" and a["scale"] == 1.0


def test_alignment_maps_whole_poses_and_scales_positions_only():
    rng = np.random.default_rng(3)
    gt = np.array([make_T(_rz(rng.uniform(-40, 40)), rng.normal(0, 3, 3)) for _ in range(12)])
    A = make_T(_rz(30.0) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]]), [4.0, -1.0, 2.0])
    est = np.linalg.inv(A) @ gt
    est[:, :3, 3] *= 0.5
    e, g = Trajectory(np.arange(12), est), Trajectory(np.arange(12), gt)
    aligned, s = m.align_trajectory(e, g, "sim3")
    assert s == pytest.approx(2.0, rel=1e-12)
    np.testing.assert_allclose(aligned.T_world_cam, gt, atol=1e-10)
    np.testing.assert_array_equal(aligned.stamps_ns, np.arange(12))
    aligned, s = m.align_trajectory(e, g, "se3")
    assert s == 1.0
    np.testing.assert_allclose(aligned.T_world_cam[:, :3, :3], gt[:, :3, :3], atol=1e-10)  # rotations still map
    same, s = m.align_trajectory(e, g, "none")
    assert same is e and s == 1.0
    a = m.ate(e, g, "sim3")
    assert a["scale"] == pytest.approx(2.0) and a["rmse_m"] < 1e-9 and a["align"] == "sim3"
    with pytest.raises(InputError, match=r"^align must be 'se3', 'sim3' or 'none', got 'SE3'$"):
        m.align_trajectory(e, g, "SE3")
    with pytest.raises(InputError, match=r"^align: estimate has 12 poses but ground truth has 3"):
        m.align_trajectory(e, Trajectory(np.arange(3), gt[:3]), "se3")


def test_umeyama_input_checks_and_the_smallest_valid_set():
    x = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    R, t, s = m.align_umeyama(x, x @ _rz(20).T + 1.0)
    np.testing.assert_allclose(R, _rz(20), atol=1e-12)
    np.testing.assert_allclose(t, [1, 1, 1], atol=1e-12)
    with pytest.raises(InputError, match=r"^align_umeyama: need two \(N, 3\) point sets of equal shape, "
                                         r"got \(3, 2\) and \(3, 2\)$"):
        m.align_umeyama(x[:, :2], x[:, :2])
    with pytest.raises(InputError, match=r"got \(3, 3\) and \(2, 3\)"):
        m.align_umeyama(x, x[:2])
    with pytest.raises(InputError, match=r"got \(3,\) and \(3,\)"):
        m.align_umeyama(x[0], x[0])
    with pytest.raises(InputError, match=r"^align_umeyama: the 4 positions are \(nearly\) collinear or identical; "
                                         r"alignment is not defined \(use align='none'\)$"):
        m.align_umeyama(np.zeros((4, 3)) + 2.0, np.zeros((4, 3)))
    with pytest.raises(InputError, match="collinear"):
        m.align_umeyama(np.outer(np.arange(5.0), [1, 0, 0]), np.outer(np.arange(5.0), [0, 0, 2]))


def test_umeyama_refuses_a_straight_line_in_any_direction():
    with pytest.raises(InputError, match="collinear"):
        m.align_umeyama(np.outer(np.arange(5.0), [1, 2, 3]), np.outer(np.arange(5.0), [3, 2, 1]))


# ------------------------------------------------------------------------------------------ devkit, angles
def test_devkit_per_length_and_step():
    n = 500  # 1 m steps along x: 499 m; the estimate 3 % long
    gt = Trajectory(np.arange(n), _line(np.arange(n, dtype=float)))
    est = Trajectory(np.arange(n), _line(1.03 * np.arange(n)))
    k = m.kitti_devkit(est, gt, lengths_m=(100.0, 250.0), step_frames=50)
    # a segment ends at the first frame strictly beyond the length: 101 and 251 frames, error 3 % of those
    n100 = len([f for f in range(0, n, 50) if f + 101 <= n - 1])
    n250 = len([f for f in range(0, n, 50) if f + 251 <= n - 1])
    assert k["per_length"]["100"]["n"] == n100 and k["per_length"]["250"]["n"] == n250
    assert k["n_segments"] == n100 + n250
    assert k["per_length"]["100"]["trans_pct"] == pytest.approx(3.0 * 101 / 100, rel=1e-9)
    assert k["per_length"]["250"]["trans_pct"] == pytest.approx(3.0 * 251 / 250, rel=1e-9)
    assert k["trans_pct"] == pytest.approx((n100 * 3.03 + n250 * 3.0 * 251 / 250) / (n100 + n250), rel=1e-9)
    assert k["per_length"]["100"]["rot_deg_per_100m"] == 0.0
    assert set(k["per_length"]) == {"100", "250"}
    # a length no segment fits is left out of per_length
    k = m.kitti_devkit(est, gt, lengths_m=(100.0, 600.0), step_frames=50)
    assert set(k["per_length"]) == {"100"}


def test_devkit_rotation_error_on_a_turning_estimate_and_rounding_near_identity():
    n = 301
    gt = Trajectory(np.arange(n), _line(np.arange(n, dtype=float)))
    T = _line(np.arange(n, dtype=float))
    T[:, :3, :3] = [_rz(0.02 * i) for i in range(n)]  # 0.02 deg per metre, positions exact
    k = m.kitti_devkit(Trajectory(np.arange(n), T), gt, lengths_m=(100.0,), step_frames=100)
    assert k["n_segments"] == 2
    assert k["rot_deg_per_100m"] == pytest.approx(100 * 0.02 * 101 / 100, rel=1e-6)
    # identical rotated poses: the error rotation is the identity up to rounding (trace may exceed 3)
    rng = np.random.default_rng(0)
    P = np.array([make_T(_rz(rng.uniform(0, 360)) @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]]), [i, 0, 0])
                  for i in range(n)])
    k = m.kitti_devkit(Trajectory(np.arange(n), P), Trajectory(np.arange(n), P.copy()), lengths_m=(100.0,),
                       step_frames=1)
    assert k["rot_deg_per_100m"] == pytest.approx(0.0, abs=1e-5) and k["trans_pct"] < 1e-9


def test_rotation_angle_of_off_orthonormal_and_stacked_matrices():
    R = _rz(50.0)
    assert m.rotation_angle_rad(1.001 * R) == pytest.approx(np.radians(50.0), rel=1e-12)
    skew = R + 1e-4 * np.array([[0, 1, 0], [0, 0, 0], [0, 0, 0]])
    assert m.rotation_angle_rad(skew) == pytest.approx(np.radians(50.0), abs=1e-4)
    out = m.rotation_angle_rad(np.stack([_rz(10.0), _rz(170.0), _rz(-120.0), np.eye(3)]))
    assert out.shape == (4,)
    np.testing.assert_allclose(out, np.radians([10.0, 170.0, 120.0, 0.0]), atol=1e-12)
    assert m.rotation_angle_rad(np.eye(3)).shape == ()
    # around 120 deg (trace 0) the two formulas meet; just above and below
    for deg in (119.9, 120.0, 120.1, 179.99):
        assert m.rotation_angle_rad(_rz(deg)) == pytest.approx(np.radians(deg), abs=1e-12)
    # a matrix with det -1 (a text-file rotation with a flipped axis) is read as its nearest rotation
    F = _rz(30.0) @ np.diag([1.0, 1.0, -1.0])
    assert np.isfinite(m.rotation_angle_rad(F))


def test_more_exact_cases(tmp_path):
    # stamp 0 has no sign
    p = m.write_tum(tmp_path / "z.tum", Trajectory(np.array([0]), np.eye(4)[None]))
    assert p.read_text().split("\n")[1].startswith("0.000000000 ")
    # the association error quotes the first and last stamps
    with pytest.raises(InputError, match=r"\(estimate 0\.\.2 ns, ground truth 10\.\.30 ns\)$"):
        m.associate(_traj([0, 1, 2]), _traj([10, 20, 30]), 2)
    # RPE pairs in metres below 1 m, and all pairs exactly at the tolerance
    T = _line([0, 1, 3, 4, 7, 8, 12])
    assert m.rpe_pairs(T, 0.5, "m") == [(i, i + 1) for i in range(6)]
    assert m.rpe_pairs(T, 4.0, "m", all_pairs=True, rel_tol=0.25) == [(0, 3), (1, 3), (2, 4), (3, 5), (4, 6), (5, 6)]


def test_devkit_segment_starts_unsorted_lengths_and_per_length_rotation():
    n = 301
    gt = Trajectory(np.arange(n), _line(np.arange(n, dtype=float)))
    xs = np.arange(n, dtype=float)
    xs[1:] += 0.5  # only the first step is wrong (1.5 m instead of 1)
    k = m.kitti_devkit(Trajectory(np.arange(n), _line(xs)), gt, lengths_m=(100.0,), step_frames=50)
    # segments start at frames 0, 50, ..., 150 (those with 101 frames after them): only the first sees the step
    assert k["n_segments"] == 4 and k["per_length"]["100"]["trans_pct"] == pytest.approx(100 * 0.5 / 100 / 4)
    # lengths need not be sorted: a start too late for 250 m still gets its 100 m segment
    k = m.kitti_devkit(Trajectory(np.arange(n), _line(xs)), gt, lengths_m=(250.0, 100.0), step_frames=50)
    assert k["per_length"]["100"]["n"] == 4 and k["per_length"]["250"]["n"] == 1
    T = _line(np.arange(n, dtype=float))
    T[:, :3, :3] = [_rz(0.02 * i) for i in range(n)]
    k = m.kitti_devkit(Trajectory(np.arange(n), T), gt, lengths_m=(100.0,), step_frames=100)
    assert k["per_length"]["100"]["rot_deg_per_100m"] == pytest.approx(100 * 0.02 * 101 / 100, rel=1e-6)
