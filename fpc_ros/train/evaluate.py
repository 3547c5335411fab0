"""Model-card figures: repeatability of an exported FPC-Net beside its teacher and classical detectors.

Same protocol as training's validation (eps 3 px, top 300, symmetric, points that warp inside)
on (a) the held-out photos warped by the fixed validation homographies (640x480) and (b) the
HPatches viewpoint sequences in ../shared/data/hpatches (1 vs 2..6, each image resized to
640x480 or 480x640 with the homography adjusted). The official tables are fpc_bench_detectors'
(docs/benchmarks.md); this is the training side's own check.

    python -m fpc_ros.train.evaluate --model fpc_ros/models/fpc_net.onnx --data ../shared/data/train \
        --hpatches ../shared/data/hpatches --json runs/eval.json
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from fpc_ros.core.fileio import write_text_atomic
from fpc_ros.core.heatmap import OnnxHeatmapModel
from fpc_ros.datasets.photos import split_photos
from fpc_ros.errors import DatasetError, cli_main
from fpc_ros.train.repeatability import (ValPair, classical_detectors, heatmap_detector, make_val_pairs,
                                         mean_repeatability)
from fpc_ros.train.teacher import TeacherConfig, TeacherDetector

VAL_SEED = 1234  # the seed fpc_train validates with


def hpatches_pairs(root: Path) -> dict[str, list[ValPair]]:
    """{sequence: [pairs 1-2 .. 1-6]} at 640x480 (landscape) or 480x640 (portrait)."""
    out = {}
    for seq in sorted(p for p in Path(root).iterdir() if p.is_dir()):
        img1 = cv2.imread(str(seq / "1.ppm"), cv2.IMREAD_GRAYSCALE)
        if img1 is None:
            raise DatasetError(f"{seq / '1.ppm'}: cannot be read")
        pairs = []
        for k in range(2, 7):
            img2 = cv2.imread(str(seq / f"{k}.ppm"), cv2.IMREAD_GRAYSCALE)
            hfile = seq / f"H_1_{k}"
            if img2 is None or not hfile.is_file():
                raise DatasetError(f"{seq}: {k}.ppm or H_1_{k} missing")
            H = np.loadtxt(hfile)
            a, sa = _resize(img1)
            b, sb = _resize(img2)
            pairs.append(ValPair(f"{seq.name}/1-{k}", a, b, sb @ H @ np.linalg.inv(sa)))
        out[seq.name] = pairs
    return out


def _resize(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    h, w = img.shape
    tw, th = (640, 480) if w >= h else (480, 640)
    S = np.diag([tw / w, th / h, 1.0])
    return cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA), S


@cli_main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m fpc_ros.train.evaluate",
        description="Repeatability of FPC-Net ONNX models vs the teacher, Shi-Tomasi, Harris and FAST.",
        epilog="example: python -m fpc_ros.train.evaluate --model fpc_ros/models/fpc_net.onnx "
               "--data ../shared/data/train --hpatches ../shared/data/hpatches")
    ap.add_argument("--model", action="append", required=True, help="ONNX model (repeatable)")
    ap.add_argument("--data", required=True, help="photo folder (its validation split is used)")
    ap.add_argument("--hpatches", help="HPatches folder with v_* sequences")
    ap.add_argument("--val-pairs", type=int, default=48)
    ap.add_argument("--teacher-homographies", type=int, default=8,
                    help="homographies of the HA-Harris teacher shown beside the model (default 8, as shipped)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--input-scale", action="append", type=float,
                    help="also evaluate each model on the images enlarged this much (repeatable)")
    ap.add_argument("--json", help="write the table as JSON here")
    args = ap.parse_args(argv)
    _, val = split_photos(args.data)
    sets = {"val_photos": make_val_pairs(val, args.val_pairs, seed=VAL_SEED)}
    if args.hpatches:
        hp = hpatches_pairs(Path(args.hpatches))
        sets.update({f"hpatches/{k}": v for k, v in hp.items()})
        sets["hpatches_all"] = [p for v in hp.values() for p in v]
    scales = list(dict.fromkeys([1.0] + (args.input_scale or [])))
    dets = {}
    for m in args.model:
        for s in scales:
            name = Path(m).name if s == 1.0 else f"{Path(m).name} x{s:g}"
            dets[name] = heatmap_detector(OnnxHeatmapModel(m, threads=args.threads, input_scale=s))
    n_h = args.teacher_homographies
    dets[f"teacher_ha_harris{n_h}"] = heatmap_detector(TeacherDetector(TeacherConfig("harris", n_h)))
    dets.update(classical_detectors())
    table = {s: {} for s in sets}
    for name, det in tqdm(dets.items(), desc="detectors"):
        for s, pairs in sets.items():
            if s == "hpatches_all":
                continue
            table[s][name] = mean_repeatability(det, pairs)
    if "hpatches_all" in table:
        # mean over all 15 pairs (each sequence has 5)
        for name in dets:
            table["hpatches_all"][name] = float(np.mean([table[f"hpatches/{k}"][name] for k in hp]))
    names = list(dets)
    print("| set | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for s, row in table.items():
        print(f"| {s} ({len(sets[s])} pairs) | " + " | ".join(f"{row[n]:.3f}" for n in names) + " |")
    if args.json:
        write_text_atomic(args.json, json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
