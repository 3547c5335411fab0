"""fpc_vo's input side: the image and camera_info subscriptions, stereo pairing by stamp and the
hand-off of pairs to the processing thread (node.queue 'newest' or 'all'), with the counts and
rates the diagnostics report, and the check that the camera_info pair fits the images."""
from __future__ import annotations

import time

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from fpc_ros.core.stamps import stamp_to_ns
from fpc_ros.errors import FpcError
from fpc_ros.ros.convert import FrameProblem, camera_info_key, stereo_from_camera_infos
from fpc_ros.ros.fifo import FifoSlot, LatestSlot
from fpc_ros.ros.pairing import StereoPairer
from fpc_ros.ros.stats import RateMeter


def input_topics(s: dict) -> dict[str, str]:
    """Relative topic names of the four inputs from the node.* parameters ``s``."""
    ns = s["node.input_namespace"].strip("/")
    pre = f"{ns}/" if ns else ""
    img = "image_rect" if s["node.rectified_input"] else "image_raw"
    sub = "/compressed" if s["node.image_transport"] == "compressed" else ""
    return {"left_image": f"{pre}left/{img}{sub}", "right_image": f"{pre}right/{img}{sub}",
            "left_info": f"{pre}left/camera_info", "right_info": f"{pre}right/camera_info"}


#: node.image_qos 'auto': how often the image publishers' reliability is looked up in the ROS graph, s
QOS_MATCH_PERIOD_S = 0.25
#: a replacing subscription takes over after this long even when it has not matched every publisher, s
QOS_SWAP_TIMEOUT_S = 2.0


def input_qos(image_qos: str, depth: int) -> QoSProfile:
    """The QoS of the input subscriptions for node.image_qos ('sensor_data' and 'auto': best effort,
    volatile; 'reliable') and node.qos_depth."""
    best_effort = image_qos != "reliable"
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                     reliability=qos_profile_sensor_data.reliability if best_effort else ReliabilityPolicy.RELIABLE)
    if best_effort:
        qos.durability = qos_profile_sensor_data.durability
    return qos


class StereoInput:
    """Subscribes ``node`` to the inputs; pairs arrive in ``slot`` as (stamp_ns, left msg, right msg,
    receive time, pairer epoch). ``counters`` (the node's) get the pairing and middleware counts."""

    def __init__(self, node, s: dict, counters: dict):
        self.node, self.counters = node, counters
        self.topics = input_topics(s)
        self.infos = {"left": None, "right": None}
        self.rates = {k: RateMeter() for k in ("left", "right", "pairs")}
        self.last_image_t = None
        self.calibrations = 0                 # distinct camera_info pairs seen
        self._key, self._calib, self._why = None, None, ""
        self.pairer = StereoPairer(int(round(s["node.pair_tolerance_ms"] * 1e6)), int(s["node.pair_buffer"]),
                                   int(round(s["node.max_stamp_gap_s"] * 1e9)))
        self.slot = LatestSlot() if s["node.queue"] == "newest" else FifoSlot(int(s["node.queue_size"]))
        qos = input_qos(s["node.image_qos"], int(s["node.qos_depth"]))
        self._img_type = CompressedImage if s["node.image_transport"] == "compressed" else Image
        self._depth = int(s["node.qos_depth"])
        self._lost_base = {"left": 0, "right": 0}     # samples lost by subscriptions replaced since
        # camera_info first: the executor serves ready subscriptions in creation order, so a pair's
        # camera_info that came with it is stored before the pair is handed on
        for side in ("left", "right"):
            node.create_subscription(CameraInfo, self.topics[f"{side}_info"], lambda m, sd=side: self._on_info(sd, m),
                                     qos)
        # image subscriptions; 'auto' replaces one by a subscription of the publishers' reliability without a
        # gap: the new one is created beside it and takes over once it has matched every publisher
        self._gen = {"left": 0, "right": 0}           # the generation whose messages count
        self._pending = {}                            # side -> (subscription, generation, publishers, since)
        self._last_ns = {"left": -1, "right": -1}     # last stamp taken per side
        self._skip_upto = {"left": (-1, 0.0), "right": (-1, 0.0)}   # (stamp, until): already taken before a swap
        self.image_subs = {side: self._subscribe_image(side, qos, 0) for side in ("left", "right")}
        if s["node.image_qos"] == "auto":
            # a best-effort reader loses whole large images a reliable writer would repeat (fragments over
            # loopback UDP: docs/node.md, "Delivery"): follow the publishers' reliability
            node.create_timer(QOS_MATCH_PERIOD_S, self.match_publishers)

    def _subscribe_image(self, side: str, qos: QoSProfile, gen: int):
        # samples the middleware lost (reader queue full, best effort) are counted too, where the rmw reports them
        ev = SubscriptionEventCallbacks(message_lost=lambda st, sd=side, g=gen: self._on_lost(sd, st, g))
        return self.node.create_subscription(self._img_type, self.topics[f"{side}_image"],
                                             lambda m, sd=side, g=gen: self._on_image(sd, m, g), qos,
                                             event_callbacks=ev)

    def match_publishers(self) -> None:
        """node.image_qos 'auto': subscribe each image topic reliable while every publisher on it is
        reliable, best effort as soon as one is not (a reliable reader gets nothing from those)."""
        now = time.monotonic()
        for side, sub in list(self.image_subs.items()):
            name = sub.topic_name
            if side in self._pending:
                new, gen, n_pub, since = self._pending[side]
                if new.get_publisher_count() < n_pub and now - since < QOS_SWAP_TIMEOUT_S:
                    continue
                del self._pending[side]
                self._lost_base[side] = self.counters[f"dds_lost_{side}"]
                self._skip_upto[side] = (self._last_ns[side], now + QOS_SWAP_TIMEOUT_S)
                self.image_subs[side], self._gen[side] = new, gen
                self.node.destroy_subscription(sub)
                reliable = new.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                self.node.get_logger().info(
                    f"{name}: {'every publisher reliable' if reliable else 'a best-effort publisher'}: subscribed "
                    f"{'reliable' if reliable else 'best effort'} (node.image_qos auto)")
                continue
            infos = self.node.get_publishers_info_by_topic(name)
            if not infos:
                continue
            want = (ReliabilityPolicy.RELIABLE if all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                                                      for i in infos) else ReliabilityPolicy.BEST_EFFORT)
            if want != sub.qos_profile.reliability:
                gen = self._gen[side] + 1
                qos = input_qos("reliable" if want == ReliabilityPolicy.RELIABLE else "sensor_data", self._depth)
                self._pending[side] = (self._subscribe_image(side, qos, gen), gen, len(infos), now)

    def _on_lost(self, side: str, status, gen: int = 0) -> None:
        if gen == self._gen[side]:
            self.counters[f"dds_lost_{side}"] = self._lost_base[side] + int(status.total_count)

    def _on_info(self, side: str, msg: CameraInfo) -> None:
        self.infos[side] = msg

    def _on_image(self, side: str, msg, gen: int = 0) -> None:
        if gen != self._gen[side]:      # a subscription replaced, or not yet taking over
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        upto, until = self._skip_upto[side]
        if stamp_ns <= upto and time.monotonic() < until:   # the replaced subscription had it already
            return
        self._last_ns[side] = stamp_ns
        self.rates[side].tick()
        self.last_image_t = time.monotonic()
        pair = self.pairer.push(side, stamp_ns, msg)
        c = self.pairer.counters
        self.counters["unpaired_left"], self.counters["unpaired_right"] = c.unpaired["left"], c.unpaired["right"]
        self.counters["duplicates"] = c.duplicates["left"] + c.duplicates["right"]
        why = self.pairer.take_reset()
        if why is not None:  # one line per discontinuity; the worker resets the odometry on the new epoch
            self.counters["stream_resets"] = c.resets
            self.node.get_logger().warning(f"{self.topics[f'{side}_image']}: {why}; pairing and odometry reset "
                                           f"(stream reset {c.resets})")
        if pair is not None:
            self.rates["pairs"].tick()
            if self.slot.put((pair[0], pair[1], pair[2], time.monotonic(), pair[3])):
                self.counters["dropped"] = self.slot.dropped

    def camera_infos(self, image_shape: tuple) -> tuple[CameraInfo, CameraInfo]:
        """The latest (left, right) camera_info, when both came and say the images' size (H, W);
        else FrameProblem 'no_camera_info' or 'size_mismatch' (then no rectification map is built:
        memory stays bounded whatever a header claims)."""
        li, ri = self.infos["left"], self.infos["right"]
        if li is None or ri is None:
            missing = [self.topics[f"{k}_info"] for k in ("left", "right") if self.infos[k] is None]
            raise FrameProblem("no_camera_info", f"no camera_info yet on {', '.join(missing)}", "WAITING")
        h, w = image_shape
        for side, info in (("left", li), ("right", ri)):
            if (int(info.width), int(info.height)) != (int(w), int(h)):
                raise FrameProblem("size_mismatch", (
                    f"{self.topics[f'{side}_image']}: image is {w}x{h} but {self.topics[f'{side}_info']} "
                    f"says {info.width}x{info.height}; no rectification map is built until they agree"), "ERROR")
        return li, ri

    def calibration(self, image_shape: tuple, rectified: bool):
        """(StereoCalibration, new) of the latest camera_info pair that fits the images (H, W); ``new``
        when the pair changed since the last call. FrameProblem when there is none (camera_infos) or
        it is unusable ('bad_calibration', until camera_info changes)."""
        li, ri = self.camera_infos(image_shape)
        key = (camera_info_key(li), camera_info_key(ri))
        if key != self._key:
            self._key, self.calibrations = key, self.calibrations + 1
            try:
                self._calib = stereo_from_camera_infos(li, ri, self.topics["left_info"], self.topics["right_info"],
                                                       rectified_input=rectified)
                return self._calib, True
            except FpcError as e:
                self.refuse(e)
        if self._calib is None:
            raise FrameProblem("bad_calibration", self._why, "ERROR")
        return self._calib, False

    def refuse(self, e: Exception) -> None:
        """The current camera_info pair is unusable (``e`` says why) until it changes."""
        self._calib, self._why = None, f"bad camera_info: {e}"
