"""fpc_bench_model: inference latency of the shipped FPC-Net (onnxruntime, CPU) at 480x640.

Prints the median of the network alone (session.run) and of the full heatmap call (pad, run,
bicubic upsample, sigmoid; with --input-scale also the resize of the input), with the thread count; the
models are timed round-robin (one call of each per repeat) and the heatmap is also given as a ratio to
the first --model; each figure is also a ratio against a fixed OpenCV
reference op timed in the same process (Shi-Tomasi response, cv2.cornerMinEigenVal 3x3, on the
same image with the same thread count), so figures from a loaded machine stay comparable.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from fpc_ros.core.fileio import check_output_file, write_text_atomic
from fpc_ros.core.heatmap import OnnxHeatmapModel, default_model_path, network_input, scale_for_network
from fpc_ros.errors import DatasetError, InputError, cli_main, number_arg, path_arg


def _median_ms(fn, repeats: int, warmup: int) -> float:
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return float(np.median(ts))


def _round_robin_ms(calls: dict, repeats: int, warmup: int) -> dict:
    """Median ms of each callable, timed in turn within every repeat (after ``warmup`` rounds)."""
    ts: dict = {k: [] for k in calls}
    for i in range(warmup + repeats):
        for k, fn in calls.items():
            t = time.perf_counter()
            fn()
            if i >= warmup:
                ts[k].append((time.perf_counter() - t) * 1e3)
    return {k: float(np.median(v)) for k, v in ts.items()}


def bench(models: list[Path], height: int = 480, width: int = 640, threads: int = 2, repeats: int = 50,
          warmup: int = 5, seed: int = 0, input_scales: tuple[float, ...] = (1.0,)) -> dict:
    """Median latencies (ms) of each model and of the cv2 reference op; see the module docstring."""
    if height < 32 or width < 32:
        raise InputError(f"image size {width}x{height}: must be at least 32x32")
    if threads < 1:
        raise InputError(f"--threads: must be >= 1, got {threads}")
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.integers(0, 256, (height, width), dtype=np.uint8), (5, 5), 1.5)
    cv2.setNumThreads(threads)
    f32 = img.astype(np.float32) / 255.0
    ref = lambda: cv2.cornerMinEigenVal(f32, 3, 3)
    out = {"height": height, "width": width, "threads": threads, "repeats": repeats,
           "reference": "cv2.cornerMinEigenVal(3, 3) float32", "models": {}}
    out["reference_ms"] = _median_ms(ref, repeats, warmup)
    # Every model's network and heatmap calls are timed round-robin, one call of each per repeat, so a
    # load change on the machine hits them all alike and their ratios stay meaningful.
    calls, meta = {}, {}
    for path in models:
        for scale in input_scales:
            m = OnnxHeatmapModel(path, threads=threads, input_scale=scale)
            x = network_input(scale_for_network(img, scale))
            key = str(path) if scale == 1.0 else f"{path} x{scale:g}"
            calls[(key, "network_ms")] = (lambda m=m, x=x: m.session.run(["heatmap"], {"image": x}))
            calls[(key, "heatmap_ms")] = (lambda m=m: m(img))
            meta[key] = {"input_scale": scale, "network_input": list(x.shape[2:]),
                         "size_mb": os.path.getsize(path) / 1e6}
    times = _round_robin_ms(calls, repeats, warmup)
    for key, v in meta.items():
        out["models"][key] = {"network_ms": times[(key, "network_ms")], "heatmap_ms": times[(key, "heatmap_ms")], **v}
    # Re-measure the reference after the models: a load change during the run shows up as a drift.
    out["reference_ms_after"] = _median_ms(ref, repeats, warmup)
    return out


@cli_main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="fpc_bench_model", description="Median inference latency of FPC-Net at 480x640 on the CPU.",
        epilog="example: fpc_bench_model --threads 2 --repeats 50 [--model a.onnx --model b_int8.onnx]")
    ap.add_argument("--model", action="append", help="ONNX file (repeatable; default: the shipped model)")
    ap.add_argument("--threads", type=number_arg(int, 1, 256), default=2)
    ap.add_argument("--height", type=number_arg(int, 8, 8192), default=480)
    ap.add_argument("--width", type=number_arg(int, 8, 8192), default=640)
    ap.add_argument("--repeats", type=number_arg(int, 1), default=50)
    ap.add_argument("--input-scale", action="append", type=number_arg(float, 0.1, 4.0),
                    help="also time the model on the image enlarged this much (repeatable; default 1 only)")
    ap.add_argument("--json", type=path_arg, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    if args.json is not None:  # before the run, not after it
        check_output_file(args.json, f"--json {args.json}")
    models = [Path(m) for m in args.model] if args.model else [default_model_path()]
    scales = tuple(dict.fromkeys([1.0] + (args.input_scale or [])))
    r = bench(models, args.height, args.width, args.threads, args.repeats, input_scales=scales)
    ref = r["reference_ms"]
    print(f"{r['width']}x{r['height']}, {r['threads']} threads, median of {r['repeats']} runs")
    print(f"reference {r['reference']}: {ref:.2f} ms (after the models: {r['reference_ms_after']:.2f} ms)")
    first = next(iter(r["models"].values()))
    print(f"{'model':<48} {'MB':>6} {'network ms':>11} {'x ref':>7} {'heatmap ms':>11} {'x ref':>7} "
          f"{'heatmap x 1st':>13}")
    for name, v in r["models"].items():
        print(f"{Path(name).name:<48} {v['size_mb']:>6.2f} {v['network_ms']:>11.2f} {v['network_ms'] / ref:>7.1f} "
              f"{v['heatmap_ms']:>11.2f} {v['heatmap_ms'] / ref:>7.1f} {v['heatmap_ms'] / first['heatmap_ms']:>13.2f}")
    print("(models timed round-robin in one process; 'x 1st': against the first --model)")
    if args.json:
        try:
            write_text_atomic(args.json, json.dumps(r, indent=1))
        except OSError as e:
            raise DatasetError(f"--json {args.json}: cannot write: {e.strerror or e}") from None
    return 0


if __name__ == "__main__":
    sys.exit(main())
