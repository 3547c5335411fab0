"""EuRoC reader and writer: the errors that name what is wrong and where (a skewed K refused by the writer, a YAML
list, a data.csv or sensor.yaml that is not text, bad sensor.yaml values and an implausible focal length put on
their line, an unpaired row whose image is missing), OpenCV-tagged sequences, the camera rate read back, the log of
a sequence without ground truth, a single ground-truth row."""
import dataclasses

import numpy as np
import pytest
from stereo_helpers import T0_NS, euroc_cameras, random_frames

from fpc_ros.core.geometry import Trajectory, make_T, se3_inverse
from fpc_ros.datasets.euroc import (euroc_calibration, euroc_cameras_from_calib, load_opencv_yaml, read_euroc,
                                    read_euroc_camera, write_euroc)
from fpc_ros.errors import DatasetError

STAMPS = T0_NS + 50_000_000 * np.arange(3)


def _root(tmp_path, c0=None, c1=None):
    d0, d1 = euroc_cameras()
    return write_euroc(tmp_path / "V", c0 or d0, c1 or d1, random_frames(STAMPS, seed=1))


@pytest.mark.parametrize("entry", [(0, 1), (1, 0), (2, 0), (2, 1)])
def test_the_writer_refuses_a_K_with_more_than_fu_fv_cu_cv(tmp_path, entry):
    c0, c1 = euroc_cameras()
    K = c0.K.copy()
    K[entry] = 0.5
    with pytest.raises(DatasetError, match=r"cam0: EuRoC intrinsics hold fu fv cu cv only"):
        write_euroc(tmp_path / "V", dataclasses.replace(c0, K=K), c1, random_frames(STAMPS))
    assert not (tmp_path / "V").exists()


def test_tagged_sequences_are_read_as_lists(tmp_path):
    root = _root(tmp_path)
    p = root / "mav0/cam0/sensor.yaml"
    text = p.read_text()
    assert "intrinsics: [" in text and "resolution: [" in text
    p.write_text(text.replace("intrinsics: [", "intrinsics: !!opencv-seq [").replace("resolution: [", "resolution: !res ["))
    want = euroc_cameras()[0]
    cam = read_euroc_camera(p)
    np.testing.assert_array_equal(cam.K, want.K)
    assert (cam.width, cam.height) == (want.width, want.height)


def test_a_yaml_list_is_not_a_sensor_file(tmp_path):
    p = tmp_path / "sensor.yaml"
    p.write_text("%YAML:1.0\n- 1\n- 2\n")
    with pytest.raises(DatasetError, match=r"sensor.yaml: expected a YAML mapping of 'key: value' lines, got list$"):
        load_opencv_yaml(p)


def test_a_data_csv_that_is_not_text_is_named(tmp_path):
    root = _root(tmp_path)
    p = root / "mav0/cam1/data.csv"
    p.write_bytes(p.read_bytes() + b"\xff\xfe,x.png\n")
    with pytest.raises(DatasetError, match=r"cam1/data.csv line 5: byte 0xff at column 1 is not UTF-8 text \(expected "
                                           r"comma-separated values\)"):
        read_euroc(root)


def test_an_implausible_focal_length_is_put_on_its_line(tmp_path):
    c0, c1 = euroc_cameras()
    K = c1.K.copy()
    K[1, 1] = 3 * K[0, 0]  # fy / fx = 3: no real sensor
    root = _root(tmp_path, c1=dataclasses.replace(c1, K=K))
    line = next(n for n, t in enumerate((root / "mav0/cam1/sensor.yaml").read_text().splitlines(), 1)
                if t.startswith("intrinsics:"))
    with pytest.raises(DatasetError, match=rf"cam1/sensor.yaml line {line}: intrinsics: fy / fx = .* is outside"):
        read_euroc(root)


def test_the_camera_rate_is_read_back(tmp_path):
    c0, c1 = euroc_cameras()
    root = _root(tmp_path, dataclasses.replace(c0, rate_hz=30.0), dataclasses.replace(c1, rate_hz=12.5))
    assert read_euroc_camera(root / "mav0/cam0/sensor.yaml").rate_hz == 30.0
    assert read_euroc_camera(root / "mav0/cam1/sensor.yaml").rate_hz == 12.5
    p = root / "mav0/cam0/sensor.yaml"
    p.write_text(p.read_text().replace("rate_hz: 30", "rate_hz: fast"))
    with pytest.raises(DatasetError, match=r"sensor.yaml line \d+: rate_hz 'fast' is not a number"):
        read_euroc_camera(p)


def _line(path, key):
    return next(n for n, t in enumerate(path.read_text().splitlines(), 1) if t.startswith(f"{key}:"))


@pytest.mark.parametrize("key, new, text", [
    ("resolution", "resolution: [64.5, 48]", r"resolution \[64.5, 48.0\] must be positive integers"),
    ("resolution", "resolution: [64, 48.5]", r"resolution \[64.0, 48.5\] must be positive integers"),
    ("intrinsics", "intrinsics: [0.0, 50.0, 32.0, 24.0]", r"intrinsics fu = 0, fv = 50: focal lengths must be > 0"),
    ("camera_model", "camera_model: omni", r"camera_model 'omni', expected 'pinhole'"),
    ("resolution", "resolution: [64, 0]", r"resolution \[64.0, 0.0\] must be positive integers"),
    ("intrinsics", "intrinsics: [.nan, 50.0, 32.0, 24.0]", r"'intrinsics' holds NaN or inf \(\[fu, fv, cu, cv\]"),
    ("intrinsics", "intrinsics: 5",
     r"'intrinsics' is '5', expected a list of 4 numbers \(\[fu, fv, cu, cv\] in pixels\)$"),
])
def test_bad_sensor_yaml_values_are_put_on_their_line(tmp_path, key, new, text):
    p = _root(tmp_path) / "mav0/cam0/sensor.yaml"
    lines = p.read_text().splitlines()
    n = _line(p, key)
    lines[n - 1] = new
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match=rf"cam0/sensor.yaml line {n}: {text}"):
        read_euroc_camera(p)


def test_a_T_BS_that_is_not_rigid_is_put_on_its_line(tmp_path):
    c0, c1 = euroc_cameras()
    T = c0.T_body_cam.copy()
    T[:3, :3] *= 1.01
    p = _root(tmp_path, c0=dataclasses.replace(c0, T_body_cam=T)) / "mav0/cam0/sensor.yaml"
    with pytest.raises(DatasetError, match=rf"cam0/sensor.yaml line {_line(p, 'T_BS')}: T_BS is not a rigid transform"):
        read_euroc_camera(p)


def test_a_sensor_yaml_that_is_not_text_is_named(tmp_path):
    p = tmp_path / "sensor.yaml"
    p.write_bytes(b"%YAML:1.0\nrate_hz: \xff\n")
    with pytest.raises(DatasetError, match=r"sensor.yaml line 2: byte 0xff .* \(expected an OpenCV YAML file\)"):
        load_opencv_yaml(p)


def test_an_unpaired_row_whose_image_is_missing_says_so(tmp_path):
    root = _root(tmp_path)
    s = STAMPS.copy()
    s[1] += 10_000  # cam1's second row is 10 us off: both rows unpaired
    (root / f"mav0/cam1/data/{STAMPS[1]}.png").rename(root / f"mav0/cam1/data/{s[1]}.png")
    (root / "mav0/cam1/data.csv").write_text("#timestamp [ns],filename\n" + "".join(f"{v},{v}.png\n" for v in s))
    (root / f"mav0/cam0/data/{STAMPS[1]}.png").unlink()
    seq = read_euroc(root)
    text = "\n".join(seq.skipped)
    assert f"cam0/data.csv line 3: stamp {STAMPS[1]} has no cam1 row within 1000 ns; frame skipped (its image is " \
           "missing too)" in text
    assert f"cam1/data.csv line 3: stamp {s[1]} has no cam0 row within 1000 ns; frame skipped\n" in text + "\n"


def test_no_ground_truth_is_logged(tmp_path, caplog):
    root = _root(tmp_path)
    with caplog.at_level("INFO", logger="fpc_ros"):
        seq = read_euroc(root)
    assert seq.ground_truth is None
    assert "no ground truth (state_groundtruth_estimate0/data.csv absent)" in caplog.text


def test_a_single_ground_truth_row(tmp_path):
    c0, c1 = euroc_cameras()
    T = make_T(np.eye(3), [1.0, 2.0, 3.0])
    root = write_euroc(tmp_path / "V", c0, c1, random_frames(STAMPS[:1]), Trajectory(STAMPS[:1], T[None]))
    row = (root / "mav0/state_groundtruth_estimate0/data.csv").read_text().splitlines()[1].split(",")
    assert int(row[0]) == STAMPS[0] and [float(v) for v in row[1:8]] == [1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0]
    assert [float(v) for v in row[8:]] == [0.0] * 9  # no velocity from one pose
    np.testing.assert_allclose(read_euroc(root).ground_truth.T_world_cam[0], T @ c0.T_body_cam, atol=1e-12)


def test_more_camera_and_yaml_errors(tmp_path):
    c0, c1 = euroc_cameras()
    with pytest.raises(DatasetError, match=r"^cam1: EuRoC radial-tangential distortion takes 4 coefficients, got 5$"):
        write_euroc(tmp_path / "V", c0, dataclasses.replace(c1, D=np.zeros(5)), random_frames(STAMPS))
    p = tmp_path / "bad.yaml"
    p.write_text("%YAML:1.0\na: [1, 2\nb: 3\n")
    with pytest.raises(DatasetError, match=r"bad.yaml line 3: not valid YAML \(expected ',' or '\]', but got ':'\); "
                                           r"expected 'key: value' lines$"):
        load_opencv_yaml(p)


def test_a_one_row_high_camera_is_a_valid_resolution(tmp_path):
    p = _root(tmp_path) / "mav0/cam0/sensor.yaml"
    p.write_text(p.read_text().replace("resolution: [64, 48]", "resolution: [64, 1]"))
    assert (read_euroc_camera(p).width, read_euroc_camera(p).height) == (64, 1)


def test_the_mav0_folder_itself_can_be_given(tmp_path):
    root = _root(tmp_path)
    assert read_euroc(root / "mav0").stamps_ns.tolist() == read_euroc(root).stamps_ns.tolist()


def test_missing_images_are_counted_in_the_warning(tmp_path, caplog):
    root = _root(tmp_path)
    (root / f"mav0/cam0/data/{STAMPS[1]}.png").unlink()
    with caplog.at_level("WARNING", logger="fpc_ros"):
        read_euroc(root)
    assert f"{root / 'mav0'}: skipped rows: 1 cam0 rows with missing images (of 3), 0 cam1 (of 3), 0 unpaired stamps; 2 stereo " \
           "frames remain" in caplog.text


def test_ground_truth_rows_of_eight_fields_and_a_bad_stamp(tmp_path):
    root = _root(tmp_path)
    d = root / "mav0/state_groundtruth_estimate0"
    d.mkdir()
    rows = [f"{s},{k}.0,0.0,0.0,1.0,0.0,0.0,0.0" for k, s in enumerate(STAMPS)]  # the short #time(ns),px.. form
    (d / "data.csv").write_text("#time(ns),px,py,pz,qw,qx,qy,qz\n" + "\n".join(rows) + "\n")
    gt = read_euroc(root).ground_truth
    c0 = euroc_cameras()[0]
    np.testing.assert_allclose(gt.T_world_cam[2], make_T(np.eye(3), [2.0, 0, 0]) @ c0.T_body_cam, atol=1e-12)
    (d / "data.csv").write_text("#time(ns),px,py,pz,qw,qx,qy,qz\nsoon,0,0,0,1,0,0,0\n")
    with pytest.raises(DatasetError, match=r"data.csv line 2: 'soon' is not an integer \(expected a timestamp in "
                                           r"ns\)"):
        read_euroc(root)


def test_ground_truth_velocities_are_exact_differences(tmp_path):
    """A body moving at (2, -1, 0.5) m/s: every written velocity is that, to rounding (stamps near 1.4e18 ns)."""
    c0, c1 = euroc_cameras()
    s = STAMPS[0] + np.array([0, 5_000_000, 10_000_000, 20_000_000, 30_000_000])
    t = (s - s[0]) * 1e-9
    T = np.repeat(np.eye(4)[None], len(s), axis=0)
    T[:, :3, 3] = np.outer(t, [2.0, -1.0, 0.5])
    root = write_euroc(tmp_path / "V", c0, c1, random_frames(s[:1]), Trajectory(s, T))
    rows = (root / "mav0/state_groundtruth_estimate0/data.csv").read_text().splitlines()[1:]
    v = np.array([[float(x) for x in r.split(",")[8:11]] for r in rows])
    np.testing.assert_allclose(v, np.tile([2.0, -1.0, 0.5], (len(s), 1)), rtol=1e-9)


def test_an_implausible_baseline_is_put_on_cam1s_T_BS(tmp_path):
    c0, c1 = euroc_cameras()
    T1 = c0.T_body_cam @ make_T(np.eye(3), [100.0, 0.0, 0.0])  # cam1 100 m to the right of cam0
    root = _root(tmp_path, c1=dataclasses.replace(c1, T_body_cam=T1))
    p = root / "mav0/cam1/sensor.yaml"
    with pytest.raises(DatasetError, match=rf"cam1/sensor.yaml line {_line(p, 'T_BS')}: T_BS \(cam0 in .*cam0/sensor"
                                           r".yaml\): right.P: baseline -P\[0,3\]/P\[0,0\] = 100 m is outside"):
        read_euroc(root)


def test_sequence_name_rates_from_calibration_and_the_T_BS_size(tmp_path):
    root = _root(tmp_path)
    assert read_euroc(root).name == "euroc_V" and read_euroc(root / "mav0").name == "euroc_V"
    c0, c1 = euroc_cameras()
    a, b = euroc_cameras_from_calib(euroc_calibration(c0, c1), c0.T_body_cam,
                                    se3_inverse(c1.T_body_cam) @ c0.T_body_cam, rate_hz=30.0)
    assert (a.rate_hz, b.rate_hz) == (30.0, 30.0)
    p = root / "mav0/cam0/sensor.yaml"
    p.write_text(p.read_text().replace("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 1.0]"))
    with pytest.raises(DatasetError, match=r"'T_BS' holds 15 values, expected 16 \(the 4x4 row-major body-from-sensor "
                                           r"transform\)"):
        read_euroc_camera(p)


def test_a_sensor_yaml_without_camera_model_is_a_pinhole(tmp_path):
    p = _root(tmp_path) / "mav0/cam0/sensor.yaml"
    want = read_euroc_camera(p)
    p.write_text("".join(t for t in p.read_text().splitlines(True) if not t.startswith("camera_model:")))
    cam = read_euroc_camera(p)
    np.testing.assert_array_equal(cam.K, want.K)
    np.testing.assert_array_equal(cam.D, want.D)


def test_cameras_from_a_calibration_default_to_20_hz(tmp_path):
    c0, c1 = euroc_cameras()
    a, b = euroc_cameras_from_calib(euroc_calibration(c0, c1), c0.T_body_cam, se3_inverse(c1.T_body_cam) @ c0.T_body_cam)
    assert (a.rate_hz, b.rate_hz) == (20.0, 20.0)


def test_a_camera_folder_without_its_image_folder_is_named(tmp_path):
    root = _root(tmp_path)
    import shutil
    shutil.rmtree(root / "mav0/cam1/data")
    with pytest.raises(DatasetError, match=r"mav0/cam1/data: image folder not found$"):
        read_euroc(root)


def test_a_missing_image_names_the_row_the_file_and_the_frame_stamp(tmp_path):
    root = _root(tmp_path)
    (root / f"mav0/cam1/data/{STAMPS[2]}.png").unlink()
    seq = read_euroc(root)
    assert list(seq.stamps_ns) == list(STAMPS[:2])
    assert seq.skipped == [f"{root / 'mav0/cam1/data.csv'} line 4: image {STAMPS[2]}.png is missing; frame "
                           f"{STAMPS[2]} skipped"]


def test_cam0_rows_after_the_last_cam1_row_are_unpaired(tmp_path):
    root = _root(tmp_path)
    (root / "mav0/cam1/data.csv").write_text("#timestamp [ns],filename\n"
                                              + "".join(f"{v},{v}.png\n" for v in STAMPS[:1]))
    seq = read_euroc(root)
    assert list(seq.stamps_ns) == [STAMPS[0]]
    assert seq.skipped == [f"{root / 'mav0/cam0/data.csv'} line {k + 2}: stamp {STAMPS[k]} has no cam1 row within "
                           "1000 ns; frame skipped" for k in (1, 2)]


def test_the_writer_replaces_its_own_output_with_overwrite(tmp_path):
    d0, d1 = euroc_cameras()
    root = _root(tmp_path)
    write_euroc(tmp_path / "V", d0, d1, random_frames(STAMPS[:2], seed=2), overwrite=True)
    assert list(read_euroc(root).stamps_ns) == list(STAMPS[:2])


def test_a_sensor_yaml_without_distortion_model_is_radial_tangential(tmp_path):
    p = _root(tmp_path) / "mav0/cam1/sensor.yaml"
    want = read_euroc_camera(p)
    p.write_text("".join(t for t in p.read_text().splitlines(True) if not t.startswith("distortion_model:")))
    np.testing.assert_array_equal(read_euroc_camera(p).D, want.D)


def test_a_matrix_without_data_is_put_on_its_line(tmp_path):
    p = _root(tmp_path) / "mav0/cam0/sensor.yaml"
    text = p.read_text()
    start = text.index("  data: [", text.index("T_BS:"))
    p.write_text(text[:start] + text[text.index("]", start) + 2:])
    with pytest.raises(DatasetError, match=rf"cam0/sensor.yaml line {_line(p, 'T_BS')}: 'T_BS' has no 'data:' list "
                                           r"\(expected the 4x4 row-major body-from-sensor transform\)$"):
        read_euroc_camera(p)


def test_cam1_at_cam0s_position_is_put_on_cam1s_T_BS(tmp_path):
    c0, c1 = euroc_cameras()
    root = _root(tmp_path, c1=dataclasses.replace(c1, T_body_cam=c0.T_body_cam.copy()))
    p = root / "mav0/cam1/sensor.yaml"
    with pytest.raises(DatasetError, match=rf"cam1/sensor.yaml line {_line(p, 'T_BS')}: T_BS puts cam1 at cam0's "
                                           r"position \(baseline [0-9.e-]+ m, cam0 in .*cam0/sensor.yaml\); a stereo pair needs "
                                           "two positions$"):
        read_euroc(root)


def test_a_sensor_yaml_without_rate_hz_is_20_hz(tmp_path):
    p = _root(tmp_path) / "mav0/cam0/sensor.yaml"
    p.write_text("".join(t for t in p.read_text().splitlines(True) if not t.startswith("rate_hz:")))
    assert read_euroc_camera(p).rate_hz == 20.0


def test_a_ground_truth_file_without_rows_is_named(tmp_path):
    p = tmp_path / "data.csv"
    p.write_text("#timestamp, p_RS_R_x [m]\n\n")
    from fpc_ros.datasets.euroc import read_groundtruth_csv
    with pytest.raises(DatasetError, match=r"data.csv: no ground-truth rows$"):
        read_groundtruth_csv(p)


@pytest.mark.parametrize("name", ["/abs/x.png", "../x.png", "a\\b.png"])
def test_an_image_name_outside_the_data_folder_is_put_on_its_line(tmp_path, name):
    p = tmp_path / "data.csv"
    p.write_text(f"#timestamp [ns],filename\n10,10.png\n20,{name}\n")
    from fpc_ros.datasets.euroc import read_image_csv
    with pytest.raises(DatasetError) as ei:
        read_image_csv(p)
    assert str(ei.value) == (f"{p} line 3: file name '{name}' must be a relative path inside the camera's data/ folder "
                             "(no leading '/', no '..', no '\\')")


def test_cameras_from_integer_poses_hold_float_poses():
    c0, c1 = euroc_cameras()
    a, b = euroc_cameras_from_calib(euroc_calibration(c0, c1), np.eye(4, dtype=int), np.eye(4, dtype=int))
    assert a.T_body_cam.dtype == b.T_body_cam.dtype == np.float64
    np.testing.assert_array_equal(a.T_body_cam, np.eye(4))


def test_a_folder_holding_cam0_but_not_named_mav0_is_not_an_euroc_folder(tmp_path):
    import shutil
    root = _root(tmp_path)
    shutil.copytree(root / "mav0", tmp_path / "flat")
    with pytest.raises(DatasetError, match=r"flat/mav0: EuRoC folder not found \(expected ROOT/mav0/ with cam0/, "
                                           r"cam1/\)$"):
        read_euroc(tmp_path / "flat")


def test_cameras_from_a_five_coefficient_calibration_keep_k1_k2_p1_p2(tmp_path):
    from fpc_ros.core.calibration import StereoCalibration
    c0, c1 = euroc_cameras()
    T_rl = se3_inverse(c1.T_body_cam) @ c0.T_body_cam
    calib = StereoCalibration.from_raw(c0.width, c0.height, c0.K, list(c0.D) + [0.0], c1.K, list(c1.D) + [0.0], T_rl)
    assert calib.right.D.shape == (5,)
    a, b = euroc_cameras_from_calib(calib, c0.T_body_cam, T_rl)
    np.testing.assert_array_equal(a.D, c0.D)
    np.testing.assert_array_equal(b.D, c1.D)
    write_euroc(tmp_path / "V", a, b, random_frames(STAMPS[:1]))  # EuRoC's 4 coefficients: the writer takes them
