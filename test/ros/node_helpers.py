"""Helpers for the fpc_vo node tests: a small generated stereo sequence (rendered once per
process), message builders, and bounded spin loops on a private rclpy Context."""
from __future__ import annotations

import os
import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from fpc_ros.core.calibration import StereoCalibration

#: the node tests' DDS settings
LOCALHOST = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}

#: Domain ids. Every ROS test names a fixed *slot* (FIRST_SLOT .. FIRST_SLOT + SLOTS - 1, one per
#: test or pair of tests that may talk) and gets its real domain id from domain_id(slot). The slots
#: are a block of SLOTS consecutive ids; ROS_DOMAIN_ID (as set when the suite starts) picks the
#: block, so two copies of the suite started with different ROS_DOMAIN_ID (modulo BLOCKS) never
#: share a domain. Unset (or 0) gives ids 40-71, the suite's historical ids, away from the default 0.
FIRST_SLOT = 40
SLOTS = 32
#: the ring of ids used: 1..BLOCKS * SLOTS (224, under Fast DDS's limit of 232 with default ports)
BLOCKS = 7
#: ROS_DOMAIN_ID as the suite was started, read once: tests set the variable for the programs they start
SUITE_DOMAIN_ID = os.environ.get("ROS_DOMAIN_ID", "")


def suite_block(env_value: str | None = None) -> int:
    """The block index 0..BLOCKS-1 chosen by ROS_DOMAIN_ID (``env_value``; default: as the suite started)."""
    text = (SUITE_DOMAIN_ID if env_value is None else env_value).strip()
    if not text:
        return 0
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"ROS_DOMAIN_ID: '{text}' is not an integer") from None
    if value < 0:
        raise ValueError(f"ROS_DOMAIN_ID: must be >= 0, got {value}")
    return value % BLOCKS


def domain_id(slot: int, env_value: str | None = None) -> int:
    """The real ROS domain id of a test's ``slot`` (FIRST_SLOT..FIRST_SLOT+SLOTS-1) in this copy's block."""
    k = int(slot) - FIRST_SLOT
    if not 0 <= k < SLOTS:
        raise ValueError(f"domain slot {slot}: must be in {FIRST_SLOT}..{FIRST_SLOT + SLOTS - 1} "
                         f"(add slots in test/ros/node_helpers.py)")
    return 1 + (FIRST_SLOT - 1 + SLOTS * suite_block(env_value) + k) % (BLOCKS * SLOTS)


@dataclass
class Sequence:
    calib: StereoCalibration
    stamps_ns: np.ndarray
    frames: list          # [(left, right)] (H, W) uint8, raw (distorted) drone images
    T_world_cam: np.ndarray  # (N, 4, 4) exact ground truth of the left camera


#: the node tests' sequence: EuRoC-like raw stereo (radial-tangential distortion, 20 Hz) from the
#: project's renderer; supersample 1 and small textures keep rendering to a few seconds
DRONE = dict(n_frames=30, width=320, height=240, seed=1, supersample=1, texture_size=256)


def as_sequence(seq) -> Sequence:
    """A StereoSequence (e.g. conftest's render_cached) -> Sequence with frames in memory."""
    frames = [(lf, rf) for _s, lf, rf in seq.frames()]
    return Sequence(seq.calib, np.asarray(seq.stamps_ns), frames, seq.ground_truth.T_world_cam)


def camera_infos(calib: StereoCalibration, stamp_ns: int):
    from fpc_ros.ros.convert import calibration_to_camera_info
    return (calibration_to_camera_info(calib.left, stamp_ns, "camera_left_optical"),
            calibration_to_camera_info(calib.right, stamp_ns, "camera_right_optical"))


@contextmanager
def ros_context(slot: int):
    """A private, initialised rclpy Context on the domain of ``slot`` (see domain_id) with localhost
    discovery; shut down after."""
    import rclpy

    old = {k: os.environ.get(k) for k in LOCALHOST}
    os.environ.update(LOCALHOST)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id(slot))
    try:
        yield ctx
    finally:
        ctx.try_shutdown()
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def spin_until(executor, cond, timeout_s: float = 10.0, step_s: float = 0.02) -> bool:
    """Spin ``executor`` until ``cond()`` is true or ``timeout_s`` passed; returns cond()."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        executor.spin_once(timeout_sec=step_s)
    return bool(cond())


def diag_values(status) -> dict:
    """DiagnosticStatus -> {key: value}."""
    return {kv.key: kv.value for kv in status.values}


class Harness:
    """fpc_vo (in this process) plus a tester node that publishes stereo input and records every
    output, both on one executor of the private Context ``ctx``."""

    def __init__(self, ctx, overrides=None, input_ns: str = "stereo", image: str = "image_raw",
                 subscribe=("odom", "pose", "path", "keypoints/image", "matches/image", "heatmap/image",
                            "landmarks", "/diagnostics"), **node_kw):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import Odometry, Path
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import CameraInfo, Image, PointCloud2

        from fpc_ros.ros.node import FpcVoNode

        params = {"frontend": "classical", "node.image_qos": "reliable", "node.qos_depth": 50}
        params.update(overrides or {})
        self.node = FpcVoNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()],
                              **node_kw)
        self.tester = rclpy.create_node("fpc_vo_tester", context=ctx)
        pre = f"{input_ns}/" if input_ns else ""
        t = self.tester
        self.pub = {"left": t.create_publisher(Image, f"{pre}left/{image}", 50),
                    "right": t.create_publisher(Image, f"{pre}right/{image}", 50),
                    "left_info": t.create_publisher(CameraInfo, f"{pre}left/camera_info", 50),
                    "right_info": t.create_publisher(CameraInfo, f"{pre}right/camera_info", 50)}
        types = {"odom": Odometry, "pose": PoseStamped, "path": Path, "keypoints/image": Image,
                 "matches/image": Image, "heatmap/image": Image, "landmarks": PointCloud2,
                 "/diagnostics": DiagnosticArray}
        self.got = {k: [] for k in subscribe}
        for k in subscribe:
            t.create_subscription(types[k], k, self.got[k].append, 100)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(t)
        ok = spin_until(self.ex, lambda: all(p.get_subscription_count() > 0 for p in self.pub.values())
                        and self.node._out.odom.get_subscription_count() > 0, 10)
        assert ok, "discovery between the tester and fpc_vo did not complete"

    def publish_infos(self, calib, stamp_ns: int, left=None, right=None):
        li, ri = camera_infos(calib, stamp_ns)
        self.pub["left_info"].publish(left or li)
        self.pub["right_info"].publish(right or ri)

    def publish_pair(self, stamp_ns: int, left, right, enc: str = "mono8", calib=None):
        from fpc_ros.ros.convert import array_to_image
        if calib is not None:
            self.publish_infos(calib, stamp_ns)
        for side, img in (("left", left), ("right", right)):
            msg = img if not isinstance(img, np.ndarray) else array_to_image(img, enc, int(stamp_ns),
                                                                              f"camera_{side}_optical")
            self.pub[side].publish(msg)

    def spin_until(self, cond, timeout_s: float = 10.0) -> bool:
        return spin_until(self.ex, cond, timeout_s)

    def wait_counter(self, name: str, value: int, timeout_s: float = 10.0) -> bool:
        return self.spin_until(lambda: self.node.counters[name] >= value, timeout_s)

    def run(self, seq: Sequence, frames=None, timeout_s: float = 10.0) -> None:
        """Publish frames one at a time, each after the previous one's odom came back."""
        for k in (range(len(seq.frames)) if frames is None else frames):
            n = len(self.got["odom"])
            self.publish_pair(int(seq.stamps_ns[k]), *seq.frames[k], calib=seq.calib)
            assert self.spin_until(lambda: len(self.got["odom"]) > n, timeout_s), \
                f"no odom for frame {k}: {self.node.counters} {self.node.status_text} {self.node.reason}"

    def close(self):
        self.node.close()
        self.ex.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self.tester.destroy_node()
