"""fpc_vo in its own process (started by launch_scripts/fpc_vo.sh), fed by this test process over
DDS on loopback (domain slots 50-51, node_helpers.domain_id): stamps, poses, overlays, reset, a flood, clean shutdown."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image
from std_srvs.srv import Trigger

from fpc_ros.core.geometry import se3_inverse
from fpc_ros.core.stamps import stamp_to_ns
from fpc_ros.ros import convert as cv

from node_helpers import DRONE, as_sequence, camera_infos, diag_values, domain_id, ros_context, spin_until
from test_node import camera_poses

REPO = Path(__file__).resolve().parents[2]
LAUNCHER = REPO / "launch_scripts" / "fpc_vo.sh"


@pytest.fixture(scope="module")
def seq(render_cached):
    return as_sequence(render_cached("drone", **DRONE))


def start_node(domain: int, log: Path, *ros_args: str) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id(domain)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return subprocess.Popen(["bash", str(LAUNCHER), str(REPO / "config" / "fpc_vo.yaml"), "-p", "frontend:=classical",
                             *ros_args], env=env, stdout=log.open("w"), stderr=subprocess.STDOUT)


def stop_node(proc: subprocess.Popen) -> int:
    """SIGINT, as Ctrl-C would; the exit code (killed after 15 s: -9)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
            return -9
    return proc.returncode


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS")


class Feeder:
    """This process's side: publishers of the stereo input, subscribers of odom, overlays, diagnostics."""

    def __init__(self, ctx):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.n = rclpy.create_node("fpc_vo_feeder", context=ctx)
        self.pub = {k: self.n.create_publisher(t, f"stereo/{k.replace('_info', '/camera_info').replace('_img', '/image_raw')}", 10)
                    for k, t in (("left_img", Image), ("right_img", Image), ("left_info", CameraInfo),
                                 ("right_info", CameraInfo))}
        self.odom, self.kp, self.diag = [], [], []
        self.n.create_subscription(Odometry, "odom", self.odom.append, 100)
        self.n.create_subscription(Image, "keypoints/image", self.kp.append, 100)
        self.n.create_subscription(DiagnosticArray, "/diagnostics", self.diag.append, 100)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.n)

    def spin_until(self, cond, timeout_s):
        return spin_until(self.ex, cond, timeout_s)

    def ready(self, timeout_s=30.0) -> bool:
        return self.spin_until(lambda: all(p.get_subscription_count() > 0 for p in self.pub.values())
                               and self.n.count_publishers("/odom") > 0, timeout_s)

    def publish(self, seq, k, stamp_ns=None):
        s = int(seq.stamps_ns[k]) if stamp_ns is None else stamp_ns
        li, ri = camera_infos(seq.calib, s)
        self.pub["left_info"].publish(li)
        self.pub["right_info"].publish(ri)
        lf, rf = seq.frames[k % len(seq.frames)]
        self.pub["left_img"].publish(cv.array_to_image(lf, "mono8", s, "camera_left_optical"))
        self.pub["right_img"].publish(cv.array_to_image(rf, "mono8", s, "camera_right_optical"))

    def last_diag(self):
        return diag_values(self.diag[-1].status[0]) if self.diag else {}

    def close(self):
        self.ex.shutdown(timeout_sec=1.0)
        self.n.destroy_node()


def test_two_processes_stamps_poses_overlays_reset(seq, tmp_path):
    log = tmp_path / "fpc_vo.log"
    proc = start_node(50, log, "-p", "node.path_max_length:=5")
    try:
        with ros_context(50) as ctx:
            f = Feeder(ctx)
            try:
                assert f.ready(), f"fpc_vo did not come up:\n{log.read_text()}"
                missing = []
                for k in range(len(seq.frames)):
                    n = len(f.odom)
                    f.publish(seq, k)
                    # the node subscribes best effort (sensor data): a lost sample is possible, not a hang
                    if not f.spin_until(lambda: len(f.odom) > n, 5.0):
                        missing.append(k)
                    if k == 20:
                        cli = f.n.create_client(Trigger, "/fpc_vo/reset")
                        assert f.spin_until(cli.service_is_ready, 5)
                        fut = cli.call_async(Trigger.Request())
                        assert f.spin_until(fut.done, 5) and fut.result().success, log.read_text()
                assert len(missing) <= 2, missing
                stamps = [stamp_to_ns(m.header.stamp) for m in f.odom]
                sent = [int(s) for k, s in enumerate(seq.stamps_ns) if k not in missing]
                assert stamps == sent
                est = camera_poses(f.odom)
                idx = [k for k in range(len(seq.frames)) if k not in missing]
                gt = se3_inverse(seq.T_world_cam[idx[0]]) @ seq.T_world_cam[idx]  # origin: first frame the node saw
                upto = idx.index(20) + 1  # before the reset, the pose follows the ground truth closely
                err = np.linalg.norm(est[:upto, :3, 3] - gt[:upto, :3, 3], axis=1)
                length = np.linalg.norm(np.diff(gt[:upto, :3, 3], axis=0), axis=1).sum()
                assert err.max() < 0.03 * length, (err.max(), length)
                w, h = seq.calib.image_size
                assert f.kp and all((m.encoding, m.width, m.height) == ("bgr8", w, h) for m in f.kp)
                assert {stamp_to_ns(m.header.stamp) for m in f.kp} <= set(stamps)
                assert f.spin_until(lambda: f.last_diag().get("resets") == "1"
                                    and f.last_diag().get("processed") == str(len(stamps)), 5), f.last_diag()
                assert f.last_diag()["status"] == "TRACKING"
            finally:
                f.close()
        assert stop_node(proc) == 0, log.read_text()
        text = log.read_text()
        assert "calibration received: 320x240" in text and "reset: tracking restarts" in text
    finally:
        stop_node(proc)


def test_flood_drops_frames_and_keeps_memory_bounded(seq, tmp_path):
    """Input at 10x the camera rate: frames are dropped (counted), nothing queues, memory stays flat."""
    log = tmp_path / "fpc_vo.log"
    proc = start_node(51, log)
    n_flood, rate_hz = 400, 200.0
    try:
        with ros_context(51) as ctx:
            f = Feeder(ctx)
            try:
                assert f.ready(), f"fpc_vo did not come up:\n{log.read_text()}"
                for k in range(5):  # warm up at a gentle pace
                    n = len(f.odom)
                    f.publish(seq, k)
                    f.spin_until(lambda: len(f.odom) > n, 5.0)
                rss0 = rss_mb(proc.pid)
                s0 = int(seq.stamps_ns[5])
                t0 = time.monotonic()
                for k in range(n_flood):
                    f.publish(seq, 5 + k % 20, s0 + k * 5_000_000)
                    f.ex.spin_once(timeout_sec=max(0.0, t0 + (k + 1) / rate_hz - time.monotonic()))
                rss1 = rss_mb(proc.pid)
                # settle: once the node is idle, every pair it formed was processed or counted as dropped
                def settled():
                    d = f.last_diag()
                    return bool(d) and int(d["paired"]) > 0 and \
                        int(d["paired"]) == int(d["processed"]) + int(d["dropped"])
                counts = lambda d: {k: d.get(k) for k in ("paired", "processed", "dropped", "step_errors",
                                                          "no_camera_info", "bad_image", "size_mismatch",
                                                          "unpaired_left", "unpaired_right", "last_problem")}
                assert f.spin_until(settled, 30), counts(f.last_diag())
                d = f.last_diag()
                paired, processed, dropped = int(d["paired"]), int(d["processed"]), int(d["dropped"])
                assert dropped > 0 and processed < paired, d
                # ~60 MB of images went in; queueing them would show up here
                assert rss1 - rss0 < 40.0, (rss0, rss1)
            finally:
                f.close()
        assert stop_node(proc) == 0, log.read_text()
    finally:
        stop_node(proc)
    print(f"flood: sent {n_flood} pairs at {rate_hz:.0f} Hz; node received {d['received_left']}/"
          f"{d['received_right']} (middleware reported lost {d['dds_lost_left']}/{d['dds_lost_right']}), "
          f"paired {paired}, processed {processed}, dropped {dropped}; "
          f"RSS {rss0:.0f} -> {rss1:.0f} MB")


def test_launcher_help_and_bad_params_file(tmp_path):
    r = subprocess.run(["bash", str(LAUNCHER), "--help"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and "Usage: launch_scripts/fpc_vo.sh [PARAMS.yaml] [ROS ARGS...]" in r.stdout
    r = subprocess.run(["bash", str(LAUNCHER), str(tmp_path / "none.yaml")], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2 and "params file" in r.stderr and "not found" in r.stderr


def test_fpc_vo_cli_errors_and_help(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id(52)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    r = subprocess.run([sys.executable, "-m", "fpc_ros.ros.node", "--help"], capture_output=True, text=True,
                       timeout=60, env=env)
    assert r.returncode == 0 and "example:" in r.stdout and "--params-file" in r.stdout
    r = subprocess.run([sys.executable, "-m", "fpc_ros.ros.node", "--ros-args", "-p", "frontend:=classical",
                        "-p", "keypoints.top_k:=0"], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2, r.stderr
    assert "error: parameter 'keypoints.top_k': value refused (must be >= 1)" in r.stderr
    r = subprocess.run([sys.executable, "-m", "fpc_ros.ros.node", "--ros-args", "--params-file",
                        str(tmp_path / "none.yaml")], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 2 and "error: invalid ROS arguments:" in r.stderr and "none.yaml" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_ros2_launch_file_is_valid_python():
    import ast
    src = (REPO / "launch_scripts" / "fpc_vo.launch.py").read_text()
    tree = ast.parse(src)
    assert "generate_launch_description" in {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "stereo/left/image_raw" in src and "params_file" in src
