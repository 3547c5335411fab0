"""datasets/kitti.py: the frame numbered like the first one past times.txt is an extra image (no line for it),
and the writer refuses a camera whose K is not its P's left 3x3 even when D = 0 and R = I."""
import shutil

import numpy as np
import pytest
from stereo_helpers import H, W, random_frames, rectified_calib

from fpc_ros.core.calibration import CameraCalibration, StereoCalibration
from fpc_ros.datasets.kitti import read_kitti, write_kitti
from fpc_ros.errors import DatasetError

STAMPS = [0, 100_000_000, 200_000_000]


def test_an_image_numbered_as_the_line_after_the_last_is_an_extra(tmp_path):
    root = write_kitti(tmp_path / "k", "00", rectified_calib(), random_frames(STAMPS))
    s = root / "sequences" / "00"
    for cam in ("image_0", "image_1"):
        shutil.copy(s / cam / "000002.png", s / cam / "000003.png")  # times.txt has lines for 0..2 only
    seq = read_kitti(root, "00")
    assert len(seq) == 3
    assert len(seq.skipped) == 1 and "1 images have no line in times.txt" in seq.skipped[0]
    assert "(first 000003.png)" in seq.skipped[0]


def test_the_writer_refuses_a_camera_whose_K_is_not_Ps_left_block(tmp_path):
    good = rectified_calib()
    L = good.left
    P = L.P.copy()
    K = L.K.copy()
    K[0, 0] *= 1.1  # D = 0, R = I, but K != P[:, :3]: not the rectified camera
    left = CameraCalibration(W, H, K, np.zeros(5), "plumb_bob", np.eye(3), P, "left")
    calib = StereoCalibration(left, good.right)
    with pytest.raises(DatasetError, match="holds rectified images only"):
        write_kitti(tmp_path / "k", "00", calib, random_frames(STAMPS[:1]))
    assert not (tmp_path / "k").exists()


def test_a_times_line_with_two_values_is_named(tmp_path):
    from fpc_ros.datasets.kitti import read_kitti_times

    p = tmp_path / "times.txt"
    p.write_text("0.0\n0.1 0.2\n0.3\n")
    with pytest.raises(DatasetError, match=r"times.txt line 2: expected one time in seconds, got '0.1 0.2'"):
        read_kitti_times(p)


def test_a_label_given_twice_is_named(tmp_path):
    from fpc_ros.datasets.kitti import read_kitti_calib

    row = " ".join(["1"] * 12)
    p = tmp_path / "calib.txt"
    p.write_text(f"P0: {row}\nP1: {row}\nP0: {row}\n")
    with pytest.raises(DatasetError, match=r"calib.txt line 3: label 'P0:' appears twice"):
        read_kitti_calib(p)


def test_a_later_image_of_another_width_alone_is_named(tmp_path):
    from fpc_ros.datasets.base import write_png

    root = write_kitti(tmp_path / "k", "00", rectified_calib(), random_frames(STAMPS))
    bad = root / "sequences" / "00" / "image_1" / "000002.png"
    write_png(bad, np.zeros((H, W + 2), np.uint8))  # same height, 2 px wider
    seq = read_kitti(root, "00")
    with pytest.raises(DatasetError, match=rf"000002.png: image is {W + 2}x{H}, expected {W}x{H} like frame "
                                           "000000.png"):
        list(seq.frames())


def test_poses_must_be_rigid_and_one_per_times_line(tmp_path):
    from fpc_ros.core.geometry import Trajectory
    from stereo_helpers import random_poses

    gt = Trajectory(np.array(STAMPS), random_poses(3, seed=1))
    root = write_kitti(tmp_path / "k", "00", rectified_calib(), random_frames(STAMPS), gt)
    p = root / "poses" / "00.txt"
    lines = p.read_text().splitlines()
    p.write_text("\n".join(lines + [lines[0]]) + "\n")  # one pose more than times.txt has lines
    with pytest.raises(DatasetError, match=r"00.txt: 4 poses but .*times.txt has 3 lines"):
        read_kitti(root, "00")
    v = lines[1].split()
    v[0] = repr(2 * float(v[0]) + 0.5)  # R no longer a rotation
    p.write_text("\n".join([lines[0], " ".join(v), lines[2]]) + "\n")
    with pytest.raises(DatasetError, match=r"00.txt line 2: .*expected a 3x4 row-major rigid pose"):
        read_kitti(root, "00")
