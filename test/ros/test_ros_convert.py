"""Image / CameraInfo / FrameResult conversions (no DDS)."""
import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.geometry import make_T, se3_inverse
from fpc_ros.core.stamps import stamp_to_ns
from fpc_ros.errors import CalibrationError, InputError
from fpc_ros.ros import convert as cv


@pytest.fixture
def gray():
    return np.random.default_rng(0).integers(0, 256, (24, 37), dtype=np.uint8)


@pytest.mark.parametrize("enc", ["mono8", "8UC1", "bgr8", "rgb8", "bgra8", "rgba8"])
@pytest.mark.parametrize("pad", [0, 5])
def test_eight_bit_encodings_to_gray(gray, enc, pad):
    ch = cv.ENCODINGS[enc][0]
    arr = gray if ch == 1 else np.repeat(gray[..., None], ch, axis=2)
    msg = cv.array_to_image(arr, enc, 5, "cam", step=37 * ch + pad)
    assert msg.step == 37 * ch + pad
    out = cv.image_to_gray(msg)
    assert out.dtype == np.uint8 and out.shape == gray.shape
    assert np.abs(out.astype(int) - gray).max() <= 1


def test_colour_channel_order_is_honoured():
    bgr = np.zeros((4, 4, 3), np.uint8)
    bgr[..., 0] = 255  # pure blue in BGR
    as_bgr = cv.image_to_gray(cv.array_to_image(bgr, "bgr8"))
    as_rgb = cv.image_to_gray(cv.array_to_image(bgr, "rgb8"))  # same bytes read as red
    assert as_bgr[0, 0] == 29 and as_rgb[0, 0] == 76  # 0.114 * 255 vs 0.299 * 255


@pytest.mark.parametrize("bigendian", [False, True])
def test_mono16_endianness_and_shift(gray, bigendian):
    v16 = (gray.astype(np.uint16) << 8) | 0x5A
    msg = cv.array_to_image(v16, "mono16", step=37 * 2 + 6, is_bigendian=bigendian)
    assert np.array_equal(cv.image_to_gray(msg), gray)
    twelve_bit = gray.astype(np.uint16) << 4
    msg12 = cv.array_to_image(twelve_bit, "mono16", is_bigendian=bigendian)
    assert np.array_equal(cv.image_to_gray(msg12, mono16_shift=4), gray)


def test_mono16_flag_matters(gray):
    v16 = gray.astype(np.uint16) << 8
    msg = cv.array_to_image(v16, "mono16", is_bigendian=True)
    msg.is_bigendian = 0  # a lying flag reads the low byte as the high one
    assert not np.array_equal(cv.image_to_gray(msg), gray)


def test_unpadded_last_row_is_accepted(gray):
    msg = cv.array_to_image(gray, "mono8", step=40)
    msg.data = bytes(msg.data)[:-3]
    assert np.array_equal(cv.image_to_gray(msg), gray)


def test_bad_images_raise_with_topic():
    msg = cv.array_to_image(np.zeros((4, 4), np.uint8), "mono8")
    msg.encoding = "yuv422"
    with pytest.raises(InputError, match=r"/cam/left: encoding 'yuv422' is not supported .*mono8"):
        cv.image_to_gray(msg, "/cam/left")
    msg = cv.array_to_image(np.zeros((4, 4), np.uint8), "mono8")
    msg.step = 3
    with pytest.raises(InputError, match=r"left: step 3 is shorter than a row of 4 px"):
        cv.image_to_gray(msg, "left")
    msg = cv.array_to_image(np.zeros((4, 4), np.uint8), "mono8")
    msg.data = bytes(10)
    with pytest.raises(InputError, match=r"left: data holds 10 bytes, 4x4 mono8 with step 4 needs 16"):
        cv.image_to_gray(msg, "left")
    with pytest.raises(InputError, match=r"image size 0x0 is empty"):
        cv.image_to_gray(Image(encoding="mono8"), "left")
    with pytest.raises(InputError, match=r"takes 3 channel"):
        cv.array_to_image(np.zeros((4, 4), np.uint8), "bgr8")


def test_stamps_round_trip():
    ns = 1_403_636_579_763_555_584
    st = cv.ns_to_stamp(ns)
    assert (st.sec, st.nanosec) == (1_403_636_579, 763_555_584)
    assert stamp_to_ns(st) == ns


def _raw_calib():
    K = np.array([[458.0, 0, 367.0], [0, 457.0, 248.0], [0, 0, 1]])
    D = np.array([-0.28, 0.07, 2e-4, 1.7e-5])
    T = make_T(np.eye(3), [-0.11, 0.0, 0.0])
    return StereoCalibration.from_raw(752, 480, K, D, K, D, T)


def test_camera_info_round_trip():
    calib = _raw_calib()
    li = cv.calibration_to_camera_info(calib.left, 7, "camera_left_optical")
    ri = cv.calibration_to_camera_info(calib.right, 7, "camera_right_optical")
    back = cv.stereo_from_camera_infos(li, ri)
    assert back.baseline_m == pytest.approx(0.11, rel=1e-6)
    assert np.allclose(back.left.K, calib.left.K) and np.allclose(back.right.P, calib.right.P)
    assert not back.is_rectified
    rect = cv.stereo_from_camera_infos(li, ri, rectified_input=True)
    assert rect.is_rectified and np.allclose(rect.K_rect, calib.K_rect)
    assert cv.camera_info_key(li) == cv.camera_info_key(cv.calibration_to_camera_info(calib.left, 99))
    li.p[0] += 1.0
    assert cv.camera_info_key(li) != cv.camera_info_key(ri)


def test_bad_camera_info_names_the_topic():
    with pytest.raises(CalibrationError, match=r"/stereo/left/camera_info: left.K: fx, fy must be > 0"):
        cv.camera_info_to_calibration(CameraInfo(width=10, height=10, distortion_model="plumb_bob"),
                                      "left", "/stereo/left/camera_info")
    calib = StereoCalibration.rectified(64, 48, 50, 50, 32, 24, 0.1)
    li = cv.calibration_to_camera_info(calib.left)
    ri = cv.calibration_to_camera_info(calib.right)
    ri.width = 32
    with pytest.raises(CalibrationError, match=r"l \+ r: right.width/height: 32x48 differs from left 64x48"):
        cv.stereo_from_camera_infos(li, ri, "l", "r")
    li.binning_x = 2
    with pytest.raises(CalibrationError, match="binning"):
        cv.camera_info_to_calibration(li, "left", "l")


def test_default_base_T_camera_is_rep103():
    T_bc = cv.pose_to_T([0, 0, 0], [-0.5, 0.5, -0.5, 0.5])
    assert np.allclose(T_bc[:3, :3], cv.R_BODY_OPTICAL)
    # camera moving along its optical axis (z) is the body moving forward (x)
    T_wc = make_T(np.eye(3), [0, 0, 2.0])
    T_ob = cv.odom_from_camera(T_wc, T_bc)
    assert np.allclose(T_ob[:3, 3], [2.0, 0, 0])
    # camera panning right (yaw about optical -y) is the body turning right (negative yaw about z)
    a = 0.3
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    T_ob = cv.odom_from_camera(make_T(Ry, [0, 0, 0]), T_bc)
    assert T_ob[1, 0] == pytest.approx(-np.sin(a))


def test_odometry_message_and_covariance():
    T_bc = cv.pose_to_T([0.1, 0.0, 0.2], [-0.5, 0.5, -0.5, 0.5])
    cov_cam = np.diag([1e-4, 4e-4, 9e-4, 1e-6, 4e-6, 9e-6])  # x, y, z, rx, ry, rz camera frame
    T_ob = cv.odom_from_camera(make_T(np.eye(3), [0, 0, 1.0]), T_bc)
    cov = cv.covariance_to_base(cov_cam, T_bc, T_ob[:3, :3])
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    # camera z (forward) variance lands on body x; rotation about camera -y on body z
    assert cov[0, 0] == pytest.approx(9e-4, rel=0.05) and cov[5, 5] == pytest.approx(4e-6)
    tw = cv.twist_between(np.eye(4), make_T(np.eye(3), [0.5, 0, 0]), 0.1)
    assert np.allclose(tw[0], [5, 0, 0]) and np.allclose(tw[1], 0)
    m = cv.odometry_msg(cv.ns_to_stamp(12), "odom", "base_link", T_ob, cov, tw, cov)
    assert m.header.frame_id == "odom" and m.child_frame_id == "base_link"
    assert m.header.stamp.nanosec == 12 and m.twist.twist.linear.x == pytest.approx(5)
    assert np.allclose(np.array(m.pose.covariance).reshape(6, 6), cov)
    back = cv.pose_to_T([m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z],
                        [m.pose.pose.orientation.x, m.pose.pose.orientation.y, m.pose.pose.orientation.z,
                         m.pose.pose.orientation.w])
    assert np.allclose(back, T_ob)
    assert np.allclose(se3_inverse(T_bc) @ T_bc, np.eye(4))


def test_point_cloud_round_trip():
    pts = np.random.default_rng(1).normal(size=(50, 3)).astype(np.float32)
    m = cv.xyz_to_cloud(pts, 3, "camera_left_optical")
    assert (m.width, m.height, m.point_step, m.row_step) == (50, 1, 12, 600)
    assert [f.name for f in m.fields] == ["x", "y", "z"]
    assert np.array_equal(cv.cloud_to_xyz(m), pts)
    assert cv.xyz_to_cloud(np.zeros((0, 3)), 0, "c").width == 0


def test_overlays_are_bgr_of_input_size(gray):
    xy = np.array([[5, 5], [10, 10], [20, 12]], np.float32)
    img = cv.keypoint_overlay(gray, xy, np.array([0, 1, 2], np.uint8))
    assert img.shape == (24, 37, 3) and img.dtype == np.uint8
    assert tuple(img[5, 8]) == cv.STATE_COLOURS[0] and tuple(img[12, 23]) == cv.STATE_COLOURS[2]
    m = cv.matches_overlay(gray, np.array([[[1, 1], [9, 9]]], np.float32))
    assert m.shape == (24, 37, 3) and tuple(m[9, 9]) == (0, 255, 0)
    h = cv.heatmap_overlay(np.linspace(0, 1, 24 * 37, dtype=np.float32).reshape(24, 37))
    assert h.shape == (24, 37, 3) and h.dtype == np.uint8
    msg = cv.array_to_image(img, "bgr8", 4, "c")
    assert (msg.encoding, msg.width, msg.height, msg.step) == ("bgr8", 37, 24, 111)


def test_odometry_covariances_lost_first_frame_and_twist():
    T_bc = cv.pose_to_T([0, 0, 0], [-0.5, 0.5, -0.5, 0.5])
    cov = np.diag([1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-6])
    T1 = make_T(np.eye(3), [0.1, 0, 0])
    pc, tw, tc = cv.odometry_covariances(T1, 100_000_000, cov, True, T_bc, 9999.0, (np.eye(4), 0))
    assert np.allclose(pc, 9999 * np.eye(6)) and tw is None and np.allclose(tc, 9999 * np.eye(6))
    pc, tw, tc = cv.odometry_covariances(T1, 100_000_000, np.full((6, 6), np.nan), False, T_bc, 9999.0)
    assert np.allclose(pc, 9999 * np.eye(6)) and tw is None
    pc, tw, tc = cv.odometry_covariances(T1, 100_000_000, cov, False, T_bc, 9999.0, (np.eye(4), 0))
    assert pc[0, 0] == pytest.approx(1e-4) and np.allclose(tw[0], [1.0, 0, 0])
    assert tc[0, 0] == pytest.approx(1e-4 / 0.01)
    pc, tw, tc = cv.odometry_covariances(T1, 0, cov, False, T_bc, 9999.0, (np.eye(4), 0))  # stamp did not advance
    assert tw is None and tc[0, 0] == 9999.0


def test_compressed_images_decode_to_gray(gray):
    import cv2
    from sensor_msgs.msg import CompressedImage
    ok, png = cv2.imencode(".png", gray)
    m = CompressedImage(format="mono8; png compressed mono8", data=png.tobytes())
    np.testing.assert_array_equal(cv.compressed_to_gray(m, "/cam/left/image_raw/compressed"), gray)  # lossless
    ok, jpg = cv2.imencode(".jpg", gray, [cv2.IMWRITE_JPEG_QUALITY, 95])
    m = CompressedImage(format="jpeg", data=jpg.tobytes())
    out = cv.compressed_to_gray(m, "t")
    assert out.shape == gray.shape and out.dtype == np.uint8 and np.abs(out.astype(int) - gray).mean() < 3
    bgr = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    ok, c = cv2.imencode(".png", bgr)
    np.testing.assert_array_equal(cv.compressed_to_gray(CompressedImage(format="png", data=c.tobytes()), "t"), gray)
    ok, p16 = cv2.imencode(".png", gray.astype(np.uint16) << 4)
    np.testing.assert_array_equal(cv.compressed_to_gray(CompressedImage(format="png", data=p16.tobytes()), "t", 4), gray)
    with pytest.raises(InputError, match=r"/cam/l/compressed: compressed image \(format 'jpeg', 5 bytes\) cannot be decoded"):
        cv.compressed_to_gray(CompressedImage(format="jpeg", data=b"\x00\x01\x02\x03\x04"), "/cam/l/compressed")
    with pytest.raises(InputError, match="has no data"):
        cv.compressed_to_gray(CompressedImage(format="jpeg"), "t")
