"""fpc_bench_detectors: the paper's HPatches protocol (Tables 1 and 2) for FPC-Net and the classical detectors.

Per pair and method: the best 300 keypoints in each image, their symmetric repeatability at
eps = 1, 3, 8 px (repeatability.py), and, for the methods that estimate a homography, the
corner error of the estimate (matching.py: descriptor-free proximity matching with and
without the alignment of align.py for heatmap methods, ratio test / cross-check for SIFT, ORB,
BRISK). Cost per pair: median of detection + description (both images) + matching + RANSAC,
single process, ``--threads`` OpenCV / onnxruntime threads; descriptor bytes per pair.

Writes benchmark_detectors.json, benchmark_detectors.md and benchmark_detectors.png into
--out, and with --write-docs replaces this tool's section of a Markdown file (docs/benchmarks.md).
"""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from fpc_ros.core.config import KEYPOINT_SELECTIONS
from fpc_ros.errors import DatasetError, InputError, cli_main, path_arg
from fpc_ros.eval import detector_report as report
from fpc_ros.eval.detectors import (ALL_METHODS, compare_models, BENCH_KEYPOINTS, DESCRIPTOR_METHODS, FPC_SCALED_PREFIX,
                                    HEATMAP_METHODS, TOP_K, TeacherParams, available_methods, fpc_input_scale, make_method)
from fpc_ros.eval.hpatches import HomographyPair, read_benchmark
from fpc_ros.eval.matching import MatchConfig, estimate_descriptors, estimate_proximity
from fpc_ros.eval.repeatability import DEFAULT_EPS, corner_error, repeatability
from fpc_ros.eval.synthetic_pairs import SyntheticPairConfig, benchmark_photos, synthetic_pairs

#: eps values of the figure's curves (the tables use --eps)
CURVE_EPS = tuple(float(e) for e in range(1, 11))


def _parse_list(text: str, name: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise InputError(f"{name}: empty list")
    return items


def _parse_eps(text: str) -> tuple[float, ...]:
    """--eps: finite distances > 0 px (a NaN or infinite threshold makes every table meaningless)."""
    out = []
    for t in _parse_list(text, "--eps"):
        try:
            v = float(t)
        except ValueError:
            raise InputError(f"--eps: '{t}' is not a number (expected distances in px > 0, e.g. 1,3,8)") from None
        if not math.isfinite(v) or v <= 0:
            raise InputError(f"--eps: '{t}' must be a finite distance > 0 px (e.g. 1,3,8)")
        out.append(v)
    return tuple(out)


def _parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--size: '{text}' is not WIDTHxHEIGHT (e.g. 640x480)") from None
    if w < 32 or h < 32:
        raise InputError(f"--size: {w}x{h} is smaller than 32x32")
    return w, h


def matchers_for(method: str) -> list[str]:
    """The homography estimators run for a method: descriptors, or proximity with / without alignment."""
    if method in DESCRIPTOR_METHODS:
        return ["descriptors"]
    return ["proximity", "proximity+align"]


def run_block(name: str, pairs: list[HomographyPair], methods: dict, homography: set[str],
              match_cfg: MatchConfig, eps: tuple[float, ...], progress: bool = True) -> dict:
    """Every method on every pair of one block -> the block's result dict (summaries + per-pair records)."""
    all_eps = tuple(sorted(set(eps) | set(CURVE_EPS)))
    records = []
    bar = tqdm(total=len(pairs) * len(methods), desc=name, disable=not progress, leave=False)
    for m_name, method in methods.items():
        if pairs:  # warm-up (session start-up, caches) stays out of the timings
            method.detect(pairs[0].image1)
        for p in pairs:
            d1, d2 = method.detect(p.image1), method.detect(p.image2)
            rep = repeatability(d1.xy, d2.xy, p.H_1to2, p.image1.shape, p.image2.shape, all_eps)
            rec = {"pair": p.name, "split": p.split, "method": m_name,
                   "n_keypoints": [len(d1.xy), len(d2.xy)], "n_shared": list(rep.n_shared),
                   "repeatability": {str(e): rep.score(e) for e in all_eps},
                   "detect_ms": d1.detect_ms + d2.detect_ms,
                   "desc_bytes": d1.desc_bytes + d2.desc_bytes, "homography": {}}
            if m_name in homography:
                for matcher in matchers_for(m_name):
                    if matcher == "descriptors":
                        res = estimate_descriptors(d1, d2, method.norm, match_cfg)
                    else:
                        res = estimate_proximity(d1, d2, p.image1.shape, p.image2.shape, match_cfg,
                                                 align=matcher == "proximity+align")
                    err = corner_error(res.H, p.H_1to2, p.image1.shape)
                    rec["homography"][matcher] = {
                        "corner_error_px": None if not np.isfinite(err) else err,
                        "n_matches": res.n_matches, "n_inliers": res.n_inliers,
                        "pair_ms": rec["detect_ms"] + res.match_ms}
            records.append(rec)
            bar.update(1)
    bar.close()
    return report.summarize_block(name, pairs, list(methods), records, eps, all_eps)


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=Path(__file__).resolve().parents[2], capture_output=True,
                             text=True, timeout=10)
        return out.stdout.strip() or None if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def model_info(method) -> dict:
    """Path, size, sha256 and last git commit (hash and date only: a commit subject is history, not a
    description of the model) of the FPC-Net model a method loaded."""
    path = Path(method.model.path)
    data = path.read_bytes()
    return {"path": str(path), "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()[:16],
            "git_commit": _git("log", "-1", "--format=%h %cI", "--", str(path))}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="fpc_bench_detectors",
        description="Repeatability and homography accuracy (the FPC-Net paper's Tables 1 and 2) on HPatches, "
                    "Oxford affine and synthetic pairs, for FPC-Net and classical detectors.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="example:\n  fpc_bench_detectors --hpatches ../shared/data/hpatches --oxford ../shared/data/oxford \\\n"
               "      --photos ../shared/data/train --synthetic-pairs 100 --out results/detectors \\\n"
               "      --write-docs docs/benchmarks.md")
    ap.add_argument("--hpatches", help="HPatches folder (i_*/v_* sequences with 1.ppm.., H_1_2..)")
    ap.add_argument("--oxford", help="Oxford affine folder (sequences with img1.ppm|.pgm.., H1to2p..)")
    ap.add_argument("--sequences", help="only these sequence names (comma list) of --hpatches / --oxford")
    ap.add_argument("--photos", help="photo folder for synthetic pairs (its validation split, see --photo-split)")
    ap.add_argument("--photo-split", default="val", help="val (default: the held-out photos) or all")
    ap.add_argument("--synthetic-pairs", type=int, default=100, help="pairs of each kind, i and v (default 100)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the synthetic pairs (default 0)")
    ap.add_argument("--size", default="640x480", help="image size WIDTHxHEIGHT (portrait images get HxW)")
    ap.add_argument("--methods", default=",".join(available_methods()),
                    help=f"comma list of {', '.join(ALL_METHODS)} (default: all this OpenCV has)")
    ap.add_argument("--homography", default=None,
                    help="methods that also estimate homographies (default: the heatmap and descriptor methods)")
    ap.add_argument("--model", default=None, help="FPC-Net ONNX file (default: the shipped fpc_ros/models/fpc_net.onnx)")
    ap.add_argument("--compare-model", action="append", default=[], metavar="NAME=PATH",
                    help="also run this FPC-Net ONNX file as method fpc_net_NAME, beside fpc_net (repeatable; "
                         "e.g. plus=fpc_ros/models/fpc_net_plus.onnx keeps the previous model as a row)")
    ap.add_argument("--input-scale", action="append", type=float,
                    help="also run FPC-Net on the images enlarged this much, as method fpc_net_xSCALE (repeatable)")
    ap.add_argument("--teacher-kind", default="harris",
                    help="corner response of the teacher method: shi or harris (default harris: the shipped "
                         "model's labels, fpc_train's default cache/labels_harris24.npz)")
    ap.add_argument("--teacher-homographies", type=int, default=TeacherParams.n_homographies,
                    help=f"homographies of the teacher's adaptation (default {TeacherParams.n_homographies}; "
                         "use the model card's figure)")
    ap.add_argument("--top-k", type=int, default=TOP_K, help=f"keypoints per image (default {TOP_K})")
    ap.add_argument("--selection", choices=KEYPOINT_SELECTIONS, default=BENCH_KEYPOINTS.selection,
                    help="peak selection of the heatmap methods: greedy (goodFeaturesToTrack's minimum distance, "
                         "as the harris / shi_tomasi rows; default) or nms (max filter)")
    ap.add_argument("--eps", default=",".join(f"{e:g}" for e in DEFAULT_EPS), help="table thresholds in px (default 1,3,8)")
    ap.add_argument("--threads", type=int, default=1, help="OpenCV and onnxruntime threads (default 1)")
    ap.add_argument("--out", type=path_arg, required=True, help="output folder (JSON, Markdown, PNG)")
    ap.add_argument("--write-docs", default=None, help="also write this tool's section of this Markdown file")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    return ap


def run(args: argparse.Namespace, argv_text: str) -> dict:
    """Run the benchmark the parsed arguments describe; returns the result dict (also written to --out)."""
    methods_list = _parse_list(args.methods, "--methods")
    for s in args.input_scale or []:
        name = f"{FPC_SCALED_PREFIX}{s:g}"
        if s != 1.0 and name not in methods_list:
            methods_list.append(name)
    for m in methods_list:
        if m not in ALL_METHODS and fpc_input_scale(m) is None:
            raise InputError(f"--methods: '{m}' is not one of {', '.join(ALL_METHODS)} "
                             f"(or {FPC_SCALED_PREFIX}SCALE)")
    compare = {}
    for name, path in compare_models(args.compare_model):
        if f"fpc_net_{name}" in methods_list:
            raise InputError(f"--compare-model '{name}={path}': method fpc_net_{name} is already there")
        compare[f"fpc_net_{name}"] = path
    methods_list += list(compare)
    if args.homography is None:
        homography = {m for m in methods_list
                      if m in HEATMAP_METHODS + DESCRIPTOR_METHODS or fpc_input_scale(m) is not None
                      or m in compare}
    else:
        homography = set(_parse_list(args.homography, "--homography"))
        extra = homography - set(methods_list)
        if extra:
            raise InputError(f"--homography: {sorted(extra)} not in --methods")
    eps = _parse_eps(args.eps)
    if args.top_k < 1 or args.threads < 1:
        raise InputError("--top-k and --threads must be >= 1")
    if args.synthetic_pairs < 0:
        raise InputError(f"--synthetic-pairs: must be >= 0, got {args.synthetic_pairs}")
    size = _parse_size(args.size)
    if not (args.hpatches or args.oxford or args.photos):
        raise InputError("nothing to run: give --hpatches, --oxford and/or --photos")
    from fpc_ros.core.fileio import check_output_dir, check_output_file
    check_output_dir(args.out, f"--out {args.out}")  # before the run, not after it
    if args.write_docs:
        check_output_file(args.write_docs, f"--write-docs {args.write_docs}")
    cv2.setNumThreads(args.threads)
    seqs = _parse_list(args.sequences, "--sequences") if args.sequences else None

    blocks = []  # (name, source text, pairs)
    for name, root in (("hpatches", args.hpatches), ("oxford", args.oxford)):
        if root:
            all_pairs = read_benchmark(root, size, name)
            if seqs is not None:
                all_pairs = [p for p in all_pairs if p.name.split("/")[0] in seqs]
                if not all_pairs:
                    raise InputError(f"--sequences: none of {seqs} is a sequence of {root}")
            blocks.append((name, str(root), all_pairs))
    if args.photos:
        photos = benchmark_photos(args.photos, args.photo_split)
        cfg = SyntheticPairConfig(width=size[0], height=size[1])
        pairs = (synthetic_pairs(photos, args.synthetic_pairs, "i", args.seed, cfg)
                 + synthetic_pairs(photos, args.synthetic_pairs, "v", args.seed, cfg))
        blocks.append(("synthetic", f"{args.photos} ({args.photo_split} split: {len(photos)} photos, "
                                    f"seed {args.seed})", pairs))

    teacher = TeacherParams(kind=args.teacher_kind, n_homographies=args.teacher_homographies)
    methods = {m: make_method(m, args.model, args.threads, args.top_k, teacher, args.selection)
               for m in methods_list if m not in compare}
    for m, path in compare.items():  # the same method as fpc_net, on another file
        methods[m] = make_method("fpc_net", path, args.threads, args.top_k, teacher, args.selection)
        methods[m].name = m
    match_cfg = MatchConfig()
    t0 = time.time()
    result = {
        "tool": "fpc_bench_detectors", "command": argv_text,
        "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "git_head": _git("rev-parse", "--short", "HEAD"),
        "load_average_start": [round(v, 2) for v in os.getloadavg()],
        "machine": {"cpu": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
                    "threads": args.threads, "opencv": cv2.__version__},
        "protocol": {"top_k": args.top_k, "selection": args.selection, "eps_px": list(eps), "size": list(size),
                     "teacher": dataclasses.asdict(teacher),
                     "match": dataclasses.asdict(match_cfg)},
        "model": model_info(methods["fpc_net"]) if "fpc_net" in methods else None,
        "paper_model": model_info(methods["fpc_net_paper"]) if "fpc_net_paper" in methods else None,
        "blocks": [],
    }
    for name, source, pairs in blocks:
        block = run_block(name, pairs, methods, homography, match_cfg, eps, not args.no_progress)
        block["source"] = source
        result["blocks"].append(block)
    result["seconds"] = round(time.time() - t0, 1)
    result["load_average_end"] = [round(v, 2) for v in os.getloadavg()]

    out = Path(args.out)
    fig = out / "benchmark_detectors.png"
    try:
        report.write_figure(result, fig)
        md = report.markdown(result, figure=fig.name)
        report.atomic_write(out / "benchmark_detectors.json", json.dumps(result, indent=1).encode())
        report.atomic_write(out / "benchmark_detectors.md", md.encode())
        if args.write_docs:
            docs = Path(args.write_docs)
            docs_fig = docs.with_name(docs.stem + "_detectors.png")
            report.write_figure(result, docs_fig)
            report.update_section(docs, report.markdown(result, figure=docs_fig.name))
    except OSError as e:
        raise DatasetError(f"--out {out}: cannot write the results: {e.strerror or e}"
                           + (f" ({e.filename})" if e.filename else "")) from None
    print(report.markdown(result, figure=fig.name, details=False))
    return result


@cli_main
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    raw = sys.argv[1:] if argv is None else list(argv)
    argv_text = "fpc_bench_detectors " + " ".join(shlex.quote(a) for a in raw)
    run(args, argv_text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
