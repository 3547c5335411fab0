"""datasets/bag.py: a mono8 image whose rows are padded (step > width) is read row by row, a step shorter than
the width is refused, and a W x H image keeps its orientation through image_msg and back."""
import numpy as np
import pytest

from fpc_ros.datasets.bag import _T, image_from_msg, image_msg
from fpc_ros.errors import DatasetError


def _padded(img, pad):
    h, w = img.shape
    rows = np.zeros((h, w + pad), np.uint8)
    rows[:, :w] = img
    rows[:, w:] = 255  # padding bytes that must not show up in the image
    return _T["sensor_msgs/msg/Image"](header=image_msg(7, "cam", img).header, height=h, width=w, encoding="mono8",
                                       is_bigendian=0, step=w + pad, data=rows.reshape(-1))


def test_padded_rows_are_read_by_the_step():
    img = np.random.default_rng(1).integers(0, 200, (5, 7), dtype=np.uint8)
    np.testing.assert_array_equal(image_from_msg(_padded(img, 3), "/left"), img)
    np.testing.assert_array_equal(image_from_msg(image_msg(7, "cam", img), "/left"), img)
    m = image_msg(7, "cam", img)
    assert (m.height, m.width, m.step) == (5, 7, 7)


def test_a_step_shorter_than_the_width_is_refused():
    img = np.zeros((4, 6), np.uint8)
    m = _T["sensor_msgs/msg/Image"](header=image_msg(7, "cam", img).header, height=4, width=6, encoding="mono8",
                                    is_bigendian=0, step=5, data=np.zeros(40, np.uint8))  # enough bytes for 4 x 6
    with pytest.raises(DatasetError, match="step >= width 6"):
        image_from_msg(m, "/left")


def test_a_gap_of_exactly_the_jump_factor_is_not_a_jump_and_one_beyond_it_is():
    from fpc_ros.datasets.bag import stamp_notes

    notes, back = stamp_notes(np.array([0, 100, 200, 300, 800]), "left", jump_factor=5.0)
    assert notes == [] and back == ""
    notes, _ = stamp_notes(np.array([0, 100, 200, 300, 801]), "left", jump_factor=5.0)
    assert len(notes) == 1 and "1 time jump(s) over 5x the median frame interval" in notes[0]
    assert "(first 300 -> 801 ns" in notes[0]


@pytest.mark.parametrize("stamp", [-1, -1_000_000_001])
def test_a_negative_stamp_is_refused(stamp):
    with pytest.raises(DatasetError, match=f"stamp {stamp} ns is negative"):
        image_msg(stamp, "cam", np.zeros((2, 3), np.uint8))
    assert image_msg(0, "cam", np.zeros((2, 3), np.uint8)).header.stamp.sec == 0


def test_a_step_back_of_one_nanosecond_is_a_step_back():
    from fpc_ros.datasets.bag import stamp_notes

    _, back = stamp_notes(np.array([10, 20, 19, 30, 29]), "right")
    assert back == "right: header stamps go back 2 time(s) (first at message 2: 19 ns after 20 ns)"


def test_the_jpeg_quality_is_the_one_asked_for():
    import cv2

    from fpc_ros.datasets.bag import compressed_image_msg

    img = np.random.default_rng(2).integers(0, 256, (32, 40), dtype=np.uint8)
    for q in (10, 60):
        m = compressed_image_msg(5, "cam", img, "jpeg", jpeg_quality=q)
        ok, want = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, q])
        assert ok and np.array_equal(np.asarray(m.data), want.reshape(-1))
    assert m.format == "mono8; jpeg compressed mono8"


def test_a_change_of_roi_do_rectify_alone_is_a_change():
    import copy

    from fpc_ros.core.calibration import StereoCalibration
    from fpc_ros.datasets.bag import camera_info_change, camera_info_msg

    a = camera_info_msg(0, "cam", StereoCalibration.rectified(64, 48, 50, 52, 31, 23, 0.1).left)
    b = copy.deepcopy(a)
    b.roi.do_rectify = True
    assert camera_info_change(a, b) == "roi: (0, 0, 0, 0, False) -> (0, 0, 0, 0, True)"
    assert camera_info_change(a, copy.deepcopy(a)) == ""


def test_unpaired_images_are_counted_and_the_first_one_named(tmp_path):
    from stereo_helpers import rewrite_bag

    from fpc_ros.core.calibration import StereoCalibration
    from fpc_ros.datasets.bag import TOPIC_LEFT, TOPIC_RIGHT, read_bag_sequence, write_bag
    from fpc_ros.datasets.base import in_memory_sequence

    stamps = 1_000_000_000 + 50_000_000 * np.arange(6)
    cal = StereoCalibration.rectified(32, 24, 30.0, 31.0, 16.0, 12.0, 0.1)
    imgs = [np.full((24, 32), k, np.uint8) for k in range(6)]
    good = write_bag(in_memory_sequence("s", cal, stamps, imgs, imgs), tmp_path / "good")
    drop = lambda topic, k, m: None if (topic == TOPIC_RIGHT and k in (1, 4)) else m  # noqa: E731
    seq = read_bag_sequence(rewrite_bag(good, tmp_path / "edited", drop))
    assert seq.stamps_ns.tolist() == stamps[[0, 2, 3, 5]].tolist()
    note = [s for s in seq.skipped if "no partner" in s]
    assert len(note) == 1 and f"2 {TOPIC_LEFT} images have no partner at the same stamp (first {stamps[1]} ns)" in note[0]
    assert [int(f[1][0, 0]) for f in seq.frames()] == [0, 2, 3, 5]


def test_reading_a_range_stops_at_its_last_frame(tmp_path, monkeypatch):
    import fpc_ros.datasets.bag as bagmod
    from fpc_ros.core.calibration import StereoCalibration
    from fpc_ros.datasets.base import in_memory_sequence

    stamps = 1_000_000_000 + 50_000_000 * np.arange(8)
    cal = StereoCalibration.rectified(32, 24, 30.0, 31.0, 16.0, 12.0, 0.1)
    imgs = [np.full((24, 32), k, np.uint8) for k in range(8)]
    seq = bagmod.read_bag_sequence(bagmod.write_bag(in_memory_sequence("s", cal, stamps, imgs, imgs), tmp_path / "b"))
    pulled = []
    real = bagmod.read_messages

    def counting(*a, **kw):
        for item in real(*a, **kw):
            pulled.append(item[0].topic)
            yield item
    monkeypatch.setattr(bagmod, "read_messages", counting)
    got = list(seq.iter_pairs(1, 3))
    assert [int(l[0, 0]) for l, _ in got] == [1, 2]
    assert len(pulled) == 6  # the images of frames 0..2, not the rest of the bag


def test_padded_rows_need_height_times_step_bytes():
    img = np.ones((4, 6), np.uint8)
    m = _padded(img, 2)
    m.data = m.data[: 4 * 6 + 2]  # more than height * width bytes, fewer than height * step
    with pytest.raises(DatasetError, match=r"holds 26 bytes, expected height\*step = 4\*8"):
        image_from_msg(m, "/left")


def test_the_db3_file_of_a_sqlite3_bag_opens_its_folder(tmp_path):
    from fpc_ros.core.calibration import StereoCalibration
    from fpc_ros.datasets.bag import open_bag, write_bag
    from fpc_ros.datasets.base import in_memory_sequence

    cal = StereoCalibration.rectified(16, 12, 20.0, 21.0, 8.0, 6.0, 0.1)
    imgs = [np.zeros((12, 16), np.uint8)] * 2
    bag = write_bag(in_memory_sequence("s", cal, [1, 2], imgs, imgs), tmp_path / "b", storage="sqlite3")
    r = open_bag(next(bag.glob("*.db3")))
    try:
        assert r.message_count == 8
    finally:
        r.close()
