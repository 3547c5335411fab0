"""stereo.shift_disparities: the offset is ADDED to every disparity, whichever its sign (a right camera's
principal point c px to the right makes every measured disparity c px too small)."""
import numpy as np
import pytest

from fpc_ros.core.config import StereoConfig
from fpc_ros.core.stereo import StereoMatches, shift_disparities, triangulate

K = np.array([[400.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])
B = 0.2


def _matches():
    xy = np.array([[100.0, 200], [300, 240], [500, 100], [320, 400]])
    disp = np.array([8.0, 16.0, 20.0, 40.0])
    return StereoMatches(np.arange(4), disp, triangulate(xy, disp, K, B), np.ones(4)), xy


@pytest.mark.parametrize("offset", [0.75, -0.75, 2.5, -2.5])
def test_offset_is_added_to_every_disparity_and_depth_follows(offset):
    m, xy = _matches()
    s = shift_disparities(m, offset, xy, K, B, StereoConfig(min_disparity_px=1.0, max_depth_m=1000.0))
    np.testing.assert_array_equal(s.index, m.index)
    np.testing.assert_allclose(s.disparity_px, m.disparity_px + offset)
    np.testing.assert_allclose(s.points_cam[:, 2], 400.0 * B / (m.disparity_px + offset))
    # a positive offset brings every point nearer, a negative one pushes it away
    assert np.all(np.sign(m.points_cam[:, 2] - s.points_cam[:, 2]) == np.sign(offset))


def test_a_negative_offset_below_the_minimum_disparity_drops_the_match():
    m, xy = _matches()
    s = shift_disparities(m, -7.5, xy, K, B, StereoConfig(min_disparity_px=1.0, max_depth_m=1000.0))
    assert list(s.index) == [1, 2, 3]                  # 8 - 7.5 = 0.5 px < 1 px: gated as the matchers gate
    s = shift_disparities(m, +7.5, xy, K, B, StereoConfig(min_disparity_px=1.0, max_depth_m=1000.0))
    assert list(s.index) == [0, 1, 2, 3]
