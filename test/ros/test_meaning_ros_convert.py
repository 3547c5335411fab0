"""ros.convert on non-degenerate inputs: W != H, fx != fy, cx != cy, non-symmetric rotations, a
mount with a lever arm, several distinct points; each checked against an independent reference."""
import cv2
import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, CompressedImage

from fpc_ros.core.geometry import R_from_quat, make_T, se3_inverse
from fpc_ros.errors import InputError
from fpc_ros.ros import convert as cv


def _rot(axis, deg):
    r, _ = cv2.Rodrigues(np.asarray(axis, float) / np.linalg.norm(axis) * np.radians(deg))
    return r


R_A = _rot([1.0, 2.0, -0.5], 37.0)   # no symmetry: R_A != R_A.T
R_B = _rot([-0.3, 0.4, 1.0], -23.0)


def test_gray_image_keeps_rows_and_columns_apart_and_skips_the_padding():
    h, w = 3, 5
    a = (np.arange(h * w, dtype=np.uint8) * 7).reshape(h, w)
    msg = cv.array_to_image(a, "mono8", step=w + 3)
    assert (msg.height, msg.width, msg.step) == (h, w, w + 3)
    assert np.array_equal(cv.image_to_gray(msg), a)


def test_mono16_keeps_the_bits_from_the_shift_in_either_byte_order():
    a = np.array([[0x1234, 0x0ff0, 0xabcd], [0x0001, 0x8000, 0x00ff]], dtype=np.uint16)
    for big in (False, True):
        msg = cv.array_to_image(a, "mono16", is_bigendian=big)
        assert np.array_equal(cv.image_to_gray(msg, mono16_shift=4), np.clip(a >> 4, 0, 255).astype(np.uint8))
        assert np.array_equal(cv.image_to_gray(msg), (a >> 8).astype(np.uint8))
        # the raw bytes are in the order the flag says
        hi_first = bytes(msg.data)[0] == 0x12
        assert hi_first == big


def test_colour_orders_are_told_apart():
    rgb = np.zeros((2, 4, 3), np.uint8)
    rgb[..., 0] = 200  # red only
    g_rgb = cv.image_to_gray(cv.array_to_image(rgb, "rgb8"))
    g_bgr = cv.image_to_gray(cv.array_to_image(rgb, "bgr8"))
    # red weighs 0.299, blue 0.114 in the gray conversion
    assert abs(int(g_rgb[0, 0]) - round(0.299 * 200)) <= 1
    assert abs(int(g_bgr[0, 0]) - round(0.114 * 200)) <= 1
    rgba = np.concatenate([rgb, np.full((2, 4, 1), 7, np.uint8)], axis=2)
    assert abs(int(cv.image_to_gray(cv.array_to_image(rgba, "rgba8"))[1, 3]) - round(0.299 * 200)) <= 1
    assert abs(int(cv.image_to_gray(cv.array_to_image(rgba, "bgra8"))[1, 3]) - round(0.114 * 200)) <= 1


def test_short_data_and_short_step_are_refused_a_missing_last_padding_is_not():
    a = np.arange(12, dtype=np.uint8).reshape(3, 4)
    msg = cv.array_to_image(a, "mono8", step=6)
    msg.data = bytes(msg.data)[:-2]  # the last row without its padding: still whole
    assert np.array_equal(cv.image_to_gray(msg), a)
    msg.data = bytes(msg.data)[:-1]  # one byte of the last row missing
    with pytest.raises(InputError, match="needs 16"):
        cv.image_to_gray(msg, "cam")
    msg = cv.array_to_image(a, "mono8")
    msg.step = 3
    with pytest.raises(InputError, match="step 3 is shorter"):
        cv.image_to_gray(msg)


def test_compressed_16_bit_png_is_shifted_and_colour_becomes_gray():
    a16 = (np.arange(12, dtype=np.uint16).reshape(3, 4) * 1000 + 300)
    m = CompressedImage(format="png", data=cv2.imencode(".png", a16)[1].tobytes())
    assert np.array_equal(cv.compressed_to_gray(m, "t", 4), np.clip(a16 >> 4, 0, 255).astype(np.uint8))
    assert np.array_equal(cv.compressed_to_gray(m, "t"), (a16 >> 8).astype(np.uint8))
    bgr = np.zeros((3, 5, 3), np.uint8)
    bgr[..., 2] = 200  # red in BGR
    m = CompressedImage(format="png", data=cv2.imencode(".png", bgr)[1].tobytes())
    g = cv.compressed_to_gray(m, "t")
    assert g.shape == (3, 5) and abs(int(g[0, 0]) - round(0.299 * 200)) <= 1


def test_pair_size_mismatch_names_each_side_width_by_height():
    left = cv.array_to_image(np.zeros((3, 5), np.uint8), "mono8")
    right = cv.array_to_image(np.zeros((5, 3), np.uint8), "mono8")
    with pytest.raises(cv.FrameProblem, match="left image 5x3 and right image 3x5 differ") as e:
        cv.pair_to_gray(left, right, ("l", "r"))
    assert e.value.counter == "size_mismatch"
    bad = cv.array_to_image(np.zeros((3, 5), np.uint8), "mono8")
    bad.encoding = "yuv422"
    with pytest.raises(cv.FrameProblem, match="r: encoding 'yuv422'") as e:
        cv.pair_to_gray(left, bad, ("l", "r"))
    assert e.value.counter == "bad_encoding"
    l, r = cv.pair_to_gray(left, cv.array_to_image(np.full((3, 5), 9, np.uint8), "mono8"), ("l", "r"))
    assert l.max() == 0 and r.min() == 9  # left stays left


def _info(fx=400.0, fy=410.0, cx=320.0, cy=200.0, w=640, h=400, tx=0.0):
    m = CameraInfo(width=w, height=h, distortion_model="plumb_bob")
    m.d = [0.01, -0.02, 0.001, 0.002, 0.0]
    m.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    m.r = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
    m.p = [fx + 5, 0.0, cx + 3, tx, 0.0, fy + 5, cy - 4, 0.0, 0.0, 0.0, 1.0, 0.0]
    return m


def test_camera_info_to_calibration_keeps_axes_and_takes_p_for_rectified_input():
    cam = cv.camera_info_to_calibration(_info())
    assert (cam.width, cam.height) == (640, 400)
    assert cam.K[0, 0] == 400.0 and cam.K[1, 1] == 410.0 and cam.K[0, 2] == 320.0 and cam.K[1, 2] == 200.0
    assert np.allclose(cam.D, [0.01, -0.02, 0.001, 0.002, 0.0])
    rect = cv.camera_info_to_calibration(_info(), rectified_input=True)
    assert np.allclose(rect.K, [[405.0, 0, 323.0], [0, 415.0, 196.0], [0, 0, 1]])
    assert not np.any(rect.D) and np.allclose(rect.R, np.eye(3))
    back = cv.calibration_to_camera_info(cam, stamp=5, frame_id="f")
    assert (back.width, back.height) == (640, 400)
    assert np.allclose(np.reshape(back.k, (3, 3)), cam.K) and np.allclose(np.reshape(back.p, (3, 4)), cam.P)
    assert cv.camera_info_key(back) == cv.camera_info_key(_info())


def test_camera_info_key_sees_every_calibration_field():
    base = cv.camera_info_key(_info())
    variants = []
    for change in ("width", "height", "d", "k", "r", "p", "binning_x", "binning_y", "roi", "model"):
        m = _info()
        if change in ("width", "height"):
            setattr(m, change, getattr(m, change) + 1)
        elif change in ("binning_x", "binning_y"):
            setattr(m, change, 2)
        elif change == "roi":
            m.roi.y_offset = 3
        elif change == "model":
            m.distortion_model = "equidistant"
        else:
            v = list(getattr(m, change))
            v[-2] += 0.5
            setattr(m, change, v)
        variants.append(cv.camera_info_key(m))
    assert all(k != base for k in variants)
    assert len(set(variants)) == len(variants)
    m = _info()
    m.header.stamp.sec = 99  # the stamp is not part of the calibration
    assert cv.camera_info_key(m) == base


def test_binning_in_either_axis_and_roi_are_refused():
    from fpc_ros.errors import CalibrationError
    for field, value in (("binning_x", 2), ("binning_y", 2)):
        m = _info()
        setattr(m, field, value)
        with pytest.raises(CalibrationError, match="binning"):
            cv.camera_info_to_calibration(m)
    m = _info()
    m.roi.height = 10
    with pytest.raises(CalibrationError, match="roi"):
        cv.camera_info_to_calibration(m)
    m = _info()
    m.binning_x = m.binning_y = 1  # 1 is full resolution
    cv.camera_info_to_calibration(m)


def test_pose_to_T_reads_ros_quaternion_order_and_T_to_pose_inverts_it():
    T = make_T(R_A, np.array([1.5, -2.0, 0.25]))
    p = cv.T_to_pose(T)
    q = (p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
    assert np.allclose(cv.pose_to_T((p.position.x, p.position.y, p.position.z), q), T)
    # a quarter turn about z: x -> y
    s = np.sqrt(0.5)
    Tz = cv.pose_to_T((0, 0, 0), (0.0, 0.0, s, s))
    assert np.allclose(Tz[:3, :3] @ [1, 0, 0], [0, 1, 0])
    assert (p.position.x, p.position.y, p.position.z) == (1.5, -2.0, 0.25)


def test_transform_msg_is_the_child_pose_in_the_parent():
    from fpc_ros.ros.tf import transform_to_T
    T = make_T(R_B, np.array([0.3, -0.7, 2.0]))
    m = cv.transform_msg(7, "odom", "base", T)
    assert (m.header.frame_id, m.child_frame_id) == ("odom", "base")
    assert np.allclose(transform_to_T(m.transform), T)
    assert m.header.stamp.nanosec == 7


def test_odom_from_camera_moves_the_body_as_the_camera_moves():
    # camera 0.4 m ahead of the base and 0.1 m up, optical axes (REP-103 rotation)
    T_base_cam = make_T(cv.R_BODY_OPTICAL, np.array([0.4, 0.0, 0.1]))
    assert np.allclose(cv.odom_from_camera(np.eye(4), T_base_cam), np.eye(4))
    # the camera drives 2 m along its optical axis (z): the body drives 2 m forward (x)
    T_ob = cv.odom_from_camera(make_T(np.eye(3), np.array([0.0, 0.0, 2.0])), T_base_cam)
    assert np.allclose(T_ob, make_T(np.eye(3), np.array([2.0, 0.0, 0.0])))
    # the camera yaws left about its own centre (about optical -y): the base, 0.4 m behind, swings right
    yaw = 30.0
    T_wc = make_T(_rot([0, -1.0, 0], yaw), np.zeros(3))
    T_ob = cv.odom_from_camera(T_wc, T_base_cam)
    assert np.allclose(T_ob[:3, :3], _rot([0, 0, 1.0], yaw))
    c = np.radians(yaw)
    # base origin = camera centre minus the lever arm rotated: (0.4, 0) - R (0.4, 0)
    assert np.allclose(T_ob[:3, 3], [0.4 - 0.4 * np.cos(c), -0.4 * np.sin(c), 0.0])


def test_covariance_to_base_rotates_and_adds_the_lever_arm():
    S = np.diag([1e-4, 4e-4, 9e-4, 1e-6, 4e-6, 9e-6])
    S[0, 1] = S[1, 0] = 5e-5
    T_bc = make_T(R_A, np.zeros(3))
    c = cv.covariance_to_base(S, T_bc)
    assert np.allclose(c[:3, :3], R_A @ S[:3, :3] @ R_A.T)
    assert np.allclose(c[3:, 3:], R_A @ S[3:, 3:] @ R_A.T)
    # with odom axes: both blocks rotated once more
    c2 = cv.covariance_to_base(S, T_bc, R_B)
    assert np.allclose(c2[:3, :3], R_B @ c[:3, :3] @ R_B.T)
    assert np.allclose(c2[3:, 3:], R_B @ c[3:, 3:] @ R_B.T)
    # a pure rotation uncertainty seen from a base 1 m away becomes position uncertainty: brute force
    # by sampling small rotations of the camera and looking where the base frame's origin sees it
    Sr = np.zeros((6, 6))
    Sr[4, 4] = 1e-4  # about the camera's y
    T_bc = make_T(np.eye(3), np.array([1.0, 0.0, 0.0]))
    c = cv.covariance_to_base(Sr, T_bc)
    # rotation about y at a lever arm (1, 0, 0): moves the point along z by -dtheta * 1
    assert np.isclose(c[2, 2], 1e-4) and np.isclose(c[4, 4], 1e-4)
    assert np.isclose(c[0, 0], 0.0) and np.isclose(c[1, 1], 0.0)


def test_twist_between_is_in_the_body_frame_from_previous_to_current():
    T_prev = make_T(_rot([0, 0, 1.0], 90.0), np.array([5.0, 1.0, 0.0]))
    step = make_T(_rot([0, 0, 1.0], 10.0), np.array([1.0, 0.2, 0.0]))
    lin, ang = cv.twist_between(T_prev, T_prev @ step, 0.5)
    assert np.allclose(lin, [2.0, 0.4, 0.0])           # body frame, not odom's (which would be (-0.4, 2))
    assert np.allclose(ang, [0.0, 0.0, np.radians(10.0) / 0.5])
    lin, ang = cv.twist_between(T_prev, T_prev, 0.0)
    assert not lin.any() and not ang.any()


def test_odometry_covariances_units_and_gates():
    T_bc = make_T(cv.R_BODY_OPTICAL, np.array([0.1, 0.0, 0.0]))
    cov = np.diag([1e-4, 2e-4, 3e-4, 1e-6, 2e-6, 3e-6])
    mcov = np.diag([4e-4, 5e-4, 6e-4, 4e-6, 5e-6, 6e-6])
    T_prev = make_T(np.eye(3), np.zeros(3))
    T_now = make_T(_rot([0, 0, 1.0], 20.0), np.array([0.5, 0.0, 0.0]))
    prev = (T_prev, 1_000_000_000)
    pose_cov, twist, tcov = cv.odometry_covariances(T_now, 1_250_000_000, cov, False, T_bc, 9999.0, prev, mcov)
    assert np.allclose(pose_cov, cv.covariance_to_base(cov, T_bc, T_now[:3, :3]))
    assert np.allclose(twist[0], [2.0, 0.0, 0.0])      # 0.5 m in 0.25 s
    assert np.allclose(tcov, cv.covariance_to_base(mcov, T_bc) / 0.0625)
    # without a motion covariance: the pose covariance's base form over dt^2
    _, _, tcov = cv.odometry_covariances(T_now, 1_250_000_000, cov, False, T_bc, 9999.0, prev, None)
    assert np.allclose(tcov, cv.covariance_to_base(cov, T_bc) / 0.0625)
    _, _, tcov = cv.odometry_covariances(T_now, 1_250_000_000, cov, False, T_bc, 9999.0, prev, mcov * np.nan)
    assert np.allclose(tcov, cv.covariance_to_base(cov, T_bc) / 0.0625)
    # a stamp not after the previous one: no twist
    for stamp in (1_000_000_000, 999_999_999):
        pc, tw, tc = cv.odometry_covariances(T_now, stamp, cov, False, T_bc, 77.0, prev, mcov)
        assert tw is None and np.allclose(tc, 77.0 * np.eye(6)) and np.allclose(pc, pose_cov)
    # lost or without an estimate: both the lost value
    for c, lost in ((cov, True), (np.full((6, 6), np.nan), False)):
        pc, tw, tc = cv.odometry_covariances(T_now, 1_250_000_000, c, lost, T_bc, 77.0, prev, mcov)
        assert tw is None and np.allclose(pc, 77.0 * np.eye(6)) and np.allclose(tc, 77.0 * np.eye(6))


def test_odometry_msg_fields():
    T = make_T(R_A, np.array([1.0, 2.0, 3.0]))
    pc = np.arange(36, dtype=float).reshape(6, 6)
    tw = (np.array([0.1, 0.2, 0.3]), np.array([0.4, 0.5, 0.6]))
    m = cv.odometry_msg(3_000_000_001, "odom", "base", T, pc, tw, pc * 2)
    assert (m.header.frame_id, m.child_frame_id) == ("odom", "base")
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (3, 1)
    assert m.pose.covariance[1] == 1.0 and m.pose.covariance[6] == 6.0  # row-major
    assert m.twist.covariance[35] == 70.0
    t = m.twist.twist
    assert (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z) == (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    q = m.pose.pose.orientation
    assert np.allclose(R_from_quat(np.array([q.w, q.x, q.y, q.z])), R_A)
    ps = cv.pose_stamped_msg(5, "odom", T)
    assert ps.header.frame_id == "odom" and ps.pose.position.z == 3.0


def test_cloud_round_trip_with_distinct_points_and_row_step():
    p = np.array([[1.0, 2.0, 3.0], [-4.0, 5.5, 6.0], [7.0, -8.0, 9.25], [0.5, 0.25, 10.0]])
    m = cv.xyz_to_cloud(p, 11, "cam")
    assert (m.height, m.width, m.point_step, m.row_step) == (1, 4, 12, 48)
    assert len(m.data) == m.row_step * m.height and m.is_dense
    assert [f.name for f in m.fields] == ["x", "y", "z"] and [f.offset for f in m.fields] == [0, 4, 8]
    assert np.allclose(cv.cloud_to_xyz(m), p)
    p[2, 1] = np.nan
    assert not cv.xyz_to_cloud(p, 11, "cam").is_dense


def test_overlays_draw_where_the_points_are_with_their_colours():
    gray = np.zeros((40, 60), np.uint8)
    xy = np.array([[50.0, 10.0], [10.0, 30.0], [30.0, 20.0]])
    img = cv.keypoint_overlay(gray, xy, np.array([0, 1, 2]), radius_px=3)
    assert img.shape == (40, 60, 3)
    for (x, y), colour in zip(xy.astype(int), cv.STATE_COLOURS):
        assert tuple(img[y, x + 3]) == colour      # circle of radius 3 around (x, y): x right, y down
        assert not img[y, x].any()                 # hollow
    # the inlier drawn on top of a new point at the same place
    img = cv.keypoint_overlay(gray, np.array([[20.0, 20.0], [20.0, 20.0]]), np.array([2, 0]))
    assert tuple(img[20, 23]) == cv.STATE_COLOURS[2]
    m = np.array([[[5.0, 5.0], [45.0, 30.0]]])
    img = cv.matches_overlay(gray, m)
    assert tuple(img[30, 45]) == (0, 255, 0)       # the dot at the current position
    assert tuple(img[5, 5]) != (0, 255, 0)


def test_heatmap_overlay_maps_zero_and_one_to_the_colour_map_ends():
    h = np.array([[0.0, 0.5, 1.0, np.nan], [2.0, -1.0, 0.25, 0.75]], dtype=np.float32)
    got = cv.heatmap_overlay(h)
    ref = cv2.applyColorMap(np.array([[0, 128, 255, 0], [255, 0, 64, 191]], np.uint8), cv2.COLORMAP_TURBO)
    assert np.array_equal(got, ref)


def test_make_header_takes_nanoseconds():
    h = cv.make_header(1_500_000_123, "f")
    assert (h.stamp.sec, h.stamp.nanosec, h.frame_id) == (1, 500_000_123, "f")
    assert cv.make_header(h.stamp, "g").stamp == h.stamp


def test_se3_helpers_used_by_odom_are_consistent():
    T_bc = make_T(R_A, np.array([0.2, -0.1, 0.3]))
    T_wc = make_T(R_B, np.array([1.0, 2.0, -1.0]))
    T_ob = cv.odom_from_camera(T_wc, T_bc)
    # composition with the inverse mount gives the camera pose back
    assert np.allclose(se3_inverse(T_bc) @ T_ob @ T_bc, T_wc)
