"""fpc_record: record topics into a rosbag2 bag (raw subscriptions into a rosbags Writer) and write
the odometry (nav_msgs/Odometry or geometry_msgs/PoseStamped) as TUM and KITTI trajectory files.

The bag is written incrementally under its final name, MCAP chunk by chunk (each with its CRC,
synced, at least once a second): a SIGKILL or power loss leaves every complete chunk on disk and
``fpc_record --recover OUT`` closes the bag there (like ``ros2 bag reindex``). A full disk stops the
recording with a one-line error and the bag is closed at its last complete chunk. Messages the
middleware reports lost are counted and reported.
"""
from __future__ import annotations

import argparse
import errno
import shutil
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fpc_ros.core.geometry import Trajectory, make_T, R_from_quat, se3_inverse
from fpc_ros.core.stamps import stamp_to_ns
from fpc_ros.errors import DatasetError, FpcError, InputError, cli_main, number_arg, path_arg
from fpc_ros.eval.metrics import write_kitti_poses, write_tum

EXAMPLE = """example:
  fpc_record out/run1 --topics /stereo/left/image_raw /odom --tum out/run1.tum --kitti out/run1.kitti --idle-stop 3
  fpc_record out/everything --duration 10          # every topic that appears, for 10 s
"""
TRAJECTORY_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped")
SKIP_BY_DEFAULT = ("/rosout", "/parameter_events")
#: why recording refuses sqlite3 (reading sqlite3 bags stays supported everywhere)
SQLITE3_REFUSED = ("--storage sqlite3: refused for recording: rosbags' sqlite3 writer commits the bag only when it "
                   "closes, so a kill keeps no message and a full disk leaves an empty bag; record with --storage "
                   "mcap (the default), whose chunks are on disk within a second")
#: pose of the left camera optical frame in base_link, x y z qx qy qz qw: the node's default (REP-103)
DEFAULT_BASE_T_CAMERA = (0.0, 0.0, 0.0, -0.5, 0.5, -0.5, 0.5)


@dataclass(frozen=True)
class RecordOptions:
    """What to record. ``topics`` empty: every topic that appears (but /rosout, /parameter_events)."""

    topics: tuple[str, ...] = ()
    trajectory_topic: str = "/odom"
    frame: str = "camera"                       # 'camera': T_world_cam (like the datasets); 'base': as published
    base_T_camera: tuple[float, ...] = DEFAULT_BASE_T_CAMERA
    storage: str = "mcap"
    qos: str = "reliable"
    depth: int = 100
    overwrite: bool = False

    def __post_init__(self):
        if self.frame not in ("camera", "base"):
            raise InputError(f"--frame must be 'camera' or 'base', got {self.frame!r}")
        if self.storage == "sqlite3":
            raise InputError(SQLITE3_REFUSED)
        if self.storage != "mcap":
            raise InputError(f"--storage must be 'mcap', got {self.storage!r}")
        if self.qos not in ("reliable", "best_effort"):
            raise InputError(f"--qos must be 'reliable' or 'best_effort', got {self.qos!r}")
        if len(self.base_T_camera) != 7 or not np.all(np.isfinite(self.base_T_camera)):
            raise InputError(f"--base-T-camera needs 7 finite numbers x y z qx qy qz qw, got {self.base_T_camera}")


@dataclass
class RecordSummary:
    out: str
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    poses: int = 0
    skipped_poses: int = 0
    wall_s: float = 0.0
    files: list[str] = field(default_factory=list)
    lost: dict[str, int] = field(default_factory=dict)   # topic -> messages the middleware reported lost

    def table(self) -> str:
        lines = [f"{'topic':40s} {'type':32s} {'messages':>8s} {'lost':>6s}"]
        for t in sorted(self.counts):
            lines.append(f"{t:40s} {self.types.get(t, ''):32s} {self.counts[t]:8d} {self.lost.get(t, 0):6d}")
        lines.append(f"{sum(self.counts.values())} messages in {self.wall_s:.2f} s -> {self.out}; "
                     f"{sum(self.lost.values())} lost in the middleware; "
                     f"{self.poses} trajectory poses ({self.skipped_poses} skipped: stamp not after the previous)")
        lines += [f"wrote {f}" for f in self.files]
        return "\n".join(lines)


def _T_from_msg(msg) -> tuple[int, np.ndarray]:
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    q, p = pose.orientation, pose.position
    stamp_ns = stamp_to_ns(msg.header.stamp)
    return stamp_ns, make_T(R_from_quat(np.array([q.w, q.x, q.y, q.z])), [p.x, p.y, p.z])


class Recorder:
    """Raw subscriptions on ``node`` written to a bag; call ``discover()`` now and then, ``close()`` at the end."""

    def __init__(self, node, out, opts: RecordOptions = RecordOptions()):
        from rosbags.rosbag2 import StoragePlugin
        from rosbags.typesys import Stores, get_typestore

        from fpc_ros.core.fileio import check_output_dir, check_replaceable
        from fpc_ros.datasets.mcap_safe import SafeWriter
        self.node, self.opts, self.out = node, opts, Path(out)
        if (self.out.exists() or self.out.is_symlink()) and not opts.overwrite:
            raise DatasetError(f"{self.out}: output exists (give a new path or --overwrite)")
        check_replaceable(self.out, f"{self.out}")
        check_output_dir(self.out.parent, f"{self.out}")
        if self.out.exists() or self.out.is_symlink():  # --overwrite: the old bag goes before recording starts
            shutil.rmtree(self.out) if self.out.is_dir() and not self.out.is_symlink() else self.out.unlink()
        self.typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = SafeWriter(self.out, version=8, storage_plugin=StoragePlugin.MCAP)
        try:
            self.writer.open()
        except OSError as e:
            raise DatasetError(f"{self.out}: cannot create the bag: {e.strerror or e}") from None
        self.failure: OSError | None = None
        # lost messages: the middleware's message_lost events, and gaps in the publication sequence
        # numbers of a topic's single publisher (what a reliable reader's full history drops unreported)
        self._lost_events: dict[str, int] = {}
        self._gaps: dict[str, int] = {}
        self._last_seq: dict[str, int] = {}
        self._single_pub: dict[str, bool] = {}
        self.lock = threading.Lock()
        self.conns, self.subs = {}, {}
        self.summary = RecordSummary(out=str(self.out))
        self.poses: list[tuple[int, np.ndarray]] = []
        self.last_msg_time = None
        self.t_start = time.monotonic()
        self._closed = False
        x, y, z, qx, qy, qz, qw = opts.base_T_camera
        self.T_base_cam = make_T(R_from_quat(np.array([qw, qx, qy, qz])), [x, y, z])
        self.warnings: list[str] = []

    def _qos(self):
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        rel = ReliabilityPolicy.RELIABLE if self.opts.qos == "reliable" else ReliabilityPolicy.BEST_EFFORT
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.opts.depth, reliability=rel)

    def wanted(self, topic: str) -> bool:
        if self.opts.topics:
            return topic in self.opts.topics or topic == self.opts.trajectory_topic
        return topic not in SKIP_BY_DEFAULT

    def discover(self) -> list[str]:
        """Subscribe to wanted topics that appeared since the last call; returns the new ones."""
        from fpc_ros.tools.replay import message_class
        new = []
        for topic in self.subs:
            self._single_pub[topic] = self.node.count_publishers(topic) == 1
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.subs or not self.wanted(topic):
                continue
            msgtype = types[0]
            if msgtype not in self.typestore.types:
                w = f"topic {topic}: type {msgtype} is not in the ROS 2 Jazzy type store; not recorded"
                if w not in self.warnings:
                    self.warnings.append(w)
                    print(f"warning: {w}", file=sys.stderr)
                continue
            cls = message_class(msgtype, topic, "the ROS graph")
            with self.lock:
                self.conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.typestore)
            self.summary.types[topic] = msgtype
            self.summary.counts[topic] = 0
            is_traj = topic == self.opts.trajectory_topic and msgtype in TRAJECTORY_TYPES
            from rclpy.event_handler import SubscriptionEventCallbacks
            ev = SubscriptionEventCallbacks(message_lost=lambda st, t=topic: self._on_lost(t, st))
            self._single_pub[topic] = self.node.count_publishers(topic) == 1
            self.subs[topic] = self.node.create_subscription(
                cls, topic, lambda raw, info, t=topic, c=cls, tr=is_traj: self._on_msg(t, c, tr, raw, info),
                self._qos(), raw=True, event_callbacks=ev)
            new.append(topic)
        return new

    def _on_lost(self, topic: str, status) -> None:
        self._lost_events[topic] = int(status.total_count)
        self._update_lost(topic)

    def _update_lost(self, topic: str) -> None:
        self.summary.lost[topic] = max(self._lost_events.get(topic, 0), self._gaps.get(topic, 0))

    def _count_gap(self, topic: str, info) -> None:
        seq = (info or {}).get("publication_sequence_number") if isinstance(info, dict) else None
        if not seq:
            return
        last = self._last_seq.get(topic)
        self._last_seq[topic] = int(seq)
        if last is not None and seq > last + 1 and self._single_pub.get(topic, False):
            self._gaps[topic] = self._gaps.get(topic, 0) + int(seq - last - 1)
            self._update_lost(topic)

    def tick(self) -> None:
        """Put a pending chunk older than a second on disk (the main loop calls this)."""
        with self.lock:
            st = getattr(self.writer, "storage", None)
            if self._closed or self.failure is not None or not hasattr(st, "tick"):
                return
            try:
                st.tick()
            except OSError as e:
                self.failure = e

    def _on_msg(self, topic, cls, is_traj, raw: bytes, info=None) -> None:
        with self.lock:
            if self._closed or self.failure is not None:
                return
            self._count_gap(topic, info)
            try:
                self.writer.write(self.conns[topic], time.time_ns(), raw)
            except OSError as e:  # full disk, I/O error: stop; close() keeps what is on disk
                self.failure = e
                return
            self.summary.counts[topic] += 1
            self.last_msg_time = time.monotonic()
        if is_traj:
            from rclpy.serialization import deserialize_message
            stamp_ns, T = _T_from_msg(deserialize_message(raw, cls))
            if self.poses and stamp_ns <= self.poses[-1][0]:
                self.summary.skipped_poses += 1
                return
            self.poses.append((stamp_ns, T))

    def trajectory(self) -> Trajectory | None:
        """Recorded poses: T_world_cam (frame 'camera', from T_odom_base) or T_odom_base (frame 'base')."""
        if not self.poses:
            return None
        T = np.array([p[1] for p in self.poses])
        if self.opts.frame == "camera":
            T = se3_inverse(self.T_base_cam) @ T @ self.T_base_cam
        return Trajectory(np.array([p[0] for p in self.poses], dtype=np.int64), T)

    def _finish_bag(self) -> None:
        """Close the bag; after a failed write, at its last complete chunk (DatasetError says what is kept)."""
        from fpc_ros.datasets.mcap_safe import repair_bag
        problem = self.failure
        try:
            self.writer.close()
        except OSError as e:
            problem = problem or e
        if problem is None:
            return
        why = "disk full" if problem.errno == errno.ENOSPC else "write failed"
        try:
            kept = repair_bag(self.out, own_metadata=True)
        except FpcError as e:
            raise DatasetError(f"{self.out}: {why} ({problem.strerror or problem}); the complete chunks stay in "
                               f"{self.out}, but it could not be closed: {e}") from None
        what = f"{kept.messages} messages in {kept.chunks} complete chunks"
        raise DatasetError(f"{self.out}: {why} ({problem.strerror or problem}) after "
                           f"{sum(self.summary.counts.values())} messages; recording stopped, the bag keeps "
                           f"{what} and opens")

    def close(self, tum=None, kitti=None) -> RecordSummary:
        """Finish the bag and write the trajectory files. Idempotent. After a failed write the bag is
        closed at its last complete chunk and DatasetError says so."""
        with self.lock:
            if self._closed:
                return self.summary
            self._closed = True
        for s in self.subs.values():
            self.node.destroy_subscription(s)
        self.summary.wall_s = time.monotonic() - self.t_start
        self._finish_bag()
        self.summary.poses = len(self.poses)
        self.summary.files.append(str(self.out))
        traj = self.trajectory()
        for path, writer in ((tum, write_tum), (kitti, write_kitti_poses)):
            if path is None:
                continue
            if traj is None:
                self.warnings.append(f"no poses on {self.opts.trajectory_topic}: {path} not written")
                print(f"warning: {self.warnings[-1]}", file=sys.stderr)
                continue
            try:
                self.summary.files.append(str(writer(path, traj)))
            except OSError as e:
                raise DatasetError(f"{path}: cannot write the trajectory: {e.strerror or e} (the bag {self.out} "
                                   "is closed and kept)") from None
        return self.summary

    def abort(self) -> None:
        """Stop on an error elsewhere: close the bag as far as it goes; what was recorded stays."""
        with self.lock:
            if self._closed:
                return
            self._closed = True
        try:
            self._finish_bag()
        except Exception as e:  # noqa: BLE001 - best effort on the way out; the chunks stay on disk
            print(f"warning: {e}", file=sys.stderr)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fpc_record", description=__doc__.splitlines()[0], epilog=EXAMPLE,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", type=path_arg, help="bag folder to create (with --recover: the cut-off bag to close)")
    p.add_argument("--recover", action="store_true",
                   help="close a bag cut off by a kill or power loss at its last complete chunk and write its "
                        "metadata.yaml (like ros2 bag reindex), then exit. A closed bag is never changed: corrupt "
                        "chunks are listed (exit 1) and the readable ones copied to OUT.repaired")
    p.add_argument("--topics", nargs="+", default=(), help="topics to record (default: all that appear)")
    p.add_argument("--duration", type=number_arg(float, 0, lo_open=True), default=None, help="stop after S seconds")
    p.add_argument("--idle-stop", type=number_arg(float, 0, lo_open=True), default=None, metavar="S",
                   help="stop when no message came for S seconds (after the first one)")
    p.add_argument("--tum", type=path_arg, default=None, help="write the trajectory topic as a TUM file")
    p.add_argument("--kitti", type=path_arg, default=None, help="write the trajectory topic as a KITTI poses file")
    p.add_argument("--trajectory-topic", default="/odom", help="Odometry or PoseStamped topic (default /odom)")
    p.add_argument("--frame", choices=("camera", "base"), default="camera",
                   help="trajectory of the camera (T_world_cam, undoing --base-T-camera; default) or of the base")
    p.add_argument("--base-T-camera", type=number_arg(float), nargs=7, default=DEFAULT_BASE_T_CAMERA, metavar="V",
                   help="camera pose in the base frame, x y z qx qy qz qw (default: fpc_vo's default)")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                   help="mcap (default; sqlite3 is refused for recording: it keeps nothing on a kill or a full disk)")
    p.add_argument("--qos", choices=("reliable", "best_effort"), default="reliable")
    p.add_argument("--overwrite", action="store_true",
                   help="replace OUT if it is a rosbag2 bag (metadata.yaml and its storage files only)")
    return p


@cli_main
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.recover:
        from fpc_ros.datasets.mcap_safe import repair_bag
        s = repair_bag(Path(args.out))
        print("\n".join(s.lines()))
        return 1 if s.copy is not None else 0  # corrupt chunks: listed, a copy without them beside the bag
    rec = None
    try:
        opts = RecordOptions(topics=tuple(args.topics), trajectory_topic=args.trajectory_topic, frame=args.frame,
                             base_T_camera=tuple(args.base_T_camera), storage=args.storage, qos=args.qos,
                             overwrite=args.overwrite)
        from fpc_ros.core.fileio import check_not_overlapping, check_output_file
        for flag, path in (("--tum", args.tum), ("--kitti", args.kitti)):  # before recording, not after it
            if path is not None:
                check_output_file(path, f"{flag} {path}")
                check_not_overlapping(path, [args.out], f"{flag} {path}")
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        ctx = rclpy.Context()
        rclpy.init(args=None, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
        node = None
        stop = threading.Event()
        prev = {}
        if threading.current_thread() is threading.main_thread():
            prev = {n: signal.signal(n, lambda *_: stop.set()) for n in (signal.SIGINT, signal.SIGTERM)}
        try:
            node = Node("fpc_record", context=ctx)
            rec = Recorder(node, args.out, opts)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            next_discover = 0.0
            print(f"recording into {args.out} (Ctrl-C to stop)", file=sys.stderr)
            while not stop.is_set():
                now = time.monotonic()
                if now >= next_discover:
                    for t in rec.discover():
                        print(f"recording {t} ({rec.summary.types[t]})", file=sys.stderr)
                    next_discover = now + 0.25
                ex.spin_once(timeout_sec=0.05)
                rec.tick()
                if rec.failure is not None:
                    break
                if args.duration is not None and now - rec.t_start >= args.duration:
                    break
                if args.idle_stop is not None and rec.last_msg_time is not None \
                        and now - rec.last_msg_time >= args.idle_stop:
                    break
            for _ in range(5):  # take what is already queued
                ex.spin_once(timeout_sec=0.01)
            summary = rec.close(args.tum, args.kitti)
            ex.shutdown()
            print(summary.table())
            if sum(summary.lost.values()):
                print(f"warning: {sum(summary.lost.values())} messages were lost in the middleware before the "
                      f"recorder got them ({', '.join(f'{t} {n}' for t, n in summary.lost.items() if n)}); "
                      "record fewer topics or replay slower", file=sys.stderr)
            return 0
        finally:
            for n, h in prev.items():
                signal.signal(n, h)
            if node is not None:
                node.destroy_node()
            rclpy.shutdown(context=ctx)
    except BaseException:  # an FpcError (the runner prints it), Ctrl-C or a bug: close what was written
        if rec is not None:
            rec.abort()
        raise


if __name__ == "__main__":
    sys.exit(main())
