"""fpc_export_onnx: checkpoint -> ONNX (opset 17, dynamic H and W), checked against torch with onnxruntime.

Contract (fpc_ros/core/heatmap.py): input ``image`` float32 [1, 1, H, W] = gray / 255, H and W
multiples of 32; output ``heatmap`` float32 [1, 1, H/s, W/s] logits, s = 4 for the 'paper' variant,
1 for 'plus' (FPC-Net+: DepthToSpace, opset-17 ONNX). BatchNorm is folded into the convolutions by
exporting in eval mode with constant folding. For 'paper' the linear FPN + head is folded too by default
(network.FoldedFPCNet: one-channel maps per level instead of 128-channel sums; the same function, about a
third less time in onnxruntime); FPC-Net+'s head is nonlinear and exports as it is. Every export is checked
against the unfolded torch model.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import warnings
from pathlib import Path

import numpy as np
import torch

from fpc_ros.errors import ModelError, cli_main
from fpc_ros.train.network import UPSAMPLE_MODES, FoldedFPCNet
from fpc_ros.train.train import load_checkpoint, model_from_checkpoint

OPSET = 17
#: sizes the export is checked at (H, W)
CHECK_SIZES = ((96, 128), (480, 640))


def export_onnx(model: torch.nn.Module, out: str | Path, check_sizes=CHECK_SIZES, atol: float = 1e-4,
                reference: torch.nn.Module | None = None) -> float:
    """Write ``model`` as ONNX to ``out`` (atomically); returns the largest |onnx - reference| over
    check_sizes, where the reference is ``model`` itself unless given (e.g. the unfolded FPCNet).
    The export fails when that exceeds atol times max(1, the reference's largest |logit|)."""
    import onnxruntime as ort

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    tmp = out.with_name(out.name + ".tmp.onnx")
    try:
        dummy = torch.zeros(1, 1, *check_sizes[0])
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # dynamo=False is the contract's exporter
            torch.onnx.export(model, (dummy,), str(tmp), dynamo=False, opset_version=OPSET,
                              input_names=["image"], output_names=["heatmap"], do_constant_folding=True,
                              dynamic_axes={"image": {2: "height", 3: "width"},
                                            "heatmap": {2: "out_height", 3: "out_width"}})
        so = ort.SessionOptions()
        so.intra_op_num_threads = 2
        sess = ort.InferenceSession(str(tmp), sess_options=so, providers=["CPUExecutionProvider"])
        rng = np.random.default_rng(0)
        err, scale = 0.0, 1.0
        for h, w in check_sizes:
            x = rng.random((1, 1, h, w), dtype=np.float32)
            with torch.no_grad():
                ref = (reference if reference is not None else model).eval()(torch.from_numpy(x)).numpy()
            got = sess.run(["heatmap"], {"image": x})[0]
            if got.shape != ref.shape:
                raise ModelError(f"{out}: ONNX output shape {got.shape} != torch {ref.shape} at {h}x{w}")
            err = max(err, float(np.abs(got - ref).max()))
            scale = max(scale, float(np.abs(ref).max()))
        # float32 rounding grows with the logits' magnitude (a trained head reaches |logit| ~ 20-50)
        if err > atol * scale:
            raise ModelError(f"{out}: ONNX and torch differ by {err:.2e} (> {atol:.0e} x max |logit| {scale:.1f})")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return err


def sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@cli_main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="fpc_export_onnx", description="Export an fpc_train checkpoint to ONNX and check it with onnxruntime.",
        epilog="example: fpc_export_onnx runs/p2/best.ckpt fpc_ros/models/fpc_net.onnx")
    ap.add_argument("checkpoint")
    ap.add_argument("out", help="output .onnx")
    ap.add_argument("--fpn-upsample", choices=UPSAMPLE_MODES, default=None,
                    help="export with this FPN top-down upsampling instead of the checkpoint's (same weights; "
                         "bicubic is ~10x slower in onnxruntime)")
    ap.add_argument("--no-fold", action="store_true",
                    help="export the FPN and head module for module (default for the 'paper' variant: folded "
                         "into one-channel maps, the same function, faster; 'plus' never folds)")
    args = ap.parse_args(argv)
    ck = load_checkpoint(args.checkpoint)
    over = {"upsample": args.fpn_upsample} if args.fpn_upsample else {}
    model = model_from_checkpoint(ck, **over).eval()
    fold = not args.no_fold and model.cfg.variant == "paper"
    graph = FoldedFPCNet(model) if fold else model
    err = export_onnx(graph, args.out, reference=model)
    size_mb = os.path.getsize(args.out) / 1e6
    print(f"{args.out}: {size_mb:.2f} MB, opset {OPSET}, max |onnx - torch| {err:.1e}, "
          f"variant {model.cfg.variant}, FPN upsample {model.cfg.upsample}{' (folded)' if fold else ''}, phase {ck.get('phase')} epoch {ck.get('epoch')} "
          f"val_rep {ck.get('val_rep', float('nan')):.4f} (as trained), "
          f"sha256 {sha256(args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
