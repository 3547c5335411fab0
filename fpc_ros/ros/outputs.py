"""What fpc_vo publishes for one processed pair: odom (with covariances and twist), pose, path, /tf,
landmarks and the overlays (keypoints, matches, heatmap), each only when someone listens where it
costs time. The node hands over the core's FrameResult and its rectified left image."""
from __future__ import annotations

import threading
import time
from collections import deque

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import Image, PointCloud2

from fpc_ros.ros import convert as cv
from fpc_ros.ros import tf as tfm


class Outputs:
    """The node's output publishers (relative names: odom, pose, path, keypoints/image, matches/image,
    heatmap/image, landmarks; with ``tf`` /tf and /tf_static), the camera ``mount`` they use and the
    path it keeps (``path_max_length`` poses)."""

    def __init__(self, node, path_max_length: int, mount: tfm.CameraMount, tf: bool,
                 frames: tfm.Frames = tfm.Frames()):
        self.node, self.frames = node, frames
        self.odom = node.create_publisher(Odometry, "odom", 10)
        self.pose = node.create_publisher(PoseStamped, "pose", 10)
        self.path_pub = node.create_publisher(Path, "path", 1)
        self.kp = node.create_publisher(Image, "keypoints/image", 2)
        self.matches = node.create_publisher(Image, "matches/image", 2)
        self.heat = node.create_publisher(Image, "heatmap/image", 2)
        self.cloud = node.create_publisher(PointCloud2, "landmarks", 2)
        self.mount = mount
        self.tf = node.create_publisher(tfm.TFMessage, "/tf", tfm.TF_QOS) if tf else None
        self.tf_static = node.create_publisher(tfm.TFMessage, "/tf_static", tfm.TF_STATIC_QOS) if tf else None
        self._lock = threading.Lock()
        self._path = deque(maxlen=max(1, int(path_max_length)))
        self._path_t = -1e9
        self._prev = None                       # (T_odom_base, stamp_ns) of the previous published frame

    @property
    def wants_heatmap(self) -> bool:
        return self.heat.get_subscription_count() > 0

    def resize_path(self, path_max_length: int) -> None:
        with self._lock:
            if max(1, int(path_max_length)) != self._path.maxlen:
                self._path = deque(self._path, maxlen=max(1, int(path_max_length)))

    def forget_motion(self) -> None:
        """The next frame has no predecessor (no twist): after a stream reset."""
        self._prev = None

    def publish(self, res, stamp_ns: int, lmsg, rmsg, calib, cov, motion_cov, left_rect, s: dict) -> None:
        """Publish one frame: ``res`` the core's FrameResult for the pair ``lmsg``, ``rmsg`` (their stamp
        and frame ids, prefixed by ``frames``), ``cov``/``motion_cov`` the accumulated pose covariance and the motion's
        (core.covariance.DriftCovariance, camera frame), ``left_rect`` the overlays' base image,
        ``s`` the node's parameters."""
        stamp, odom_f, base_f = lmsg.header.stamp, self.frames.odom_id, self.frames.base_id
        cam_f, right_f = self.frames.cameras(lmsg.header.frame_id, rmsg.header.frame_id)
        if self.tf_static is not None:
            want = self.mount.static_transforms((cam_f, right_f), calib)
            if want is not None:
                self.tf_static.publish(tfm.TFMessage(
                    transforms=[cv.transform_msg(stamp, parent, child, T) for child, (parent, T) in want.items()]))
        T_base_cam = self.mount.T_base_cam
        T_ob = cv.odom_from_camera(res.T_world_cam, T_base_cam)
        pose_cov, twist, twist_cov = cv.odometry_covariances(
            # the origin (first frame) has no estimate of its own: reported as unknown, as before
            T_ob, stamp_ns, res.covariance if cov is None or not cov.any() else cov, res.status == "LOST",
            T_base_cam, float(s["node.lost_covariance"]), self._prev, motion_cov)
        self._prev = (T_ob, stamp_ns)
        self.odom.publish(cv.odometry_msg(stamp, odom_f, base_f, T_ob, pose_cov, twist, twist_cov))
        ps = cv.pose_stamped_msg(stamp, odom_f, T_ob)
        self.pose.publish(ps)
        if int(s["node.path_max_length"]) > 0:
            self._publish_path(ps, stamp, odom_f, float(s["node.path_period_s"]))
        if self.tf is not None:
            self.tf.publish(tfm.TFMessage(transforms=[cv.transform_msg(stamp, odom_f, base_f, T_ob)]))
        if self.cloud.get_subscription_count() > 0:
            self.cloud.publish(cv.xyz_to_cloud(res.landmarks_cam, stamp, cam_f))
        if left_rect is not None and self.kp.get_subscription_count() > 0:
            img = cv.keypoint_overlay(left_rect, res.keypoints_xy, res.keypoint_state)
            self.kp.publish(cv.array_to_image(img, "bgr8", stamp, cam_f))
        if left_rect is not None and self.matches.get_subscription_count() > 0:
            self.matches.publish(cv.array_to_image(cv.matches_overlay(left_rect, res.matches_xy), "bgr8", stamp, cam_f))
        if res.heatmap is not None and self.wants_heatmap:
            self.heat.publish(cv.array_to_image(cv.heatmap_overlay(res.heatmap), "bgr8", stamp, cam_f))

    def _publish_path(self, ps, stamp, odom_f: str, period_s: float) -> None:
        """Keep the pose; publish the path at most every ``period_s`` and only while subscribed (a
        long path costs milliseconds to serialise)."""
        now = time.monotonic()
        with self._lock:
            self._path.append(ps)
            if now - self._path_t < period_s or self.path_pub.get_subscription_count() == 0:
                return
            path = Path(header=cv.make_header(stamp, odom_f), poses=list(self._path))
            self._path_t = now
        self.path_pub.publish(path)
