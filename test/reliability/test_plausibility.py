"""Silent wrong results and tracebacks from dataset files and settings: implausible calibrations,
infinite settings, a camera_info change inside a bag, ground-truth rotations that are no rotations,
stamps beyond int64, file names leaving the dataset, and runs with no tracked frame."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from fpc_ros.core import config as cfgmod
from fpc_ros.core.calibration import CameraCalibration, StereoCalibration
from fpc_ros.core.geometry import R_from_quat, Trajectory, make_T
from fpc_ros.datasets.bag import TOPIC_LEFT_INFO, read_bag_sequence, write_bag
from fpc_ros.datasets.base import in_memory_sequence
from fpc_ros.datasets.euroc import EurocCamera, read_euroc, write_euroc
from fpc_ros.datasets.kitti import read_kitti, write_kitti
from fpc_ros.errors import CalibrationError, DatasetError, FpcError, InputError
from fpc_ros.eval import metrics as M
from fpc_ros.eval import vo_eval

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "datasets"))
from stereo_helpers import rewrite_bag  # noqa: E402

W, H = 64, 48
STAMPS = 1_000_000_000 + 50_000_000 * np.arange(5)
K_EUROC = np.array([[458.654, 0, 367.215], [0, 457.296, 248.375], [0, 0, 1.0]])
D_EUROC = np.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05])


def _frames(n=len(STAMPS), seed=0):
    rng = np.random.default_rng(seed)
    return [(int(s), rng.integers(0, 256, (H, W), dtype=np.uint8), rng.integers(0, 256, (H, W), dtype=np.uint8))
            for s in STAMPS[:n]]


def _poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([make_T(R_from_quat(rng.normal(size=4)), rng.normal(size=3)) for _ in range(n)])


def _rect():
    return StereoCalibration.rectified(W, H, 50.0, 50.0, 32.0, 24.0, 0.5)


def _raw(K=K_EUROC, D=D_EUROC, w=752, h=480):
    return StereoCalibration.from_raw(w, h, K, D, K, D, make_T(np.eye(3), [-0.11, 0, 0]))


# --- one plausibility check of a calibration -------------------------------------------------------
@pytest.mark.parametrize("args, match", [
    ((1241, 376, 1e-6, 1e-6, 607.0, 185.0, 0.54), r"left.K: fx = 1e-06 px is outside 24.82..124100 px \(0.02..100 x the "
                                                  r"image width 1241 px: a field of view between 0.6 and 175 deg\)"),
    ((1241, 376, 1e12, 1e12, 607.0, 185.0, 0.54), r"left.K: fx = 1e\+12 px is outside 24.82..124100 px"),
    ((1241, 376, 718.0, 300.0, 607.0, 185.0, 0.54), r"left.K: fy / fx = 300 / 718 = 0.418 is outside 0.5..2"),
    ((1241, 376, 718.0, 718.0, 1e5, 185.0, 0.54), r"left.K: principal point cx = 100000 px is outside -620.5..1861.5 px"),
    ((1241, 376, 718.0, 718.0, 607.0, -400.0, 0.54), r"left.K: principal point cy = -400 px is outside -188..564 px"),
    ((1241, 376, 718.0, 718.0, 607.0, 185.0, 7e5), r"right.P: baseline -P\[0,3\]/P\[0,0\] = 700000 m is outside "
                                                   r"0.001..10 m, the range of real stereo rigs"),
    ((1241, 376, 718.0, 718.0, 607.0, 185.0, 1e-4), r"right.P: baseline .* = 0.0001 m is outside 0.001..10 m"),
    ((4, 376, 3.0, 718.0, 2.0, 185.0, 0.54), r"left.width/height: 4x376 px is outside 8..32768 px per side"),
    ((100000, 376, 7e4, 718.0, 5e4, 185.0, 0.54), r"left.width/height: 100000x376 px is outside 8..32768 px"),
])
def test_implausible_rectified_calibration_names_field_value_and_bound(args, match):
    with pytest.raises(CalibrationError, match=match):
        StereoCalibration.rectified(*args)


def test_real_calibrations_are_plausible():
    StereoCalibration.rectified(1241, 376, 718.856, 718.856, 607.1928, 185.2157, 0.5372)  # KITTI 00-02
    c = _raw()                                                                             # EuRoC cam0 twice
    assert not c.is_rectified and 0.1 < c.baseline_m < 0.12


@pytest.mark.parametrize("D, match", [
    ([50, 0, 0, 0], r"left.D: undistorted focal length fx' = \d+ px is 47.3x the raw fx 459 px \(sane 0.25x..4x; "
                    r"horizontal field of view 2.0 deg\): the distortion coefficients \[50.0, 0.0, 0.0, 0.0\] do not "
                    r"describe this lens"),
    ([0, 0, 5, 0], r"left.D: undistorted focal length .* do not describe this lens"),
    ([-50, 0, 0, 0], r"left.D: the distortion coefficients \[-50.0, 0.0, 0.0, 0.0\] fold the image: going out from "
                     r"the principal point, the lens model turns back at raw pixel \(\d+, \d+\), inside the ellipse "
                     r"inscribed in the 752x480 image"),
    ([-0.5, 0, 0, 0], r"left.D: .* fold the image"),
])
def test_absurd_distortion_in_camera_info_is_refused(D, match):
    """camera_info carries K, D, R, P: the P of a good calibration with k1 = 50 in D (offline ATE 4.43 m)."""
    good = _raw()
    with pytest.raises(CalibrationError, match=match):
        CameraCalibration(752, 480, K_EUROC, np.array(D, float), "plumb_bob", good.left.R, good.left.P, "left")


def test_rectified_P_far_from_K_is_refused():
    good = _raw()
    P = good.left.P.copy()
    P[:2, :3] *= 0.1
    P[2, :3] = [0, 0, 1]
    with pytest.raises(CalibrationError, match=r"left.P: rectified focal length fx' = 4\d px is 0.0\d+x the raw fx "
                                               r"459 px \(sane 0.25x..4x"):
        StereoCalibration(CameraCalibration(752, 480, K_EUROC, D_EUROC, "plumb_bob", good.left.R, P, "left"),
                          CameraCalibration(752, 480, K_EUROC, D_EUROC, "plumb_bob", good.right.R,
                                            np.hstack([P[:, :3], good.right.P[:, 3:] * 0.1]), "right"))


def test_kitti_calib_txt_with_absurd_focal_length(tmp_path):
    root = write_kitti(tmp_path / "k", "00", _rect(), _frames())
    (root / "sequences/00/calib.txt").write_text("P0: 1e12 0 32 0 0 1e12 24 0 0 0 1 0\n"
                                                 "P1: 1e12 0 32 -5e11 0 1e12 24 0 0 0 1 0\n")
    with pytest.raises(DatasetError, match=r"00/calib.txt: P0/P1 do not form a rectified stereo pair: left.K: "
                                           r"fx = 1e\+12 px is outside 1.28..6400 px"):
        read_kitti(root, "00")


def _euroc(tmp_path, D0=D_EUROC, gt=None):
    K = K_EUROC * [[W / 752], [H / 480], [1]]
    c0 = EurocCamera(W, H, K, np.asarray(D0, float), np.eye(4))
    c1 = EurocCamera(W, H, K, D_EUROC, make_T(np.eye(3), [0.11, 0, 0]))
    return write_euroc(tmp_path / "e", c0, c1, _frames(), gt)


@pytest.mark.parametrize("k1, match", [
    (50.0, r"cam0/sensor.yaml line \d+: distortion_coefficients: rectified focal length fx' = \d+ px is [\d.]+x the "
           r"raw fx \d+ px \(sane 0.25x..4x"),
    (-50.0, r"cam0/sensor.yaml line \d+: distortion_coefficients: the distortion coefficients \[-50.0, .*\] fold "
            r"the image"),
])
def test_euroc_sensor_yaml_absurd_distortion_names_line(tmp_path, k1, match):
    root = _euroc(tmp_path, D0=[k1, 0, 0, 0])
    with pytest.raises(DatasetError, match=match):
        read_euroc(root)


def _bag_rewritten(tmp_path, seq, edit):
    """write_bag(seq), then a copy whose messages pass through ``edit(topic, k, msg)`` (k: index on the topic)."""
    good = write_bag(seq, tmp_path / "good")

    def passed(topic, k, m):
        edit(topic, k, m)
        return m
    return rewrite_bag(good, tmp_path / "edited", passed)


def _raw_seq(gt=None):
    K = K_EUROC * [[W / 752], [H / 480], [1]]
    calib = StereoCalibration.from_raw(W, H, K, D_EUROC, K, D_EUROC, make_T(np.eye(3), [-0.11, 0, 0]))
    fr = _frames()
    return in_memory_sequence("raw", calib, STAMPS, [f[1] for f in fr], [f[2] for f in fr], gt)


def test_bag_camera_info_with_k1_50_is_refused(tmp_path):
    def edit(topic, k, m):
        if topic == TOPIC_LEFT_INFO:
            m.d[0] = 50.0
    bag = _bag_rewritten(tmp_path, _raw_seq(), edit)
    with pytest.raises(DatasetError, match=r"/stereo/left/camera_info: camera_info is not a usable calibration: "
                                           r"left.D: undistorted focal length .* is [\d.]+x the raw fx"):
        read_bag_sequence(bag)


# --- a camera_info change inside a bag -----------------------------------------------------------
def test_bag_camera_info_change_ends_the_sequence_with_a_warning(tmp_path, caplog):
    def edit(topic, k, m):
        if topic == TOPIC_LEFT_INFO and k >= 3:
            m.k[0] += 0.5
    seq = _raw_seq(gt=Trajectory(STAMPS, _poses(len(STAMPS))))
    fx = float(seq.calib.left.K[0, 0])
    bag = _bag_rewritten(tmp_path, seq, edit)
    got = read_bag_sequence(bag)
    assert got.stamps_ns.tolist() == STAMPS[:3].tolist() and len(got.ground_truth) == 3
    note = (f"/stereo/left/camera_info changes at stamp {STAMPS[3]} ns (k[0]: {fx:.9g} -> {fx + 0.5:.9g}); a sequence "
            f"has one calibration, so the 2 frames from that stamp on are left out (the live node re-initialises "
            f"there with the new calibration); to evaluate them, cut the bag at {STAMPS[3]} ns")
    assert any(s.endswith(note) for s in got.skipped), got.skipped
    assert note in caplog.text
    assert len(list(got.frames())) == 3


def test_bag_camera_info_restamped_but_equal_is_no_change(tmp_path):
    seq = _raw_seq()
    got = read_bag_sequence(_bag_rewritten(tmp_path, seq, lambda topic, k, m: None))
    assert len(got) == len(STAMPS) and got.skipped == []


def test_bag_camera_info_change_at_the_first_frame_pair_leaves_nothing(tmp_path):
    def edit(topic, k, m):
        if topic == TOPIC_LEFT_INFO and k >= 1:
            m.d[1] += 0.01
    bag = _bag_rewritten(tmp_path, _raw_seq(), edit)
    got = read_bag_sequence(bag)
    assert len(got) == 1 and "(d[1]: " in got.skipped[-1]


# --- settings finite where infinity is meaningless ---------------------------------------------------
def _float_settings():
    return [(name, default) for name, default, _ in cfgmod.settings(cfgmod.OdometryConfig)
            if isinstance(default, float)]


def test_every_float_setting_refuses_inf_and_nan():
    assert len(_float_settings()) > 20
    for name, _default in _float_settings():
        for bad in (math.inf, -math.inf, math.nan):
            with pytest.raises(InputError, match=rf"^parameters: {name}: must be a finite number.*, got {bad}$"):
                cfgmod.params_to_config({name: bad})


def test_yaml_inf_is_refused_naming_file_and_field(tmp_path):
    p = tmp_path / "vo.yaml"
    p.write_text("fpc_vo:\n  ros__parameters:\n    pose:\n      ransac_reproj_px: .inf\n")
    with pytest.raises(InputError, match=r"vo.yaml: pose.ransac_reproj_px: must be a finite number > 0, got inf"):
        cfgmod.load_config(p)
    p.write_text("fpc_vo:\n  ros__parameters:\n    stereo:\n      max_depth_m: .nan\n")
    with pytest.raises(InputError, match=r"vo.yaml: stereo.max_depth_m: must be a finite number > 0, got nan"):
        cfgmod.load_config(p)


# --- ground truth that is no rigid motion -------------------------------------------------------------
def test_kitti_poses_scaled_rotation_is_refused(tmp_path):
    T = _poses(len(STAMPS))
    root = write_kitti(tmp_path / "k", "00", _rect(), _frames(), Trajectory(STAMPS, T))
    lines = (root / "poses/00.txt").read_text().splitlines()
    bad = T[2].copy()
    bad[:3, :3] *= 2
    lines[2] = " ".join(f"{v:.12e}" for v in bad[:3].ravel())
    (root / "poses/00.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=r"poses/00.txt line 3: rotation is not orthonormal: R\^T R differs from I "
                                           r"by 3 \(tolerance 0.001\) \(expected a 3x4 row-major rigid pose"):
        read_kitti(root, "00")


def test_euroc_groundtruth_quaternion_not_unit_is_refused(tmp_path):
    root = _euroc(tmp_path, gt=Trajectory(STAMPS, _poses(len(STAMPS))))
    p = root / "mav0/state_groundtruth_estimate0/data.csv"
    lines = p.read_text().splitlines()
    f = lines[2].split(",")
    f[4:8] = [repr(2 * float(x)) for x in f[4:8]]
    lines[2] = ",".join(f)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=r"data.csv line 3: quaternion \[.*\] is not unit: norm 2 \(tolerance "
                                           r"0.001\) \(expected q_RS w x y z of unit norm\)"):
        read_euroc(root)


def test_tum_and_kitti_files_for_evaluation_refuse_non_rotations(tmp_path):
    traj = Trajectory(STAMPS, _poses(len(STAMPS)))
    tum = M.write_tum(tmp_path / "a.tum", traj)
    lines = tum.read_text().splitlines()
    f = lines[-1].split()
    f[4:8] = [repr(2 * float(x)) for x in f[4:8]]
    tum.write_text("\n".join(lines[:-1] + [" ".join(f)]) + "\n")
    with pytest.raises(DatasetError, match=r"a.tum:\d+: quaternion \[.*\] is not unit: norm 2 \(tolerance 0.001\)"):
        M.read_tum(tum)
    kit = M.write_kitti_poses(tmp_path / "a.kitti", traj)
    lines = kit.read_text().splitlines()
    v = np.array(lines[0].split(), float).reshape(3, 4)
    v[:, :3] = np.diag([1.0, 1.0, -1.0])  # a reflection
    kit.write_text("\n".join([" ".join(str(float(x)) for x in v.ravel())] + lines[1:]) + "\n")
    with pytest.raises(DatasetError, match=r"a.kitti:1: rotation is a reflection \(det R = -1\)"):
        M.read_kitti_poses(kit)


def test_bag_groundtruth_quaternion_not_unit_is_refused(tmp_path):
    def edit(topic, k, m):
        if topic == "/ground_truth/pose" and k == 1:
            m.pose.orientation.w *= 2
            m.pose.orientation.x *= 2
            m.pose.orientation.y *= 2
            m.pose.orientation.z *= 2
    bag = _bag_rewritten(tmp_path, _raw_seq(gt=Trajectory(STAMPS, _poses(len(STAMPS)))), edit)
    with pytest.raises(DatasetError, match=rf"/ground_truth/pose at stamp {STAMPS[1]} ns: quaternion .* is not unit: "
                                           r"norm 2 \(tolerance 0.001\)"):
        read_bag_sequence(bag)


# --- stamps beyond int64: a clear error, no traceback ------------------------------------------------
@pytest.mark.parametrize("text, match", [
    ("1e30", r"times.txt line 3: time 1e30 s is beyond the int64 nanosecond range \(\+-9223372036 s, the year 2262\)"),
    ("1e10", r"times.txt line 3: time 1e10 s is beyond the int64 nanosecond range"),
    ("-1e10", r"times.txt line 3: time -1e10 s is beyond the int64 nanosecond range"),
])
def test_kitti_times_beyond_int64(tmp_path, text, match):
    root = write_kitti(tmp_path / "k", "00", _rect(), _frames())
    p = root / "sequences/00/times.txt"
    lines = p.read_text().splitlines()
    lines[2] = text
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=match):
        read_kitti(root, "00")


def test_euroc_overlong_stamp(tmp_path):
    root = _euroc(tmp_path)
    p = root / "mav0/cam0/data.csv"
    lines = p.read_text().splitlines()
    lines[2] = "99999999999999999999," + lines[2].split(",")[1]
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=r"cam0/data.csv line 3: 99999999999999999999 is outside the int64 range "
                                           r"\(expected a timestamp in ns; at most 9223372036854775807\)"):
        read_euroc(root)


# --- file names read from a dataset stay inside it ----------------------------------------------------
@pytest.mark.parametrize("name", ["/etc/hostname", "../../outside.png", "sub/../../x.png", "..\\x.png"])
def test_euroc_csv_file_name_leaving_the_dataset_is_refused(tmp_path, name):
    root = _euroc(tmp_path)
    (tmp_path / "outside.png").write_bytes((root / "mav0/cam0/data" / f"{STAMPS[0]}.png").read_bytes())
    p = root / "mav0/cam0/data.csv"
    lines = p.read_text().splitlines()
    lines[1] = f"{STAMPS[0]},{name}"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=rf"cam0/data.csv line 2: file name '{name.replace(chr(92), chr(92) * 2)}' "
                                           r"must be a relative path inside the camera's data/ folder"):
        read_euroc(root)


# --- a run with no tracked frame is a failure --------------------------------------------------------------
def _run(statuses):
    stamps = STAMPS[:len(statuses)]
    run = vo_eval.Run("offline", "classical", Trajectory(stamps, np.repeat(np.eye(4)[None], len(stamps), 0)),
                      len(STAMPS))
    run.status = {int(s): st for s, st in zip(stamps, statuses)}
    return run


def test_run_failure_rules():
    assert vo_eval.run_failure(_run(["INITIALIZING", "TRACKING", "LOST"])) is None
    assert vo_eval.run_failure(_run(["INITIALIZING", "LOST", "LOST", "LOST", "INITIALIZING"])) == (
        "no frame tracked: 5 of 5 frames processed, none TRACKING (2 INITIALIZING, 3 LOST)")
    assert vo_eval.run_failure(vo_eval.Run("live", "fpc_net", None, 36)) == "no pose produced (36 frames in the input)"


def test_report_of_a_run_without_tracking_is_written_and_fails(tmp_path):
    seq = _raw_seq(gt=Trajectory(STAMPS, _poses(len(STAMPS))))
    run = _run(["INITIALIZING"] + ["LOST"] * 4)
    with pytest.raises(FpcError, match=r"^classical offline: no frame tracked: 5 of 5 frames processed, none TRACKING "
                                       r"\(1 INITIALIZING, 4 LOST\) \(report: .*results.md\)$"):
        vo_eval.write_report(tmp_path / "out", "raw", seq, [run], [], plots=False)
    md = (tmp_path / "out/results.md").read_text()
    assert "**FAILED** classical offline: no frame tracked" in md
    assert (tmp_path / "out/results.json").is_file() and (tmp_path / "out/offline_classical.tum").is_file()


def test_fpc_eval_offline_exits_non_zero_when_nothing_tracks(tmp_path, capsys):
    """Left = right (zero disparity everywhere): no landmark, no tracked frame; the report is written."""
    from fpc_ros.tools import evaluate
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 256, (H, W), dtype=np.uint8) for _ in STAMPS]
    T = np.repeat(np.eye(4)[None], len(STAMPS), 0)
    T[:, 0, 3] = 0.1 * np.arange(len(STAMPS))
    seq = in_memory_sequence("flat", _rect(), STAMPS, imgs, imgs, Trajectory(STAMPS, T))
    bag = write_bag(seq, tmp_path / "flat")
    rc = evaluate.main(["offline", str(bag), "--out", str(tmp_path / "out"), "--frontend", "classical",
                        "--no-plots", "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2
    assert f"error: classical offline: no frame tracked: {len(STAMPS)} of {len(STAMPS)} frames processed, none " \
           f"TRACKING ({len(STAMPS)} LOST) (report: {tmp_path / 'out' / 'results.md'})" in err
    assert "**FAILED** classical offline" in (tmp_path / "out/results.md").read_text()


@pytest.mark.parametrize("K, match", [
    ([[1e-6, 0, 32], [0, 1e-6, 24], [0, 0, 1]], r"cam0/sensor.yaml line \d+: intrinsics: fx = 1e-06 px is outside "
                                                r"1.28..6400 px"),
    ([[1e12, 0, 32], [0, 1e12, 24], [0, 0, 1]], r"cam0/sensor.yaml line \d+: intrinsics: fx = 1e\+12 px"),
    ([[40, 0, 1e5], [0, 40, 24], [0, 0, 1]], r"cam0/sensor.yaml line \d+: intrinsics: principal point cx = "
                                             r"100000 px is outside -32..96 px"),
])
def test_euroc_sensor_yaml_absurd_intrinsics_name_the_line(tmp_path, K, match):
    c0 = EurocCamera(W, H, np.array(K, float), D_EUROC, np.eye(4))
    c1 = EurocCamera(W, H, K_EUROC * [[W / 752], [H / 480], [1]], D_EUROC, make_T(np.eye(3), [0.11, 0, 0]))
    root = write_euroc(tmp_path / "e", c0, c1, _frames())
    with pytest.raises(DatasetError, match=match):
        read_euroc(root)


def test_euroc_700_km_baseline(tmp_path):
    K = K_EUROC * [[W / 752], [H / 480], [1]]
    root = write_euroc(tmp_path / "e", EurocCamera(W, H, K, D_EUROC, np.eye(4)),
                       EurocCamera(W, H, K, D_EUROC, make_T(np.eye(3), [7e5, 0, 0])), _frames())
    with pytest.raises(DatasetError, match=r"cam1/sensor.yaml line \d+: T_BS \(cam0 in .*cam0/sensor.yaml\): right.P: "
                                           r"baseline .* = 700000 m is outside 0.001..10 m"):
        read_euroc(root)
