"""datasets/euroc.py: ground truth given for a sensor S (state_groundtruth_estimate0/sensor.yaml T_BS not the
identity) is turned into the body pose T_world_body = T_world_S inv(T_BS), then into the left camera's."""
import numpy as np
import pytest
from stereo_helpers import T0_NS, euroc_cameras, random_frames, random_poses

from fpc_ros.core.geometry import R_from_quat, Trajectory, make_T
from fpc_ros.datasets.euroc import read_euroc, write_euroc
from fpc_ros.errors import DatasetError

STAMPS = T0_NS + 50_000_000 * np.arange(4)


def test_ground_truth_of_a_sensor_off_the_body_is_moved_to_the_body(tmp_path):
    c0, c1 = euroc_cameras()
    T_world_body = random_poses(len(STAMPS), seed=4)
    T_B_S = make_T(R_from_quat([0.9, 0.2, -0.3, 0.25]), [0.3, -0.12, 0.07])  # R != R^T, off the body
    gt_sensor = Trajectory(STAMPS, T_world_body @ T_B_S)  # what the ground-truth rows hold: T_world_S
    root = write_euroc(tmp_path / "V", c0, c1, random_frames(STAMPS), gt_sensor)
    yaml = root / "mav0" / "state_groundtruth_estimate0" / "sensor.yaml"
    data = ", ".join(repr(float(v)) for v in T_B_S.ravel())
    text = yaml.read_text()
    start = text.index("data: [")
    yaml.write_text(text[:start] + f"data: [{data}]\n")
    seq = read_euroc(root)
    np.testing.assert_allclose(seq.ground_truth.T_world_cam, T_world_body @ c0.T_body_cam, atol=1e-9)


def test_a_T_BS_whose_last_row_is_not_0_0_0_1_is_refused(tmp_path):
    c0, c1 = euroc_cameras()
    root = write_euroc(tmp_path / "V", c0, c1, random_frames(STAMPS[:2]))
    yaml = root / "mav0" / "cam0" / "sensor.yaml"
    text = yaml.read_text()
    assert text.count("0.0, 0.0, 0.0, 1.0]") == 1
    yaml.write_text(text.replace("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 0.0, 2.0]"))
    with pytest.raises(DatasetError, match=r"sensor.yaml line \d+: T_BS is not a rigid transform"):
        read_euroc(root)


def test_the_writer_refuses_a_repeated_stamp(tmp_path):
    c0, c1 = euroc_cameras()
    frames = random_frames([STAMPS[0], STAMPS[1], STAMPS[1]])
    with pytest.raises(DatasetError, match=rf"frame 2: stamp {STAMPS[1]} ns is not greater than the previous"):
        write_euroc(tmp_path / "V", c0, c1, frames)
    assert not (tmp_path / "V").exists()


@pytest.mark.parametrize("fu, fv", [(45.0, 0.0), (0.0, 45.0), (45.0, -3.0)])
def test_each_focal_length_must_be_positive(tmp_path, fu, fv):
    from fpc_ros.datasets.euroc import read_euroc_camera

    c0, c1 = euroc_cameras()
    root = write_euroc(tmp_path / "V", c0, c1, random_frames(STAMPS[:1]))
    yaml = root / "mav0" / "cam1" / "sensor.yaml"
    lines = yaml.read_text().splitlines()
    k = next(i for i, t in enumerate(lines) if t.startswith("intrinsics:"))
    cu, cv = c1.K[0, 2], c1.K[1, 2]
    lines[k] = f"intrinsics: [{fu}, {fv}, {cu}, {cv}]"
    yaml.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=rf"sensor.yaml line {k + 1}: intrinsics fu = {fu:g}, fv = {fv:g}: "
                                           "focal lengths must be > 0 px"):
        read_euroc_camera(yaml)


def test_a_ground_truth_row_of_seven_fields_is_refused(tmp_path):
    c0, c1 = euroc_cameras()
    root = write_euroc(tmp_path / "V", c0, c1, random_frames(STAMPS), Trajectory(STAMPS, random_poses(4, seed=1)))
    p = root / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    lines = p.read_text().splitlines()
    lines[2] = ",".join(lines[2].split(",")[:7])  # the stamp, p x y z, q w x y: q z missing
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=r"data.csv line 3: expected at least 8 fields .* got 7"):
        read_euroc(root)


def test_the_right_cameras_first_image_is_checked_against_the_resolution(tmp_path):
    from fpc_ros.datasets.base import write_png

    c0, c1 = euroc_cameras()
    root = write_euroc(tmp_path / "V", c0, c1, random_frames(STAMPS))
    write_png(root / "mav0" / "cam1" / "data" / f"{STAMPS[0]}.png", np.zeros((10, 12), np.uint8))
    with pytest.raises(DatasetError, match=rf"cam1/data/{STAMPS[0]}.png: image is 12x10, sensor.yaml resolution "
                                           rf"says {c0.width}x{c0.height}"):
        read_euroc(root)


def test_rows_exactly_the_pairing_tolerance_apart_are_a_pair(tmp_path):
    c0, c1 = euroc_cameras()
    root = write_euroc(tmp_path / "V", c0, c1, random_frames(STAMPS))
    csv = root / "mav0" / "cam1" / "data.csv"
    csv.write_text("#timestamp [ns],filename\n" + "".join(f"{s + 700},{s}.png\n" for s in STAMPS))
    assert len(read_euroc(root, pair_tol_ns=700)) == 4
    with pytest.raises(DatasetError, match="no cam0/cam1 row pair"):
        read_euroc(root, pair_tol_ns=699)


def test_a_frame_exactly_the_gt_tolerance_past_the_last_row_gets_its_pose(tmp_path):
    c0, c1 = euroc_cameras()
    gt = Trajectory(STAMPS[:3], random_poses(3, seed=6))
    root = write_euroc(tmp_path / "V", c0, c1, random_frames(STAMPS), gt)
    step = int(STAMPS[3] - STAMPS[2])
    seq = read_euroc(root, gt_tol_ns=step)
    assert seq.ground_truth.stamps_ns.tolist() == STAMPS.tolist()
    np.testing.assert_allclose(seq.ground_truth.T_world_cam[3], gt.T_world_cam[2] @ c0.T_body_cam, atol=1e-9)
    assert read_euroc(root, gt_tol_ns=step - 1).ground_truth.stamps_ns.tolist() == STAMPS[:3].tolist()
