"""fpc_record: raw recording into a bag that replays, trajectory files evo reads, clean stop on SIGINT."""
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from evo.tools import file_interface  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from fpc_ros.core.geometry import make_T, quat_from_R, se3_inverse  # noqa: E402
from fpc_ros.errors import DatasetError, InputError  # noqa: E402
from fpc_ros.eval.metrics import read_kitti_poses, read_tum  # noqa: E402
from fpc_ros.tools import record, replay  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from node_helpers import domain_id  # noqa: E402
from test_replay import make_bag  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture
def ros_ctx(monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id(62)))
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def _rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def _odom(stamp_ns, T):
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp_ns), 10 ** 9)
    m.header.frame_id, m.child_frame_id = "odom", "base_link"
    w, x, y, z = quat_from_R(T[:3, :3])
    m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = (float(v) for v in T[:3, 3])
    m.pose.pose.orientation.w, m.pose.pose.orientation.x = float(w), float(x)
    m.pose.pose.orientation.y, m.pose.pose.orientation.z = float(y), float(z)
    return m


def _spin(ex, rec, seconds, until=None):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rec.discover()
        ex.spin_once(timeout_sec=0.01)
        if until is not None and until():
            break


def test_records_odometry_and_topics_then_replays(tmp_path, ros_ctx):
    ctx = ros_ctx
    pub_node, rec_node = Node("src", context=ctx), Node("rec", context=ctx)
    odom_pub = pub_node.create_publisher(Odometry, "/odom", 100)
    chat_pub = pub_node.create_publisher(String, "/chat", 100)
    rec = record.Recorder(rec_node, tmp_path / "rec", record.RecordOptions(topics=("/chat",)))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rec_node)
    _spin(ex, rec, 3.0, until=lambda: len(rec.subs) == 2)
    assert set(rec.subs) == {"/chat", "/odom"}
    # wait until both publishers are matched with the recorder's subscriptions (not a fixed sleep)
    _spin(ex, rec, 10.0, until=lambda: odom_pub.get_subscription_count() >= 1 and chat_pub.get_subscription_count() >= 1)
    assert odom_pub.get_subscription_count() >= 1 and chat_pub.get_subscription_count() >= 1
    # camera poses T_world_cam along a curve; the node publishes T_odom_base = T_bc T_wc T_bc^-1
    x, y, z, qx, qy, qz, qw = record.DEFAULT_BASE_T_CAMERA
    from fpc_ros.core.geometry import R_from_quat
    T_bc = make_T(R_from_quat(np.array([qw, qx, qy, qz])), [x, y, z])
    stamps = 1_700_000_000 * 10 ** 9 + np.arange(25) * 50_000_000
    T_wc = [make_T(_rot(1, 0.02 * k), [0.1 * k, 0.01 * k, 0.5 * k]) for k in range(25)]
    for k, (s, T) in enumerate(zip(stamps, T_wc)):
        odom_pub.publish(_odom(s, T_bc @ T @ se3_inverse(T_bc)))
        if k % 5 == 0:
            chat_pub.publish(String(data=f"c{k}"))
        ex.spin_once(timeout_sec=0.005)
    odom_pub.publish(_odom(stamps[3], np.eye(4)))  # out of order: skipped, counted
    _spin(ex, rec, 3.0, until=lambda: rec.summary.counts.get("/odom", 0) >= 26 and rec.summary.counts["/chat"] >= 5)
    summary = rec.close(tmp_path / "traj.tum", tmp_path / "traj.kitti")
    ex.shutdown()
    assert summary.counts == {"/odom": 26, "/chat": 5}
    assert summary.poses == 25 and summary.skipped_poses == 1
    assert "31 messages" in summary.table()
    # the bag is complete and typed; nothing temporary is left beside it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec", "traj.kitti", "traj.tum"]
    with Reader(tmp_path / "rec") as r:
        assert {c.topic: (c.msgtype, c.msgcount) for c in r.connections} == {
            "/odom": ("nav_msgs/msg/Odometry", 26), "/chat": ("std_msgs/msg/String", 5)}
    # the trajectory is the camera's again, in both files; evo reads the TUM file
    tum = read_tum(tmp_path / "traj.tum")
    np.testing.assert_array_equal(tum.stamps_ns, stamps)
    np.testing.assert_allclose(tum.T_world_cam, np.array(T_wc), atol=1e-8)
    kit = read_kitti_poses(tmp_path / "traj.kitti", stamps)
    np.testing.assert_allclose(kit.T_world_cam, np.array(T_wc), atol=1e-8)
    ev = file_interface.read_tum_trajectory_file(str(tmp_path / "traj.tum"))
    assert ev.num_poses == 25
    np.testing.assert_allclose(ev.positions_xyz, np.array(T_wc)[:, :3, 3], atol=1e-8)
    # the recorded bag plays back
    player = replay.Player(pub_node, tmp_path / "rec", replay.ReplayOptions(rate=50.0, progress=False))
    s = player.run()
    player.close()
    assert s.sent == {"/odom": 26, "/chat": 5}
    pub_node.destroy_node()
    rec_node.destroy_node()


def test_records_a_replayed_bag_and_refuses_existing_output(tmp_path, ros_ctx):
    ctx = ros_ctx
    bag = make_bag(tmp_path / "src", 1_000 * 10 ** 9 + np.arange(10) * 10_000_000)
    pub_node, rec_node = Node("src", context=ctx), Node("rec", context=ctx)
    player = replay.Player(pub_node, bag, replay.ReplayOptions(rate=1.0, progress=False))
    rec = record.Recorder(rec_node, tmp_path / "copy", record.RecordOptions(topics=("/cam/image", "/chat")))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rec_node)
    _spin(ex, rec, 3.0, until=lambda: len(rec.subs) == 2)
    # wait until the player's publishers are matched with the recorder's subscriptions (not a fixed sleep)
    matched = lambda: all(player.publishers[t].get_subscription_count() >= 1 for t in ("/cam/image", "/chat"))  # noqa: E731
    _spin(ex, rec, 10.0, until=matched)
    assert matched()
    import threading
    t = threading.Thread(target=player.run)
    t.start()
    _spin(ex, rec, 3.0, until=lambda: not t.is_alive() and rec.summary.counts.get("/cam/image") == 10)
    t.join()
    player.close()
    s = rec.close(tmp_path / "none.tum")
    ex.shutdown()
    assert s.counts == {"/cam/image": 10, "/chat": 5}
    assert not (tmp_path / "none.tum").exists() and any("no poses on /odom" in w for w in rec.warnings)
    with Reader(tmp_path / "copy") as r:
        raw = [bytes(d) for c, _, d in r.messages() if c.topic == "/cam/image"]
    with Reader(bag) as r:
        orig = [bytes(d) for c, _, d in r.messages() if c.topic == "/cam/image"]
    assert raw == orig  # byte for byte
    with pytest.raises(DatasetError, match=r"copy: output exists"):
        record.Recorder(rec_node, tmp_path / "copy")
    with pytest.raises(InputError, match=r"--frame must be 'camera' or 'base'"):
        record.RecordOptions(frame="world")
    r2 = record.Recorder(rec_node, tmp_path / "kept")
    r2.abort()  # an error elsewhere: the bag is closed, nothing recorded is deleted
    assert (tmp_path / "kept" / "metadata.yaml").is_file() and not list(tmp_path.glob(".kept*"))
    with Reader(tmp_path / "kept") as r:
        assert r.message_count == 0
    pub_node.destroy_node()
    rec_node.destroy_node()


def test_cli_stops_cleanly_on_sigint(tmp_path):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain_id(63)), PYTHONPATH=REPO)
    out = tmp_path / "sig"
    p = subprocess.Popen([sys.executable, "-m", "fpc_ros.tools.record", str(out), "--duration", "60",
                          "--tum", str(tmp_path / "t.tum")], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        end = time.monotonic() + 20
        while time.monotonic() < end and not (out / "sig.mcap").is_file():
            time.sleep(0.05)
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        so, se = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, se
    assert (out / "metadata.yaml").is_file() and not list(tmp_path.glob(".sig*"))
    assert "0 messages" in so and "no poses on /odom" in se
    assert record.main([str(out)]) == 2  # exists: one-line error, exit 2
