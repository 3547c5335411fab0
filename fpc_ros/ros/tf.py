"""TF for fpc_vo without tf2_ros: tf2_msgs/TFMessage on /tf and /tf_static with tf2's own QoS, the
camera mount from camera_info, and the static tree other nodes (robot_state_publisher) publish.

tf2_msgs comes from a full ROS install or, in the pip venv, from launch_scripts/build_tf2_msgs.sh;
``TFMessage`` is None when neither provides it (the node then broadcasts no TF and says so).
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.geometry import R_from_quat, make_T, quat_from_R

try:
    from tf2_msgs.msg import TFMessage
except ImportError:  # pip venv without the tf2_msgs build
    TFMessage = None

#: tf2_ros's TransformBroadcaster and TransformListener QoS (DynamicBroadcasterQoS / DynamicListenerQoS)
TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
#: tf2_ros's StaticBroadcasterQoS / StaticListenerQoS: latched, so late listeners get the mount
TF_STATIC_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: longest parent chain followed from a camera frame up to the base frame
MAX_CHAIN = 64


#: node.frame_prefix's value that takes the prefix from the node's namespace
AUTO_PREFIX = "auto"


def frame_prefix(value: str, namespace: str) -> str:
    """The frame prefix for node.frame_prefix ``value`` in ``namespace``: 'auto' is the namespace
    without its leading '/' plus '/' ('/robot1' -> 'robot1/', the root namespace -> ''); any other
    value as given with one trailing '/' ('' stays '')."""
    text = namespace if value == AUTO_PREFIX else value
    text = text.strip().strip("/")
    return f"{text}/" if text else ""


@dataclass(frozen=True)
class Frames:
    """The frame ids the node publishes, each with ``prefix`` in front (a fleet's robots share one
    /tf): ``odom``, ``base``, and the optical frames ``left``/``right`` ('' takes the image
    header's frame id, or ``camera_left_optical`` / ``camera_right_optical`` without one)."""

    prefix: str = ""
    odom: str = "odom"
    base: str = "base_link"
    left: str = ""
    right: str = ""

    def apply(self, frame: str) -> str:
        """``frame`` with the prefix in front, once (a frame id that already has it is kept)."""
        f = frame.strip().strip("/")
        return f if not self.prefix or f.startswith(self.prefix) else self.prefix + f

    @property
    def odom_id(self) -> str:
        return self.apply(self.odom)

    @property
    def base_id(self) -> str:
        return self.apply(self.base)

    def cameras(self, left_header: str, right_header: str) -> tuple[str, str]:
        """(left, right) optical frame ids for images whose headers say ``left_header``, ``right_header``."""
        return (self.apply(self.left or left_header or "camera_left_optical"),
                self.apply(self.right or right_header or "camera_right_optical"))


def transform_to_T(tr) -> np.ndarray:
    """geometry_msgs/Transform -> (4, 4) pose of the child in the parent."""
    q = tr.rotation
    n = float(np.sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z))
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion ({q.x}, {q.y}, {q.z}, {q.w}) has no direction")
    R = R_from_quat(np.array([q.w, q.x, q.y, q.z]) / n)
    return make_T(R, np.array([tr.translation.x, tr.translation.y, tr.translation.z], dtype=np.float64))


def T_left_right(calib: StereoCalibration) -> np.ndarray:
    """Pose (4, 4) of the raw right optical frame in the raw left one, from camera_info R and P:
    the rectified right camera sits at x = baseline in the rectified left frame, same axes."""
    R1, R2 = calib.left.R, calib.right.R
    return make_T(R1.T @ R2, R1.T @ np.array([calib.baseline_m, 0.0, 0.0]))


class StaticTree:
    """The static transforms others publish on /tf_static: child -> (parent, T_parent_child).
    Our own transforms coming back are recognised (same parent, same value) and left out."""

    def __init__(self):
        self.edges: dict[str, tuple[str, np.ndarray]] = {}
        self.ours: dict[str, tuple[str, np.ndarray]] = {}

    def add(self, msg) -> list[str]:
        """Take one TFMessage; returns the child frames that came from another publisher."""
        new = []
        for t in msg.transforms:
            parent, child = t.header.frame_id.strip("/"), t.child_frame_id.strip("/")
            try:
                T = transform_to_T(t.transform)
            except ValueError:
                continue
            mine = self.ours.get(child)
            if mine is not None and mine[0] == parent and np.allclose(mine[1], T, atol=1e-9):
                continue
            self.edges[child] = (parent, T)
            new.append(child)
        return new

    def lookup(self, parent: str, child: str) -> np.ndarray | None:
        """T_parent_child through the chain of static parents above ``child``; None without one."""
        T, frame = np.eye(4), child
        for _ in range(MAX_CHAIN):
            if frame == parent:
                return T
            edge = self.edges.get(frame)
            if edge is None:
                return None
            frame, T = edge[0], edge[1] @ T
        return None


class CameraMount:
    """Where the left camera sits on the base, and what the node puts on /tf_static.

    The mount is ``T_base_cam`` (node.base_T_camera) until /tf_static from another node (a URDF)
    holds a chain base -> left camera, which then replaces it. ``static_transforms`` gives what to
    send: base -> left camera (unless others publish it) and left -> right camera (from camera_info,
    unless already there), only when it changed since the last send. Thread-safe."""

    def __init__(self, base_frame: str, T_base_cam: np.ndarray, log):
        self.base, self.T_base_cam, self.source = base_frame, T_base_cam, "parameter node.base_T_camera"
        self.tree = StaticTree()
        self.cam_frames: tuple[str, str] | None = None   # (left, right) optical frame ids, from the first pair
        self._sent = None                                # {child: (parent, T)} last sent on /tf_static
        self._log = log
        self._lock = threading.Lock()

    def on_tf_static(self, msg) -> None:
        """Static transforms of other nodes: a base -> left camera chain replaces the parameter."""
        with self._lock:
            if self.tree.add(msg) and self.cam_frames is not None:
                self._resolve()

    def _resolve(self) -> bool:
        """Take the mount from /tf_static when it holds base -> left camera (lock held); True if so."""
        left = self.cam_frames[0]
        T = self.tree.lookup(self.base, left)
        if T is None:
            return False
        if self.source != "/tf_static" or not np.allclose(T, self.T_base_cam, atol=1e-9):
            self.T_base_cam, self.source = T, "/tf_static"
            q = quat_from_R(T[:3, :3])  # w, x, y, z
            self._log(f"camera mount {self.base} -> {left} taken from /tf_static (xyz {np.round(T[:3, 3], 4).tolist()}, "
                      f"quat xyzw {[round(float(v), 4) for v in (q[1], q[2], q[3], q[0])]}); node.base_T_camera is not used")
        return True

    def static_transforms(self, frames: tuple[str, str], calib: StereoCalibration | None):
        """{child: (parent, T)} to send on /tf_static for the camera ``frames`` (left, right), or None
        when nothing changed since the last send."""
        with self._lock:
            if self.cam_frames is None:
                self.cam_frames = frames
            left, right = self.cam_frames
            want = {}
            if not self._resolve():
                want[left] = (self.base, self.T_base_cam)
            if right != left and calib is not None and self.tree.lookup(left, right) is None \
                    and right not in self.tree.edges:
                want[right] = (left, T_left_right(calib))
            sent = self._sent
            if sent is not None and sent.keys() == want.keys() and all(
                    sent[k][0] == want[k][0] and np.allclose(sent[k][1], want[k][1]) for k in want):
                return None
            self.tree.ours.update(want)
            self._sent = want
        if sent is None:
            self._log(f"/tf_static: {', '.join(f'{p} -> {c}' for c, (p, _T) in want.items()) or 'nothing'}"
                      f" (camera mount from {self.source})")
        return want
