"""fpc_replay: publish a rosbag2 bag (mcap or sqlite3) through rclpy with its original timing.

Messages go out as the raw CDR bytes stored in the bag (``Publisher.publish(bytes)``), at the
bag's receive stamps scaled by ``--rate``. Every send time is computed from the start of the play
(``t0 + (stamp - first) / rate`` on the monotonic clock), so sleeping late never accumulates drift.
ROS arguments follow ``--ros-args``: ``-r __ns:=/robot1`` publishes the bag's topics under that
namespace (``/stereo/left/image_raw`` as ``/robot1/stereo/left/image_raw``; /clock stays global), for a
namespaced node.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from fpc_ros.core.stamps import ns_to_sec_nanosec
from fpc_ros.datasets.bag import open_bag, read_messages
from fpc_ros.errors import DatasetError, InputError, cli_main, number_arg

EXAMPLE = """example:
  fpc_replay out/kitti06_bag --rate 0.5 --clock
  fpc_replay out/euroc_bag --topics /stereo/left/image_raw /stereo/right/image_raw --start 1.0 --duration 2
  fpc_replay out/kitti06_bag --wait-subscribers 10 --ros-args -r __ns:=/robot1   # into /robot1's fpc_vo
"""
QOS_CHOICES = ("reliable", "best_effort")
#: slowest and fastest playback factors (a send time far beyond these is no number a sleep takes: a
#: traceback instead of a play)
RATE_RANGE = (1e-3, 1e6)
#: --wait-subscribers: the set of subscribed topics must hold this long before the play starts (the
#: endpoints of one subscriber are discovered one by one)
SUBSCRIBERS_SETTLE_S = 0.3


@dataclass(frozen=True)
class ReplayOptions:
    """How to play a bag. Times in seconds of bag time; ``clock_hz`` 0 publishes no /clock."""

    rate: float = 1.0
    loop: bool = False
    max_loops: int = 0                 # with ``loop``: stop after this many passes (0: until stopped)
    start_s: float = 0.0
    duration_s: float | None = None
    topics: tuple[str, ...] = ()
    clock_hz: float = 0.0
    qos: str = "reliable"
    depth: int = 100
    wait_subscribers_s: float = 0.0
    progress: bool = True
    # lockstep: before each message on ``ack_after`` (but the first) wait until ``ack_topic`` has
    # answered every earlier one (or ``ack_timeout_s`` passed); the schedule shifts by the wait
    ack_topic: str = ""
    ack_type: str = "nav_msgs/msg/Odometry"
    ack_after: str = ""
    ack_timeout_s: float = 10.0
    # topics whose first message is sent once before the play starts (calibration before images)
    prime: tuple[str, ...] = ()

    def __post_init__(self):
        import math
        for name, v in (("--rate", self.rate), ("--start", self.start_s), ("--clock", self.clock_hz),
                        ("--lockstep-timeout", self.ack_timeout_s), ("--wait-subscribers", self.wait_subscribers_s),
                        ("--duration", 1.0 if self.duration_s is None else self.duration_s)):
            if not math.isfinite(v):
                raise InputError(f"{name} must be a finite number, got {v}")
        if self.max_loops < 0:
            raise InputError(f"--loops must be >= 1 passes, got {self.max_loops}")
        if not RATE_RANGE[0] <= self.rate <= RATE_RANGE[1]:
            raise InputError(f"--rate must be in [{RATE_RANGE[0]:g}, {RATE_RANGE[1]:g}], got {self.rate:g}")
        if self.start_s < 0:
            raise InputError(f"--start must be >= 0 s, got {self.start_s}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise InputError(f"--duration must be > 0 s, got {self.duration_s}")
        if self.qos not in QOS_CHOICES:
            raise InputError(f"--qos must be one of {QOS_CHOICES}, got {self.qos!r}")
        if self.clock_hz < 0:
            raise InputError(f"--clock rate must be >= 0 Hz, got {self.clock_hz}")
        if self.depth < 1:
            raise InputError(f"QoS depth must be >= 1, got {self.depth}")
        if bool(self.ack_topic) != bool(self.ack_after):
            raise InputError("--lockstep needs both the answer topic and the topic it answers")
        if not self.ack_timeout_s > 0:
            raise InputError(f"--lockstep-timeout must be > 0 s, got {self.ack_timeout_s}")


@dataclass
class ReplaySummary:
    """What was sent: per-topic counts, wall and bag durations, how late sends were (ms)."""

    bag: str
    sent: dict[str, int] = field(default_factory=dict)
    published_as: dict[str, str] = field(default_factory=dict)   # bag topic -> the name it went out on
    types: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0
    bag_s: float = 0.0
    loops: int = 0
    clock_msgs: int = 0
    late_ms_median: float = 0.0
    late_ms_max: float = 0.0
    interrupted: bool = False
    acks: int = 0
    ack_timeouts: int = 0
    ack_wait_s: float = 0.0
    primed: int = 0
    send_times_s: list[float] = field(default_factory=list)   # monotonic send time of every message
    bag_times_ns: list[int] = field(default_factory=list)     # its bag receive stamp

    def table(self) -> str:
        lines = [f"{'topic':40s} {'type':32s} {'sent':>7s}"]
        for t in sorted(self.sent):
            name = self.published_as.get(t, t)
            lines.append(f"{name:40s} {self.types.get(t, ''):32s} {self.sent[t]:7d}")
        speed = self.bag_s / self.wall_s if self.wall_s > 0 else float("nan")
        lines.append(f"{sum(self.sent.values())} messages in {self.wall_s:.2f} s wall for {self.bag_s:.2f} s of bag "
                     f"(x{speed:.2f}); {self.loops} pass(es); /clock msgs {self.clock_msgs}; "
                     f"send lateness median {self.late_ms_median:.2f} ms, max {self.late_ms_max:.2f} ms"
                     + (f"; primed {self.primed}" if self.primed else "")
                     + (f"; lockstep: {self.acks} answers, {self.ack_timeouts} timeouts, waited {self.ack_wait_s:.2f} s"
                        if self.acks or self.ack_timeouts else "")
                     + ("; INTERRUPTED" if self.interrupted else ""))
        return "\n".join(lines)


def message_class(msgtype: str, topic: str, bag):
    """The rclpy message class for a bag type name 'pkg/msg/Name' (DatasetError if not installed)."""
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise DatasetError(f"{bag}: topic {topic} has message type {msgtype!r}, expected 'package/msg/Name'")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError):
        raise DatasetError(f"{bag}: topic {topic} has unknown message type {msgtype} (no Python package "
                           f"{parts[0]} with msg {parts[2]} is installed); leave the topic out with --topics") from None


def _qos(opts: ReplayOptions, connection):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    durable = False
    for p in getattr(connection.ext, "offered_qos_profiles", []) or []:
        durable |= getattr(getattr(p, "durability", None), "name", "") == "TRANSIENT_LOCAL"
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=opts.depth,
        reliability=ReliabilityPolicy.RELIABLE if opts.qos == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE)


def _median(xs):
    s = sorted(xs)
    return s[len(s) // 2] if s else 0.0


class Player:
    """Publishes one bag from a given rclpy node. ``run`` blocks until done or ``stop`` is set."""

    def __init__(self, node, bag, opts: ReplayOptions = ReplayOptions()):
        self.node, self.opts, self.bag = node, opts, Path(bag)
        self.reader = open_bag(bag)
        conns = self.reader.connections
        if opts.topics:
            have = {c.topic for c in conns}
            missing = [t for t in opts.topics if t not in have]
            if missing:
                raise DatasetError(f"{self.bag}: topic(s) {missing} not in the bag (it has {sorted(have)})")
            conns = [c for c in conns if c.topic in opts.topics]
        if not conns:
            raise DatasetError(f"{self.bag}: no topics to play")
        self.connections = conns
        self.types = {c.topic: c.msgtype for c in conns}
        self.publishers = {}
        # in a namespace (-r __ns:=/robot1) the bag's absolute names are taken relative to it
        namespaced = node.get_namespace() not in ("", "/")
        for c in conns:
            if c.topic not in self.publishers:
                name = c.topic.lstrip("/") if namespaced else c.topic
                self.publishers[c.topic] = node.create_publisher(message_class(c.msgtype, c.topic, self.bag),
                                                                 name, _qos(opts, c))
        self.clock_pub = None
        if opts.clock_hz > 0:
            from rosgraph_msgs.msg import Clock
            self.clock_pub = node.create_publisher(Clock, "/clock", 10)
        b0 = self.reader.start_time
        self.start_ns = b0 + int(round(opts.start_s * 1e9))
        self.stop_ns = self.reader.end_time + 1
        if opts.duration_s is not None:
            self.stop_ns = min(self.stop_ns, self.start_ns + int(round(opts.duration_s * 1e9)))
        if self.start_ns >= self.stop_ns:
            raise InputError(f"{self.bag}: --start {opts.start_s} s is past the end of the bag "
                             f"({(self.reader.end_time - b0) / 1e9:.3f} s long)")
        self.total = sum(c.msgcount for c in conns)  # upper bound when --start/--duration cut the bag
        self.stop = threading.Event()
        for t in opts.prime:
            if t not in self.publishers:
                raise DatasetError(f"{self.bag}: --prime topic {t} is not among the played topics")
        self._acks = 0
        self._ack_node = self._ack_exec = None
        if opts.ack_topic:
            if opts.ack_after not in self.publishers:
                raise DatasetError(f"{self.bag}: --lockstep topic {opts.ack_after} is not among the played topics")
            from rclpy.executors import SingleThreadedExecutor
            from rclpy.node import Node
            # own node and executor: the caller may spin ``node`` elsewhere
            self._ack_node = Node("fpc_replay_lockstep", context=node.context)
            self._ack_node.create_subscription(message_class(opts.ack_type, opts.ack_topic, "--lockstep"),
                                               opts.ack_topic, self._on_ack, 100, raw=True)
            self._ack_exec = SingleThreadedExecutor(context=node.context)
            self._ack_exec.add_node(self._ack_node)

    def _on_ack(self, _raw) -> None:
        self._acks += 1

    def _wait_acks(self, want: int, summary: ReplaySummary) -> float:
        """Spin until ``want`` answers came (or timeout); returns the seconds waited."""
        t = time.monotonic()
        end = t + self.opts.ack_timeout_s
        while self._acks < want and not self.stop.is_set():
            if time.monotonic() >= end:
                summary.ack_timeouts += 1
                break
            self._ack_exec.spin_once(timeout_sec=0.005)
        self._ack_exec.spin_once(timeout_sec=0)
        summary.acks = self._acks
        waited = time.monotonic() - t
        summary.ack_wait_s += waited
        return waited

    def _prime(self, summary: ReplaySummary) -> None:
        todo = set(self.opts.prime)
        for conn, _stamp, raw in self._messages():
            if conn.topic in todo:
                self.publishers[conn.topic].publish(bytes(raw))
                summary.primed += 1
                todo.discard(conn.topic)
            if not todo:
                break

    def wanted_topics(self) -> set[str]:
        """The played (bag) topics some node subscribes to, with every other played topic those nodes
        subscribe to (they may not be discovered yet on their own)."""
        by_name = {p.topic_name: t for t, p in self.publishers.items()}
        want, nodes = set(), set()
        for name, t in by_name.items():
            infos = self.node.get_subscriptions_info_by_topic(name)
            if infos:
                want.add(t)
                nodes |= {(i.node_name, i.node_namespace) for i in infos}
        for n, ns in nodes:
            try:
                subs = self.node.get_subscriber_names_and_types_by_node(n, ns)
            except Exception:  # the node left the graph meanwhile
                continue
            want |= {by_name[name] for name, _types in subs if name in by_name}
        return want

    def wait_for_subscribers(self) -> list[str]:
        """Wait up to ``wait_subscribers_s`` until the topics somebody subscribes to (wanted_topics) are
        all matched, and that set has held for SUBSCRIBERS_SETTLE_S; return the played topics without
        a subscriber (all of them when nobody subscribed in time)."""
        end = time.monotonic() + self.opts.wait_subscribers_s
        held, since = None, 0.0
        while True:
            now = time.monotonic()
            want = self.wanted_topics()
            ready = bool(want) and all(self.publishers[t].get_subscription_count() > 0 for t in want)
            if not ready or want != held:
                held, since = (want if ready else None), now
            if (held is not None and now - since >= SUBSCRIBERS_SETTLE_S) or now >= end or self.stop.is_set():
                return sorted(t for t, p in self.publishers.items() if p.get_subscription_count() == 0)
            time.sleep(0.02)

    def _publish_clock(self, bag_ns: int, summary: ReplaySummary):
        from rosgraph_msgs.msg import Clock
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = ns_to_sec_nanosec(bag_ns)
        self.clock_pub.publish(msg)
        summary.clock_msgs += 1

    def _sleep_until(self, target: float, t0: float, summary: ReplaySummary):
        """Sleep until monotonic ``target``; publish /clock in between at clock_hz (bag time interpolated)."""
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= target:
                return
            step = target - now
            if self.clock_pub is not None:
                step = min(step, 1.0 / self.opts.clock_hz)
                self._publish_clock(self.start_ns + int((now - t0) * self.opts.rate * 1e9), summary)
            self.stop.wait(step) if step > 0.05 else time.sleep(step)

    def _messages(self):
        return read_messages(self.reader, self.bag, self.connections, self.start_ns, self.stop_ns)

    def run(self) -> ReplaySummary:
        from tqdm import tqdm
        opts = self.opts
        summary = ReplaySummary(bag=str(self.bag), types=dict(self.types), sent={t: 0 for t in self.publishers},
                                published_as={t: p.topic_name for t, p in self.publishers.items()})
        late = []
        bar = tqdm(total=self.total * (1 if not opts.loop else opts.max_loops) or None, unit="msg", desc="replay",
                   disable=not opts.progress, file=sys.stderr, dynamic_ncols=True)
        if opts.prime:
            self._prime(summary)
            time.sleep(0.05)  # let the primed messages arrive before the images
        t_start = time.monotonic()
        pass_offset_s = 0.0  # wall time (already divided by rate) at which the current pass starts
        triggers = 0  # messages sent on ack_after
        try:
            while not self.stop.is_set():
                first = None
                last_ns = self.start_ns
                t0 = t_start + pass_offset_s
                for conn, stamp_ns, raw in self._messages():
                    if self.stop.is_set():
                        break
                    first = self.start_ns if first is None else first
                    if opts.ack_topic and conn.topic == opts.ack_after and triggers > 0:
                        w = self._wait_acks(triggers - summary.ack_timeouts, summary)
                        t0 += w
                        pass_offset_s += w
                    target = t0 + (stamp_ns - first) / 1e9 / opts.rate
                    self._sleep_until(target, t0, summary)
                    if self.stop.is_set():
                        break
                    if self.clock_pub is not None:
                        self._publish_clock(stamp_ns, summary)
                    self.publishers[conn.topic].publish(bytes(raw))
                    now = time.monotonic()
                    late.append((now - target) * 1e3)
                    summary.send_times_s.append(now)
                    summary.bag_times_ns.append(int(stamp_ns))
                    summary.sent[conn.topic] += 1
                    triggers += conn.topic == opts.ack_after
                    last_ns = stamp_ns
                    bar.update(1)
                    if summary.sent[conn.topic] == 1 or bar.n % 50 == 0:
                        bar.set_postfix_str(f"bag t={(stamp_ns - self.reader.start_time) / 1e9:.2f}s")
                if opts.ack_topic and triggers > 0 and not self.stop.is_set():
                    pass_offset_s += self._wait_acks(triggers - summary.ack_timeouts, summary)
                if first is None:
                    raise DatasetError(f"{self.bag}: no messages between {opts.start_s} s and "
                                       f"{(self.stop_ns - self.reader.start_time) / 1e9:.3f} s")
                summary.loops += 1
                summary.bag_s += (last_ns - self.start_ns) / 1e9
                if not opts.loop or (opts.max_loops and summary.loops >= opts.max_loops):
                    break
                # next pass starts one mean inter-message gap after the last message of this one
                gap_s = (last_ns - self.start_ns) / 1e9 / max(1, sum(summary.sent.values()) / summary.loops - 1)
                pass_offset_s += ((last_ns - self.start_ns) / 1e9 + gap_s) / opts.rate
        except KeyboardInterrupt:
            summary.interrupted = True
        finally:
            bar.close()
            summary.wall_s = time.monotonic() - t_start
            summary.late_ms_median = float(_median(late))
            summary.late_ms_max = float(max(late)) if late else 0.0
            summary.interrupted |= self.stop.is_set()
        return summary

    def close(self):
        if self._ack_node is not None:
            self._ack_exec.shutdown()
            self._ack_node.destroy_node()
            self._ack_node = None
        self.reader.close()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fpc_replay", description=__doc__.splitlines()[0], epilog=EXAMPLE,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", help="rosbag2 folder (with metadata.yaml; mcap or sqlite3)")
    p.add_argument("--rate", type=number_arg(float, *RATE_RANGE), default=1.0,
                   help=f"playback speed factor in [{RATE_RANGE[0]:g}, {RATE_RANGE[1]:g}] (default 1)")
    p.add_argument("--loop", action="store_true", help="play again from --start when the end is reached")
    p.add_argument("--loops", type=number_arg(int, 1), default=None, metavar="N",
                   help="with or without --loop: play N passes in all, then stop")
    p.add_argument("--start", type=number_arg(float, 0), default=0.0, help="skip the first S seconds of bag time")
    p.add_argument("--duration", type=number_arg(float, 0, lo_open=True), default=None,
                   help="play only D seconds of bag time")
    p.add_argument("--topics", nargs="+", default=(), help="topics to play (default: all)")
    p.add_argument("--clock", type=number_arg(float, 0, 1e6, lo_open=True), nargs="?", const=100.0, default=0.0,
                   metavar="HZ",
                   help="publish /clock (rosgraph_msgs/Clock) in bag time, at HZ between messages (default 100)")
    p.add_argument("--qos", choices=QOS_CHOICES, default="reliable", help="reliability of the publishers")
    p.add_argument("--depth", type=number_arg(int, 1, 100000), default=100,
                   help="publisher history depth (default 100)")
    p.add_argument("--wait-subscribers", type=number_arg(float, 0), default=0.0, metavar="S",
                   help="wait up to S seconds until the topics somebody subscribes to (and every other played "
                        "topic that subscriber takes) are matched before playing")
    p.add_argument("--lockstep", nargs=2, metavar=("ANSWER", "AFTER"), default=None,
                   help="before each message on AFTER wait until topic ANSWER has answered all earlier ones "
                        "(e.g. --lockstep /odom /stereo/left/image_raw: no frame is dropped by a slow node; "
                        "in a namespace give ANSWER relative, 'odom', and AFTER as the bag names it)")
    p.add_argument("--lockstep-type", default="nav_msgs/msg/Odometry", help="message type of ANSWER")
    p.add_argument("--lockstep-timeout", type=number_arg(float, 0, lo_open=True), default=10.0,
                   help="seconds to wait for one answer")
    p.add_argument("--prime", nargs="+", default=(), metavar="TOPIC",
                   help="send the first message of these topics once before playing (e.g. camera_info)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--ros-args", dest="_ros_args", action="store_true",
                   help="what follows are ROS arguments (e.g. -r __ns:=/robot1, -r /stereo/left/image_raw:=/cam0)")
    return p


@cli_main
def main(argv=None) -> int:
    from rclpy.impl.implementation_singleton import rclpy_implementation as _impl
    from rclpy.utilities import remove_ros_args
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        own = remove_ros_args(["fpc_replay", *argv])[1:]
    except _impl.RCLError as e:  # a remap rule rcl cannot parse
        raise InputError(f"invalid ROS arguments: {str(e).split(', at ')[0]}") from None
    args = build_parser().parse_args(own)
    opts = ReplayOptions(rate=args.rate, loop=args.loop or args.loops is not None, max_loops=args.loops or 0,
                         start_s=args.start, duration_s=args.duration,
                         topics=tuple(args.topics), clock_hz=args.clock or 0.0, qos=args.qos, depth=args.depth,
                         wait_subscribers_s=args.wait_subscribers, progress=not args.no_progress,
                         ack_topic=args.lockstep[0] if args.lockstep else "",
                         ack_after=args.lockstep[1] if args.lockstep else "", ack_type=args.lockstep_type,
                         ack_timeout_s=args.lockstep_timeout, prime=tuple(args.prime))
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    ctx = rclpy.Context()
    # our own handlers stop the play cleanly; rclpy's would shut the context down under the publishers
    try:
        rclpy.init(args=["fpc_replay", *argv], context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    except _impl.RCLError as e:  # a bad remap rule, a params file that cannot be read...
        raise InputError(f"invalid ROS arguments: {str(e).split(', at ')[0]}") from None
    node = None
    try:
        try:
            node = Node("fpc_replay", context=ctx)
        except Exception as e:  # rclpy's InvalidNamespaceException and kin: a bad __ns
            raise InputError(f"invalid ROS arguments: {str(e).splitlines()[0]}") from None
        player = Player(node, args.bag, opts)
        prev = {}
        if threading.current_thread() is threading.main_thread():
            prev = {n: signal.signal(n, lambda *_: player.stop.set()) for n in (signal.SIGINT, signal.SIGTERM)}
        try:
            if opts.wait_subscribers_s > 0:
                lonely = player.wait_for_subscribers()
                if len(lonely) == len(player.publishers):
                    print(f"warning: no subscriber after {opts.wait_subscribers_s} s on {lonely}", file=sys.stderr)
                elif lonely:
                    print(f"note: nobody subscribes to {lonely}; played all the same", file=sys.stderr)
            summary = player.run()
        finally:
            for n, h in prev.items():
                signal.signal(n, h)
            player.close()
        print(summary.table())
        return 0 if not summary.interrupted else 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)


if __name__ == "__main__":
    sys.exit(main())
