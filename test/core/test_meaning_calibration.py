"""core/calibration.py on raw pairs whose two cameras differ (K' != K, one camera rectified and the other not,
fx of left and right apart): the rectified intrinsics are P's, each image is remapped with its own camera's maps,
and the pair checks look at both image sides and all of the left P's last column."""
import cv2
import numpy as np
import pytest

from fpc_ros.core import calibration as cal
from fpc_ros.core.calibration import CameraCalibration, Rectifier, StereoCalibration
from fpc_ros.core.geometry import R_from_quat, make_T
from fpc_ros.errors import CalibrationError

W, H = 640, 400
K = np.array([[460.0, 0, 330.0], [0, 455.0, 190.0], [0, 0, 1.0]])
D = np.array([-0.28, 0.074, 0.0002, 1.8e-05])


def _raw_pair():
    T_rl = make_T(R_from_quat([1, 0.004, -0.006, 0.002]), [-0.11, 0.002, -0.001])
    return StereoCalibration.from_raw(W, H, K, D, K * [[1.02], [1.02], [1]], D * 0.9, T_rl)


def _cam(name, P, R=np.eye(3), Kc=None, w=W, h=H):
    Kc = P[:, :3] if Kc is None else Kc
    return CameraCalibration(w, h, Kc, np.zeros(5), "plumb_bob", R, P, name)


def test_rectified_intrinsics_are_the_left_P_not_its_K():
    c = _raw_pair()
    assert np.abs(c.left.K - c.left.P[:, :3]).max() > 1.0        # the test means something: K' != K
    np.testing.assert_array_equal(c.K_rect, c.left.P[:, :3])
    assert c.fx_px == c.left.P[0, 0]


def test_each_image_is_remapped_with_its_own_cameras_maps():
    c = _raw_pair()
    rng = np.random.default_rng(2)
    left = cv2.GaussianBlur((rng.random((H, W)) * 255).astype(np.uint8), (5, 5), 1.5)
    right = cv2.GaussianBlur((rng.random((H, W)) * 255).astype(np.uint8), (5, 5), 1.5)
    out_l, out_r = Rectifier(c)(left, right)
    for img, cam, out in ((left, c.left, out_l), (right, c.right, out_r)):
        mx, my = cv2.initUndistortRectifyMap(cam.K, cam.D, cam.R, cam.P[:, :3], (W, H), cv2.CV_32FC1)
        np.testing.assert_array_equal(out, cv2.remap(img, mx, my, cv2.INTER_LINEAR))


def test_a_pair_whose_right_camera_alone_is_raw_is_remapped():
    P0 = np.hstack([K, np.zeros((3, 1))])
    P1 = P0.copy()
    P1[0, 3] = -K[0, 0] * 0.12
    R_right = cv2.Rodrigues(np.array([0.0, 0.01, 0.0]))[0]
    c = StereoCalibration(_cam("left", P0), _cam("right", P1, R=R_right))
    assert c.left.is_rectified and not c.right.is_rectified and not c.is_rectified
    img = cv2.GaussianBlur((np.random.default_rng(3).random((H, W)) * 255).astype(np.uint8), (5, 5), 1.5)
    out_l, out_r = Rectifier(c)(img, img)
    assert np.abs(out_r.astype(int) - img).mean() > 5              # turned by 0.01 rad: about 4.6 px
    np.testing.assert_array_equal(out_l, img)                      # the identity map of the rectified left


def test_the_pair_checks_both_image_sides_and_the_whole_left_last_column():
    P0 = np.hstack([K, np.zeros((3, 1))])
    P1 = P0.copy()
    P1[0, 3] = -K[0, 0] * 0.12
    with pytest.raises(CalibrationError, match=r"right.width/height: 640x380 differs from left 640x400"):
        StereoCalibration(_cam("left", P0), _cam("right", P1, h=380))
    bad = P0.copy()
    bad[2, 3] = 0.5
    with pytest.raises(CalibrationError, match="left.P: last column must be zero"):
        StereoCalibration(_cam("left", bad), _cam("right", P1))


def test_the_rectified_focal_length_is_judged_against_the_left_raw_one():
    Kl = np.array([[500.0, 0, 320], [0, 500.0, 200], [0, 0, 1]])
    Kr = np.array([[300.0, 0, 320], [0, 300.0, 200], [0, 0, 1]])
    P1 = np.hstack([np.diag([1500.0, 1500.0, 1.0]), np.zeros((3, 1))])
    cal._check_rectified_focal((W, H), Kl, np.zeros(5), Kr, np.zeros(5), P1, "plumb_bob")   # 3x the left: inside
    with pytest.raises(CalibrationError, match="is 5x the raw fx 300"):
        cal._check_rectified_focal((W, H), Kr, np.zeros(5), Kl, np.zeros(5), P1, "plumb_bob")


def test_a_focal_ratio_that_is_not_finite_is_refused():
    cam = _cam("left", np.hstack([K, np.zeros((3, 1))]))
    for bad in (float("nan"), float("inf")):
        with pytest.raises(CalibrationError, match="left.D: undistorted focal length"):
            cal._check_focal_ratio("left.D", "undistorted", bad, cam, "why")


def test_a_camera_ahead_of_or_behind_the_other_is_refused_as_such():
    """Not 'the same position' (the baseline is the whole distance), and not a distortion fault (OpenCV's
    rectification of such a pair gives a negative focal length, which the focal-ratio check blamed on D)."""
    for t, where in (([1e-7, 0.0, -0.1], "0.1 m ahead of"), ([0.02, 0.01, 0.1], "0.1 m behind")):
        with pytest.raises(CalibrationError, match=rf"^T_right_left: the right camera is {where} the left one and "
                                                   r".* only side-by-side stereo is supported$"):
            StereoCalibration.from_raw(W, H, K, np.zeros(4), K, np.zeros(4), make_T(np.eye(3), t))
    # turned 90 deg about y, a translation along the right camera's z is a sideways baseline for the left one
    R = cv2.Rodrigues(np.array([0.0, np.pi / 2, 0.0]))[0]
    with pytest.raises(CalibrationError) as e:
        StereoCalibration.from_raw(W, H, K, np.zeros(4), K, np.zeros(4), make_T(R, [0.0, 0.0, -0.1]))
    assert "side-by-side" not in str(e.value)


def test_a_matrix_with_too_many_values_is_refused_by_name():
    with pytest.raises(CalibrationError, match=r"left.K: expected 9 values \(shape \(3, 3\)\), got 10"):
        CameraCalibration(W, H, np.r_[K.ravel(), 0.0], np.zeros(5), "plumb_bob", np.eye(3),
                          np.hstack([K, np.zeros((3, 1))]), "left")


def test_a_raw_rotation_a_little_off_and_a_right_P_whose_last_row_differs_are_refused():
    T = make_T(np.eye(3) * 1.001, [-0.1, 0.0, 0.0])
    with pytest.raises(CalibrationError, match="T_right_left: rotation part is not a rotation matrix"):
        StereoCalibration.from_raw(W, H, K, np.zeros(4), K, np.zeros(4), T)
    P0 = np.hstack([K, np.zeros((3, 1))])
    P1 = P0.copy()
    P1[0, 3] = -K[0, 0] * 0.12
    P1[2, 2] = 1.01
    with pytest.raises(CalibrationError, match="right.P: its 3x3 part must equal left.P's"):
        StereoCalibration(_cam("left", P0), _cam("right", P1, Kc=K))
