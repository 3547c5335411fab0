"""fpc_vo faults: duplicates, stamp jumps both ways and a restart (in process); a camera_info that
claims 12000x12000 beside 1226x370 images (a separate process, its peak RSS measured)."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from node_helpers import DRONE, Harness, as_sequence, camera_infos, domain_id, ros_context, spin_until  # noqa: E402

from fpc_ros.core.calibration import CameraCalibration, StereoCalibration  # noqa: E402
from fpc_ros.ros import convert as cv  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
RSS_LIMIT_MB = 400.0


@pytest.fixture(scope="module")
def seq(render_cached):
    return as_sequence(render_cached("drone", **DRONE))


def test_duplicates_are_dropped_and_jumps_reset_once_each(seq):
    with ros_context(68) as ctx:
        h = Harness(ctx, overrides={"node.max_stamp_gap_s": 1.0})
        try:
            s = [int(x) for x in seq.stamps_ns]
            h.run(seq, range(0, 6))
            n_odom = len(h.got["odom"])
            # the last pair sent again: dropped and counted, no reset, no output
            h.publish_pair(s[5], *seq.frames[5], calib=seq.calib)
            assert h.wait_counter("duplicates", 2)
            h.spin_until(lambda: False, 0.3)
            assert len(h.got["odom"]) == n_odom and h.node.counters["stream_resets"] == 0
            # the stream restarts (stamps go back): one reset, then it tracks again
            h.run(seq, range(0, 4))
            assert h.node.counters["stream_resets"] == 1
            # a jump 100 s ahead: one more reset
            far = seq.stamps_ns + 100 * 10**9
            for k in range(4, 8):
                n = len(h.got["odom"])
                h.publish_pair(int(far[k]), *seq.frames[k], calib=seq.calib)
                assert h.spin_until(lambda: len(h.got["odom"]) > n)
            c = h.node.counters
            assert c["stream_resets"] == 2 and c["duplicates"] == 2 and c["processed"] == 6 + 4 + 4
            assert c["step_errors"] == 0
            assert h.node.last_result.status.name in ("INITIALIZING", "TRACKING")
        finally:
            h.close()


def _peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmHWM")


def test_huge_camera_info_is_refused_before_any_map_is_built(tmp_path):
    """The shipped FPC-Net front end (the default); 12000x12000 camera_info, 1226x370 images."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id(69)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
    log = tmp_path / "fpc_vo.log"
    proc = subprocess.Popen([sys.executable, "-m", "fpc_ros.ros.node", "--ros-args", "--params-file",
                             str(REPO / "config" / "fpc_vo.yaml"), "-p", "node.image_qos:=reliable"],
                            env=env, stdout=log.open("w"), stderr=subprocess.STDOUT)
    try:
        from sensor_msgs.msg import CameraInfo, Image
        with ros_context(69) as ctx:
            from rclpy.executors import SingleThreadedExecutor
            n = rclpy.create_node("huge_info_feeder", context=ctx)
            pub = {k: n.create_publisher(t, f"stereo/{k}", 10) for k, t in
                   (("left/image_raw", Image), ("right/image_raw", Image), ("left/camera_info", CameraInfo),
                    ("right/camera_info", CameraInfo))}
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(n)
            assert spin_until(ex, lambda: all(p.get_subscription_count() > 0 for p in pub.values()), 60), \
                log.read_text()
            K = np.array([[700.0, 0, 6000], [0, 700.0, 6000], [0, 0, 1]])
            cam = lambda tx, name: CameraCalibration(12000, 12000, K, np.zeros(5), "plumb_bob", np.eye(3),
                                                     np.hstack([K, [[tx], [0], [0]]]), name)
            calib = StereoCalibration(cam(0.0, "left"), cam(-0.54 * 700.0, "right"))
            rss_before = _peak_rss_mb(proc.pid)
            rng = np.random.default_rng(0)
            img = rng.integers(0, 256, (370, 1226), dtype=np.uint8)
            t0 = 10**18
            for k in range(20):
                s = t0 + k * 100_000_000
                li, ri = camera_infos(calib, s)
                pub["left/camera_info"].publish(li)
                pub["right/camera_info"].publish(ri)
                pub["left/image_raw"].publish(cv.array_to_image(img, "mono8", s, "l"))
                pub["right/image_raw"].publish(cv.array_to_image(img, "mono8", s, "r"))
                spin_until(ex, lambda: False, 0.1)
            spin_until(ex, lambda: False, 1.0)
            peak = _peak_rss_mb(proc.pid)
            n.destroy_node()
        print(f"fpc_vo peak RSS {peak:.0f} MB (before the huge camera_info {rss_before:.0f} MB)")
        assert proc.poll() is None, log.read_text()
        assert peak < RSS_LIMIT_MB
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    text = log.read_text()
    lines = [ln for ln in text.splitlines() if "image is 1226x370 but stereo/left/camera_info says 12000x12000" in ln]
    assert len(lines) == 1 and "[ERROR]" in lines[0], text  # once: rate-limited, not 20 times
    assert proc.returncode == 0, text
    assert "Traceback" not in text



@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_node_stops_cleanly_on_a_signal_mid_run(seq, tmp_path, sig):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id(69)), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO))
    log = tmp_path / "fpc_vo.log"
    proc = subprocess.Popen([sys.executable, "-m", "fpc_ros.ros.node", "--ros-args", "--params-file",
                             str(REPO / "config" / "fpc_vo.yaml"), "-p", "frontend:=classical",
                             "-p", "node.image_qos:=reliable"], env=env, stdout=log.open("w"), stderr=subprocess.STDOUT)
    try:
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CameraInfo, Image
        with ros_context(69) as ctx:
            n = rclpy.create_node("signal_feeder", context=ctx)
            pub = {k: n.create_publisher(t, f"stereo/{k}", 10) for k, t in
                   (("left/image_raw", Image), ("right/image_raw", Image), ("left/camera_info", CameraInfo),
                    ("right/camera_info", CameraInfo))}
            odom = []
            n.create_subscription(Odometry, "odom", odom.append, 10)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(n)
            assert spin_until(ex, lambda: all(p.get_subscription_count() > 0 for p in pub.values()), 60), \
                log.read_text()
            for k in range(6):  # keep feeding while the signal arrives
                s = int(seq.stamps_ns[k])
                li, ri = camera_infos(seq.calib, s)
                pub["left/camera_info"].publish(li)
                pub["right/camera_info"].publish(ri)
                pub["left/image_raw"].publish(cv.array_to_image(seq.frames[k][0], "mono8", s, "l"))
                pub["right/image_raw"].publish(cv.array_to_image(seq.frames[k][1], "mono8", s, "r"))
                spin_until(ex, lambda: False, 0.15)
                if k == 3:
                    assert spin_until(ex, lambda: len(odom) > 0, 20), log.read_text()
                    proc.send_signal(sig)
            rc = proc.wait(20)
            n.destroy_node()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = log.read_text()
    assert rc == 0 and "Traceback" not in text, text
