"""fpc_replay pieces without DDS (fpc_ros/tools/replay.py): the parser's defaults and bounds, /clock
messages counted and stamped in bag time, the summary table's line, the publishers' QoS, and Player's
schedule, passes, priming, lockstep waits and subscriber wait on a simulated clock (a stand-in node whose
publishers log the simulated send time)."""
from types import SimpleNamespace

import numpy as np
import pytest

from fpc_ros.errors import DatasetError, InputError

pytest.importorskip("rclpy")
from fpc_ros.tools import replay  # noqa: E402
from standins import stand_in_executor  # noqa: E402


def test_parser_defaults_and_bounds():
    p = replay.build_parser()
    a = p.parse_args(["bag"])
    assert (a.rate, a.loop, a.loops, a.start, a.duration, a.topics, a.clock, a.qos, a.depth, a.wait_subscribers,
            a.lockstep, a.lockstep_type, a.lockstep_timeout, a.prime, a.no_progress) == \
        (1.0, False, None, 0.0, None, (), 0.0, "reliable", 100, 0.0, None, "nav_msgs/msg/Odometry", 10.0, (), False)
    assert p.parse_args(["bag", "--clock"]).clock == 100.0 and p.parse_args(["bag", "--start", "0"]).start == 0.0
    for bad in (["--duration", "0"], ["--clock", "0"], ["--lockstep-timeout", "0"], ["--loops", "0"],
                ["--depth", "0"], ["--start", "-1"], ["--wait-subscribers", "-1"]):
        with pytest.raises(SystemExit):
            p.parse_args(["bag", *bad])
    assert p.parse_args(["bag", "--duration", "0.001"]).duration == 0.001


def test_clock_messages_are_counted_and_carry_the_bag_time():
    sent = []
    fake = SimpleNamespace(clock_pub=SimpleNamespace(publish=sent.append))
    s = replay.ReplaySummary(bag="b")
    replay.Player._publish_clock(fake, 1_500_000_007, s)
    replay.Player._publish_clock(fake, 2_000_000_000, s)
    assert s.clock_msgs == 2
    assert [(m.clock.sec, m.clock.nanosec) for m in sent] == [(1, 500_000_007), (2, 0)]


def test_summary_table():
    s = replay.ReplaySummary(bag="b", sent={"/a": 3, "/b": 1}, published_as={"/a": "/ns/a"},
                             types={"/a": "std_msgs/msg/String"}, wall_s=2.0, bag_s=4.0, loops=1, clock_msgs=5,
                             late_ms_median=0.5, late_ms_max=2.25)
    lines = s.table().splitlines()
    assert lines[0] == f"{'topic':40s} {'type':32s} {'sent':>7s}"
    assert lines[1] == f"{'/ns/a':40s} {'std_msgs/msg/String':32s} {3:7d}"
    assert lines[2] == f"{'/b':40s} {'':32s} {1:7d}"
    assert lines[3] == ("4 messages in 2.00 s wall for 4.00 s of bag (x2.00); 1 pass(es); /clock msgs 5; "
                        "send lateness median 0.50 ms, max 2.25 ms")
    s.primed, s.acks, s.ack_timeouts, s.ack_wait_s, s.interrupted = 2, 4, 1, 0.5, True
    assert s.table().splitlines()[-1].endswith("; primed 2; lockstep: 4 answers, 1 timeouts, waited 0.50 s; "
                                               "INTERRUPTED")
    assert "(xnan)" in replay.ReplaySummary(bag="b").table()
    assert "4 messages in 0.50 s wall for 2.00 s of bag (x4.00);" in replay.ReplaySummary(
        bag="b", sent={"/a": 4}, wall_s=0.5, bag_s=2.0).table()


# --- a simulated clock: Player's schedule, waits and /clock without DDS or real time ------------------
class _Clock:
    """time.monotonic / time.sleep for replay's module, and a stop event whose wait advances the clock."""

    def __init__(self, t=0.0):
        self.t, self.sleeps = t, []

    def monotonic(self):
        return self.t

    def sleep(self, s):
        self.sleeps.append(s)
        self.t += max(s, 0.0)

    # Player.stop
    def is_set(self):
        return False

    def wait(self, s):
        self.sleep(s)
        return False

    def set(self):
        pass


class _Pub:
    def __init__(self, clock, name, log, delay_s=0.0):
        self.clock, self.topic_name, self.log, self.delay_s = clock, name, log, delay_s

    def publish(self, msg):
        self.log.append((self.clock.t, self.topic_name, msg))
        self.clock.t += self.delay_s                # a send that takes this long

    def get_subscription_count(self):
        return 1


class _Node:
    def __init__(self, clock, delay_s=0.0):
        self.clock, self.log, self.delay_s = clock, [], delay_s

    def get_namespace(self):
        return "/"

    def create_publisher(self, _cls, name, _qos):
        return _Pub(self.clock, name, self.log, self.delay_s)


def _bag(tmp_path, stamps_ns, cal_ns=None):
    from rosbags.rosbag2 import Writer

    from fpc_ros.datasets.bag import TYPESTORE
    String = TYPESTORE.types["std_msgs/msg/String"]
    with Writer(tmp_path / "b", version=8) as w:
        a = w.add_connection("/a", "std_msgs/msg/String", typestore=TYPESTORE)
        c = w.add_connection("/cal", "std_msgs/msg/String", typestore=TYPESTORE)
        w.write(c, int(stamps_ns[0] if cal_ns is None else cal_ns),
                TYPESTORE.serialize_cdr(String(data="cal"), "std_msgs/msg/String"))
        for k, s in enumerate(stamps_ns):
            w.write(a, int(s), TYPESTORE.serialize_cdr(String(data=f"m{k}"), "std_msgs/msg/String"))
    return tmp_path / "b"


def _player(monkeypatch, tmp_path, stamps_ns, delay_s=0.0, cal_ns=None, **kw):
    clock = _Clock(1000.0)
    monkeypatch.setattr(replay, "time", clock)
    node = _Node(clock, delay_s)
    p = replay.Player(node, _bag(tmp_path, stamps_ns, cal_ns), replay.ReplayOptions(**{"progress": False, **kw}))
    p.stop = clock
    return p, node, clock


def test_every_message_goes_out_at_its_bag_time_over_the_rate_never_before(monkeypatch, tmp_path):
    """Stamps over 12 s at rate 2: each send on the simulated clock is at t_start + (stamp - first) / 2,
    not a nanosecond early."""
    stamps = 50 * 10 ** 9 + np.array([0, 1, 3, 7, 12]) * 2 * 10 ** 9
    p, node, clock = _player(monkeypatch, tmp_path, stamps, rate=2.0, topics=("/a",))
    t_start = clock.t
    s = p.run()
    p.close()
    want = t_start + (stamps - stamps[0]) / 1e9 / 2.0
    got = np.array([t for t, _, _ in node.log])
    assert len(got) == 5 and np.all(got >= want) and np.all(got - want < 1e-9), got - want
    assert s.send_times_s == list(got) and s.bag_times_ns == list(stamps)
    assert s.bag_s == 24.0 and s.loops == 1 and s.bag == str(tmp_path / "b")


def test_a_second_pass_starts_one_mean_gap_after_the_first_ends(monkeypatch, tmp_path):
    """Five messages 10 ms apart, two passes: the second pass's messages are 50 ms after the first's (40 ms of
    play and one mean gap)."""
    stamps = 10 ** 9 + np.arange(5) * 10_000_000
    p, node, clock = _player(monkeypatch, tmp_path, stamps, topics=("/a",), loop=True, max_loops=2)
    s = p.run()
    p.close()
    t = np.array([x for x, _, _ in node.log])
    assert len(t) == 10 and s.loops == 2
    np.testing.assert_allclose(t[5:] - t[:5], 0.05, atol=1e-9)


def test_primed_messages_go_out_just_before_the_play(monkeypatch, tmp_path):
    """--prime: the first /cal is sent, a 50 ms pause, then the play starts with its schedule."""
    stamps = 10 ** 9 + np.arange(3) * 10_000_000
    p, node, clock = _player(monkeypatch, tmp_path, stamps, prime=("/cal",))
    t_prime = clock.t
    s = p.run()
    p.close()
    assert s.primed == 1 and node.log[0][:2] == (t_prime, "/cal")
    first_play = node.log[1][0]
    assert 0.0 < first_play - t_prime <= 0.06


def test_the_progress_bar_shows_the_bag_time_on_each_topics_first_message_and_every_50(monkeypatch, tmp_path):
    import tqdm
    shown = []

    class Bar:
        def __init__(self, **kw):
            self.n = 0
            shown.append(("options", kw["total"], kw["unit"], kw["desc"], kw["disable"], kw["dynamic_ncols"]))

        def update(self, k):
            self.n += k

        def set_postfix_str(self, text):
            shown.append((self.n, text))

        def close(self):
            pass
    monkeypatch.setattr(tqdm, "tqdm", Bar)
    stamps = 10 ** 9 + np.arange(120) * 1_000_000
    p, node, clock = _player(monkeypatch, tmp_path, stamps)
    p.run()
    p.close()
    assert shown.pop(0) == ("options", 121, "msg", "replay", True, True)
    assert [n for n, _ in shown] == [1, 2, 50, 100]
    assert shown[0][1] == "bag t=0.00s" and shown[3][1] == "bag t=0.10s"  # /a's 99th message, 98 ms in


def test_clock_between_messages_is_the_bag_time_the_rate_has_reached(monkeypatch):
    """_sleep_until: /clock at clock_hz while waiting, start + (now - t0) x rate in bag time, exactly."""
    clock = _Clock(110.0)
    monkeypatch.setattr(replay, "time", clock)
    sent = []
    fake = SimpleNamespace(stop=clock, clock_pub=SimpleNamespace(publish=sent.append), start_ns=7 * 10 ** 9,
                           opts=SimpleNamespace(clock_hz=4.0, rate=2.0))
    fake._publish_clock = lambda ns, s: replay.Player._publish_clock(fake, ns, s)
    s = replay.ReplaySummary(bag="b")
    replay.Player._sleep_until(fake, 111.0, 100.0, s)
    ns = [m.clock.sec * 10 ** 9 + m.clock.nanosec for m in sent]
    assert s.clock_msgs == len(sent) == 4 and clock.t == 111.0
    assert ns == [7 * 10 ** 9 + 20 * 10 ** 9 + k * 500_000_000 for k in range(4)]


def _acker(clock, ack_at, timeout_s):
    """A stand-in Player for _wait_acks: answers arrive at the simulated times ack_at."""
    fake = SimpleNamespace(opts=SimpleNamespace(ack_timeout_s=timeout_s), stop=clock, _acks=0)

    def spin_once(timeout_sec):
        clock.t += timeout_sec
        fake._acks = sum(t <= clock.t for t in ack_at)
    fake._ack_exec = SimpleNamespace(spin_once=spin_once)
    return fake


def test_lockstep_waits_add_up_and_a_timeout_is_counted(monkeypatch):
    clock = _Clock(0.0)
    monkeypatch.setattr(replay, "time", clock)
    fake = _acker(clock, [0.02], 0.1)
    s = replay.ReplaySummary(bag="b")
    w1 = replay.Player._wait_acks(fake, 1, s)                # answered after 20 ms
    assert (s.acks, s.ack_timeouts) == (1, 0) and 0.015 < w1 < 0.03
    w2 = replay.Player._wait_acks(fake, 2, s)                # never answered: times out after 0.1 s
    assert (s.acks, s.ack_timeouts) == (1, 1) and 0.1 <= w2 < 0.11
    assert s.ack_wait_s == w1 + w2


def test_the_subscriber_wait_ends_once_the_set_has_held_the_settle_time(monkeypatch):
    """Matched at t = 0 and unchanged at t = SUBSCRIBERS_SETTLE_S: the wait returns there, at its second look."""
    times = iter([0.0, 0.0, replay.SUBSCRIBERS_SETTLE_S, 1.0, 2.0, 3.0])
    looks = []
    monkeypatch.setattr(replay, "time", SimpleNamespace(monotonic=lambda: next(times), sleep=lambda s: None))
    pub = SimpleNamespace(get_subscription_count=lambda: 1)
    fake = SimpleNamespace(opts=SimpleNamespace(wait_subscribers_s=10.0), stop=_Clock(),
                           publishers={"/a": pub, "/b": SimpleNamespace(get_subscription_count=lambda: 0)},
                           wanted_topics=lambda: looks.append(1) or {"/a"})
    assert replay.Player.wait_for_subscribers(fake) == ["/b"]
    assert len(looks) == 2


def test_median_is_the_upper_middle_and_zero_for_none():
    assert replay._median([3.0, 1.0, 2.0]) == 2.0
    assert replay._median([4.0, 1.0, 3.0, 2.0]) == 3.0
    assert replay._median([]) == 0.0


def _conn(*durabilities):
    profiles = [SimpleNamespace(durability=SimpleNamespace(name=d)) for d in durabilities]
    return SimpleNamespace(ext=SimpleNamespace(offered_qos_profiles=profiles))


def test_publishers_are_transient_local_when_the_recorded_publisher_was():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    opts = replay.ReplayOptions(depth=7)
    for conn, durable in ((_conn("TRANSIENT_LOCAL"), True), (_conn("VOLATILE", "TRANSIENT_LOCAL"), True),
                          (_conn("VOLATILE"), False), (_conn(), False),
                          (SimpleNamespace(ext=SimpleNamespace()), False),
                          (SimpleNamespace(ext=SimpleNamespace(offered_qos_profiles=[SimpleNamespace()])), False)):
        q = replay._qos(opts, conn)
        assert q.durability == (DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE)
        assert (q.history, q.depth, q.reliability) == (HistoryPolicy.KEEP_LAST, 7, ReliabilityPolicy.RELIABLE)
    q = replay._qos(replay.ReplayOptions(qos="best_effort"), _conn())
    assert q.reliability == ReliabilityPolicy.BEST_EFFORT


def test_parser_bounds_at_their_edges_and_every_help():
    p = replay.build_parser()
    assert p.parse_args(["bag", "--lockstep-timeout", "0.5"]).lockstep_timeout == 0.5
    assert p.parse_args(["bag", "--loops", "1"]).loops == 1 and p.parse_args(["bag", "--ros-args"])._ros_args
    assert p.parse_args(["bag", "--clock", "0.5"]).clock == 0.5
    assert p.parse_args(["bag", "--qos", "best_effort"]).qos == "best_effort"
    with pytest.raises(SystemExit):
        p.parse_args(["bag", "--qos", "fast"])
    help_text = " ".join(p.format_help().split())
    for text in ("reliability of the publishers", "message type of ANSWER", "seconds to wait for one answer",
                 "play again from --start when the end is reached", "topics to play (default: all)",
                 "usage: fpc_replay ", " --ros-args ", "no progress bar", "play only D seconds of bag time",
                 "publish /clock (rosgraph_msgs/Clock) in bag time, at HZ between messages (default 100)",
                 "rosbag2 folder (with metadata.yaml; mcap or sqlite3)",
                 "publish a rosbag2 bag (mcap or sqlite3) through rclpy with its original timing.",
                 "what follows are ROS arguments (e.g. -r __ns:=/robot1, -r /stereo/left/image_raw:=/cam0)",
                 "wait up to S seconds until the topics somebody subscribes to (and every other played topic that "
                 "subscriber takes) are matched before playing", "playback speed factor in [0.001, 1e+06]"):
        assert text in help_text, text
    assert replay.ReplayOptions(rate=1e6).rate == 1e6 and replay.ReplayOptions(rate=1e-3).rate == 1e-3
    with pytest.raises(InputError, match=r"--rate must be in"):
        replay.ReplayOptions(rate=1e6 * (1 + 1e-12))


def test_an_unknown_message_type_names_its_package_and_message():
    with pytest.raises(DatasetError, match=r"^b: topic /odd has unknown message type foo_msgs/msg/Bar \(no Python "
                                           r"package foo_msgs with msg Bar is installed\); leave the topic out with "
                                           r"--topics$"):
        replay.message_class("foo_msgs/msg/Bar", "/odd", "b")
    with pytest.raises(DatasetError, match=r"^b: topic /odd has message type 'foo/Bar', expected 'package/msg/Name'$"):
        replay.message_class("foo/Bar", "/odd", "b")
    assert replay.message_class("std_msgs/msg/String", "/a", "b").__name__ == "String"


def test_a_clock_under_one_hertz_is_still_published(monkeypatch, tmp_path):
    p, node, clock = _player(monkeypatch, tmp_path, 10 ** 9 + np.arange(2) * 10_000_000, clock_hz=0.5)
    assert p.clock_pub is not None and p.clock_pub.topic_name == "/clock"
    p.close()
    (tmp_path / "2").mkdir()
    p, node, clock = _player(monkeypatch, tmp_path / "2", 10 ** 9 + np.arange(2) * 10_000_000)
    assert p.clock_pub is None
    p.close()


def test_topics_to_prime_or_answer_must_be_played(monkeypatch, tmp_path):
    stamps = 10 ** 9 + np.arange(2) * 10_000_000
    with pytest.raises(DatasetError, match=r"/b: --prime topic /cam is not among the played topics$"):
        _player(monkeypatch, tmp_path, stamps, prime=("/cam",))
    with pytest.raises(DatasetError, match=r"/b: --lockstep topic /cal is not among the played topics$"):
        (tmp_path / "2").mkdir()
        _player(monkeypatch, tmp_path / "2", stamps, topics=("/a",), ack_topic="/odom", ack_after="/cal")


def test_a_stop_during_a_long_wait_ends_it_at_once(monkeypatch):
    """Waits longer than 50 ms are on the stop event: stopping wakes the play (10 ms later here), it does not
    sleep the rest of the second."""
    clock = _Clock(0.0)
    monkeypatch.setattr(replay, "time", clock)

    class Stop:
        stopped = False

        def is_set(self):
            return self.stopped

        def wait(self, s):
            self.stopped = True
            clock.t += 0.01
            return True
    fake = SimpleNamespace(stop=Stop(), clock_pub=None, opts=SimpleNamespace(clock_hz=0.0, rate=1.0))
    replay.Player._sleep_until(fake, 1.0, 0.0, replay.ReplaySummary(bag="b"))
    assert clock.t == 0.01


def test_the_subscriber_wait_needs_every_wanted_topic_matched(monkeypatch):
    """/a is wanted from t = 0 but matched only from t = 0.3: the set holds from there, and the wait ends at
    t = 0.6, its third look."""
    times, now = iter([0.0, 0.0, 0.3, 0.6, 0.9, 1.2]), [0.0]

    def monotonic():
        now[0] = next(times)
        return now[0]
    looks = []
    monkeypatch.setattr(replay, "time", SimpleNamespace(monotonic=monotonic, sleep=lambda s: None))
    pub = SimpleNamespace(get_subscription_count=lambda: int(now[0] >= 0.3))
    fake = SimpleNamespace(opts=SimpleNamespace(wait_subscribers_s=10.0), stop=_Clock(), publishers={"/a": pub},
                           wanted_topics=lambda: looks.append(now[0]) or {"/a"})
    assert replay.Player.wait_for_subscribers(fake) == []
    assert looks == [0.0, 0.3, 0.6]


def test_a_subscriber_that_left_the_graph_does_not_hide_the_others_topics():
    """Three nodes subscribe to /t0; the first one the graph query reaches has left: the other two's topics
    (/t1, /t2) are still wanted."""
    nodes = list({(k, 0) for k in range(3)})    # int names: the set's order is fixed, the first one has left
    gone = nodes[0]

    def by_node(name, ns):
        if (name, ns) == gone:
            raise RuntimeError("node left")
        return [(f"/t{name}", ["std_msgs/msg/String"]), ("/elsewhere", ["std_msgs/msg/String"])]
    graph = SimpleNamespace(
        get_subscriptions_info_by_topic=lambda name: [SimpleNamespace(node_name=k, node_namespace=0) for k in range(3)]
        if name == "/t0" else [],
        get_subscriber_names_and_types_by_node=by_node)
    pubs = {f"/t{k}": SimpleNamespace(topic_name=f"/t{k}") for k in range(3)}
    want = replay.Player.wanted_topics(SimpleNamespace(node=graph, publishers=pubs))
    assert want == {"/t0"} | {f"/t{k}" for k, _ in nodes[1:]}


def test_sends_that_take_time_are_late_by_it(monkeypatch, tmp_path):
    """Each send takes 2 ms: the lateness, taken once a message is sent, is 2 ms for every message."""
    stamps = 10 ** 9 + np.arange(4) * 100_000_000
    p, node, clock = _player(monkeypatch, tmp_path, stamps, delay_s=0.002, topics=("/a",))
    s = p.run()
    p.close()
    assert abs(s.late_ms_max - 2.0) < 1e-6 and abs(s.late_ms_median - 2.0) < 1e-6


@pytest.mark.parametrize("send_s", [0.0, 0.6])
def test_a_stop_while_waiting_for_the_next_message_ends_the_play_with_its_summary(monkeypatch, tmp_path, send_s):
    """Stopped half a second in: during the wait for the second message, or (a first send of 0.6 s) before it
    is read."""
    stamps = 10 ** 9 + np.array([0, 1000]) * 1_000_000
    p, node, clock = _player(monkeypatch, tmp_path, stamps, delay_s=send_s, topics=("/a",))

    class Stop(_Clock):                               # set half a second into the play
        def is_set(self):
            return clock.t >= t_stop

        def wait(self, s):
            clock.t += s
    t_stop = clock.t + 0.5
    p.stop = Stop()
    s = p.run()
    p.close()
    assert s is not None and s.interrupted and s.sent == {"/a": 1} and len(node.log) == 1


def test_every_primed_topic_is_counted_and_the_bar_shows_the_bag_time_from_the_bags_start(monkeypatch, tmp_path):
    """Two primed topics count two; /a's first message, 375 ms after /cal opened the bag, shows t=0.38s."""
    import tqdm
    shown = []

    class Bar:
        n = 0

        def __init__(self, **kw):
            pass

        def update(self, k):
            self.n += k

        def set_postfix_str(self, text):
            shown.append(text)

        def close(self):
            pass
    monkeypatch.setattr(tqdm, "tqdm", Bar)
    stamps = 10 ** 9 + 375_000_000 + np.arange(2) * 10_000_000
    p, node, clock = _player(monkeypatch, tmp_path, stamps, cal_ns=10 ** 9, topics=("/a",))
    p.run()
    p.close()
    assert shown[0] == "bag t=0.38s"
    (tmp_path / "2").mkdir()
    p, node, clock = _player(monkeypatch, tmp_path / "2", stamps, cal_ns=10 ** 9, prime=("/cal", "/a"))
    assert p.run().primed == 2
    p.close()


def test_a_lockstep_timeout_that_is_not_positive_is_refused_by_name():
    for bad in (0.0, -1.0):
        with pytest.raises(InputError, match=rf"^--lockstep-timeout must be > 0 s, got {bad}$"):
            replay.ReplayOptions(ack_timeout_s=bad)


def test_a_play_without_a_message_on_the_answered_topic_waits_for_no_answer(monkeypatch, tmp_path):
    """--lockstep on /cal, whose only message lies before --start: nothing to answer, so no wait (the answer
    executor is never spun), before or after the pass."""
    import rclpy.executors
    import rclpy.node
    spins = []

    class Node:
        def __init__(self, name, context):
            pass

        def create_subscription(self, *a, **kw):
            pass

        def destroy_node(self):
            pass

    Exec = stand_in_executor(spins.append)
    monkeypatch.setattr(rclpy.node, "Node", Node)
    monkeypatch.setattr(rclpy.executors, "SingleThreadedExecutor", Exec)
    monkeypatch.setattr(_Node, "context", None, raising=False)
    stamps = 10 ** 9 + 200_000_000 + np.arange(3) * 10_000_000
    p, node, clock = _player(monkeypatch, tmp_path, stamps, cal_ns=10 ** 9, start_s=0.1, ack_topic="/odom",
                             ack_after="/cal")
    s = p.run()
    p.close()
    assert s.sent == {"/a": 3, "/cal": 0} and spins == [] and (s.acks, s.ack_timeouts, s.ack_wait_s) == (0, 0, 0.0)
