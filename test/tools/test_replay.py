"""fpc_replay: timing against the bag's stamps, topic selection, /clock, and clear errors on bad bags."""
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from fpc_ros.datasets.bag import TYPESTORE, image_msg  # noqa: E402
from fpc_ros.errors import DatasetError, InputError  # noqa: E402
from fpc_ros.tools import replay  # noqa: E402
from node_helpers import domain_id  # noqa: E402


def make_bag(path, stamps_ns, storage="mcap", extra_type=None):
    """A bag with /cam/image (8x6 mono8) and /chat (String) at the given receive stamps."""
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3) as w:
        ci = w.add_connection("/cam/image", "sensor_msgs/msg/Image", typestore=TYPESTORE)
        cs = w.add_connection("/chat", "std_msgs/msg/String", typestore=TYPESTORE)
        if extra_type:
            cx = w.add_connection("/odd", extra_type, msgdef="int32 x", rihs01="RIHS01_" + "0" * 64)
            w.write(cx, int(stamps_ns[0]), b"\x00\x01\x00\x00\x07\x00\x00\x00")
        for k, s in enumerate(stamps_ns):
            img = np.full((6, 8), k % 256, np.uint8)
            w.write(ci, int(s), TYPESTORE.serialize_cdr(image_msg(int(s), "cam", img), "sensor_msgs/msg/Image"))
            if k % 2 == 0:
                w.write(cs, int(s) + 1000, TYPESTORE.serialize_cdr(TYPESTORE.types["std_msgs/msg/String"](data=f"m{k}"),
                                                                   "std_msgs/msg/String"))
    return path


@pytest.fixture
def ros_ctx(monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id(61)))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    nodes = []

    def make(name):
        n = Node(name, context=ctx)
        nodes.append(n)
        return n
    yield ctx, make
    for n in nodes:
        n.destroy_node()
    rclpy.shutdown(context=ctx)


def _play_and_receive(ctx, make, bag, opts, topic="/cam/image", msg_type=Image, timeout_s=10.0):
    """Play ``bag`` from a thread; receive ``topic`` raw here. Returns (summary, [(t_mono, bytes)], clocks)."""
    sub_node, pub_node = make("rx"), make("tx")
    got, clocks = [], []
    sub_node.create_subscription(msg_type, topic, lambda m: got.append((time.monotonic(), m)), 100, raw=True)
    sub_node.create_subscription(Clock, "/clock", lambda m: clocks.append(m), 100)
    player = replay.Player(pub_node, bag, opts)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(sub_node)
    out = {}
    t = threading.Thread(target=lambda: out.setdefault("s", player.run()))
    end = time.monotonic() + 3.0
    while player.publishers[topic].get_subscription_count() == 0 and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
    t.start()
    end = time.monotonic() + timeout_s
    while (t.is_alive() or time.monotonic() < end - timeout_s + 0.3) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.005)
    player.stop.set()
    t.join(2.0)
    for _ in range(20):
        ex.spin_once(timeout_sec=0.01)
    ex.shutdown()
    player.close()
    return out["s"], got, clocks


def test_rate_1_keeps_the_bags_intervals(tmp_path, ros_ctx):
    rng = np.random.default_rng(0)
    gaps_ns = rng.integers(20, 80, 40) * 1_000_000   # irregular 20..80 ms gaps, 2 s in all
    stamps = 1_700_000_000 * 10 ** 9 + np.concatenate(([0], np.cumsum(gaps_ns)))
    bag = make_bag(tmp_path / "b", stamps)
    summary, got, _ = _play_and_receive(*ros_ctx, bag, replay.ReplayOptions(rate=1.0, progress=False))
    assert summary.sent == {"/cam/image": 41, "/chat": 21}
    assert len(got) == 41
    recv = np.diff([t for t, _ in got]) * 1e3
    bag_ms = np.diff(stamps) / 1e6
    err = np.abs(recv - bag_ms)
    print(f"rate 1: |received interval - bag interval| median {np.median(err):.2f} ms, max {err.max():.2f} ms")
    assert np.median(err) <= 5.0
    # the bytes arrive unchanged
    msg = deserialize_message(got[5][1], Image)
    assert msg.width == 8 and msg.data[0] == 5 and msg.header.stamp.nanosec == stamps[5] % 10 ** 9


def test_rate_5_plays_in_a_fifth_of_the_time(tmp_path, ros_ctx):
    stamps = 1_400_000_000 * 10 ** 9 + np.arange(95) * 50_000_000  # 95 frames at 20 Hz: 4.7 s
    bag = make_bag(tmp_path / "b", stamps)
    summary, got, _ = _play_and_receive(*ros_ctx, bag, replay.ReplayOptions(rate=5.0, progress=False))
    ratio = summary.wall_s / summary.bag_s
    print(f"rate 5: 95 frames, {summary.bag_s:.2f} s of bag in {summary.wall_s:.3f} s wall (ratio {ratio:.3f})")
    assert len(got) == 95
    assert ratio >= 0.2 - 1e-3          # never faster than the schedule
    assert ratio < 0.3                  # and close to a fifth


def test_topics_start_duration_and_clock(tmp_path, ros_ctx):
    stamps = 1_000 * 10 ** 9 + np.arange(30) * 20_000_000  # 0.6 s
    bag = make_bag(tmp_path / "b", stamps)
    opts = replay.ReplayOptions(rate=2.0, topics=("/cam/image",), start_s=0.1, duration_s=0.2, clock_hz=200,
                                progress=False)
    summary, got, clocks = _play_and_receive(*ros_ctx, bag, opts)
    assert summary.sent == {"/cam/image": 10}   # stamps 0.10 .. 0.28 s
    assert len(got) == 10
    assert clocks, "no /clock received"
    c = [m.clock.sec * 10 ** 9 + m.clock.nanosec for m in clocks]
    assert min(c) >= stamps[5] - 1 and max(c) <= stamps[14] + 1 and c == sorted(c)
    assert "10 messages" in summary.table() and "/cam/image" in summary.table()


def test_loop_plays_again(tmp_path, ros_ctx):
    stamps = 1_000 * 10 ** 9 + np.arange(5) * 10_000_000
    bag = make_bag(tmp_path / "b", stamps)
    ctx, make = ros_ctx
    player = replay.Player(make("tx"), bag, replay.ReplayOptions(rate=1.0, loop=True, progress=False))
    threading.Timer(0.15, player.stop.set).start()
    s = player.run()
    player.close()
    assert s.loops >= 2 and s.sent["/cam/image"] >= 10
    # passes follow each other on one schedule: sends stay increasing and no pass starts early
    assert np.all(np.diff(s.send_times_s) >= 0)


def test_sqlite3_bag_plays_through_the_cli(tmp_path, ros_ctx, capsys):
    bag = make_bag(tmp_path / "b", 1_000 * 10 ** 9 + np.arange(4) * 5_000_000, storage="sqlite3")
    assert replay.main([str(bag), "--rate", "4", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "/cam/image" in out and "6 messages" in out


def test_bad_bags_give_clear_errors(tmp_path, ros_ctx, capsys):
    ctx, make = ros_ctx
    node = make("tx")
    with pytest.raises(DatasetError, match=r"nothere: bag not found"):
        replay.Player(node, tmp_path / "nothere")
    bag = make_bag(tmp_path / "b", 1_000 * 10 ** 9 + np.arange(3) * 5_000_000)
    (bag / "metadata.yaml").rename(tmp_path / "meta.bak")
    with pytest.raises(DatasetError, match=r"b: missing metadata.yaml"):
        replay.Player(node, bag)
    assert replay.main([str(bag), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "missing metadata.yaml" in err
    odd = make_bag(tmp_path / "odd", 1_000 * 10 ** 9 + np.arange(3) * 5_000_000, extra_type="foo_msgs/msg/Bar")
    with pytest.raises(DatasetError, match=r"odd: topic /odd has unknown message type foo_msgs/msg/Bar"):
        replay.Player(node, odd)
    p = replay.Player(node, odd, replay.ReplayOptions(topics=("/chat",), progress=False))  # leaving it out works
    p.close()
    with pytest.raises(DatasetError, match=r"topic\(s\) \['/nope'\] not in the bag"):
        replay.Player(node, odd, replay.ReplayOptions(topics=("/nope",)))
    with pytest.raises(InputError, match=r"--start 9.0 s is past the end"):
        replay.Player(node, odd, replay.ReplayOptions(start_s=9.0, topics=("/chat",)))
    with pytest.raises(InputError, match=r"--rate must be in \[0.001, 1e\+06\], got 0"):
        replay.ReplayOptions(rate=0)
    with pytest.raises(InputError, match=r"--rate must be in \[0.001, 1e\+06\], got 1e-300"):
        replay.ReplayOptions(rate=1e-300)


def test_a_rate_too_small_to_schedule_is_refused_at_the_command_line(tmp_path, capsys):
    bag = make_bag(tmp_path / "b", 1_000 * 10 ** 9 + np.arange(2) * 5_000_000)
    with pytest.raises(SystemExit) as e:
        replay.main([str(bag), "--rate", "1e-300", "--no-progress"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "argument --rate: must be >= 0.001, got '1e-300'" in err and "Traceback" not in err


def test_ros_args_namespace_the_bags_topics(tmp_path, ros_ctx, capsys):
    """`--ros-args -r __ns:=/robot1`: the bag's /cam/image goes out as /robot1/cam/image."""
    ctx, make = ros_ctx
    bag = make_bag(tmp_path / "b", 1_000 * 10 ** 9 + np.arange(5) * 5_000_000)
    rx = make("rx")
    got, plain = [], []
    rx.create_subscription(Image, "/robot1/cam/image", got.append, 100, raw=True)
    rx.create_subscription(Image, "/cam/image", plain.append, 100, raw=True)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rx)
    out = {}
    t = threading.Thread(target=lambda: out.setdefault("rc", replay.main(
        [str(bag), "--no-progress", "--wait-subscribers", "20", "--ros-args", "-r", "__ns:=/robot1"])))
    t.start()
    end = time.monotonic() + 30
    while (t.is_alive() or len(got) < 5) and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.01)
    t.join(5)
    ex.shutdown()
    assert out.get("rc") == 0 and len(got) == 5 and not plain
    table = capsys.readouterr().out
    assert "/robot1/cam/image" in table and "/robot1/chat" in table


def test_bad_ros_args_are_a_clear_error(tmp_path, ros_ctx, capsys):
    bag = make_bag(tmp_path / "b", 1_000 * 10 ** 9 + np.arange(2) * 5_000_000)
    assert replay.main([str(bag), "--no-progress", "--ros-args", "-r", "__ns:=/a b"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: invalid ROS arguments") and "Traceback" not in err


def test_wait_subscribers_waits_for_the_subscribed_topics_only(tmp_path, ros_ctx):
    """Only /cam/image has a subscriber: the wait ends once it is matched and /chat is reported lonely
    (waiting for every played topic would last the whole --wait-subscribers time)."""
    ctx, make = ros_ctx
    bag = make_bag(tmp_path / "b", 1_000 * 10 ** 9 + np.arange(3) * 5_000_000)
    make("rx").create_subscription(Image, "/cam/image", lambda m: None, 10)
    player = replay.Player(make("tx"), bag, replay.ReplayOptions(wait_subscribers_s=120.0, progress=False))
    try:
        t0 = time.monotonic()
        assert player.wait_for_subscribers() == ["/chat"]
        assert time.monotonic() - t0 < 60.0   # not the 120 s timeout: a behaviour check, not a speed one
        assert player.wanted_topics() == {"/cam/image"}
    finally:
        player.close()


@pytest.mark.parametrize("damage", ["chunk", "truncated"])
def test_corrupt_bags_are_reported_with_the_file(tmp_path, ros_ctx, damage):
    ctx, make = ros_ctx
    bag = make_bag(tmp_path / "b", 1_000 * 10 ** 9 + np.arange(200) * 5_000_000)
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    if damage == "chunk":  # random bytes over records inside the chunk: lengths and opcodes become garbage
        mid = len(data) // 3
        data[mid:mid + 4096] = np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes()
        message = r"b: corrupt bag data after \d+ messages: b.mcap: chunk \d+ at byte \d+ is corrupt"
    else:
        data = data[:len(data) // 2]
        message = r"b: cannot open as a rosbag2 bag: b.mcap: torn record at byte \d+ .*; fpc_record --recover .*/b closes it"
    mcap.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=message):
        p = replay.Player(make("tx"), bag, replay.ReplayOptions(rate=1000.0, progress=False))
        p.run()


def test_lockstep_waits_for_a_slow_consumer_and_prime_sends_first(tmp_path, ros_ctx):
    """A consumer that answers each image on /ack after 30 ms and keeps only the newest one (like fpc_vo)."""
    from nav_msgs.msg import Odometry
    ctx, make = ros_ctx
    stamps = 1_000 * 10 ** 9 + np.arange(20) * 1_000_000       # 1 kHz: far faster than the consumer
    bag = make_bag(tmp_path / "b", stamps)
    worker = make("slow")
    ack_pub = worker.create_publisher(Odometry, "/ack", 100)
    seen, first_chat = [], []
    pending = []

    def on_image(raw):
        pending[:] = [raw]  # newest only: anything not processed in time is lost

    worker.create_subscription(Image, "/cam/image", on_image, 100, raw=True)
    worker.create_subscription(String, "/chat", lambda m: first_chat.append((len(seen), m.data)), 100)
    opts = replay.ReplayOptions(rate=1.0, progress=False, ack_topic="/ack", ack_after="/cam/image",
                                ack_timeout_s=3.0, prime=("/chat",))
    player = replay.Player(make("tx"), bag, opts)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(worker)
    stop = threading.Event()

    def consume():
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.002)
            if pending:
                raw = pending.pop()
                time.sleep(0.03)
                seen.append(deserialize_message(raw, Image).data[0])
                ack_pub.publish(Odometry())
    t = threading.Thread(target=consume)
    t.start()
    end = time.monotonic() + 3
    while player.publishers["/cam/image"].get_subscription_count() == 0 and time.monotonic() < end:
        time.sleep(0.01)
    time.sleep(0.2)
    s = player.run()
    stop.set()
    t.join(2)
    ex.shutdown()
    player.close()
    assert seen == list(range(20)), seen   # every frame processed, in order
    assert s.acks == 20 and s.ack_timeouts == 0
    assert s.primed == 1 and first_chat and first_chat[0] == (0, "m0")   # primed before any image
    assert "lockstep: 20 answers, 0 timeouts" in s.table()


def test_wait_subscribers_warns_only_when_nobody_subscribes(tmp_path, ros_ctx, capsys):
    ctx, make = ros_ctx
    bag = make_bag(tmp_path / "b", 1_000 * 10 ** 9 + np.arange(2) * 5_000_000)
    assert replay.main([str(bag), "--no-progress", "--wait-subscribers", "0.5"]) == 0
    assert "warning: no subscriber after 0.5 s on ['/cam/image', '/chat']" in capsys.readouterr().err
    rx = make("rx")
    rx.create_subscription(Image, "/cam/image", lambda m: None, 10)
    assert replay.main([str(bag), "--no-progress", "--wait-subscribers", "20"]) == 0
    err = capsys.readouterr().err
    assert "note: nobody subscribes to ['/chat']; played all the same" in err and "warning" not in err
