"""StereoSequence.frames: an image source one pair short of the frames asked for is an error, never a
silently shorter sequence (the last frame missing)."""
import numpy as np
import pytest

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.datasets.base import StereoSequence
from fpc_ros.errors import DatasetError

W, H = 16, 12
CAL = StereoCalibration.rectified(W, H, 10.0, 10.0, 8.0, 6.0, 0.1)


def _pairs(n):
    return lambda a, b: iter([(np.full((H, W), k, np.uint8), np.full((H, W), k, np.uint8)) for k in range(n)])


def test_a_source_one_pair_short_is_an_error():
    s = StereoSequence("bag", CAL, np.array([1, 2, 3]), iter_pairs=_pairs(2))
    got = []
    with pytest.raises(DatasetError, match=r"^bag: image source ended at frame 2, expected 3 frames$"):
        for stamp, _l, _r in s.frames():
            got.append(stamp)
    assert got == [1, 2]


def test_a_range_one_pair_short_is_an_error_and_a_full_one_is_not():
    s = StereoSequence("bag", CAL, np.array([1, 2, 3, 4]), iter_pairs=_pairs(1))
    with pytest.raises(DatasetError, match=r"^bag: image source ended at frame 2, expected 3 frames$"):
        list(s.frames(1, 2))
    assert [t for t, _l, _r in s.frames(1, 1)] == [2]
