"""Each focal length is judged against its own image side: fx against the width, fy against the height.

On a strongly non-square image the two sides differ by 16x, so a focal length that is plausible for one
side is not for the other; the bounds are FOCAL_PER_SIDE_RANGE x the side."""
import numpy as np
import pytest

from fpc_ros.core.calibration import FOCAL_PER_SIDE_RANGE, CameraCalibration
from fpc_ros.errors import CalibrationError


def _camera(width, height, fx, fy):
    K = np.array([[fx, 0.0, width / 2], [0.0, fy, height / 2], [0.0, 0.0, 1.0]])
    return CameraCalibration(width, height, K, np.zeros(5), "plumb_bob", np.eye(3), np.hstack([K, np.zeros((3, 1))]))


def test_fy_above_the_bound_of_a_short_image_is_refused_and_named():
    # 640 x 40: fy may reach 100 x 40 = 4000 px; 5000 px is within 100 x the width but not the height
    hi = FOCAL_PER_SIDE_RANGE[1]
    assert 40 * hi < 5000 < 640 * hi
    with pytest.raises(CalibrationError, match=r"camera\.K: fy = 5000 px is outside .* the image height 40 px"):
        _camera(640, 40, 5000.0, 5000.0)


def test_fy_within_the_bound_of_a_tall_image_is_accepted():
    # 40 x 640: fy = 5000 px lies inside 0.02..100 x the height 640; fx = 2500 inside 0.02..100 x the width 40
    cam = _camera(40, 640, 2500.0, 5000.0)
    assert cam.K[1, 1] == 5000.0
