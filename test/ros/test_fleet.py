"""Two robots at once (domain slot 59): fpc_vo started twice by launch_scripts/fpc_vo.sh in the
namespaces /robot1 and /robot2 with different shipped presets, each fed by its own fpc_replay of the
same bag (`--ros-args -r __ns:=...`, lockstep on its own robot's odom). Each robot has its own topics,
its own TF tree on the shared /tf and /tf_static (frames prefixed with the namespace, the camera mount
and the left -> right transform of both) and its own parameters from a params file keyed '/**'."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
from nav_msgs.msg import Odometry
from rcl_interfaces.srv import GetParameters

from fpc_ros.datasets.bag import write_bag
from fpc_ros.ros import tf as tfm

from node_helpers import DRONE, domain_id, ros_context, spin_until
from test_node_process import stop_node

REPO = Path(__file__).resolve().parents[2]
LAUNCHER = REPO / "launch_scripts" / "fpc_vo.sh"
ROBOTS = {"robot1": "kitti.yaml", "robot2": "euroc.yaml"}   # min_depth_m 2.0 and 0.4 (the default is 0.3)
N_FRAMES = 12


def _env():
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id(59)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1")


@pytest.fixture(scope="module")
def bag(render_cached, tmp_path_factory):
    return write_bag(render_cached("drone", **DRONE), tmp_path_factory.mktemp("fleet") / "bag", count=N_FRAMES)


def _get_params(node, ex, robot: str, names: list[str]) -> list:
    cli = node.create_client(GetParameters, f"/{robot}/fpc_vo/get_parameters")
    assert spin_until(ex, cli.service_is_ready, 20), f"/{robot}/fpc_vo/get_parameters not available"
    fut = cli.call_async(GetParameters.Request(names=names))
    assert spin_until(ex, fut.done, 10)
    return [v.double_value if v.type == 3 else v.string_value for v in fut.result().values]


def test_two_namespaced_robots_keep_separate_topics_tf_trees_and_parameters(bag, tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    logs = {r: tmp_path / f"{r}.log" for r in ROBOTS}
    nodes, replays = {}, {}
    try:
        for robot, preset in ROBOTS.items():
            nodes[robot] = subprocess.Popen(
                ["bash", str(LAUNCHER), str(REPO / "config" / preset), "-p", "frontend:=classical",
                 "-p", "node.image_qos:=reliable", "-r", f"__ns:=/{robot}"],
                env=_env(), stdout=logs[robot].open("w"), stderr=subprocess.STDOUT)
        with ros_context(59) as ctx:
            n = rclpy.create_node("fleet_watcher", context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(n)
            odom = {r: [] for r in ROBOTS}
            tf, static = [], []
            for r in ROBOTS:
                n.create_subscription(Odometry, f"/{r}/odom", odom[r].append, 100)
            n.create_subscription(tfm.TFMessage, "/tf", tf.append, tfm.TF_QOS)
            n.create_subscription(tfm.TFMessage, "/tf_static", static.append, tfm.TF_STATIC_QOS)
            try:
                # parameters per robot, from the presets under each namespace
                for robot, want in (("robot1", 2.0), ("robot2", 0.4)):
                    got = _get_params(n, ex, robot, ["stereo.min_depth_m", "node.frame_prefix"])
                    assert got == [want, "auto"], (robot, got, logs[robot].read_text())
                for robot in ROBOTS:
                    replays[robot] = subprocess.Popen(
                        [sys.executable, "-m", "fpc_ros.tools.replay", str(bag), "--no-progress",
                         "--wait-subscribers", "30", "--lockstep", "odom", "/stereo/left/image_raw",
                         "--lockstep-timeout", "20", "--prime", "/stereo/left/camera_info",
                         "/stereo/right/camera_info", "--ros-args", "-r", f"__ns:=/{robot}"],
                        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                assert spin_until(ex, lambda: all(p.poll() is not None for p in replays.values()), 240)
                spin_until(ex, lambda: all(len(odom[r]) >= N_FRAMES for r in ROBOTS), 5)
                spin_until(ex, lambda: len({t.child_frame_id for m in static for t in m.transforms}) >= 4, 10)
            finally:
                ex.shutdown(timeout_sec=1.0)
                n.destroy_node()
        for robot, p in replays.items():
            out = p.stdout.read()
            assert p.returncode == 0, out
            assert f"/{robot}/stereo/left/image_raw" in out and "0 timeouts" in out, out
        for robot in ROBOTS:
            assert stop_node(nodes[robot]) == 0, logs[robot].read_text()
    finally:
        for p in list(nodes.values()) + list(replays.values()):
            if p.poll() is None:
                p.kill()
                p.wait(5)
    # separate topics: each robot's odom only on its own namespace, every frame, its own frames
    for robot in ROBOTS:
        assert len(odom[robot]) == N_FRAMES, (robot, len(odom[robot]), logs[robot].read_text())
        assert {(m.header.frame_id, m.child_frame_id) for m in odom[robot]} == {(f"{robot}/odom", f"{robot}/base_link")}
    # separate TF trees on the one /tf
    pairs = {(t.header.frame_id, t.child_frame_id) for m in tf for t in m.transforms}
    assert pairs == {("robot1/odom", "robot1/base_link"), ("robot2/odom", "robot2/base_link")}, pairs
    edges = {(t.header.frame_id, t.child_frame_id) for m in static for t in m.transforms}
    assert edges == {(f"{r}/{a}", f"{r}/{b}") for r in ROBOTS for a, b in
                     (("base_link", "camera_left_optical"), ("camera_left_optical", "camera_right_optical"))}, edges
    for robot in ROBOTS:   # each took its mount from its own parameter, not from the other robot's /tf_static
        assert "(camera mount from parameter node.base_T_camera)" in logs[robot].read_text()


def test_shipped_params_files_apply_in_any_namespace():
    """A file keyed 'fpc_vo:' matches only /fpc_vo: under /robot1 it would be silently ignored."""
    import yaml
    for f in sorted((REPO / "config").glob("*.yaml")):
        assert list(yaml.safe_load(f.read_text())) == ["/**"], f.name


def test_tf_remapped_into_the_namespace_for_per_robot_tf_topics():
    """The alternative layout (nav2's multi-robot one): `-r /tf:=tf -r /tf_static:=tf_static` under
    /robot1 publishes and reads /robot1/tf and /robot1/tf_static."""
    from fpc_ros.ros.node import FpcVoNode
    with ros_context(59) as ctx:
        node = FpcVoNode(context=ctx, cli_args=["--ros-args", "-r", "__ns:=/robot1", "-r", "/tf:=tf",
                                                "-r", "/tf_static:=tf_static", "-p", "frontend:=classical"])
        try:
            assert (node._out.tf.topic_name, node._out.tf_static.topic_name) == ("/robot1/tf", "/robot1/tf_static")
            assert node.get_fully_qualified_name() == "/robot1/fpc_vo" and node.frames.base_id == "robot1/base_link"
        finally:
            node.close()
            node.destroy_node()
