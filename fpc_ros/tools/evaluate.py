"""fpc_eval: score the stereo odometry on a bag, offline or live, and write tables, JSON and plots.

offline  StereoOdometry straight on the bag's images (no middleware; deterministic).
live     fpc_replay -> fpc_vo node (a subprocess) -> fpc_record, over DDS on loopback. The replay
         runs in lockstep with the node's /odom (each left image waits until the previous one was
         answered) so a slow machine drops no frame; --no-lockstep plays on the bag's clock instead.
both     the two, and how far apart their trajectories are frame by frame.
"""
from __future__ import annotations

import argparse
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from fpc_ros.core.config import FRONTENDS
from fpc_ros.errors import DatasetError, InputError, cli_main, number_arg, path_arg
from fpc_ros.eval import vo_eval

EXAMPLE = """example:
  fpc_eval offline out/kitti06_bag --out out/eval_kitti --frontend fpc_net sift orb
  fpc_eval live out/kitti06_bag --out out/eval_kitti_live --frontend fpc_net
  fpc_eval both out/demo/bag --out out/demo/eval --config config/fpc_vo.yaml
"""
IMAGE_TOPICS = ("/stereo/left/image_raw", "/stereo/right/image_raw")
INFO_TOPICS = ("/stereo/left/camera_info", "/stereo/right/camera_info")


def _default_domain() -> str:
    return os.environ.get("ROS_DOMAIN_ID") or str(80 + os.getpid() % 20)


def _node_base_T_camera(config_path):
    """node.base_T_camera from the params file when it sets one, else fpc_vo's default."""
    from fpc_ros.tools.record import DEFAULT_BASE_T_CAMERA
    if config_path is None or not Path(config_path).is_file():
        return DEFAULT_BASE_T_CAMERA
    import yaml
    doc = yaml.safe_load(Path(config_path).read_text()) or {}
    from fpc_ros.core.config import params_block
    node = params_block(doc, config_path).get("node") or {}
    v = node.get("base_T_camera")
    return tuple(float(x) for x in v) if v is not None else DEFAULT_BASE_T_CAMERA


def node_command(frontend: str, config_path=None, extra=()) -> list[str]:
    """The fpc_vo command line the live mode starts (reliable inputs, the same YAML as offline)."""
    cmd = [sys.executable, "-m", "fpc_ros.ros.node", "--ros-args"]
    if config_path is not None and Path(config_path).is_file():
        cmd += ["--params-file", str(config_path)]
    cmd += ["-p", f"frontend:={frontend}", "-p", "node.image_qos:=reliable", "-p", "node.qos_depth:=20",
            "-p", "node.path_max_length:=0"]
    return cmd + list(extra)


def run_live(bag, frontend: str, out_dir, config_path=None, rate: float = 1.0, lockstep: bool = True,
             domain_id: str | None = None, startup_timeout_s: float = 90.0, frame_timeout_s: float = 30.0,
             progress: bool = True, n_input: int | None = None, loops: int = 1) -> vo_eval.Run:
    """Replay ``bag`` (``loops`` passes) into a fresh fpc_vo subprocess and record its /odom. Returns the
    live Run (its ``counters`` hold the node's final diagnostics counters)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from fpc_ros.tools import record as rec_mod
    from fpc_ros.tools import replay as rep_mod

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    domain = domain_id or _default_domain()
    os.environ["ROS_DOMAIN_ID"] = domain
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).resolve().parents[2])] +
                                        ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    log_path = out / f"live_{frontend}_node.log"
    cmd = node_command(frontend, config_path)
    run = vo_eval.Run("live", frontend, None, n_input or 0)
    run.notes.append(f"node: {shlex.join(cmd[1:])} (ROS_DOMAIN_ID={domain}); log {log_path.name}")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    log = open(log_path, "w")
    proc = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)
    nodes, stop_spin, player, rec = [], threading.Event(), None, None
    diag = {}
    spin_thread = None
    try:
        rec_node = Node("fpc_eval_record", context=ctx)
        pub_node = Node("fpc_eval_replay", context=ctx)
        nodes += [rec_node, pub_node]
        rec_bag = out / f"live_{frontend}_record"
        rec = rec_mod.Recorder(rec_node, rec_bag, rec_mod.RecordOptions(
            topics=("/odom", "/diagnostics"), trajectory_topic="/odom", overwrite=True,
            base_T_camera=_node_base_T_camera(config_path)))

        def on_diag(msg):
            for st in msg.status:
                if st.name.startswith("fpc_vo"):
                    diag.update({kv.key: kv.value for kv in st.values})
        rec_node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(rec_node)

        def spin():
            next_d = 0.0
            while not stop_spin.is_set():
                if time.monotonic() >= next_d:
                    rec.discover()
                    next_d = time.monotonic() + 0.2
                ex.spin_once(timeout_sec=0.02)
        spin_thread = threading.Thread(target=spin, name="fpc_eval_spin", daemon=True)
        spin_thread.start()
        opts = rep_mod.ReplayOptions(
            rate=rate, topics=IMAGE_TOPICS + INFO_TOPICS, qos="reliable", depth=100, progress=progress,
            ack_topic="/odom" if lockstep else "", ack_after=IMAGE_TOPICS[0] if lockstep else "",
            ack_timeout_s=frame_timeout_s, prime=INFO_TOPICS, loop=loops > 1, max_loops=max(0, loops) if loops > 1 else 0)
        player = rep_mod.Player(pub_node, bag, opts)
        # wait for the node: its four input subscriptions, and the recorder on /odom
        end = time.monotonic() + startup_timeout_s
        while True:
            if proc.poll() is not None:
                log.flush()
                tail = Path(log_path).read_text().strip().splitlines()[-3:]
                raise InputError(f"fpc_vo exited with code {proc.returncode} before the replay: {' | '.join(tail)}")
            lonely = [t for t, p in player.publishers.items() if p.get_subscription_count() == 0]
            if not lonely and "/odom" in rec.subs:
                break
            if time.monotonic() > end:
                raise InputError(f"fpc_vo did not subscribe to {lonely} within {startup_timeout_s:.0f} s "
                                 f"(see {log_path})")
            time.sleep(0.1)
        time.sleep(0.5)  # publisher-subscriber matching settles in both directions
        t0 = time.perf_counter()

        def watchdog():  # a node that dies mid-replay must not leave the lockstep waiting per frame
            while not stop_spin.is_set() and not player.stop.is_set():
                if proc.poll() is not None:
                    player.stop.set()
                    return
                time.sleep(0.2)
        threading.Thread(target=watchdog, name="fpc_eval_watchdog", daemon=True).start()
        summary = player.run()
        if proc.poll() is not None:
            log.flush()
            tail = Path(log_path).read_text().strip().splitlines()[-3:]
            raise InputError(f"fpc_vo exited with code {proc.returncode} during the replay: {' | '.join(tail)}")
        sent = summary.sent.get(IMAGE_TOPICS[0], 0)
        end = time.monotonic() + (5.0 if lockstep else 30.0)
        while rec.summary.counts.get("/odom", 0) < sent - summary.ack_timeouts and time.monotonic() < end:
            time.sleep(0.05)
        run.wall_s = time.perf_counter() - t0
        time.sleep(1.2)  # one more diagnostics period for the final counters
        run.notes.append(f"replay: {sent} left images sent, x{rate:g} rate, "
                         + (f"lockstep on /odom ({summary.ack_timeouts} timeouts)" if lockstep else "bag timing"))
    finally:
        stop_spin.set()
        if spin_thread is not None:
            spin_thread.join(5.0)
        if player is not None:
            player.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        log.close()
        try:
            if rec is not None:
                rec.close(out / f"live_{frontend}_recorded.tum")
        finally:
            for n in nodes:
                n.destroy_node()
            rclpy.shutdown(context=ctx)
    run.est = rec.trajectory()
    run.counters = {k: int(diag[k]) for k in ("processed", "dropped", "unpaired_left", "unpaired_right",
                                              "no_camera_info", "step_errors", "lost", "stream_resets", "duplicates")
                    if k in diag and diag[k].isdigit()}
    if not diag:
        run.notes.append("no /diagnostics received from the node: drop counters unknown")
    else:
        run.notes.append("node counters: " + ", ".join(f"{k} {v}" for k, v in run.counters.items()))
        try:
            run.right_cx_offset_px = float(diag.get("right_cx_offset_px", "nan"))
        except ValueError:
            run.right_cx_offset_px = None
        note = vo_eval.right_cx_note(run.right_cx_offset_px, diag.get("right_cx_estimate_px"))
        if note:
            run.notes.append(note)
    return run


def _sequence(bag):
    from fpc_ros.datasets.bag import read_bag_sequence
    return read_bag_sequence(bag)


def evaluate(mode: str, bag, out_dir, frontends=("fpc_net",), config_path="config/fpc_vo.yaml", rate: float = 1.0,
             lockstep: bool = True, progress: bool = True, plots: bool = True, command: str = "",
             pairs: bool = False) -> dict:
    """Run the requested modes for each front end (and the pair protocol when ``pairs``); write the report."""
    if mode not in ("offline", "live", "both"):
        raise InputError(f"mode must be offline, live or both, got {mode!r}")
    from fpc_ros.core.fileio import check_output_dir
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"--out {out_dir}: is an existing file; give a folder (results.md, JSON, plots go there)")
    check_output_dir(out_dir, f"--out {out_dir}")  # before any work: a run is never lost to an unwritable path
    bag = Path(bag)
    seq = _sequence(bag)
    for note in seq.skipped:  # repeats, time jumps, unpaired images: said, never silently cut
        print(f"warning: {note}", file=sys.stderr)
    runs, comparisons, pair_fes = [], [], {}
    for fe in frontends:
        if fe not in FRONTENDS:
            raise InputError(f"--frontend {fe!r}: expected one of {FRONTENDS}")
        cfg, where = vo_eval.load_odometry_config(config_path, fe)
        pair = {}
        if mode in ("offline", "both"):
            r = vo_eval.run_offline(seq, cfg, progress=progress)
            r.notes.append(f"config: {where}")
            runs.append(r)
            pair["offline"] = r
        if mode in ("live", "both"):
            r = run_live(bag, fe, out_dir, config_path, rate=rate, lockstep=lockstep, progress=progress,
                         n_input=len(seq))
            runs.append(r)
            pair["live"] = r
        if len(pair) == 2:
            comparisons.append(vo_eval.compare_runs(pair["offline"], pair["live"]))
        if pairs:
            from fpc_ros.core.frontends import make_frontend
            pair_fes[fe] = make_frontend(cfg)
    pair_res = None
    if pairs and seq.ground_truth is not None:
        from fpc_ros.eval.pairs import evaluate_pairs
        base, _ = vo_eval.load_odometry_config(config_path)
        pair_res = evaluate_pairs(seq, pair_fes, base, progress=progress)
    notes = "".join(f"- input: {n}\n" for n in seq.skipped)
    try:
        return vo_eval.write_report(out_dir, seq.name, seq, runs, comparisons, plots=plots, command=command,
                                    pairs=pair_res, **({"extra_md": "\n" + notes} if notes else {}))
    except OSError as e:  # a full or failing disk: one line, never a traceback
        raise DatasetError(f"--out {out_dir}: cannot write the report: {e.strerror or e}"
                           + (f" ({e.filename})" if e.filename else "")) from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fpc_eval", description=__doc__.splitlines()[0], epilog=EXAMPLE,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=("offline", "live", "both"))
    p.add_argument("bag", help="rosbag2 folder with the fpc_convert topics (ground truth optional)")
    p.add_argument("--out", type=path_arg, required=True, help="folder for trajectories, results.md/json and plots")
    p.add_argument("--config", default="config/fpc_vo.yaml", help="the node's YAML (defaults when absent)")
    p.add_argument("--frontend", nargs="+", default=["fpc_net"], choices=FRONTENDS)
    p.add_argument("--rate", type=number_arg(float, 0, lo_open=True), default=1.0,
                   help="live: replay speed factor (default 1)")
    p.add_argument("--no-lockstep", action="store_true", help="live: play on the bag's clock (frames may drop)")
    p.add_argument("--pairs", action="store_true",
                   help="also run the paper's pair protocol (KLT-chosen pairs, P3P-RANSAC error vs inlier matches)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    return p


@cli_main
def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    cmd = "fpc_eval " + shlex.join(sys.argv[1:] if argv is None else list(argv))
    doc = evaluate(args.mode, args.bag, args.out, args.frontend, args.config, rate=args.rate,
                   lockstep=not args.no_lockstep, progress=not args.no_progress, plots=not args.no_plots,
                   command=cmd, pairs=args.pairs)
    print(doc["markdown"])
    print(f"wrote {args.out}/results.md, results.json and {len(doc['files'])} files")
    return 0


if __name__ == "__main__":
    sys.exit(main())
