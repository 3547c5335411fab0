"""KITTI odometry reader and writer: round trips, the shared snippet of sequence 06, and bad input."""
import shutil

import numpy as np
import pytest
from stereo_helpers import H, W, random_frames, random_poses, rectified_calib

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.geometry import Trajectory, make_T
from fpc_ros.datasets.base import write_png
from fpc_ros.datasets.kitti import read_kitti, read_kitti_calib, read_kitti_times, write_kitti
from fpc_ros.errors import DatasetError

STAMPS = np.array([0, 103_641_600, 207_283_201, 310_924_800, 414_566_401, 518_208_000])


@pytest.fixture()
def kitti_root(tmp_path):
    frames = random_frames(STAMPS)
    gt = Trajectory(STAMPS, random_poses(len(STAMPS), seed=3))
    root = write_kitti(tmp_path / "kitti", "04", rectified_calib(), frames, gt)
    return root, frames, gt


def test_round_trip_calibration_poses_stamps_pixels(kitti_root):
    root, frames, gt = kitti_root
    seq = read_kitti(root, "04")
    calib = rectified_calib()
    assert len(seq) == len(frames) and seq.skipped == []
    assert np.array_equal(seq.stamps_ns, STAMPS)
    for got, want in ((seq.calib.left, calib.left), (seq.calib.right, calib.right)):
        assert (got.width, got.height) == (W, H)
        for f in ("K", "P", "R"):
            np.testing.assert_allclose(getattr(got, f), getattr(want, f), rtol=1e-12, atol=1e-9)
        assert not np.any(got.D) and got.distortion_model == "plumb_bob"
    assert abs(seq.calib.baseline_m - calib.baseline_m) < 1e-9
    assert seq.calib.is_rectified
    np.testing.assert_allclose(seq.ground_truth.T_world_cam, gt.T_world_cam, rtol=0, atol=1e-9)
    assert np.array_equal(seq.ground_truth.stamps_ns, STAMPS)
    got = list(seq.frames())
    for (s, l, r), (s2, l2, r2) in zip(got, frames):
        assert s == s2 and np.array_equal(l, l2) and np.array_equal(r, r2)
    assert [f[0] for f in seq.frames(start=2, count=3)] == STAMPS[2:5].tolist()


def test_layout_is_native(kitti_root):
    root, _, _ = kitti_root
    s = root / "sequences" / "04"
    assert sorted(p.name for p in (s / "image_0").iterdir()) == [f"{i:06d}.png" for i in range(len(STAMPS))]
    assert (s / "calib.txt").read_text().splitlines()[0].startswith("P0: 5.012345678901e+01 ")
    assert len((root / "poses" / "04.txt").read_text().splitlines()[0].split()) == 12
    assert not [p for p in root.parent.iterdir() if ".tmp-" in p.name]


def test_without_poses_ground_truth_is_none(tmp_path):
    root = write_kitti(tmp_path / "k", 11, rectified_calib(), random_frames(STAMPS[:3]))
    seq = read_kitti(root, "11")
    assert seq.ground_truth is None and len(seq) == 3


def test_pairs_with_stamps_ns_and_sequence_input(tmp_path):
    frames = random_frames(STAMPS[:3])
    root = write_kitti(tmp_path / "a", "00", rectified_calib(), [(l, r) for _, l, r in frames], stamps_ns=STAMPS[:3])
    seq = read_kitti(root, "00")
    again = write_kitti(tmp_path / "b", "00", seq.calib, seq)
    assert np.array_equal(read_kitti(again, "00").stamps_ns, STAMPS[:3])


def test_missing_images_are_one_summary_line(kitti_root):
    root, frames, gt = kitti_root
    (root / "sequences/04/image_1/000002.png").unlink()
    (root / "sequences/04/image_0/000004.png").unlink()
    (root / "sequences/04/image_0/000005.png").unlink()
    seq = read_kitti(root, "04")
    assert len(seq) == 3 and np.array_equal(seq.stamps_ns, STAMPS[[0, 1, 3]])
    assert len(seq.skipped) == 1 and "3 of 6 frames" in seq.skipped[0] and "(frames 2, 4-5)" in seq.skipped[0]
    np.testing.assert_allclose(seq.ground_truth.T_world_cam, gt.T_world_cam[[0, 1, 3]], atol=1e-9)
    assert np.array_equal(list(seq.frames())[2][1], frames[3][1])


def test_times_parse_to_exact_ns(tmp_path):
    p = tmp_path / "times.txt"
    p.write_text("0.000000e+00\n1.044989e-01\n2.077935e-01\n1403715273.262142976\n1403715273.2621429775\n")
    assert read_kitti_times(p).tolist() == [0, 104498900, 207793500, 1403715273262142976, 1403715273262142978]


def test_real_sequence_06(shared_data):
    seq = read_kitti(shared_data / "kitti", "06")
    assert len(seq) == 36 and seq.calib.image_size == (1226, 370)
    assert len(seq.skipped) == 1 and "1065 of 1101" in seq.skipped[0] and "36-1100" in seq.skipped[0]
    assert seq.stamps_ns[1] == 104_498_900
    assert abs(seq.calib.fx_px - 707.0912) < 1e-9 and abs(seq.calib.baseline_m - 379.8145 / 707.0912) < 1e-12
    assert len(seq.ground_truth) == 36
    np.testing.assert_allclose(seq.ground_truth.T_world_cam[1, :3, 3], [-1.401751e-02, -2.820321e-02, 1.198998e+00])
    s, left, right = next(seq.frames(35))
    assert left.shape == right.shape == (370, 1226) and left.dtype == np.uint8


def test_real_calib_labeled_and_unlabeled_agree(shared_data):
    d = shared_data / "kitti/sequences/06"
    assert not (d / "calib_unlabeled.txt").read_bytes().endswith(b"\n")
    a, b = read_kitti_calib(d / "calib.txt"), read_kitti_calib(d / "calib_unlabeled.txt")
    assert sorted(a) == sorted(b) == ["P0", "P1"]
    for k in a:
        assert np.array_equal(a[k], b[k])
    seq = read_kitti(shared_data / "kitti", "06", calib_name="calib_unlabeled.txt")
    assert np.array_equal(seq.calib.right.P, a["P1"])


def test_unlabeled_calib_with_tr(tmp_path):
    p = tmp_path / "calib.txt"
    rows = [" ".join(str(float(v)) for v in np.arange(12) + k) for k in range(5)]
    P0 = "700 0 600 0 0 700 180 0 0 0 1 0"
    P1 = "700 0 600 -378 0 700 180 0 0 0 1 0"
    p.write_text("\n".join([P0, P1] + rows[2:]))  # no final newline, P2 P3 Tr
    c = read_kitti_calib(p)
    assert sorted(c) == ["P0", "P1", "P2", "P3", "Tr"] and c["P1"][0, 3] == -378


# --- bad input ------------------------------------------------------------------------------------
def _expect(match, fn, *a, **k):
    with pytest.raises(DatasetError, match=match):
        fn(*a, **k)


def test_missing_sequence_folder(tmp_path):
    _expect(r"sequences/07: KITTI sequence folder not found", read_kitti, tmp_path, "07")


def test_missing_image_folder(kitti_root):
    root, _, _ = kitti_root
    shutil.rmtree(root / "sequences/04/image_1")
    _expect(r"image_1: image folder not found", read_kitti, root, "04")


def test_missing_times(kitti_root):
    root, _, _ = kitti_root
    (root / "sequences/04/times.txt").unlink()
    _expect(r"times.txt: file not found", read_kitti, root, "04")


@pytest.mark.parametrize("text, match", [
    ("P0: 1 2 3\nP1: 1 2 3 4 5 6 7 8 9 10 11 12\n", r"calib.txt line 1: expected 12 numbers for the 3x4 matrix 'P0', got 3"),
    ("P0: " + "1 " * 12 + "\nP1: 1 2 3 4 x 6 7 8 9 10 11 12\n", r"calib.txt line 2: 'x' is not a number \(expected the 3x4 matrix 'P1'\)"),
    ("P0: " + "1 " * 12 + "\n", r"calib.txt: no 'P1' line"),
    ("P0: " + "1 " * 12 + "\n" + "1 " * 12 + "\n", r"calib.txt line 2: expected a label such as 'P1:'"),
    ("1 " * 12 + "\n" + "1 " * 11, r"calib.txt line 2: expected 12 numbers for the 3x4 matrix 'P1', got 11"),
    # the sequence's images are 64x48: a plausible K with a negative baseline
    ("P0: 50 0 32 0 0 50 24 0 0 0 1 0\nP1: 50 0 32 27 0 50 24 0 0 0 1 0\n", r"calib.txt: P0/P1 do not form a rectified stereo pair: .*baseline"),
])
def test_malformed_calib(kitti_root, text, match):
    root, _, _ = kitti_root
    (root / "sequences/04/calib.txt").write_text(text)
    _expect(match, read_kitti, root, "04")


def test_non_increasing_times(kitti_root):
    root, _, _ = kitti_root
    (root / "sequences/04/times.txt").write_text("0.0\n0.1\n0.3\n0.3\n0.4\n0.5\n")
    _expect(r"times.txt line 4: timestamp 300000000 is not greater than the previous 300000000", read_kitti, root, "04")


def test_bad_times_value(kitti_root):
    root, _, _ = kitti_root
    (root / "sequences/04/times.txt").write_text("0.0\n0.1\nabc\n0.3\n0.4\n0.5\n")
    _expect(r"times.txt line 3: 'abc' is not a number \(expected a time in seconds\)", read_kitti, root, "04")


def test_pose_count_and_line(kitti_root):
    root, _, _ = kitti_root
    p = root / "poses/04.txt"
    lines = p.read_text().splitlines()
    p.write_text("\n".join(lines[:-1]) + "\n")
    _expect(r"04.txt: 5 poses but .*times.txt has 6 lines", read_kitti, root, "04")
    p.write_text("\n".join(lines[:2] + ["1 2 3"] + lines[3:]) + "\n")
    _expect(r"04.txt line 3: expected 12 numbers for a 3x4 row-major pose, got 3", read_kitti, root, "04")


def test_cameras_of_different_sizes(kitti_root):
    root, _, _ = kitti_root
    write_png(root / "sequences/04/image_1/000000.png", np.zeros((H, W + 2), np.uint8))
    _expect(r"image_1/000000.png: cameras of different sizes: image_1 is 66x48, image_0 is 64x48", read_kitti, root, "04")


def test_image_size_change_mid_sequence(kitti_root):
    root, _, _ = kitti_root
    write_png(root / "sequences/04/image_0/000003.png", np.zeros((H - 1, W), np.uint8))
    seq = read_kitti(root, "04")
    with pytest.raises(DatasetError, match=r"image_0/000003.png: image is 64x47, expected 64x48"):
        list(seq.frames())


def test_output_exists(kitti_root):
    root, frames, _ = kitti_root
    _expect(r"kitti: output path exists", write_kitti, root, "04", rectified_calib(), frames)
    write_kitti(root, "05", rectified_calib(), frames[:2], overwrite=True)
    assert read_kitti(root, "05").stamps_ns.tolist() == STAMPS[:2].tolist()
    assert not (root / "sequences/04").exists()


def test_failed_write_leaves_nothing(tmp_path):
    frames = random_frames(STAMPS[:4])
    frames[2] = (frames[2][0], frames[2][1], np.zeros((H, W + 1), np.uint8))
    _expect(r"frame 2: right image is \(48, 65\), expected \(48, 64\)", write_kitti, tmp_path / "out", "00",
            rectified_calib(), frames)
    assert list(tmp_path.iterdir()) == []


def test_writer_rejects_raw_and_bad_stamps(tmp_path):
    K = np.array([[50, 0, 32], [0, 50, 24], [0, 0, 1.0]])
    raw = StereoCalibration.from_raw(W, H, K, [-0.2, 0.05, 0, 0], K, [-0.2, 0.05, 0, 0],
                                     make_T(np.eye(3), [-0.1, 0, 0]))
    _expect(r"holds rectified images only", write_kitti, tmp_path / "r", "00", raw, random_frames(STAMPS[:2]))
    frames = random_frames([0, 5, 5])
    _expect(r"frame 2: stamp 5 ns is not greater than the previous 5 ns", write_kitti, tmp_path / "s", "00",
            rectified_calib(), frames)
    gt = Trajectory(STAMPS[:2], random_poses(2))
    _expect(r"needs one pose per frame", write_kitti, tmp_path / "g", "00", rectified_calib(),
            random_frames(STAMPS[:3]), gt)
    assert list(tmp_path.iterdir()) == []
