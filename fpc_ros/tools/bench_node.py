"""fpc_bench_node: the fpc_vo node's sustained rate and stamp-to-publish latency at camera rates.

For each preset (EuRoC-like 752x480 at 20 Hz, KITTI-like 1241x376 at 10 Hz) a short generated
sequence is rendered; StereoOdometry.step runs on it in this process first (the baseline: what
the core alone sustains); then fpc_vo is started in its own process and this process publishes
the frames at the camera rate over DDS on loopback (ping-pong order so the motion stays
continuous), stamping each pair with the wall clock. Reported: input and output rates, the share
of pairs processed, drops, and the latency from the image stamp to the odom message arriving here
(transport both ways included), with the node's own processing time from /diagnostics.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fpc_ros.core.fileio import write_text_atomic
from fpc_ros.core.stamps import stamp_to_ns
from fpc_ros.errors import InputError, cli_main, number_arg

PRESETS = {"euroc": ("drone", 752, 480, 20.0), "kitti": ("car", 1241, 376, 10.0)}
#: real sequences from --data ($FPC_SHARED_DATA, else ../shared/data): name -> (reader, sub-folder, camera Hz)
REAL = {"kitti06": ("kitti", "kitti", 10.0), "euroc_v101": ("euroc", "euroc/V1_01_easy", 20.0)}
#: the largest ROS domain id Fast DDS takes with its default ports
MAX_DOMAIN_ID = 232
DEFAULT_DATA = Path(os.environ.get("FPC_SHARED_DATA", Path(__file__).resolve().parents[3] / "shared" / "data"))


def _load_real(name: str, data: Path):
    """(calib, frames, size) of a real sequence: every stereo pair it has, in order."""
    reader, sub, _rate = REAL[name]
    root = data / sub
    if not root.exists():
        raise InputError(f"--preset {name}: {root} not found (give the data folder with --data)")
    if reader == "kitti":
        from fpc_ros.datasets.kitti import read_kitti
        seq = read_kitti(root, "06")
    else:
        from fpc_ros.datasets.euroc import read_euroc
        seq = read_euroc(root)
    frames = [(lf, rf) for _s, lf, rf in seq.frames()]
    w, h = seq.calib.image_size
    return seq.calib, frames, w, h


def _render(kind: str, w: int, h: int, n: int, seed: int):
    from tqdm import tqdm

    from fpc_ros.datasets.synthetic import SyntheticConfig, render_sequence

    seq = render_sequence(SyntheticConfig(kind=kind, n_frames=n, width=w, height=h, seed=seed, supersample=1))
    frames = [(lf, rf) for _s, lf, rf in tqdm(seq.frames(), total=n, desc=f"render {kind} {w}x{h}", leave=False)]
    return seq.calib, frames


def _baseline_ms(calib, frames, frontend: str, threads: int, period_ns: int) -> tuple[float, float]:
    """Mean and p95 milliseconds of StereoOdometry.step over the frames (ping-pong, like the feed)."""
    from fpc_ros.core.config import OdometryConfig
    from fpc_ros.core.odometry import StereoOdometry

    vo = StereoOdometry(calib, OdometryConfig(frontend=frontend, threads=threads))
    order = list(range(len(frames))) + list(range(len(frames) - 2, 0, -1))
    ms = []
    for k, i in enumerate(order * 2):
        t = time.perf_counter()
        vo.step(k * period_ns, *frames[i])
        if k >= 2:  # first frames warm caches up
            ms.append((time.perf_counter() - t) * 1e3)
    return float(np.mean(ms)), float(np.percentile(ms, 95))


def _replay_ms(calib, frames, processed: list[tuple[int, int]], frontend: str, threads: int) -> float:
    """Mean ms of StereoOdometry.step over exactly the (stamp, frame index) pairs the node processed:
    the same frame gaps, so the cost of larger inter-frame motion is not counted as node overhead."""
    from fpc_ros.core.config import OdometryConfig
    from fpc_ros.core.odometry import StereoOdometry

    vo = StereoOdometry(calib, OdometryConfig(frontend=frontend, threads=threads))
    ms = []
    for k, (s, i) in enumerate(processed):
        t = time.perf_counter()
        vo.step(s, *frames[i])
        if k >= 2:
            ms.append((time.perf_counter() - t) * 1e3)
    return float(np.mean(ms)) if ms else float("nan")


def _proc_threads(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("Threads:"):
                return int(line.split()[1])
    except OSError:
        pass
    return -1


def _run_node(calib, frames, rate_hz: float, seconds: float, frontend: str, threads: int, domain: int,
              warmup_s: float, node_params=(), record: bool = False) -> dict:
    """Start fpc_vo (and fpc_record on /odom and /tf with ``record``), feed it at rate_hz for seconds,
    return the measurements."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import CameraInfo, Image

    from fpc_ros.ros import convert as cv

    from fpc_ros.ros import transport

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    transport.default_env()  # this process publishes the images: its transport matters most
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    log = tempfile.NamedTemporaryFile("w+", prefix="fpc_bench_node_", suffix=".log", delete=False)
    proc = subprocess.Popen([sys.executable, "-m", "fpc_ros.ros.node", "--ros-args", "-p", f"frontend:={frontend}",
                             "-p", f"threads:={threads}", *[x for p in node_params for x in ("-p", p)]],
                            env=env, stdout=log, stderr=subprocess.STDOUT)
    rec_dir = tempfile.mkdtemp(prefix="fpc_bench_record_") if record else None
    rec = None
    if record:
        rec = subprocess.Popen([sys.executable, "-m", "fpc_ros.tools.record", os.path.join(rec_dir, "bag"),
                                "--topics", "/odom", "/tf", "--tum", os.path.join(rec_dir, "odom.tum")],
                               env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("fpc_bench_feeder", context=ctx)
    try:
        pubs = [node.create_publisher(t, f"stereo/{n}", 10) for t, n in
                ((Image, "left/image_raw"), (Image, "right/image_raw"), (CameraInfo, "left/camera_info"),
                 (CameraInfo, "right/camera_info"))]
        recv: list[tuple[int, int]] = []   # (stamp ns, receive wall ns)
        diags: list[dict] = []
        node.create_subscription(Odometry, "odom", lambda m: recv.append((stamp_to_ns(m.header.stamp),
                                                                         time.time_ns())), 100)
        node.create_subscription(DiagnosticArray, "/diagnostics",
                                 lambda a: diags.append({kv.key: kv.value for kv in a.status[0].values}), 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + 60
        while time.monotonic() < end and not (all(p.get_subscription_count() for p in pubs)
                                              and node.count_publishers("/odom")
                                              and (rec is None or node.count_subscribers("/odom") >= 2)):
            if proc.poll() is not None:
                log.seek(0)
                raise InputError(f"fpc_vo exited with {proc.returncode}:\n{log.read()[-2000:]}")
            ex.spin_once(timeout_sec=0.05)
        li0 = cv.calibration_to_camera_info(calib.left, 0, "camera_left_optical")
        ri0 = cv.calibration_to_camera_info(calib.right, 0, "camera_right_optical")
        order = list(range(len(frames))) + list(range(len(frames) - 2, 0, -1))
        period = 1.0 / rate_hz
        sent: list[int] = []
        sent_frame: dict[int, int] = {}
        t0 = time.monotonic()
        k = 0
        while time.monotonic() - t0 < warmup_s + seconds:
            s = time.time_ns()
            li0.header.stamp = ri0.header.stamp = cv.ns_to_stamp(s)
            lf, rf = frames[order[k % len(order)]]
            pubs[2].publish(li0)
            pubs[3].publish(ri0)
            pubs[0].publish(cv.array_to_image(lf, "mono8", s, "camera_left_optical"))
            pubs[1].publish(cv.array_to_image(rf, "mono8", s, "camera_right_optical"))
            sent.append(s)
            sent_frame[s] = order[k % len(order)]
            k += 1
            nxt = t0 + k * period
            while (dt := nxt - time.monotonic()) > 0:
                ex.spin_once(timeout_sec=dt)
        t_end = time.monotonic()
        while time.monotonic() - t_end < 1.5:  # the last pair's answer and one more diagnostics message
            ex.spin_once(timeout_sec=0.05)
        threads_node = _proc_threads(proc.pid)
    finally:
        node.destroy_node()
        ctx.try_shutdown()
        for p in (proc, rec):
            if p is None:
                continue
            p.send_signal(2)
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()
        os.unlink(log.name)
    recorded = -1
    if rec_dir is not None:
        tum = Path(rec_dir) / "odom.tum"
        recorded = sum(1 for ln in tum.read_text().splitlines() if ln and not ln.startswith("#")) if tum.is_file() else 0
        import shutil
        shutil.rmtree(rec_dir, ignore_errors=True)
    w0 = sent[0] + int(warmup_s * 1e9)
    w1 = sent[-1]
    sent_w = [s for s in sent if s >= w0]
    got = [(s, r) for s, r in recv if w0 <= s <= w1]
    lat = np.array([(r - s) * 1e-6 for s, r in got]) if got else np.array([np.nan])
    span_s = (w1 - w0) * 1e-9
    d = diags[-1] if diags else {}
    return {
        "input_hz": (len(sent_w) - 1) / span_s if span_s > 0 else float("nan"),
        "output_hz": len(got) / span_s if span_s > 0 else float("nan"),
        "processed_share": len(got) / max(len(sent_w), 1),
        "latency_ms_mean": float(np.mean(lat)), "latency_ms_p50": float(np.median(lat)),
        "latency_ms_p95": float(np.percentile(lat, 95)), "latency_ms_p99": float(np.percentile(lat, 99)),
        "latency_ms_max": float(np.max(lat)),
        "delivered_share": int(d.get("received_left", -1)) / max(len(sent), 1),
        "recorded_poses": recorded,
        "node_processing_ms_mean": float(d.get("processing_ms_mean", "nan")),
        "node_step_ms_mean": float(d.get("step_ms_mean", "nan")),
        "node_dropped": int(d.get("dropped", -1)), "node_paired": int(d.get("paired", -1)),
        "node_status": d.get("status", "?"), "node_threads": threads_node, "pairs_sent": len(sent),
        "node_received_left": int(d.get("received_left", -1)),
        "node_dds_lost_left": int(d.get("dds_lost_left", -1)),
        "node_processed": int(d.get("processed", -1)),
        "processed_frames": [(s, sent_frame[s]) for s, _r in recv if s in sent_frame],
    }


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fpc_bench_node", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  fpc_bench_node --preset euroc kitti --seconds 20 --frontend fpc_net --json out/bench_node.json")
    p.add_argument("--preset", nargs="+", choices=sorted(PRESETS) + sorted(REAL), default=["euroc", "kitti"],
                   help="generated sequences (euroc, kitti) or real ones from --data (kitti06: KITTI 06 at 10 Hz, "
                        "euroc_v101: the EuRoC V1_01 snippet at 20 Hz)")
    p.add_argument("--data", type=Path, default=DEFAULT_DATA, help=f"real data folder (default {DEFAULT_DATA})")
    p.add_argument("--record", action="store_true", help="run fpc_record on /odom and /tf during the feed")
    p.add_argument("--frontend", default="fpc_net", choices=("fpc_net", "classical", "sift", "orb"))
    p.add_argument("--threads", type=int, default=1, help="onnxruntime / OpenCV threads of the node (default 1, the node's)")
    p.add_argument("--seconds", type=float, default=15.0, help="measured feed duration per preset (default 15)")
    p.add_argument("--warmup", type=float, default=3.0, help="seconds fed before measuring (default 3)")
    p.add_argument("--frames", type=int, default=None,
                   help="frames per preset, fed ping-pong (default: 20 rendered; every pair of a real sequence)")
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--domain-id", type=number_arg(int, 0, MAX_DOMAIN_ID), default=None,
                   help="ROS domain of the benchmark (default: ROS_DOMAIN_ID, or 0 when it is unset, as for any "
                        "ROS program)")
    p.add_argument("--node-param", action="append", default=[], metavar="NAME:=VALUE",
                   help="extra parameter for the node, e.g. node.image_qos:=reliable (repeatable)")
    p.add_argument("--json", type=Path, help="also write the results here (atomically)")
    return p


def domain_from_env(env=None) -> int:
    """The ROS domain ROS_DOMAIN_ID names (0 when unset or empty); InputError for anything else."""
    text = (os.environ if env is None else env).get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return 0
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise InputError(f"ROS_DOMAIN_ID '{text}': expected an integer in [0, {MAX_DOMAIN_ID}] (or --domain-id)")
    return value


@cli_main
def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    if a.domain_id is None:
        a.domain_id = domain_from_env()
    if a.seconds <= 0 or (a.frames is not None and a.frames < 3) or a.threads < 1:
        raise InputError("--seconds must be > 0, --frames >= 3 and --threads >= 1")
    for p in a.node_param:
        if ":=" not in p:
            raise InputError(f"--node-param '{p}': expected NAME:=VALUE")
    if a.frontend == "fpc_net":
        from fpc_ros.core.heatmap import default_model_path
        if not default_model_path().is_file():
            raise InputError(f"{default_model_path()}: model file not found (use --frontend classical)")
    rows = []
    for name in a.preset:
        if name in REAL:
            rate = REAL[name][2]
            calib, frames, w, h = _load_real(name, a.data)
            frames = frames[:a.frames] if a.frames else frames
        else:
            kind, w, h, rate = PRESETS[name]
            calib, frames = _render(kind, w, h, a.frames or 20, a.seed)
        base_ms, base_p95 = _baseline_ms(calib, frames, a.frontend, a.threads, int(1e9 / rate))
        r = _run_node(calib, frames, rate, a.seconds, a.frontend, a.threads, a.domain_id, a.warmup, a.node_param,
                      a.record)
        r["core_same_frames_ms"] = _replay_ms(calib, frames, r.pop("processed_frames"), a.frontend, a.threads)
        r.update(preset=name, size=f"{w}x{h}", camera_hz=rate, core_ms_mean=base_ms, core_ms_p95=base_p95,
                 core_max_hz=1e3 / base_ms, rate_ratio_node_vs_core=r["output_hz"] / min(rate, 1e3 / base_ms))
        rows.append(r)
    info = {"cpu_count": os.cpu_count(), "threads": a.threads, "frontend": a.frontend, "node_params": a.node_param,
            "seconds": a.seconds, "warmup_s": a.warmup, "record": a.record,
            "fastrtps_profile": os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")}
    print(f"fpc_bench_node: frontend {a.frontend}, node threads (onnxruntime/OpenCV) {a.threads}, "
          f"{os.cpu_count()} CPU cores on this machine, {a.seconds:.0f} s measured per preset, "
          f"load average {os.getloadavg()[0]:.1f}" + (f", node params {' '.join(a.node_param)}" if a.node_param else "")
          + (", fpc_record on /odom and /tf" if a.record else "")
          + f", Fast DDS profile {os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE') or 'none (builtin transports)'}")
    print("| preset | camera Hz | core ms | delivered | processed | dropped in node | lost in DDS | latency ms "
          "p50 / p95 / p99 | p50 / core | recorded |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['preset']} | {r['camera_hz']:.0f} | {r['core_ms_mean']:.1f} | {100 * r['delivered_share']:.1f}% "
              f"| {100 * r['processed_share']:.1f}% | {r['node_dropped']} | {r['node_dds_lost_left']} "
              f"| {r['latency_ms_p50']:.0f} / {r['latency_ms_p95']:.0f} / {r['latency_ms_p99']:.0f} "
              f"| {r['latency_ms_p50'] / r['core_ms_mean']:.2f} "
              f"| {r['recorded_poses'] if r['recorded_poses'] >= 0 else '-'} |")
    print("| preset | size | camera Hz | core ms (p95) | core max Hz | input Hz | output Hz | processed | "
          "latency ms mean / p50 / p95 / max | node proc ms (step) | core ms on the node's frames | received/sent (lost) | "
          "dropped/paired | node threads | output/achievable |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['preset']} | {r['size']} | {r['camera_hz']:.0f} | {r['core_ms_mean']:.1f} ({r['core_ms_p95']:.1f}) "
              f"| {r['core_max_hz']:.1f} | {r['input_hz']:.1f} | {r['output_hz']:.1f} | {100 * r['processed_share']:.0f}% "
              f"| {r['latency_ms_mean']:.0f} / {r['latency_ms_p50']:.0f} / {r['latency_ms_p95']:.0f} / "
              f"{r['latency_ms_max']:.0f} | {r['node_processing_ms_mean']:.1f} ({r['node_step_ms_mean']:.1f}) "
              f"| {r['core_same_frames_ms']:.1f} | {r['node_received_left']}/{r['pairs_sent']} "
              f"({r['node_dds_lost_left']}) "
              f"| {r['node_dropped']}/{r['node_paired']} "
              f"| {r['node_threads']} | {r['rate_ratio_node_vs_core']:.2f} |")
    print("core ms (p95): StereoOdometry.step alone on consecutive frames, in this process, before the node ran; "
          "core ms on the node's frames: the same, after, on exactly the frames the node processed (same gaps); "
          "output/achievable: node output rate / min(camera rate, core-alone rate on consecutive frames)")
    if a.json:
        write_text_atomic(a.json, json.dumps({"info": info, "results": rows}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
