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
