"""Keypoint heatmaps: the shipped FPC-Net through onnxruntime, and a classical corner response.

Every backend maps a gray image (H, W) uint8 to a heatmap (H, W) float32 in [0, 1].

ONNX model contract (what fpc_export_onnx writes):
  input  ``image``   float32 [1, 1, H, W], gray / 255 (range [0, 1]); H, W multiples of 32
  output ``heatmap`` float32 [1, 1, H/s, W/s] logits, s = 4 (the paper's stride-4 head) or 1
  (FPC-Net+'s depth-to-space head); s is read from the shapes, so both kinds of model run here.
The stride-4 logits are upsampled here with bicubic cv2.resize (as the paper does at
inference: an ONNX bicubic Resize costs ~20 ms at 480x640, cv2 ~1 ms), then squashed by a sigmoid.

``input_scale`` s > 1 runs the network on the image enlarged s times (bilinear) and resamples its
logits straight to the input's pixels, so the stride-4 head lands every 4/s input pixels: finer
localisation for s^2 the network cost (as SIFT doubles its input). Measured on the shipped model
(MODEL_CARD.md): validation repeatability 0.506 at s = 1, 0.564 at 1.25, 0.587 at 1.5.
"""
from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from fpc_ros.core.config import INPUT_SCALE_RANGE
from fpc_ros.core.homography import corner_response
from fpc_ros.errors import InputError, ModelError

INPUT_NAME = "image"
OUTPUT_NAME = "heatmap"
PAD_MULTIPLE = 32


def default_model_path() -> Path:
    """Path of the FPC-Net model shipped inside the package (fpc_ros/models/fpc_net.onnx)."""
    return Path(str(resources.files("fpc_ros.models").joinpath("fpc_net.onnx")))


def paper_model_path() -> Path:
    """The reference model: the paper's network (linear head at stride 4) as this project trained it
    (fpc_ros/models/fpc_net_paper.onnx), kept for the 'paper' rows of the benchmark tables."""
    return Path(str(resources.files("fpc_ros.models").joinpath("fpc_net_paper.onnx")))


def check_gray(image: np.ndarray, name: str = "image") -> np.ndarray:
    """Validate a gray image: (H, W) uint8, at least 32x32. Returns it contiguous."""
    if not isinstance(image, np.ndarray):
        raise InputError(f"{name}: expected a numpy array, got {type(image).__name__}")
    if image.ndim != 2:
        raise InputError(f"{name}: expected a gray (H, W) image, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise InputError(f"{name}: expected dtype uint8, got {image.dtype}")
    if image.shape[0] < 32 or image.shape[1] < 32:
        raise InputError(f"{name}: {image.shape[1]}x{image.shape[0]} is smaller than 32x32")
    return np.ascontiguousarray(image)


class HeatmapModel(Protocol):
    """Anything that turns a gray image into a keypoint heatmap."""

    name: str

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """image (H, W) uint8 -> heatmap (H, W) float32 in [0, 1]."""
        ...


def sigmoid(x: np.ndarray) -> np.ndarray:
    """Logistic function, float32 (tanh form: no overflow for large negative logits). A new array;
    float32 input is computed in one buffer (the same operations, without four temporaries)."""
    x = np.asarray(x)
    if x.dtype != np.float32:
        return (0.5 * (np.tanh(0.5 * x) + 1.0)).astype(np.float32)
    y = np.multiply(x, np.float32(0.5))
    np.tanh(y, out=y)
    y += np.float32(1.0)
    y *= np.float32(0.5)
    return y


def network_input(image: np.ndarray) -> np.ndarray:
    """Gray uint8 (H, W) -> the contract's input float32 [1, 1, H', W'] = gray / 255, padded
    (reflect, bottom and right) to multiples of PAD_MULTIPLE."""
    h, w = image.shape
    ph, pw = -h % PAD_MULTIPLE, -w % PAD_MULTIPLE
    if ph or pw:
        image = cv2.copyMakeBorder(image, 0, ph, 0, pw, cv2.BORDER_REFLECT_101)
    x = image.astype(np.float32)
    x *= np.float32(1.0 / 255.0)
    return x[None, None]


def scale_for_network(image: np.ndarray, input_scale: float) -> np.ndarray:
    """image (H, W) -> the image the network runs on: enlarged (bilinear) or reduced (area) by input_scale."""
    if input_scale == 1.0:
        return image
    h, w = image.shape[:2]
    size = (max(PAD_MULTIPLE, round(w * input_scale)), max(PAD_MULTIPLE, round(h * input_scale)))
    return cv2.resize(image, size, interpolation=cv2.INTER_LINEAR if input_scale > 1 else cv2.INTER_AREA)


def resample_logits(logits: np.ndarray, stride: int, net_shape: tuple[int, int], out_shape: tuple[int, int],
                    interp: int = cv2.INTER_CUBIC) -> np.ndarray:
    """Logits (h, w) of a stride-``stride`` head on an image of net_shape (H', W') -> (H, W) = out_shape.

    Cell i covers network pixels [s*i, s*i + s), centre s*i + (s-1)/2; network pixel u is input
    pixel (u + 0.5) * W / W' - 0.5 (pixel centres aligned). The identity map is just a crop.
    """
    (hn, wn), (h, w) = net_shape, out_shape
    if stride == 1 and (hn, wn) == (h, w):
        return np.ascontiguousarray(logits[:h, :w])
    sx, sy = w / wn, h / hn
    c = (stride - 1) / 2.0 + 0.5
    M = np.array([[stride * sx, 0, c * sx - 0.5], [0, stride * sy, c * sy - 0.5]], np.float32)
    return cv2.warpAffine(logits, M, (w, h), flags=interp | cv2.WARP_FILL_OUTLIERS,
                          borderMode=cv2.BORDER_REPLICATE)


class OnnxHeatmapModel:
    """FPC-Net through onnxruntime. Loads the shipped model unless ``path`` is given.

    input_scale: the network runs on the image resized by this factor (see the module docstring).
    """

    def __init__(self, path: str | os.PathLike | None = None, providers: str = "cpu",
                 threads: int = 2, upsample: str = "bicubic", input_scale: float = 1.0):
        import onnxruntime as ort

        self.path = Path(path) if path is not None else default_model_path()
        lo, hi = INPUT_SCALE_RANGE
        if not (isinstance(input_scale, (int, float)) and lo <= input_scale <= hi):
            raise ModelError(f"input_scale: must be a number in [{lo}, {hi}], got {input_scale!r}")
        self.input_scale = float(input_scale)
        self.name = "fpc_net" if self.input_scale == 1.0 else f"fpc_net_x{self.input_scale:g}"
        if not self.path.is_file():
            raise ModelError(f"{self.path}: model file not found")
        if upsample not in ("bicubic", "bilinear"):
            raise ModelError(f"upsample: '{upsample}' is not 'bicubic' or 'bilinear'")
        self._interp = cv2.INTER_CUBIC if upsample == "bicubic" else cv2.INTER_LINEAR
        available = ort.get_available_providers()
        if providers == "cpu":
            prov = ["CPUExecutionProvider"]
        elif providers == "cuda":
            if "CUDAExecutionProvider" not in available:
                raise ModelError(f"providers: CUDA was asked for but onnxruntime offers only {available}")
            prov = ["CUDAExecutionProvider", "CPUExecutionProvider"]
        else:
            raise ModelError(f"providers: '{providers}' is not 'cpu' or 'cuda'")
        so = ort.SessionOptions()
        so.intra_op_num_threads = int(threads)
        so.inter_op_num_threads = 1
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        # Idle intra-op workers block instead of spinning: the spin after each run cost ~70 ms of CPU
        # per KITTI frame at 2 threads (measured: 117 vs 47 ms CPU per run, the same wall time or less)
        # that the rest of the step, the replayer and the recorder need on a 2-core machine.
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=so, providers=prov)
        except Exception as e:  # onnxruntime raises its own exception zoo
            raise ModelError(f"{self.path}: onnxruntime cannot load it: {e}") from e
        ins, outs = self.session.get_inputs(), self.session.get_outputs()
        if len(ins) != 1 or ins[0].name != INPUT_NAME or len(ins[0].shape) != 4:
            raise ModelError(f"{self.path}: expected one rank-4 input '{INPUT_NAME}', got "
                             f"{[(i.name, i.shape) for i in ins]}")
        if not outs or outs[0].name != OUTPUT_NAME or len(outs[0].shape) != 4:
            raise ModelError(f"{self.path}: expected a rank-4 output '{OUTPUT_NAME}', got "
                             f"{[(o.name, o.shape) for o in outs]}")

    def logits(self, image: np.ndarray) -> tuple[np.ndarray, int]:
        """image (H, W) uint8 -> (raw logits (h, w) float32 of the padded image, stride)."""
        x = network_input(check_gray(image))
        try:
            out = self.session.run([OUTPUT_NAME], {INPUT_NAME: x})[0][0, 0]
        except Exception as e:  # e.g. a model exported with a fixed input size
            raise ModelError(f"{self.path}: onnxruntime cannot run it on a {x.shape[3]}x{x.shape[2]} input "
                             f"(model input {self.session.get_inputs()[0].shape}): {str(e).splitlines()[0]}") from e
        # The output stride is read from the shapes: 4 for the paper's head, 1 for FPC-Net+'s.
        sh, sw = x.shape[2] / out.shape[0], x.shape[3] / out.shape[1]
        if sh != sw or sh not in (1, 2, 4, 8):
            raise ModelError(f"{self.path}: output {out.shape[1]}x{out.shape[0]} for input {x.shape[3]}x{x.shape[2]} "
                             f"is not a stride of 1, 2, 4 or 8")
        return out, int(sh)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        img = check_gray(image)
        x = scale_for_network(img, self.input_scale)
        lg, stride = self.logits(x)
        if stride == 1 and x.shape == img.shape:  # the identity resampling is a crop: no copy before the sigmoid
            return sigmoid(lg[:img.shape[0], :img.shape[1]])
        return sigmoid(resample_logits(lg, stride, x.shape, img.shape, self._interp))


class ClassicalHeatmap:
    """Shi-Tomasi or Harris corner response, normalised to [0, 1]; needs no model file."""

    def __init__(self, kind: str = "shi", block_size: int = 3, ksize: int = 3, harris_k: float = 0.04):
        if kind not in ("shi", "harris"):
            raise InputError(f"classical heatmap kind: '{kind}' is not 'shi' or 'harris'")
        self.kind, self.block_size, self.ksize, self.harris_k = kind, block_size, ksize, harris_k
        self.name = f"classical_{kind}"

    def __call__(self, image: np.ndarray) -> np.ndarray:
        img = check_gray(image).astype(np.float32) * (1.0 / 255.0)
        r = corner_response(img, self.kind, self.block_size, self.ksize, self.harris_k)
        # A fixed compression keeps scores comparable across images (no per-image max).
        return (r / (r + np.float32(1e-3))).astype(np.float32)
