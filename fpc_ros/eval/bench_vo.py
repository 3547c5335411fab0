"""fpc_bench_vo: the four front ends through the same StereoOdometry back end on real data.

For each dataset (EuRoC V1_01_easy snippet and KITTI 06 snippet from ../shared/data, read with
fpc_ros.datasets' readers; or any EuRoC / KITTI folder) and each front end (fpc_net, classical,
sift, orb; heatmap front ends also with --stereo-modes), one StereoOdometry run, then:
frames tracked, ATE RMSE (SE(3) Umeyama alignment), RPE per frame (translation RMSE, rotation
RMSE; evo definitions, fpc_ros.eval.metrics), and median time per stage and per whole step.
Timings are single-process with --threads OpenCV / onnxruntime threads; the ratio column is the
median step against the classical front end's, measured in the same process.

Writes bench_vo.json (and bench_vo.md) into --out atomically.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fpc_ros.core.config import FRONTENDS, OdometryConfig, StereoConfig, load_config
from fpc_ros.core.fileio import check_output_dir, write_text_atomic
from fpc_ros.core.geometry import Trajectory
from fpc_ros.core.odometry import StereoOdometry, TrackingStatus
from fpc_ros.errors import DatasetError, InputError, ModelError, cli_main, path_arg
from fpc_ros.eval import metrics as M
from fpc_ros.eval.detectors import compare_models

STAGES = ("rectify", "rectify_right", "frontend", "frontend_right", "stereo", "tracking", "pose", "total")
MAX_DT_NS = 1_000_000  # EuRoC ground truth differs from image stamps by up to 256 ns


def default_data() -> Path:
    return Path(os.environ.get("FPC_SHARED_DATA", Path(__file__).resolve().parents[2].parent / "shared" / "data"))


def _datasets(args):
    from fpc_ros.datasets.euroc import read_euroc
    from fpc_ros.datasets.kitti import read_kitti

    out = []
    if args.euroc != "none":
        out.append(("euroc", read_euroc(args.euroc)))
    if args.kitti != "none":
        out.append(("kitti", read_kitti(args.kitti, args.kitti_sequence)))
    return out


def run_one(seq, cfg: OdometryConfig, frames, progress: bool = True) -> dict:
    """One StereoOdometry run over preloaded frames [(stamp, left, right)] -> figures (dict)."""
    vo = StereoOdometry(seq.calib, cfg)
    stamps, poses, status, times = [], [], [], {k: [] for k in STAGES}
    it = tqdm(frames, desc=f"{seq.name} {cfg.frontend}/{cfg.stereo.mode}", leave=False, disable=not progress)
    for stamp, left, right in it:
        r = vo.step(stamp, left, right)
        stamps.append(stamp)
        poses.append(r.T_world_cam)
        status.append(r.status)
        for k in STAGES:
            if k in r.timings_ms:
                times[k].append(r.timings_ms[k])
    est = Trajectory(np.array(stamps, np.int64), np.array(poses))
    res = dict(frames=len(frames),
               tracked=int(sum(s == TrackingStatus.TRACKING for s in status)),
               lost=int(sum(s == TrackingStatus.LOST for s in status)),
               median_ms={k: float(np.median(v)) for k, v in times.items() if v},
               n_stage_samples={k: len(v) for k, v in times.items() if v})
    if seq.ground_truth is not None and len(seq.ground_truth) >= 2:
        e, g = M.associate(est, seq.ground_truth, MAX_DT_NS)
        a = M.ate(e, g, align="se3")
        p = M.rpe(e, g, delta=1, unit="frames")
        res.update(n_gt=len(g), ate_rmse_m=a["rmse_m"], rpe_trans_m=p["trans_rmse_m"], rpe_rot_deg=p["rot_rmse_deg"],
                   gt_path_m=float(np.sum(np.linalg.norm(np.diff(g.positions, axis=0), axis=1))))
    return res


def _variants(args, base: OdometryConfig):
    for fe in args.frontends:
        modes = args.stereo_modes if fe in ("fpc_net", "classical") else ["descriptors"]
        for mode in modes:
            stereo = base.stereo if mode == "descriptors" else dataclasses.replace(base.stereo, mode=mode)
            label = f"{fe}" + ("" if mode in ("descriptors", base.stereo.mode) and len(modes) == 1 else f"/{mode}")
            yield label, dataclasses.replace(base, frontend=fe, threads=args.threads, stereo=stereo)
            if fe == "fpc_net":  # the same front end on other model files, right after it
                for name, path in args.compare_model:
                    yield label.replace("fpc_net", f"fpc_net_{name}", 1), \
                        dataclasses.replace(base, frontend=fe, threads=args.threads, stereo=stereo, model_path=path)


def _fmt(v, f="{:.4f}"):
    return "n/a" if v is None else f.format(v)


def table(name: str, rows: list[tuple[str, dict]], base_ms: float | None) -> str:
    head = ("| front end | tracked | ATE RMSE (m) | RPE trans (m/frame) | RPE rot (deg/frame) | "
            "frontend ms | frontend right ms | stereo ms | tracking ms | pose ms | step ms | x classical |")
    lines = [f"### {name}", "", head, "|" + "---|" * 12]
    for label, r in rows:
        if "error" in r:
            lines.append(f"| {label} | {r['error']} |" + " |" * 10)
            continue
        m = r["median_ms"]
        ratio = m["total"] / base_ms if base_ms else None
        lines.append(
            f"| {label} | {r['tracked']}/{r['frames'] - 1} | {_fmt(r.get('ate_rmse_m'))} | {_fmt(r.get('rpe_trans_m'))} | "
            f"{_fmt(r.get('rpe_rot_deg'), '{:.3f}')} | {_fmt(m.get('frontend'), '{:.1f}')} | "
            f"{_fmt(m.get('frontend_right'), '{:.1f}')} | {_fmt(m.get('stereo'), '{:.1f}')} | "
            f"{_fmt(m.get('tracking'), '{:.1f}')} | {_fmt(m.get('pose'), '{:.1f}')} | {_fmt(m['total'], '{:.1f}')} | "
            f"{_fmt(ratio, '{:.2f}')} |")
    return "\n".join(lines)


@cli_main
def main(argv=None) -> int:
    data = default_data()
    ap = argparse.ArgumentParser(
        prog="fpc_bench_vo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example: fpc_bench_vo --threads 2 --out bench_out\n"
               "         fpc_bench_vo --kitti none --frontends classical,sift --stereo-modes epipolar,keypoints")
    ap.add_argument("--euroc", default=str(data / "euroc" / "V1_01_easy"), help="EuRoC folder holding mav0/ ('none' to skip)")
    ap.add_argument("--kitti", default=str(data / "kitti"), help="KITTI folder holding sequences/ ('none' to skip)")
    ap.add_argument("--kitti-sequence", default="06")
    ap.add_argument("--frontends", default=",".join(FRONTENDS), help="comma list of " + ", ".join(FRONTENDS))
    ap.add_argument("--stereo-modes", default="epipolar",
                    help="heatmap front ends: comma list of epipolar (network on the left only), keypoints (both)")
    ap.add_argument("--compare-model", action="append", default=[], metavar="NAME=PATH",
                    help="also run the fpc_net front end on this ONNX file, as row fpc_net_NAME (repeatable)")
    ap.add_argument("--config", default=None, help="fpc_vo.yaml-style file for everything else (default: defaults)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=1, help="run each sequence this many times back to back (timing)")
    ap.add_argument("--out", type=path_arg, default="bench_vo_out", help="folder for bench_vo.json / bench_vo.md")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    args.frontends = [f.strip() for f in args.frontends.split(",") if f.strip()]
    bad = [f for f in args.frontends if f not in FRONTENDS]
    if bad or not args.frontends:
        raise InputError(f"--frontends: {bad or 'empty'} not in {FRONTENDS}")
    args.stereo_modes = [m.strip() for m in args.stereo_modes.split(",") if m.strip()]
    for m in args.stereo_modes:
        StereoConfig(mode=m)
    if args.repeat < 1 or args.threads < 1:
        raise InputError("--repeat and --threads must be >= 1")
    args.compare_model = compare_models(args.compare_model)
    if args.compare_model and "fpc_net" not in args.frontends:
        raise InputError("--compare-model needs fpc_net in --frontends")
    base = load_config(args.config) if args.config else OdometryConfig()
    check_output_dir(args.out, f"--out {args.out}")  # before the run, not after it
    import cv2
    cv2.setNumThreads(args.threads)
    report = dict(threads=args.threads, machine=platform.processor() or platform.machine(),
                  cpu_count=os.cpu_count(), python=sys.version.split()[0], opencv=cv2.__version__,
                  started=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), datasets={})
    md = [f"fpc_bench_vo: {args.threads} thread(s), {os.cpu_count()} CPUs; median ms per stage "
          "(stages run only on some frames, e.g. stereo on keyframes, have their own median)."]
    for key, seq in _datasets(args):
        frames = list(seq.frames()) * 1
        for s in seq.skipped[:3]:
            print(f"note: {seq.name}: {s}", file=sys.stderr)
        rows = []
        w, h = seq.calib.image_size
        for label, cfg in _variants(args, base):
            try:
                r = None
                for _ in range(args.repeat):
                    r = run_one(seq, cfg, frames, progress=not args.no_progress)
            except ModelError as e:
                r = dict(error=f"not run: {e}")
            rows.append((label, r))
        base_ms = next((r["median_ms"]["total"] for lab, r in rows if lab.startswith("classical") and "error" not in r),
                       None)
        title = f"{key}: {seq.name} ({len(frames)} frames, {w}x{h})"
        md.append(table(title, rows, base_ms))
        report["datasets"][key] = dict(name=seq.name, frames=len(frames), size=[w, h],
                                       skipped=len(seq.skipped), results=dict(rows))
    text = "\n\n".join(md) + "\n"
    print(text)
    out = Path(args.out)
    try:
        write_text_atomic(out / "bench_vo.json", json.dumps(report, indent=2) + "\n")
        write_text_atomic(out / "bench_vo.md", text)
    except OSError as e:
        raise DatasetError(f"--out {out}: cannot write the report: {e.strerror or e}") from None
    print(f"wrote {out / 'bench_vo.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
