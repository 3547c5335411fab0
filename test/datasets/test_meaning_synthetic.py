"""datasets/synthetic.py on a tiny drone rig whose image is not the preset's shape: the intrinsics scale x by the
width and y by the height, the right camera sits where the body's T_BS1 puts it, and the rectified view's ground
truth is the rectified left camera (x_rect = R1 x_cam0)."""
import numpy as np
import pytest

from fpc_ros.core.geometry import se3_inverse
from fpc_ros.datasets.synthetic import EUROC_K0, EUROC_T_BS0, EUROC_T_BS1, SyntheticConfig, rectified_view, \
    render_sequence

W, H = 48, 20  # x scale 48 / 752, y scale 20 / 480: not the preset's aspect


@pytest.fixture(scope="module")
def seq():
    return render_sequence(SyntheticConfig(kind="drone", n_frames=3, width=W, height=H, texture_size=64,
                                           supersample=1, blur_sigma_px=0.0))


def test_intrinsics_scale_with_the_width_and_the_height(seq):
    fx, fy, cx, cy = EUROC_K0
    sx, sy = W / 752, H / 480
    K = seq.calib.left.K
    np.testing.assert_allclose(K, [[fx * sx, 0, (cx + 0.5) * sx - 0.5], [0, fy * sy, (cy + 0.5) * sy - 0.5], [0, 0, 1]])
    assert seq.calib.image_size == (W, H)


def test_the_right_camera_is_where_the_body_puts_it(seq):
    f = seq.render(2)
    T_world_body = f.T_world_left @ se3_inverse(EUROC_T_BS0)
    np.testing.assert_allclose(f.T_world_right, T_world_body @ EUROC_T_BS1, atol=1e-12)
    np.testing.assert_allclose(f.T_world_left, seq.ground_truth.T_world_cam[2], atol=1e-12)
    assert f.stamp_ns == seq.stamps_ns[2] and seq.stamps_ns[2] - seq.stamps_ns[1] == 50_000_000


def test_the_rectified_views_ground_truth_is_the_rectified_left_camera(seq):
    calib, gt, _ = rectified_view(seq)
    R1 = seq.calib.left.R
    assert not np.allclose(R1, R1.T)
    X = np.array([1.3, -0.4, 2.2, 1.0])  # a world point
    for k in range(len(seq)):
        p_cam0 = (se3_inverse(seq.ground_truth.T_world_cam[k]) @ X)[:3]
        p_rect = (se3_inverse(gt.T_world_cam[k]) @ X)[:3]
        np.testing.assert_allclose(p_rect, R1 @ p_cam0, atol=1e-12)
    assert calib.is_rectified and calib.baseline_m == pytest.approx(seq.calib.baseline_m)


def test_frames_outside_the_sequence_are_refused(seq):
    from fpc_ros.errors import InputError

    for i in (-1, len(seq)):
        with pytest.raises(InputError, match=rf"frame {i} is outside 0..{len(seq) - 1}"):
            seq.render(i)
    assert seq.render(len(seq) - 1).stamp_ns == seq.stamps_ns[-1]


def test_the_euroc_layout_holds_body_ground_truth_at_its_rate(seq, tmp_path):
    from fpc_ros.datasets.euroc import read_euroc, read_euroc_camera, read_groundtruth_csv
    from fpc_ros.datasets.synthetic import write_sequence

    out = write_sequence(seq, tmp_path / "e", layout="euroc")
    gt = read_groundtruth_csv(out / "mav0" / "state_groundtruth_estimate0" / "data.csv")
    assert np.all(np.diff(gt.stamps_ns) == 5_000_000)  # 200 Hz
    assert gt.stamps_ns[0] == seq.stamps_ns[0] and gt.stamps_ns[-1] == seq.stamps_ns[-1] and len(gt) == 21
    np.testing.assert_allclose(read_euroc_camera(out / "mav0" / "cam1" / "sensor.yaml").T_body_cam, EUROC_T_BS1)
    back = read_euroc(out)
    np.testing.assert_allclose(back.ground_truth.T_world_cam, seq.ground_truth.T_world_cam, atol=1e-9)
