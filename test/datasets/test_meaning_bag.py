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
