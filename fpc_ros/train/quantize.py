"""Static int8 variant of an exported FPC-Net (onnxruntime QDQ, per-channel weights), calibrated on photos.

Issue 3 allows shipping it only if it keeps >= 97 % of the fp32 model's repeatability; this command
writes it and prints both figures on the fpc_train validation pairs, so the decision is measured.

    python -m fpc_ros.train.quantize fpc_ros/models/fpc_net.onnx out/fpc_net_int8.onnx --data ../shared/data/train
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import cv2
import numpy as np

from fpc_ros.core.heatmap import INPUT_NAME, OnnxHeatmapModel
from fpc_ros.datasets.photos import split_photos
from fpc_ros.errors import ModelError, cli_main
from fpc_ros.train.repeatability import VAL_SIZE, fit_landscape, heatmap_detector, make_val_pairs, mean_repeatability

#: fraction of the fp32 repeatability the int8 model must keep (issue 3)
KEEP_FRACTION = 0.97


def calibration_images(photos: list[Path], n: int) -> list[np.ndarray]:
    """The first n training photos, landscape 640x480, as network inputs (1, 1, 480, 640) float32."""
    w, h = VAL_SIZE
    out = []
    for p in photos[:n]:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is not None:
            out.append((fit_landscape(img, w, h).astype(np.float32) / 255.0)[None, None])
    return out


def quantize(fp32: Path, out: Path, images: list[np.ndarray]) -> None:
    """Write the static int8 (QDQ) model of ``fp32`` to ``out`` atomically."""
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static

    class Reader(CalibrationDataReader):
        def __init__(self):
            self._it = iter(images)

        def get_next(self):
            x = next(self._it, None)
            return None if x is None else {INPUT_NAME: x}

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.onnx")
    try:
        quantize_static(str(fp32), str(tmp), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                        weight_type=QuantType.QInt8, activation_type=QuantType.QUInt8)
        os.replace(tmp, out)
    except Exception as e:
        tmp.unlink(missing_ok=True)
        raise ModelError(f"{fp32}: int8 quantisation failed: {e}") from e


@cli_main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fpc_ros.train.quantize",
                                 description="Static int8 FPC-Net, calibrated on training photos, with its repeatability.",
                                 epilog="example: python -m fpc_ros.train.quantize fpc_ros/models/fpc_net.onnx "
                                        "out/fpc_net_int8.onnx --data ../shared/data/train")
    ap.add_argument("model", help="fp32 ONNX model")
    ap.add_argument("out", help="int8 ONNX file to write")
    ap.add_argument("--data", required=True, help="photo folder: train split calibrates, val split measures")
    ap.add_argument("--calibration", type=int, default=32, help="calibration photos (default 32)")
    ap.add_argument("--val-pairs", type=int, default=48)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    fp32 = Path(args.model)
    OnnxHeatmapModel(fp32)  # a clear error for a missing or wrong model, before any work
    train, val = split_photos(args.data)
    quantize(fp32, Path(args.out), calibration_images(train, args.calibration))
    pairs = make_val_pairs(val, args.val_pairs, seed=1234)
    rep = {name: mean_repeatability(heatmap_detector(OnnxHeatmapModel(p, threads=args.threads)), pairs)
           for name, p in (("fp32", fp32), ("int8", Path(args.out)))}
    ratio = rep["int8"] / rep["fp32"]
    print(f"validation repeatability ({len(pairs)} pairs): fp32 {rep['fp32']:.4f}, int8 {rep['int8']:.4f} "
          f"({100 * ratio:.1f} % of fp32; ship only if >= {100 * KEEP_FRACTION:.0f} %: "
          f"{'yes' if ratio >= KEEP_FRACTION else 'no'}); {Path(args.out).stat().st_size / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
