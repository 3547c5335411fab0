"""ROS messages <-> numpy and core types, with numpy only (no cv_bridge, no tf2).

Images: sensor_msgs/Image in mono8, mono16, bgr8, rgb8, bgra8, rgba8 (and the aliases 8UC1,
16UC1) -> gray (H, W) uint8; padded rows (step > width * bytes) and the big-endian flag are
honoured. CameraInfo <-> CameraCalibration. FrameResult -> Odometry, PoseStamped, PointCloud2 and
bgr8 overlay images.

Frames: the core's ``T_world_cam`` is the pose of the raw left optical frame, identity at the
first frame. The node publishes ``T_odom_base = T_base_cam @ T_world_cam @ T_cam_base`` so that
``odom`` coincides with ``base_link`` at the first frame and is body-aligned (REP-103: x forward,
y left, z up) when ``T_base_cam`` is the optical-to-body rotation.
"""
from __future__ import annotations

import cv2
import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseStamped, TransformStamped, Twist
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2, PointField
from std_msgs.msg import Header

from fpc_ros.core.calibration import CameraCalibration, StereoCalibration
from fpc_ros.core.covariance import adjoint
from fpc_ros.core.geometry import R_from_quat, make_T, quat_from_R, se3_inverse
from fpc_ros.core.stamps import ns_to_sec_nanosec
from fpc_ros.errors import CalibrationError, InputError

#: encoding -> (channels, bytes per channel, cv2 code to gray or None)
ENCODINGS = {
    "mono8": (1, 1, None),
    "8UC1": (1, 1, None),
    "mono16": (1, 2, None),
    "16UC1": (1, 2, None),
    "bgr8": (3, 1, cv2.COLOR_BGR2GRAY),
    "rgb8": (3, 1, cv2.COLOR_RGB2GRAY),
    "bgra8": (4, 1, cv2.COLOR_BGRA2GRAY),
    "rgba8": (4, 1, cv2.COLOR_RGBA2GRAY),
}

#: REP-103: the optical frame (x right, y down, z forward) seen from the body (x forward, y left, z up)
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: overlay colours (BGR) for keypoint_state 0 new, 1 tracked, 2 inlier
STATE_COLOURS = ((255, 128, 0), (0, 200, 255), (0, 255, 0))


# --- stamps -----------------------------------------------------------------------------
def ns_to_stamp(stamp_ns: int) -> Time:
    """Integer nanoseconds (>= 0) -> builtin_interfaces/Time."""
    s, ns = ns_to_sec_nanosec(stamp_ns)
    return Time(sec=s, nanosec=ns)


def make_header(stamp, frame_id: str) -> Header:
    """A Header with the given stamp (Time or int nanoseconds) and frame id."""
    if not isinstance(stamp, Time):
        stamp = ns_to_stamp(stamp)
    return Header(stamp=stamp, frame_id=frame_id)


# --- images -----------------------------------------------------------------------------
def image_to_gray(msg: Image, topic: str = "image", mono16_shift: int = 8) -> np.ndarray:
    """sensor_msgs/Image -> gray (H, W) uint8. mono16 keeps bits [shift, shift + 8).

    Raises InputError naming ``topic`` for an unsupported encoding, a zero size, a step shorter
    than a row or a data buffer shorter than the rows it should hold.
    """
    enc = msg.encoding
    if enc not in ENCODINGS:
        raise InputError(f"{topic}: encoding '{enc}' is not supported "
                         f"(expected one of {', '.join(ENCODINGS)})")
    ch, bpc, code = ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise InputError(f"{topic}: image size {w}x{h} is empty")
    row = w * ch * bpc
    if step < row:
        raise InputError(f"{topic}: step {step} is shorter than a row of {w} px x {ch * bpc} bytes = {row}")
    buf = np.frombuffer(msg.data, dtype=np.uint8)
    need = step * (h - 1) + row
    if buf.size < need:
        raise InputError(f"{topic}: data holds {buf.size} bytes, {w}x{h} {enc} with step {step} needs {need}")
    if buf.size < step * h:  # a last row without its padding
        buf = np.concatenate([buf, np.zeros(step * h - buf.size, np.uint8)])
    rows = buf[: step * h].reshape(h, step)[:, :row]
    if bpc == 2:
        dt = np.dtype(">u2" if msg.is_bigendian else "<u2")
        img16 = np.ascontiguousarray(rows).view(dt).reshape(h, w)
        return np.clip(img16.astype(np.uint32) >> int(mono16_shift), 0, 255).astype(np.uint8)
    if ch == 1:
        return np.ascontiguousarray(rows)
    return cv2.cvtColor(np.ascontiguousarray(rows).reshape(h, w, ch), code)


def compressed_to_gray(msg, topic: str, mono16_shift: int = 8) -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg, png: whatever cv2.imdecode reads) -> gray (H, W) uint8.
    16-bit png is shifted right by ``mono16_shift`` like mono16; colour is converted to gray."""
    buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    if buf.size == 0:
        raise InputError(f"{topic}: compressed image (format '{msg.format}') has no data")
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{topic}: compressed image (format '{msg.format}', {buf.size} bytes) cannot be decoded")
    if img.dtype == np.uint16:
        img = (img >> int(mono16_shift)).clip(0, 255).astype(np.uint8)
    elif img.dtype != np.uint8:
        raise InputError(f"{topic}: compressed image decodes to {img.dtype}; expected 8 or 16 bit")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    return np.ascontiguousarray(img)


class FrameProblem(InputError):
    """An input pair the node skips: ``counter`` names the diagnostics counter it counts in;
    ``status`` ('WAITING', 'ERROR') is the node's status while it lasts, None to keep it."""

    def __init__(self, counter: str, text: str, status: str | None = None):
        super().__init__(text)
        self.counter, self.status = counter, status


def pair_to_gray(lmsg, rmsg, topics: tuple[str, str], mono16_shift: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A stereo pair of Image or CompressedImage messages -> two gray (H, W) uint8 of one size;
    FrameProblem 'bad_encoding', 'bad_image' or 'size_mismatch' naming the topic otherwise."""
    out = []
    for msg, topic in zip((lmsg, rmsg), topics):
        if not isinstance(msg, CompressedImage) and msg.encoding not in ENCODINGS:
            raise FrameProblem("bad_encoding", f"{topic}: encoding '{msg.encoding}' is not supported "
                                               f"({', '.join(ENCODINGS)})")
        try:
            out.append(compressed_to_gray(msg, topic, mono16_shift) if isinstance(msg, CompressedImage)
                       else image_to_gray(msg, topic, mono16_shift))
        except InputError as e:
            raise FrameProblem("bad_image", str(e)) from None
    (hl, wl), (hr, wr) = out[0].shape, out[1].shape
    if (hl, wl) != (hr, wr):
        raise FrameProblem("size_mismatch", f"left image {wl}x{hl} and right image {wr}x{hr} differ")
    return out[0], out[1]


def array_to_image(arr: np.ndarray, encoding: str, stamp=0, frame_id: str = "",
                   step: int | None = None, is_bigendian: bool = False) -> Image:
    """numpy (H, W) or (H, W, C) -> sensor_msgs/Image; ``step`` > natural pads every row."""
    if encoding not in ENCODINGS:
        raise InputError(f"encoding '{encoding}' is not one of {', '.join(ENCODINGS)}")
    ch, bpc, _ = ENCODINGS[encoding]
    a = np.asarray(arr)
    h, w = a.shape[:2]
    if (a.shape[2] if a.ndim == 3 else 1) != ch:
        raise InputError(f"encoding '{encoding}' takes {ch} channel(s), array has shape {a.shape}")
    natural = w * ch * bpc
    if bpc == 2:
        raw = np.ascontiguousarray(a.astype(">u2" if is_bigendian else "<u2")).view(np.uint8)
    else:
        raw = np.ascontiguousarray(a, dtype=np.uint8)
    raw = raw.reshape(h, natural)
    step = natural if step is None else int(step)
    if step < natural:
        raise InputError(f"step {step} is shorter than a row ({natural} bytes)")
    if step > natural:
        raw = np.hstack([raw, np.zeros((h, step - natural), np.uint8)])
    msg = Image(header=make_header(stamp, frame_id), height=h, width=w, encoding=encoding,
                is_bigendian=int(bool(is_bigendian)), step=step)
    msg.data = raw.tobytes()
    return msg


# --- calibration ------------------------------------------------------------------------
def camera_info_key(msg: CameraInfo) -> tuple:
    """Everything in a CameraInfo that defines the calibration (not the stamp): change detection."""
    return (int(msg.width), int(msg.height), msg.distortion_model, tuple(msg.d), tuple(msg.k),
            tuple(msg.r), tuple(msg.p), int(msg.binning_x), int(msg.binning_y),
            (msg.roi.x_offset, msg.roi.y_offset, msg.roi.width, msg.roi.height))


def camera_info_to_calibration(msg: CameraInfo, name: str = "camera", topic: str = "camera_info",
                               rectified_input: bool = False) -> CameraCalibration:
    """sensor_msgs/CameraInfo -> CameraCalibration. ``rectified_input``: images are already
    rectified, so only P counts (K = P[:, :3], D = 0, R = I), as image_proc's image_rect.

    Raises CalibrationError naming ``topic`` and the field at fault.
    """
    if msg.binning_x > 1 or msg.binning_y > 1 or msg.roi.width or msg.roi.height:
        raise CalibrationError(f"{topic}: binning ({msg.binning_x}, {msg.binning_y}) and roi are not supported; "
                               "expected full-resolution images (binning 0 or 1, empty roi)")
    try:
        P = np.asarray(msg.p, dtype=np.float64).reshape(3, 4)
        if rectified_input:
            return CameraCalibration(msg.width, msg.height, P[:, :3], np.zeros(5), "plumb_bob",
                                     np.eye(3), P, name)
        model = msg.distortion_model or "plumb_bob"
        D = np.asarray(msg.d, dtype=np.float64)
        return CameraCalibration(msg.width, msg.height, np.asarray(msg.k).reshape(3, 3), D, model,
                                 np.asarray(msg.r).reshape(3, 3), P, name)
    except CalibrationError as e:
        raise CalibrationError(f"{topic}: {e}") from e


def stereo_from_camera_infos(left: CameraInfo, right: CameraInfo, left_topic: str = "left/camera_info",
                             right_topic: str = "right/camera_info",
                             rectified_input: bool = False) -> StereoCalibration:
    """Two CameraInfo messages -> StereoCalibration (CalibrationError names the topic)."""
    lc = camera_info_to_calibration(left, "left", left_topic, rectified_input)
    rc = camera_info_to_calibration(right, "right", right_topic, rectified_input)
    try:
        return StereoCalibration(lc, rc)
    except CalibrationError as e:
        raise CalibrationError(f"{left_topic} + {right_topic}: {e}") from e


def calibration_to_camera_info(cam: CameraCalibration, stamp=0, frame_id: str = "") -> CameraInfo:
    """CameraCalibration -> sensor_msgs/CameraInfo."""
    msg = CameraInfo(header=make_header(stamp, frame_id), width=cam.width, height=cam.height,
                     distortion_model=cam.distortion_model)
    msg.d = [float(v) for v in cam.D]
    msg.k = cam.K.reshape(-1).astype(float)
    msg.r = cam.R.reshape(-1).astype(float)
    msg.p = cam.P.reshape(-1).astype(float)
    return msg


# --- poses ------------------------------------------------------------------------------
def pose_to_T(xyz, quat_xyzw) -> np.ndarray:
    """Translation (3,) and ROS-order quaternion (x, y, z, w) -> (4, 4)."""
    x, y, z, w = (float(v) for v in quat_xyzw)
    return make_T(R_from_quat(np.array([w, x, y, z])), xyz)


def T_to_pose(T: np.ndarray) -> Pose:
    """(4, 4) -> geometry_msgs/Pose."""
    q = quat_from_R(T[:3, :3])
    p = Pose()
    p.position.x, p.position.y, p.position.z = (float(v) for v in T[:3, 3])
    p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z = (float(v) for v in q)
    return p


def odom_from_camera(T_world_cam: np.ndarray, T_base_cam: np.ndarray) -> np.ndarray:
    """Camera pose in the odometry world (4, 4) -> T_odom_base (4, 4)."""
    return T_base_cam @ T_world_cam @ se3_inverse(T_base_cam)


def covariance_to_base(cov_cam: np.ndarray, T_base_cam: np.ndarray, R_odom_base: np.ndarray | None = None) -> np.ndarray:
    """Pose covariance (6, 6) in the camera frame -> base frame (Ad Sigma Ad^T); then, when
    ``R_odom_base`` is given, with axes rotated into odom (ROS: pose covariance in header frame)."""
    A = adjoint(T_base_cam)
    c = A @ np.asarray(cov_cam, dtype=np.float64).reshape(6, 6) @ A.T
    if R_odom_base is not None:
        B = np.zeros((6, 6))
        B[:3, :3] = B[3:, 3:] = R_odom_base
        c = B @ c @ B.T
    return 0.5 * (c + c.T)


def twist_between(T_prev: np.ndarray, T_curr: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame (linear (3,), angular (3,)) velocity from two T_odom_base poses dt_s apart."""
    if dt_s <= 0:
        return np.zeros(3), np.zeros(3)
    D = se3_inverse(T_prev) @ T_curr
    rvec, _ = cv2.Rodrigues(D[:3, :3])
    return D[:3, 3] / dt_s, rvec.reshape(3) / dt_s


def odometry_covariances(T_odom_base: np.ndarray, stamp_ns: int, cov_cam: np.ndarray, lost: bool,
                         T_base_cam: np.ndarray, lost_covariance: float, prev=None, motion_cov_cam=None):
    """(pose covariance (6, 6) in odom axes, twist ((3,), (3,)) or None, twist covariance (6, 6)).

    ``cov_cam``: the pose covariance in the camera frame (the node passes the accumulated one of
    core.covariance.DriftCovariance); ``prev`` = (T_odom_base, stamp_ns) of the previous published
    frame; ``motion_cov_cam``: covariance (6, 6) of the motion since that frame, in the camera frame.
    While lost, or without an estimate (non-finite covariance), both covariances are
    ``lost_covariance`` on the diagonal, as peers (rtabmap) do. The twist covariance is the motion's
    covariance in the base frame / dt^2 (without one: the pose covariance / dt^2).
    """
    big = float(lost_covariance) * np.eye(6)
    if lost or not np.all(np.isfinite(cov_cam)):
        return big, None, big
    pose_cov = covariance_to_base(cov_cam, T_base_cam, T_odom_base[:3, :3])
    if prev is None or stamp_ns <= prev[1]:
        return pose_cov, None, big
    dt = (stamp_ns - prev[1]) * 1e-9
    m = cov_cam if motion_cov_cam is None or not np.all(np.isfinite(motion_cov_cam)) else motion_cov_cam
    return pose_cov, twist_between(prev[0], T_odom_base, dt), covariance_to_base(m, T_base_cam) / (dt * dt)


def odometry_msg(stamp, odom_frame: str, child_frame: str, T_odom_base: np.ndarray,
                 pose_cov: np.ndarray, twist: tuple[np.ndarray, np.ndarray] | None = None,
                 twist_cov: np.ndarray | None = None) -> Odometry:
    """nav_msgs/Odometry with pose in odom and twist in the child frame; covariances (6, 6)."""
    m = Odometry(header=make_header(stamp, odom_frame), child_frame_id=child_frame)
    m.pose.pose = T_to_pose(T_odom_base)
    m.pose.covariance = np.asarray(pose_cov, dtype=np.float64).reshape(36)
    tw = Twist()
    if twist is not None:
        (tw.linear.x, tw.linear.y, tw.linear.z), (tw.angular.x, tw.angular.y, tw.angular.z) = \
            (tuple(float(v) for v in twist[0]), tuple(float(v) for v in twist[1]))
    m.twist.twist = tw
    if twist_cov is not None:
        m.twist.covariance = np.asarray(twist_cov, dtype=np.float64).reshape(36)
    return m


def pose_stamped_msg(stamp, frame: str, T: np.ndarray) -> PoseStamped:
    """geometry_msgs/PoseStamped of a (4, 4) pose."""
    return PoseStamped(header=make_header(stamp, frame), pose=T_to_pose(T))


def transform_msg(stamp, parent: str, child: str, T: np.ndarray) -> TransformStamped:
    """geometry_msgs/TransformStamped parent <- child."""
    m = TransformStamped(header=make_header(stamp, parent), child_frame_id=child)
    q = quat_from_R(T[:3, :3])
    m.transform.translation.x, m.transform.translation.y, m.transform.translation.z = (float(v) for v in T[:3, 3])
    m.transform.rotation.w, m.transform.rotation.x, m.transform.rotation.y, m.transform.rotation.z = \
        (float(v) for v in q)
    return m


# --- point clouds -----------------------------------------------------------------------
_XYZ_FIELDS = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
               for i, n in enumerate("xyz")]


def xyz_to_cloud(points: np.ndarray, stamp, frame_id: str) -> PointCloud2:
    """points (N, 3) metres -> sensor_msgs/PointCloud2 with float32 x, y, z (unorganised)."""
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float32).reshape(-1, 3))
    m = PointCloud2(header=make_header(stamp, frame_id), height=1, width=int(p.shape[0]),
                    fields=list(_XYZ_FIELDS), is_bigendian=False, point_step=12,
                    row_step=12 * int(p.shape[0]), is_dense=bool(np.all(np.isfinite(p))))
    m.data = p.tobytes()
    return m


def cloud_to_xyz(msg: PointCloud2) -> np.ndarray:
    """Inverse of xyz_to_cloud for clouds whose first three fields are float32 x, y, z: (N, 3)."""
    buf = np.frombuffer(msg.data, dtype=np.uint8).reshape(-1, msg.point_step)
    return np.ascontiguousarray(buf[:, :12]).view(np.float32).reshape(-1, 3)


# --- overlays ---------------------------------------------------------------------------
def keypoint_overlay(gray: np.ndarray, xy: np.ndarray, state: np.ndarray, radius_px: int = 3) -> np.ndarray:
    """gray (H, W) uint8, keypoints xy (N, 2), state (N,) 0 new / 1 tracked / 2 inlier -> bgr (H, W, 3)."""
    img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    xy = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
    st = np.asarray(state).reshape(-1)
    for s in (0, 1, 2):  # inliers drawn last, on top
        for x, y in np.round(xy[st == s]).astype(int):
            cv2.circle(img, (int(x), int(y)), radius_px, STATE_COLOURS[s], 1, cv2.LINE_8)
    return img


def matches_overlay(gray: np.ndarray, matches_xy: np.ndarray) -> np.ndarray:
    """gray (H, W) uint8, matches (M, 2, 2) (prev xy, curr xy) -> bgr (H, W, 3): motion since the
    previous frame as a line ending in a dot at the current position."""
    img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    m = np.round(np.asarray(matches_xy, dtype=np.float32).reshape(-1, 2, 2)).astype(int)
    for (x0, y0), (x1, y1) in m:
        cv2.line(img, (int(x0), int(y0)), (int(x1), int(y1)), (0, 200, 255), 1, cv2.LINE_AA)
        cv2.circle(img, (int(x1), int(y1)), 2, (0, 255, 0), -1)
    return img


def heatmap_overlay(heatmap: np.ndarray) -> np.ndarray:
    """heatmap (H, W) float in [0, 1] -> colour-mapped bgr (H, W, 3) uint8 (TURBO)."""
    h8 = np.clip(np.nan_to_num(np.asarray(heatmap, dtype=np.float32)) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return cv2.applyColorMap(h8, cv2.COLORMAP_TURBO)
