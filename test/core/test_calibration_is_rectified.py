"""CameraCalibration.is_rectified needs all three: no distortion, R = I, and K equal to P[:, :3]."""
import dataclasses

import numpy as np

from fpc_ros.core.calibration import StereoCalibration


def test_k_different_from_p_means_the_images_need_remapping():
    cal = StereoCalibration.rectified(640, 480, 400.0, 400.0, 320.0, 240.0, 0.2)
    cam = cal.left
    assert cam.is_rectified and cal.is_rectified
    for K in (np.array([[420.0, 0, 320], [0, 400, 240], [0, 0, 1]]),     # another focal length
              np.array([[400.0, 0, 330], [0, 400, 240], [0, 0, 1]]),     # another principal point
              np.array([[400.0, 0, 320], [0, 400, 236], [0, 0, 1]])):
        other = dataclasses.replace(cam, K=K)
        assert not np.any(other.D) and np.allclose(other.R, np.eye(3))   # only K differs ...
        assert not other.is_rectified                                      # ... and that is enough
    assert not dataclasses.replace(cam, D=np.array([0.01, 0, 0, 0, 0])).is_rectified
    R = np.array([[1.0, 0, 0], [0, np.cos(0.01), -np.sin(0.01)], [0, np.sin(0.01), np.cos(0.01)]])
    assert not dataclasses.replace(cam, R=R).is_rectified
