"""Front ends behind one interface: gray image -> Features (keypoints, optional descriptors, heatmap).

'fpc_net' (the shipped ONNX model) and 'classical' (Shi-Tomasi response) produce a heatmap and
keypoints without descriptors: the back end associates them by proximity. 'sift' and 'orb' give
OpenCV keypoints with descriptors: the back end matches those instead, so all four feed the same
stereo / tracking / pose code and comparisons are fair.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fpc_ros.core.config import KeypointConfig, OdometryConfig
from fpc_ros.core.heatmap import ClassicalHeatmap, OnnxHeatmapModel, check_gray
from fpc_ros.core.keypoints import detect_keypoints
from fpc_ros.errors import InputError


@dataclass(frozen=True)
class Features:
    """xy (N, 2) float32 pixels; score (N,) float32; desc (N, D) uint8/float32 or None; heatmap (H, W) or None."""

    xy: np.ndarray
    score: np.ndarray
    desc: np.ndarray | None = None
    heatmap: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.xy.shape[0])


class HeatmapFrontend:
    """Any HeatmapModel + detect_keypoints. No descriptors: association is by proximity."""

    uses_descriptors = False

    def __init__(self, model, cfg: KeypointConfig = KeypointConfig()):
        self.model, self.cfg = model, cfg
        self.name = getattr(model, "name", "heatmap")

    def __call__(self, image: np.ndarray, top_k: int | None = None) -> Features:
        """image (H, W) uint8 -> Features with heatmap (H, W) float32."""
        hm = self.model(check_gray(image))
        kp = detect_keypoints(hm, self.cfg, top_k)
        return Features(kp.xy, kp.score, None, hm)


class DescriptorFrontend:
    """OpenCV SIFT or ORB: keypoints with descriptors (temporal and stereo matching by descriptor)."""

    uses_descriptors = True

    def __init__(self, kind: str, cfg: KeypointConfig = KeypointConfig()):
        if kind == "sift":
            self.detector = cv2.SIFT_create(nfeatures=cfg.top_k)
            self.norm = cv2.NORM_L2
        elif kind == "orb":
            self.detector = cv2.ORB_create(nfeatures=cfg.top_k, edgeThreshold=max(cfg.border_px, 16),
                                           fastThreshold=10)
            self.norm = cv2.NORM_HAMMING
        else:
            raise InputError(f"frontend: '{kind}' is not 'sift' or 'orb'")
        self.name, self.cfg = kind, cfg

    def __call__(self, image: np.ndarray, top_k: int | None = None) -> Features:
        img = check_gray(image)
        kps, desc = self.detector.detectAndCompute(img, None)
        if not kps or desc is None:
            return Features(np.zeros((0, 2), np.float32), np.zeros((0,), np.float32),
                            np.zeros((0, self.detector.descriptorSize()), np.float32 if self.norm == cv2.NORM_L2
                                     else np.uint8), None)
        xy = np.array([k.pt for k in kps], np.float32)
        score = np.array([k.response for k in kps], np.float32)
        h, w = img.shape
        b = self.cfg.border_px
        keep = (xy[:, 0] >= b) & (xy[:, 0] < w - b) & (xy[:, 1] >= b) & (xy[:, 1] < h - b)
        xy, score, desc = xy[keep], score[keep], desc[keep]
        order = np.argsort(-score, kind="stable")[: (top_k or self.cfg.top_k)]
        return Features(xy[order], score[order], desc[order], None)


def make_frontend(cfg: OdometryConfig):
    """OdometryConfig -> the front end it names (FPC-Net loads cfg.model_path or the shipped model)."""
    if cfg.frontend == "fpc_net":
        model = OnnxHeatmapModel(cfg.model_path or None, providers=cfg.providers, threads=cfg.threads,
                                 input_scale=cfg.input_scale)
        return HeatmapFrontend(model, cfg.keypoints)
    if cfg.frontend == "classical":
        return HeatmapFrontend(ClassicalHeatmap("shi"), cfg.keypoints)
    if cfg.frontend in ("sift", "orb"):
        return DescriptorFrontend(cfg.frontend, cfg.keypoints)
    raise InputError(f"frontend: '{cfg.frontend}' is not one of fpc_net, classical, sift, orb")
