"""fpc_bench_startup: seconds from starting fpc_vo to its first /odom while a camera already streams.

This process is the camera: KITTI-size stereo pairs (random texture, a rectified camera_info pair,
fx 718 px, baseline 0.54 m) at ``--rate`` with rclpy's default QoS, from before the node starts to
after its first odom. Each run starts ``python -m fpc_ros.ros.node`` with config/fpc_vo.yaml and
times the phases from its log: the process up to the node's 'fpc_vo: frontend ...' line
(interpreter, imports, parameters, front end and model), up to 'calibration received' (the first
pair in the pipeline), and up to the first odom message here.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from fpc_ros.errors import InputError, cli_main, number_arg

EXAMPLE = """example:
  nice -n 5 python -m fpc_ros.tools.bench_startup --runs 3 --frontend fpc_net
"""
REPO = Path(__file__).resolve().parents[2]
#: log lines that end a phase, in order
MARKS = (("constructed", "fpc_vo: frontend"), ("first_pair", "calibration received"))
#: --bare: a plain rclpy subscriber in place of fpc_vo (what DDS discovery alone costs), and its lines
BARE = """
import time, rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Image
ctx = rclpy.Context(); rclpy.init(context=ctx)
node = rclpy.create_node("bare_subscriber", context=ctx)
got = []
node.create_subscription(Image, "stereo/left/image_raw", got.append, 5)
print("bare: subscribed", flush=True)
ex = SingleThreadedExecutor(context=ctx); ex.add_node(node)
while not got:
    ex.spin_once(timeout_sec=0.01)
print("bare: first image", flush=True)
"""
BARE_MARKS = (("constructed", "bare: subscribed"), ("first_pair", "bare: first image"))


def _camera(node, width: int, height: int):
    """Publishers and a publish(k) for the streaming camera."""
    import numpy as np
    from sensor_msgs.msg import CameraInfo, Image

    from fpc_ros.core.calibration import StereoCalibration
    from fpc_ros.ros.convert import array_to_image, calibration_to_camera_info

    calib = StereoCalibration.rectified(width, height, 718.0, 718.0, width / 2, height / 2, 0.54)
    rng = np.random.default_rng(0)
    base = (rng.random((height // 4 + 1, width // 4 + 1)) * 255).astype(np.uint8)
    left = np.kron(base, np.ones((4, 4), np.uint8))[:height, :width].copy()
    right = np.roll(left, -20, axis=1)
    pubs = {k: node.create_publisher(t, f"stereo/{k}", 10) for k, t in (
        ("left/image_raw", Image), ("right/image_raw", Image), ("left/camera_info", CameraInfo),
        ("right/camera_info", CameraInfo))}

    def publish(stamp_ns: int) -> None:
        pubs["left/camera_info"].publish(calibration_to_camera_info(calib.left, stamp_ns, "camera_left_optical"))
        pubs["right/camera_info"].publish(calibration_to_camera_info(calib.right, stamp_ns, "camera_right_optical"))
        pubs["left/image_raw"].publish(array_to_image(left, "mono8", stamp_ns, "camera_left_optical"))
        pubs["right/image_raw"].publish(array_to_image(right, "mono8", stamp_ns, "camera_right_optical"))
    return publish


def one_run(ctx, frontend: str, rate: float, width: int, height: int, env: dict, timeout_s: float,
            params=(), bare: bool = False) -> dict:
    """Start the node while the camera streams; the phase times in seconds from the start."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor

    node = rclpy.create_node("startup_camera", context=ctx)
    publish = _camera(node, width, height)
    first_odom = []
    node.create_subscription(Odometry, "odom", lambda m: first_odom or first_odom.append(time.monotonic()), 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()

    def stream():
        k, t0 = 0, time.monotonic()
        while not stop.is_set():
            publish(1_000_000_000 + int(k * 1e9 / rate))
            k += 1
            stop.wait(max(0.0, t0 + k / rate - time.monotonic()))
    cam = threading.Thread(target=stream, daemon=True)
    cam.start()
    time.sleep(1.0)                                   # the camera streams before the node exists
    marks: dict[str, float] = {}
    t0 = time.monotonic()
    cmd = [sys.executable, "-c", BARE] if bare else [
        sys.executable, "-m", "fpc_ros.ros.node", "--ros-args", "--params-file", str(REPO / "config" / "fpc_vo.yaml"),
        "-p", f"frontend:={frontend}", *sum((["-p", p] for p in params), [])]
    marks_of = BARE_MARKS if bare else MARKS
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log = []

    def read():
        for line in proc.stdout:
            log.append(line)
            for name, text in marks_of:
                if text in line and name not in marks:
                    marks[name] = time.monotonic() - t0
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        end = t0 + timeout_s
        while not (marks.get("first_pair") if bare else first_odom) and time.monotonic() < end and \
                (proc.poll() is None or bare):
            ex.spin_once(timeout_sec=0.01)
    finally:
        stop.set()
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        reader.join(5)
        cam.join(5)
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
    out = {name: marks.get(name, float("nan")) for name, _ in marks_of}
    if bare:
        if "first_pair" not in marks:
            raise InputError(f"the bare subscriber got no image within {timeout_s} s: {''.join(log)[-2000:]}")
        out["first_odom"] = out["first_pair"]
        return out
    if not first_odom:
        raise InputError(f"no odom within {timeout_s} s of starting fpc_vo; its log:\n{''.join(log)[-2000:]}")
    out["first_odom"] = first_odom[0] - t0
    return out


@cli_main
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="fpc_bench_startup", description=__doc__.split("\n\n")[0], epilog=EXAMPLE,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=number_arg(int, 1, 100), default=3)
    p.add_argument("--frontend", default="fpc_net", choices=("fpc_net", "classical", "sift", "orb"))
    p.add_argument("--rate", type=number_arg(float, 1.0, 100.0), default=10.0, help="camera rate, Hz (default 10)")
    p.add_argument("--width", type=number_arg(int, 64, 4096), default=1241)
    p.add_argument("--height", type=number_arg(int, 64, 4096), default=376)
    p.add_argument("--timeout", type=number_arg(float, 1.0, 600.0), default=60.0)
    p.add_argument("--node-param", action="append", default=[], metavar="NAME:=VALUE",
                   help="extra parameter for the node (repeatable)")
    p.add_argument("--bare", action="store_true",
                   help="start a plain rclpy subscriber instead of fpc_vo: the time DDS discovery alone takes "
                        "(its 'first /odom' is its first image)")
    p.add_argument("--json", type=Path, help="also write the runs here (atomically)")
    a = p.parse_args(argv)
    for q in a.node_param:
        if ":=" not in q:
            raise InputError(f"--node-param '{q}': expected NAME:=VALUE")
    import rclpy

    from fpc_ros.ros import transport
    from fpc_ros.tools.bench_node import domain_from_env
    env = transport.default_env(dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get(
        "ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"), PYTHONUNBUFFERED="1"))
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", *transport.PROFILE_VARS) if k in env})
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_from_env())
    runs = []
    try:
        for _ in range(a.runs):
            runs.append(one_run(ctx, a.frontend, a.rate, a.width, a.height, env, a.timeout, a.node_param, a.bare))
            print("run: " + ", ".join(f"{k} {v:.2f} s" for k, v in runs[-1].items()), file=sys.stderr, flush=True)
    finally:
        ctx.try_shutdown()
    import statistics
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    each = ", ".join(f"{r['first_odom']:.2f}" for r in runs)
    print(f"| frontend | runs | to 'fpc_vo: frontend' (constructed) | to the first pair | to the first /odom |\n"
          f"|---|---|---|---|---|\n| {'bare rclpy subscriber' if a.bare else a.frontend} | {a.runs} | {med['constructed']:.2f} s | {med['first_pair']:.2f} s | "
          f"{med['first_odom']:.2f} s (runs: {each}) |")
    if a.json is not None:
        from fpc_ros.core.fileio import write_text_atomic
        write_text_atomic(a.json, json.dumps({"frontend": a.frontend, "runs": runs, "median": med}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
