"""EuRoC reader and writer: the errors that name what is wrong (a skewed K refused by the writer, a YAML list, a
data.csv that is not text, an implausible focal length put on its sensor.yaml line), OpenCV-tagged sequences, the
camera rate read back."""
import dataclasses

import numpy as np
import pytest
from stereo_helpers import T0_NS, euroc_cameras, random_frames

from fpc_ros.datasets.euroc import load_opencv_yaml, read_euroc, read_euroc_camera, write_euroc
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
