"""fpc_vo: the ROS 2 node. Stereo images and camera_info in; odometry, pose, path, overlays,
landmarks and diagnostics out. The node holds no algorithm: it converts messages, pairs them,
hands the newest pair to a worker thread that runs ``StereoOdometry.step``, and publishes.

Topics (relative names, remappable with --ros-args -r):
  in   <input_namespace>/{left,right}/image_raw (image_rect with node.rectified_input),
       <input_namespace>/{left,right}/camera_info   (input_namespace defaults to 'stereo')
  out  odom, pose, path, keypoints/image, matches/image, heatmap/image, landmarks, /diagnostics,
       /tf (odom -> base_link) and /tf_static (base_link -> left and right optical frames)
  srv  ~/reset (std_srvs/Trigger)
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
import traceback
from collections import deque

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, PointCloud2
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from std_srvs.srv import Trigger

from fpc_ros.core import config as cfgmod
from fpc_ros.core.covariance import DriftCovariance
from fpc_ros.core.stamps import stamp_to_ns
from fpc_ros.errors import FpcError, InputError, run_cli
from fpc_ros.ros import convert as cv
from fpc_ros.ros import diagnostics as dg
from fpc_ros.ros import params as pm
from fpc_ros.ros import tf as tfm
from fpc_ros.ros import transport
from fpc_ros.ros.fifo import FifoSlot, LatestSlot
from fpc_ros.ros.pairing import StereoPairer
from fpc_ros.ros.stats import RateMeter, WindowStats

NODE_NAME = "fpc_vo"
#: stamp-to-publish latencies beyond this are stamps of another clock, not latency (diagnostics skip them)
MAX_STAMP_LATENCY_MS = 60_000.0
def default_frontend_factory(config):
    """The front end the config names (loads the ONNX model once, at start-up)."""
    from fpc_ros.core.frontends import make_frontend
    return make_frontend(config)


def default_pipeline_factory(calib, config, frontend):
    """StereoOdometry over ``calib``; ``frontend`` is reused (re-wrapped when keypoint knobs changed)."""
    from fpc_ros.core.frontends import HeatmapFrontend
    from fpc_ros.core.odometry import StereoOdometry
    if frontend is not None and getattr(frontend, "cfg", config.keypoints) != config.keypoints:
        frontend = (HeatmapFrontend(frontend.model, config.keypoints) if isinstance(frontend, HeatmapFrontend)
                    else default_frontend_factory(config))
    return StereoOdometry(calib, config, frontend)


class FpcVoNode(Node):
    """The fpc_vo node. ``frontend_factory(config)`` builds the front end at start-up (a missing
    model fails here) and ``pipeline_factory(calib, config, frontend)`` the odometry whenever the
    calibration or a parameter changes; tests may pass their own. ``context``,
    ``parameter_overrides`` and ``cli_args`` go to rclpy's Node."""

    def __init__(self, *, context=None, parameter_overrides=None, cli_args=None, namespace=None,
                 frontend_factory=default_frontend_factory, pipeline_factory=default_pipeline_factory,
                 node_name: str = NODE_NAME):
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides,
                         cli_args=cli_args, namespace=namespace)
        self._factory = pipeline_factory
        try:
            self._declare_all()
            self._frontend = frontend_factory(self._config)
        except BaseException:
            self.destroy_node()
            raise
        s = self._p
        self._T_base_cam = cv.pose_to_T(s["node.base_T_camera"][:3], s["node.base_T_camera"][3:])
        self._lock = threading.RLock()          # guards pipeline, config, pose offset, path
        self._pipeline = None
        self._calib = None
        self._calib_key = None
        self._rect_maps = None
        self._config_dirty = False
        self._T_offset = np.eye(4)              # pose of the current pipeline's world in the first one
        self._T_world_cam = np.eye(4)           # last published camera pose
        self._prev_T_odom_base, self._prev_stamp_ns = None, None
        self._drift = DriftCovariance()         # pose covariance accumulated along the run (core/covariance.py)
        self._path = deque(maxlen=max(1, int(s["node.path_max_length"])))
        self._path_t = -1e9
        self._infos = {"left": None, "right": None}
        self.counters = dict.fromkeys(dg.COUNTERS, 0)
        self.last_result = None
        self.status_text, self.reason = "WAITING", "waiting for images"
        self.last_problem = ""
        self._diag_prev = {}
        self._last_image_t = None
        self._last_warn = {}
        self.rates = {k: RateMeter() for k in ("left", "right", "pairs", "processed")}
        self.t_process_ms, self.t_step_ms = WindowStats(), WindowStats()
        self.t_stamp_latency_ms, self.t_recv_latency_ms = WindowStats(), WindowStats()

        self._pairer = StereoPairer(int(round(s["node.pair_tolerance_ms"] * 1e6)), int(s["node.pair_buffer"]),
                                    int(round(s["node.max_stamp_gap_s"] * 1e9)))
        self._epoch = 0                         # pairer epoch the pipeline's state belongs to
        self._slot = LatestSlot() if s["node.queue"] == "newest" else FifoSlot(int(s["node.queue_size"]))
        self._make_io()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._work, name="fpc_vo_worker", daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"fpc_vo: frontend {self._config.frontend}, inputs {self.topics['left_image']} "
            f"{self.topics['right_image']} ({s['node.image_qos']}), pairing tolerance "
            f"{s['node.pair_tolerance_ms']} ms; waiting for camera_info")

    # --- parameters ------------------------------------------------------------------------
    def _declare_all(self) -> None:
        """Declare node.* and every core knob; bad values raise InputError with the reason."""
        self._p = {}
        self._core_specs = pm.core_param_specs()
        self._core_names = [sp.name for sp in self._core_specs]
        for spec in pm.node_param_specs() + self._core_specs:
            try:
                p = self.declare_parameter(spec.name, spec.default, pm.descriptor(spec))
            except InvalidParameterTypeException as e:
                raise InputError(f"parameter '{spec.name}': wrong type ({e}); expected "
                                 f"{type(spec.default).__name__} like the default {spec.default!r}") from None
            except (InvalidParameterValueException, ParameterException) as e:
                bounds = f" (must be {spec.bounds})" if spec.bounds else ""
                raise InputError(f"parameter '{spec.name}': value refused{bounds}: {e}") from None
            self._p[spec.name] = p.value
            if spec.name.startswith("node."):
                pm.check_node_value(spec.name, p.value)
        self._config = cfgmod.params_to_config({n: self._p[n] for n in self._core_names}, "ROS parameters")

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Refuse bad values with the reason; accepted core changes re-initialise the pipeline
        on the next frame (at the current pose)."""
        new = dict(self._p)
        for prm in params:
            if prm.name in ("use_sim_time",):
                continue
            if prm.name not in new:
                return SetParametersResult(successful=False, reason=f"unknown parameter '{prm.name}'")
            new[prm.name] = prm.value
        try:
            for prm in params:
                if prm.name.startswith("node."):
                    pm.check_node_value(prm.name, prm.value)
            cfg = cfgmod.params_to_config({n: new[n] for n in self._core_names}, "parameter update")
        except FpcError as e:
            return SetParametersResult(successful=False, reason=str(e))
        with self._lock:
            changed_core = cfg != self._config
            self._p = new
            if changed_core:
                self._config, self._config_dirty = cfg, True
            self._pairer.tolerance_ns = int(round(new["node.pair_tolerance_ms"] * 1e6))
            if int(new["node.path_max_length"]) != self._path.maxlen:
                self._path = deque(self._path, maxlen=max(1, int(new["node.path_max_length"])))
        if changed_core:
            self.get_logger().info("parameters changed: the pipeline re-initialises at the current pose")
        return SetParametersResult(successful=True)

    # --- topics ----------------------------------------------------------------------------
    def _make_io(self) -> None:
        s = self._p
        ns = s["node.input_namespace"].strip("/")
        pre = f"{ns}/" if ns else ""
        img = "image_rect" if s["node.rectified_input"] else "image_raw"
        sub = "/compressed" if s["node.image_transport"] == "compressed" else ""
        img_type = CompressedImage if sub else Image
        self.topics = {"left_image": f"{pre}left/{img}{sub}", "right_image": f"{pre}right/{img}{sub}",
                       "left_info": f"{pre}left/camera_info", "right_info": f"{pre}right/camera_info"}
        if s["node.image_qos"] == "reliable":
            qin = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(s["node.qos_depth"]),
                             reliability=ReliabilityPolicy.RELIABLE)
        else:
            qin = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(s["node.qos_depth"]),
                             reliability=qos_profile_sensor_data.reliability,
                             durability=qos_profile_sensor_data.durability)
        for side in ("left", "right"):
            # samples the middleware lost (reader queue full, best effort) are counted too, where the rmw reports them
            ev = SubscriptionEventCallbacks(message_lost=lambda st, sd=side: self._on_lost(sd, st))
            self.create_subscription(img_type, self.topics[f"{side}_image"], lambda m, sd=side: self._on_image(sd, m), qin,
                                     event_callbacks=ev)
        self.create_subscription(CameraInfo, self.topics["left_info"], lambda m: self._on_info("left", m), qin)
        self.create_subscription(CameraInfo, self.topics["right_info"], lambda m: self._on_info("right", m), qin)
        self.pub_odom = self.create_publisher(Odometry, "odom", 10)
        self.pub_pose = self.create_publisher(PoseStamped, "pose", 10)
        self.pub_path = self.create_publisher(Path, "path", 1)
        self.pub_kp = self.create_publisher(Image, "keypoints/image", 2)
        self.pub_matches = self.create_publisher(Image, "matches/image", 2)
        self.pub_heat = self.create_publisher(Image, "heatmap/image", 2)
        self.pub_cloud = self.create_publisher(PointCloud2, "landmarks", 2)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_timer(float(s["node.diagnostics_period_s"]), self.publish_diagnostics)
        self.pub_tf = self.pub_tf_static = None
        self._static_tree = tfm.StaticTree()
        self._mount_source = "parameter node.base_T_camera"
        self._static_sent = None                 # {child: (parent, T)} last sent on /tf_static
        self._cam_frames = None                  # (left, right) optical frame ids, from the first pair
        if s["node.publish_tf"]:
            if tfm.TFMessage is None:
                self.get_logger().warning("node.publish_tf is true but tf2_msgs is not importable: no /tf, "
                                          "no /tf_static (launch_scripts/build_tf2_msgs.sh builds it into the venv)")
            else:
                self.pub_tf = self.create_publisher(tfm.TFMessage, "/tf", tfm.TF_QOS)
                self.pub_tf_static = self.create_publisher(tfm.TFMessage, "/tf_static", tfm.TF_STATIC_QOS)
                self.create_subscription(tfm.TFMessage, "/tf_static", self._on_tf_static, tfm.TF_STATIC_QOS)

    def _warn(self, key: str, text: str, period_s: float = 5.0, error: bool = False) -> None:
        """Log at most once per ``period_s`` per ``key`` (bad input comes at camera rate)."""
        now = time.monotonic()
        if now - self._last_warn.get(key, -1e9) >= period_s:
            self._last_warn[key] = now
            if error:  # two call sites: rclpy refuses one site logging at two severities
                self.get_logger().error(text)
            else:
                self.get_logger().warning(text)

    def _on_lost(self, side: str, status) -> None:
        self.counters[f"dds_lost_{side}"] = int(status.total_count)

    def _on_info(self, side: str, msg: CameraInfo) -> None:
        self._infos[side] = msg

    def _on_image(self, side: str, msg: Image) -> None:
        self.rates[side].tick()
        self._last_image_t = time.monotonic()
        pair = self._pairer.push(side, stamp_to_ns(msg.header.stamp), msg)
        c = self._pairer.counters
        self.counters["unpaired_left"], self.counters["unpaired_right"] = c.unpaired["left"], c.unpaired["right"]
        self.counters["duplicates"] = c.duplicates["left"] + c.duplicates["right"]
        why = self._pairer.take_reset()
        if why is not None:  # one line per discontinuity; the worker resets the odometry on the new epoch
            self.counters["stream_resets"] = c.resets
            self.get_logger().warning(f"{self.topics[f'{side}_image']}: {why}; pairing and odometry reset "
                                      f"(stream reset {c.resets})")
        if pair is not None:
            self.rates["pairs"].tick()
            if self._slot.put((pair[0], pair[1], pair[2], time.monotonic(), pair[3])):
                self.counters["dropped"] = self._slot.dropped

    # --- processing ------------------------------------------------------------------------
    def _work(self) -> None:
        while not self._stop.is_set():
            item = self._slot.take(timeout_s=0.1)
            if item is None:
                continue
            try:
                self.process_pair(*item)
            except Exception as e:  # a bug must not kill the worker silently: report and go on
                if not self.context.ok():  # shutting down (SIGINT): the publishers are gone, not a fault
                    return
                self.counters["step_errors"] += 1
                self.last_problem = f"{type(e).__name__}: {e}"
                self.status_text, self.reason = "ERROR", self.last_problem
                self._warn("worker", f"processing failed: {e}\n{traceback.format_exc()}", error=True)

    def _calibration(self, image_shape: tuple) -> bool:
        """Build or refresh the pipeline from the latest camera_info pair; False when unusable.
        ``image_shape`` (H, W) of the images: a camera_info of another size is refused before any
        map is built (memory stays bounded whatever its header claims)."""
        li, ri = self._infos["left"], self._infos["right"]
        if li is None or ri is None:
            self.counters["no_camera_info"] += 1
            missing = [self.topics[f"{k}_info"] for k in ("left", "right") if self._infos[k] is None]
            self.status_text, self.reason = "WAITING", f"no camera_info yet on {', '.join(missing)}"
            self._warn("no_info", f"skipping frames: {self.reason}")
            return False
        h_img, w_img = image_shape
        for side, info in (("left", li), ("right", ri)):
            if (int(info.width), int(info.height)) != (int(w_img), int(h_img)):
                self.counters["size_mismatch"] += 1
                self.status_text, self.reason = "ERROR", (
                    f"{self.topics[f'{side}_image']}: image is {w_img}x{h_img} but {self.topics[f'{side}_info']} "
                    f"says {info.width}x{info.height}; no rectification map is built until they agree")
                self.last_problem = self.reason
                self._warn("info_size", f"skipping frames: {self.reason}", error=True)
                return False
        key = (cv.camera_info_key(li), cv.camera_info_key(ri))
        if key == self._calib_key:
            if self._pipeline is None:  # this calibration was refused already
                self.counters["bad_calibration"] += 1
                self.status_text = "ERROR"
                self._warn("bad_calib", f"skipping frames: {self.reason}")
            return self._pipeline is not None
        first = self._calib_key is None
        self._calib_key = key
        try:
            calib = cv.stereo_from_camera_infos(li, ri, self.topics["left_info"], self.topics["right_info"],
                                                rectified_input=bool(self._p["node.rectified_input"]))
            with self._lock:
                self._calib = calib
                self._rect_maps = None if calib.is_rectified else calib.rectification_maps()[:2]
                self._rebuild(f"calibration {'received' if first else 'changed'}: "
                              f"{calib.image_size[0]}x{calib.image_size[1]}, fx {calib.fx_px:.2f} px, "
                              f"baseline {calib.baseline_m:.4f} m, {'rectified' if calib.is_rectified else 'raw'}")
        except FpcError as e:
            with self._lock:
                self._pipeline = None
            self.counters["bad_calibration"] += 1
            self.status_text, self.reason = "ERROR", f"bad camera_info: {e}"
            self._warn("bad_calib_new", f"skipping frames until camera_info changes: {self.reason}", error=True)
            return False
        if not first:
            self.counters["calibration_changes"] += 1
        return True

    def _rebuild(self, why: str) -> None:
        """(Re)create the pipeline; the pose continues from the last published one."""
        self._pipeline = self._factory(self._calib, self._config, self._frontend)
        self._frontend = getattr(self._pipeline, "frontend", self._frontend)
        self._T_offset = self._T_world_cam.copy()
        self._config_dirty = False
        self.counters["reinitialisations"] += 1
        self.get_logger().info(f"{why}; pipeline (re)initialised at the current pose")

    def _images(self, lmsg: Image, rmsg: Image):
        """Both images as gray uint8, or None after counting why not."""
        out = []
        for side, msg in (("left", lmsg), ("right", rmsg)):
            topic = self.topics[f"{side}_image"]
            if isinstance(msg, CompressedImage):
                try:
                    out.append(cv.compressed_to_gray(msg, topic, int(self._p["node.mono16_shift"])))
                except InputError as e:
                    self.counters["bad_image"] += 1
                    self.last_problem = str(e)
                    self._warn("img", f"skipping frame: {e}")
                    return None
                continue
            if msg.encoding not in cv.ENCODINGS:
                self.counters["bad_encoding"] += 1
                self.last_problem = f"{topic}: encoding '{msg.encoding}' is not supported ({', '.join(cv.ENCODINGS)})"
                self._warn("enc", f"skipping frame: {self.last_problem}")
                return None
            try:
                out.append(cv.image_to_gray(msg, topic, int(self._p["node.mono16_shift"])))
            except InputError as e:
                self.counters["bad_image"] += 1
                self.last_problem = str(e)
                self._warn("img", f"skipping frame: {e}")
                return None
        if out[0].shape != out[1].shape:
            self.counters["size_mismatch"] += 1
            self.last_problem = (f"left image {out[0].shape[1]}x{out[0].shape[0]} and right image "
                           f"{out[1].shape[1]}x{out[1].shape[0]} differ")
            self._warn("size", f"skipping frame: {self.last_problem}")
            return None
        return out

    def process_pair(self, stamp_ns: int, lmsg: Image, rmsg: Image, t_recv: float, epoch: int = 0) -> None:
        """Convert, run one odometry step and publish everything for one stereo pair (``epoch``: the
        pairer's; a newer one than the pipeline's resets the odometry first)."""
        t0 = time.perf_counter()
        imgs = self._images(lmsg, rmsg)
        if imgs is None or not self._calibration(imgs[0].shape):
            return
        left, right = imgs
        w, h = self._calib.image_size
        if left.shape != (h, w):
            self.counters["size_mismatch"] += 1
            self.last_problem = (f"{self.topics['left_image']}: image is {left.shape[1]}x{left.shape[0]} but "
                           f"{self.topics['left_info']} says {w}x{h}")
            self._warn("size_info", f"skipping frame: {self.last_problem}")
            return
        want_heat = self.pub_heat.get_subscription_count() > 0
        with self._lock:
            if self._config_dirty:
                try:
                    self._rebuild("parameters changed")
                except FpcError as e:  # keep the running pipeline
                    self._config_dirty = False
                    self.counters["step_errors"] += 1
                    self.last_problem = f"parameters could not be applied, the previous pipeline runs on: {e}"
                    self.get_logger().error(self.last_problem)
            if epoch != self._epoch:  # the stream restarted or jumped: start over at the current pose
                self._epoch = epoch
                self._pipeline.reset()
                self._prev_T_odom_base, self._prev_stamp_ns = None, None
            try:
                t_step = time.perf_counter()
                res = self._pipeline.step(stamp_ns, left, right, want_heatmap=want_heat)
                self.t_step_ms.add((time.perf_counter() - t_step) * 1e3)
            except InputError as e:
                self.counters["step_errors"] += 1
                self.last_problem = str(e)
                self._warn("step", f"frame {stamp_ns} refused: {e}")
                return
            T_world_cam = self._T_offset @ np.asarray(res.T_world_cam, dtype=np.float64)
            self._T_world_cam = T_world_cam
            # the published pose continues across resets, so its uncertainty does too
            cov, motion_cov = self._drift.update(T_world_cam, res.covariance, bool(res.is_keyframe),
                                                 getattr(res.status, "name", "") != "LOST")
        self.last_result = res
        self.counters["processed"] += 1
        status = getattr(res.status, "name", str(res.status))
        if status == "LOST":
            self.counters["lost"] += 1
        self.status_text, self.reason = status, res.reason
        self._publish(res, stamp_ns, lmsg, left, T_world_cam, rmsg, cov, motion_cov)
        self.rates["processed"].tick()
        self.t_process_ms.add((time.perf_counter() - t0) * 1e3)
        # against the node's clock (sim time with use_sim_time); a stamp from another epoch (a dataset's
        # replayed stamps without /clock) says nothing about latency and is left out
        lat_ms = (self.get_clock().now().nanoseconds - stamp_ns) * 1e-6
        if -1e3 < lat_ms < MAX_STAMP_LATENCY_MS:
            self.t_stamp_latency_ms.add(lat_ms)
        self.t_recv_latency_ms.add((time.monotonic() - t_recv) * 1e3)

    # --- outputs ---------------------------------------------------------------------------
    def _publish(self, res, stamp_ns: int, lmsg: Image, left: np.ndarray, T_world_cam: np.ndarray,
                 rmsg: Image | None = None, cov: np.ndarray | None = None, motion_cov: np.ndarray | None = None) -> None:
        s = self._p
        stamp = lmsg.header.stamp
        odom_f, base_f = s["node.odom_frame_id"], s["node.base_frame_id"]
        cam_f = s["node.camera_frame_id"] or lmsg.header.frame_id or "camera_left_optical"
        if self.pub_tf_static is not None:
            self._send_static(lmsg, rmsg)
        T_ob = cv.odom_from_camera(T_world_cam, self._T_base_cam)
        lost = getattr(res.status, "name", "") == "LOST"
        prev = None if self._prev_T_odom_base is None else (self._prev_T_odom_base, self._prev_stamp_ns)
        pose_cov, twist, twist_cov = cv.odometry_covariances(
            # the origin (first frame) has no estimate of its own: reported as unknown, as before
            T_ob, stamp_ns, res.covariance if cov is None or not cov.any() else cov, lost, self._T_base_cam,
            float(s["node.lost_covariance"]), prev, motion_cov)
        self._prev_T_odom_base, self._prev_stamp_ns = T_ob, stamp_ns
        self.pub_odom.publish(cv.odometry_msg(stamp, odom_f, base_f, T_ob, pose_cov, twist, twist_cov))
        ps = cv.pose_stamped_msg(stamp, odom_f, T_ob)
        self.pub_pose.publish(ps)
        if int(s["node.path_max_length"]) > 0:
            now = time.monotonic()
            with self._lock:
                self._path.append(ps)
                due = now - self._path_t >= float(s["node.path_period_s"])
                if due and self.pub_path.get_subscription_count() > 0:
                    path = Path(header=cv.make_header(stamp, odom_f), poses=list(self._path))
                    self._path_t = now
                else:
                    path = None
            if path is not None:
                self.pub_path.publish(path)
        if self.pub_tf is not None:
            self.pub_tf.publish(tfm.TFMessage(transforms=[cv.transform_msg(stamp, odom_f, base_f, T_ob)]))
        if self.pub_cloud.get_subscription_count() > 0:
            self.pub_cloud.publish(cv.xyz_to_cloud(res.landmarks_cam, stamp, cam_f))
        want_kp = self.pub_kp.get_subscription_count() > 0
        want_m = self.pub_matches.get_subscription_count() > 0
        if want_kp or want_m:
            rect = self._rectified_left(left)
            if want_kp:
                img = cv.keypoint_overlay(rect, res.keypoints_xy, res.keypoint_state)
                self.pub_kp.publish(cv.array_to_image(img, "bgr8", stamp, cam_f))
            if want_m:
                img = cv.matches_overlay(rect, res.matches_xy)
                self.pub_matches.publish(cv.array_to_image(img, "bgr8", stamp, cam_f))
        if res.heatmap is not None and self.pub_heat.get_subscription_count() > 0:
            self.pub_heat.publish(cv.array_to_image(cv.heatmap_overlay(res.heatmap), "bgr8", stamp, cam_f))

    # --- TF ------------------------------------------------------------------------------
    def _frames(self, lmsg: Image, rmsg: Image | None) -> tuple[str, str]:
        """(left, right) optical frame ids: node.camera_frame_id or the images' header frame ids."""
        left = self._p["node.camera_frame_id"] or lmsg.header.frame_id or "camera_left_optical"
        right = (rmsg.header.frame_id if rmsg is not None else "") or "camera_right_optical"
        return left.strip("/"), right.strip("/")

    def _on_tf_static(self, msg) -> None:
        """Static transforms of other nodes (a URDF): a base -> left camera chain replaces node.base_T_camera."""
        with self._lock:
            if self._static_tree.add(msg) and self._cam_frames is not None:
                self._resolve_mount()

    def _resolve_mount(self) -> bool:
        """Take the camera mount from /tf_static when it holds base -> left camera (lock held); True if so."""
        base, left = self._p["node.base_frame_id"], self._cam_frames[0]
        T = self._static_tree.lookup(base, left)
        if T is None:
            return False
        if self._mount_source != "/tf_static" or not np.allclose(T, self._T_base_cam, atol=1e-9):
            self._T_base_cam, self._mount_source = T, "/tf_static"
            q = cv.T_to_pose(T).orientation
            self.get_logger().info(
                f"camera mount {base} -> {left} taken from /tf_static (xyz {np.round(T[:3, 3], 4).tolist()}, "
                f"quat xyzw {[round(v, 4) for v in (q.x, q.y, q.z, q.w)]}); node.base_T_camera is not used")
        return True

    def _send_static(self, lmsg: Image, rmsg: Image | None) -> None:
        """/tf_static: base -> left camera (unless /tf_static already has it) and left -> right camera
        (from camera_info, unless already there); sent again only when it changes."""
        with self._lock:
            if self._cam_frames is None:
                self._cam_frames = self._frames(lmsg, rmsg)
            left, right = self._cam_frames
            base = self._p["node.base_frame_id"]
            want = {}
            if not self._resolve_mount():
                want[left] = (base, self._T_base_cam)
            if right != left and self._calib is not None and self._static_tree.lookup(left, right) is None \
                    and right not in self._static_tree.edges:
                want[right] = (left, tfm.T_left_right(self._calib))
            sent = self._static_sent
            if sent is not None and sent.keys() == want.keys() and all(
                    sent[k][0] == want[k][0] and np.allclose(sent[k][1], want[k][1]) for k in want):
                return
            self._static_tree.ours.update(want)
            self._static_sent = want
        stamp = lmsg.header.stamp
        self.pub_tf_static.publish(tfm.TFMessage(
            transforms=[cv.transform_msg(stamp, parent, child, T) for child, (parent, T) in want.items()]))
        if sent is None:
            self.get_logger().info(f"/tf_static: {', '.join(f'{p} -> {c}' for c, (p, _T) in want.items()) or 'nothing'}"
                                   f" (camera mount from {self._mount_source})")

    def _rectified_left(self, left: np.ndarray) -> np.ndarray:
        """The left image in the rectified geometry the keypoints live in (overlays only)."""
        maps = self._rect_maps
        if maps is None:
            return left
        import cv2
        return cv2.remap(left, maps[0], maps[1], cv2.INTER_LINEAR)

    # --- service and diagnostics -----------------------------------------------------------
    def _on_reset(self, request, response):
        with self._lock:
            if self._pipeline is None:
                response.success = False
                response.message = "no pipeline yet: waiting for camera_info and images"
                return response
            self._pipeline.reset()
            self.counters["resets"] += 1
        response.success = True
        response.message = "tracking restarts at the current pose"
        self.get_logger().info("reset: tracking restarts at the current pose")
        return response

    def diagnostics(self) -> DiagnosticStatus:
        """One DiagnosticStatus: rates, latencies, counts, status and reason. WARN when lost,
        waiting, or when input problems were counted since the previous call; ERROR on a bad
        calibration or a failed step."""
        c = dict(self.counters)
        new = {k: c[k] - self._diag_prev.get(k, 0) for k in dg.PROBLEM_COUNTERS if c[k] > self._diag_prev.get(k, 0)}
        self._diag_prev = c
        status, reason = self.status_text, self.reason
        idle = None if self._last_image_t is None else time.monotonic() - self._last_image_t
        if idle is not None and idle > max(2.0, 2 * float(self._p["node.diagnostics_period_s"])):
            status, reason = "WAITING", f"no images for {idle:.1f} s (last status {self.status_text}: {self.reason})"
        level, msg = dg.level_and_message(status, reason, new)
        pc = self._pairer.counters
        vals = {"status": status, "reason": reason, "last_problem": self.last_problem}
        vals.update(dg.timing_values(self.rates, {
            "processing_ms": self.t_process_ms, "step_ms": self.t_step_ms,
            "latency_stamp_to_publish_ms": self.t_stamp_latency_ms,
            "latency_receive_to_publish_ms": self.t_recv_latency_ms}))
        vals.update(received_left=pc.received["left"], received_right=pc.received["right"], paired=pc.paired)
        vals.update({k: c[k] for k in dg.COUNTERS})
        vals.update(dg.result_values(self.last_result))
        vals["frontend"] = self._config.frontend
        return dg.make_status(f"{self.get_name()}: stereo odometry", self.get_fully_qualified_name(), level, msg, vals)

    def publish_diagnostics(self) -> None:
        arr = DiagnosticArray(header=cv.make_header(self.get_clock().now().to_msg(), ""))
        arr.status = [self.diagnostics()]
        self.pub_diag.publish(arr)

    def close(self) -> None:
        """Stop the worker thread (call before destroy_node)."""
        self._stop.set()
        self._slot.close()
        self._worker.join(timeout=5.0)


# --- command line ---------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(
        prog="fpc_vo",
        description="Descriptor-free stereo visual odometry node (FPC-Net heatmap keypoints, P3P-RANSAC).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  fpc_vo --ros-args --params-file config/fpc_vo.yaml "
               "-r stereo/left/image_raw:=/cam0/image_raw -r stereo/right/image_raw:=/cam1/image_raw\n"
               "  (or launch_scripts/fpc_vo.sh, which also sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)")


def _main(argv=None) -> int:
    from rclpy.impl.implementation_singleton import rclpy_implementation as _impl
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else [sys.argv[0]] + list(argv))
    try:
        _parser().parse_args(remove_ros_args(argv)[1:])
        transport.default_env()  # before the first participant: Fast DDS reads its profile once
        ctx = rclpy.Context()
        rclpy.init(args=argv, context=ctx)
    except _impl.RCLError as e:  # a bad remap rule, a params file that cannot be read...
        raise InputError(f"invalid ROS arguments: {str(e).split(', at ')[0]}") from None
    node = None
    try:
        node = FpcVoNode(context=ctx)
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        if threading.current_thread() is threading.main_thread():
            import signal  # SIGTERM (docker stop, systemd, launch) ends the spin like Ctrl-C: a clean exit 0
            signal.signal(signal.SIGTERM, signal.default_int_handler)
        try:
            ex.spin()
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        return 0
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        if ctx.ok():
            ctx.try_shutdown()


def main(argv=None) -> int:
    """Run the node until SIGINT / SIGTERM. Returns 0, or 2 with a one-line error."""
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
