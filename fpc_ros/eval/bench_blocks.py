"""Where an FPC-Net model's time goes: onnxruntime's own per-node profile, summed per network block.

    python -m fpc_ros.eval.bench_blocks --model fpc_ros/models/fpc_net.onnx --model other.onnx \
        --size 1242x375 --size 752x480 --threads 1

Each model runs ``--repeats`` times per size with onnxruntime's profiler on (one session per model
and size, the models interleaved in one process, so their ratios share the machine's load). The
kernel times of the nodes are grouped by the module they come from (the exporter names nodes after
the torch modules: ``backbone/features.5/...``, ``head/head.1/...``, ``lateral.0``) and the median
over the repeats is printed per block, with the block's share of the whole.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np

from fpc_ros.core.heatmap import default_model_path, network_input
from fpc_ros.errors import InputError, ModelError, cli_main


def block_of(node_name: str, op: str = "") -> str:
    """The network block a node belongs to, from its exported name ('/backbone/features.5/block/...' ->
    'features.5'; '/lateral.0/Conv' -> 'lateral.0'; '/head/head.1/...' -> 'head.1'); other nodes by
    their operator: 'fpn Resize', 'fpn Add' (the top-down path), 'layout' (onnxruntime's own
    memory-layout reorders)."""
    m = re.search(r"(features\.\d+|lateral\.\d+|head\.\d+|stem)", node_name)
    if m:
        return m.group(1)
    if op.startswith("Reorder") or "Reorder" in node_name:
        return "layout"
    return f"fpn {op}" if op else "fpn"


def profile_model(path: Path, width: int, height: int, threads: int, repeats: int) -> dict[str, float]:
    """Median ms per block over ``repeats`` runs of the model on a (height, width) image (the first run
    is a warm-up and not counted)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.enable_profiling = True
    with tempfile.TemporaryDirectory() as tmp:
        so.profile_file_prefix = os.path.join(tmp, "prof")
        try:
            sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own exception zoo
            raise ModelError(f"{path}: onnxruntime cannot load it: {e}") from e
        x = network_input(np.random.default_rng(0).integers(0, 256, (height, width), dtype=np.uint8))
        for _ in range(repeats + 1):
            sess.run(None, {sess.get_inputs()[0].name: x})
        events = json.loads(Path(sess.end_profiling()).read_text())
    # onnxruntime writes a run's node events before that run's 'model_run' event
    per_run: list[dict[str, float]] = []
    cur: dict[str, float] = defaultdict(float)
    for e in events:
        if e.get("cat") == "Node" and e.get("name", "").endswith("_kernel_time"):
            cur[block_of(e["name"], e.get("args", {}).get("op_name", ""))] += e["dur"] / 1e3
        elif e.get("cat") == "Session" and e.get("name") == "model_run":
            per_run.append(cur)
            cur = defaultdict(float)
    per_run = per_run[1:]  # the warm-up
    if not per_run:
        raise ModelError(f"{path}: onnxruntime's profile holds no timed run")
    blocks = sorted({b for r in per_run for b in r}, key=_order)
    out = {b: float(np.median([r.get(b, 0.0) for r in per_run])) for b in blocks}
    out["total"] = float(np.median([sum(r.values()) for r in per_run]))
    return out


def _order(block: str) -> tuple[int, int]:
    kinds = ("stem", "features", "lateral", "fpn", "head", "layout")
    name, _, idx = block.split(" ")[0].partition(".")
    return kinds.index(name) if name in kinds else len(kinds), int(idx) if idx.isdigit() else 0


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--size: expected WIDTHxHEIGHT such as 1242x375, got '{text}'") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise InputError(f"--size: {w}x{h} must be 16..8192 px on each side")
    return w, h


@cli_main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fpc_ros.eval.bench_blocks",
                                 description="Per-block time of FPC-Net models (onnxruntime's profiler).",
                                 epilog="example: python -m fpc_ros.eval.bench_blocks --model a.onnx --model b.onnx "
                                        "--size 1242x375 --size 752x480 --threads 1")
    ap.add_argument("--model", action="append", default=[], help="ONNX file (repeatable; default: the shipped one)")
    ap.add_argument("--size", action="append", default=[], help="WIDTHxHEIGHT (repeatable; default 1242x375, 752x480)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    if not 1 <= args.threads <= 64 or not 1 <= args.repeats <= 10000:
        raise InputError(f"--threads ({args.threads}) must be 1..64 and --repeats ({args.repeats}) 1..10000")
    models = [Path(m) for m in args.model] or [default_model_path()]
    for m in models:
        if not m.is_file():
            raise InputError(f"--model {m}: file not found")
    sizes = [_size(s) for s in args.size] or [(1242, 375), (752, 480)]
    if args.json is not None:
        j = Path(args.json)
        if not args.json or j.is_dir() or not j.parent.is_dir():
            raise InputError(f"--json '{args.json}': must be a file path in an existing folder")
    res: dict = {"threads": args.threads, "repeats": args.repeats, "models": {}}
    for w, h in sizes:
        figs = {m.name: profile_model(m, w, h, args.threads, args.repeats) for m in models}
        base = figs[models[0].name]["total"]
        print(f"\n{w}x{h}, {args.threads} thread(s), median of {args.repeats} runs, ms (onnxruntime kernel time)")
        blocks = sorted({b for f in figs.values() for b in f if b != "total"}, key=_order)
        names = list(figs)
        print("| block | " + " | ".join(names) + " |")
        print("|---|" + "---|" * len(names))
        for b in blocks:
            print(f"| {b} | " + " | ".join(f"{figs[n][b]:.2f}" if b in figs[n] else "-" for n in names) + " |")
        print("| **total** | " + " | ".join(f"**{figs[n]['total']:.2f}** ({figs[n]['total'] / base:.2f}x)"
                                          for n in names) + " |")
        res["models"][f"{w}x{h}"] = figs
    if args.json is not None:
        from fpc_ros.core.fileio import write_text_atomic
        write_text_atomic(Path(args.json), json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
