"""The benchmarked detectors behind one interface: gray image -> Detection.

Heatmap methods (keypoints by fpc_ros.core.keypoints.detect_keypoints, no descriptors):
  fpc_net    the shipped ONNX model (OnnxHeatmapModel)
  classical  the project's classical backend (ClassicalHeatmap('shi'))
  teacher    the training teacher: homographic adaptation of the Shi-Tomasi (or Harris) response. The same
             algorithm and parameters as fpc_ros/train/teacher.py (TeacherConfig defaults,
             TEACHER_H homographies), re-written here because eval may not import train; a
             test checks the two agree.
OpenCV point detectors (no descriptors): harris, shi_tomasi (goodFeaturesToTrack), fast.
OpenCV detectors with descriptors: sift, orb, brisk (if the OpenCV build has it).

Every method keeps its best ``top_k`` points (300 in the paper's protocol), none closer than
``border_px`` to the border, and spaced by the same NMS radius where the detector has one
(ORB and BRISK keep OpenCV's multi-scale output: one corner may fire on several pyramid levels).
"""
from __future__ import annotations

import time
from pathlib import Path
from dataclasses import dataclass

import cv2
import numpy as np

from fpc_ros.core.config import KEYPOINT_SELECTIONS, KeypointConfig
from fpc_ros.core.heatmap import ClassicalHeatmap, OnnxHeatmapModel, check_gray, paper_model_path
from fpc_ros.core.homography import HomographyConfig, adapted_response, random_homography
from fpc_ros.core.keypoints import detect_keypoints
from fpc_ros.errors import InputError

TOP_K = 300
#: keypoint extraction for every heatmap method: goodFeaturesToTrack's greedy minimum-distance selection,
#: the one the harris / shi_tomasi rows get from OpenCV, so every corner response is ranked the same way
#: (fpc_bench_detectors --selection nms gives the max-filter NMS the training validation uses)
BENCH_KEYPOINTS = KeypointConfig(quantile=0.0, min_score=0.0, nms_radius_px=4, top_k=TOP_K, border_px=8,
                                 subpixel=True, selection="greedy")
#: fpc_net: the shipped model (or --model); fpc_net_paper: the paper's network (models/fpc_net_paper.onnx)
HEATMAP_METHODS = ("fpc_net", "fpc_net_paper", "classical", "teacher")
POINT_METHODS = ("harris", "shi_tomasi", "fast")
DESCRIPTOR_METHODS = ("sift", "orb", "brisk")
ALL_METHODS = HEATMAP_METHODS + POINT_METHODS + DESCRIPTOR_METHODS
#: 'fpc_net_x1.5': FPC-Net with the network on the image enlarged 1.5 times (OnnxHeatmapModel.input_scale)
FPC_SCALED_PREFIX = "fpc_net_x"


def fpc_input_scale(name: str) -> float | None:
    """Input scale of an FPC-Net method name ('fpc_net' -> 1.0, 'fpc_net_x1.5' -> 1.5); None otherwise."""
    if name == "fpc_net":
        return 1.0
    if name.startswith(FPC_SCALED_PREFIX):
        try:
            return float(name[len(FPC_SCALED_PREFIX):])
        except ValueError:
            return None
    return None


@dataclass(frozen=True)
class Detection:
    """xy (N, 2) float32 pixels, best first; score (N,); heatmap (H, W) float32 or None.

    desc_xy (M, 2) / desc (M, D) are the points that have descriptors (a descriptor may drop
    points near the border) or None; detect_ms is detection + description time of this image.
    """

    xy: np.ndarray
    score: np.ndarray
    heatmap: np.ndarray | None = None
    desc_xy: np.ndarray | None = None
    desc: np.ndarray | None = None
    detect_ms: float = 0.0

    @property
    def desc_bytes(self) -> int:
        return 0 if self.desc is None else int(self.desc.nbytes)


def _border_keep(xy: np.ndarray, shape: tuple[int, int], b: int) -> np.ndarray:
    h, w = shape
    return (xy[:, 0] >= b) & (xy[:, 0] <= w - 1 - b) & (xy[:, 1] >= b) & (xy[:, 1] <= h - 1 - b)


# --- the teacher (train's defaults; the algorithm is fpc_ros.core.homography's, shared with train) ---

@dataclass(frozen=True)
class TeacherParams:
    """Homographic adaptation: TeacherConfig defaults and TEACHER_H of fpc_ros/train."""

    #: corner response: 'shi' (cornerMinEigenVal) or 'harris' (cornerHarris)
    kind: str = "shi"
    harris_k: float = 0.04
    n_homographies: int = 24
    block_size: int = 3
    ksize: int = 3
    max_angle_deg: float = 20.0
    max_scale: float = 1.25
    max_perspective: float = 0.1
    max_translation: float = 0.05
    #: each image gets its own generator seeded with this, so results do not depend on order
    seed: int = 1

    def __post_init__(self):
        if self.kind not in ("shi", "harris"):
            raise InputError(f"teacher.kind: '{self.kind}' is not 'shi' or 'harris'")
        if self.n_homographies < 1:
            raise InputError(f"teacher.n_homographies: must be >= 1, got {self.n_homographies}")


def _homographies(p: TeacherParams) -> HomographyConfig:
    return HomographyConfig(max_angle_deg=p.max_angle_deg, max_scale=p.max_scale,
                            max_perspective=p.max_perspective, max_translation=p.max_translation)


def teacher_homography(rng: np.random.Generator, width: int, height: int, p: TeacherParams) -> np.ndarray:
    """The teacher's random homography (same draws, in the same order, as train's)."""
    return random_homography(rng, width, height, _homographies(p))


def teacher_response(image: np.ndarray, p: TeacherParams, rng: np.random.Generator) -> np.ndarray:
    """image (H, W) uint8 -> corner response averaged over random homographies (H, W) float32."""
    return adapted_response(image, p.n_homographies, _homographies(p), rng, p.kind, p.block_size, p.ksize,
                            p.harris_k)


class TeacherHeatmap:
    """The teacher as a HeatmapModel: gray -> adapted response (its peaks are the labels), squashed to [0, 1]."""

    def __init__(self, params: TeacherParams = TeacherParams()):
        self.params, self.name = params, f"teacher_{params.kind}"

    def __call__(self, image: np.ndarray) -> np.ndarray:
        r = teacher_response(check_gray(image), self.params, np.random.default_rng(self.params.seed))
        # Monotone (the same peaks); keeps the map's contrast like ClassicalHeatmap for the alignment.
        return (r / (r + np.float32(1e-3))).astype(np.float32)


# --- methods -------------------------------------------------------------------------------------

class HeatmapMethod:
    """Any HeatmapModel + detect_keypoints; no descriptors."""

    has_descriptors = False

    def __init__(self, name: str, model, cfg: KeypointConfig = BENCH_KEYPOINTS):
        self.name, self.model, self.cfg = name, model, cfg

    def detect(self, image: np.ndarray) -> Detection:
        t0 = time.perf_counter()
        hm = self.model(check_gray(image))
        kp = detect_keypoints(hm, self.cfg)
        return Detection(kp.xy, kp.score, hm, detect_ms=1e3 * (time.perf_counter() - t0))


class GoodFeaturesMethod:
    """cv2.goodFeaturesToTrack (Shi-Tomasi or Harris): best top_k corners spaced by the NMS radius."""

    has_descriptors = False

    def __init__(self, harris: bool, cfg: KeypointConfig = BENCH_KEYPOINTS, quality: float = 1e-4):
        self.name = "harris" if harris else "shi_tomasi"
        self.harris, self.cfg, self.quality = harris, cfg, quality

    def detect(self, image: np.ndarray) -> Detection:
        img = check_gray(image)
        t0 = time.perf_counter()
        b = self.cfg.border_px
        mask = np.zeros(img.shape, np.uint8)
        mask[b:img.shape[0] - b, b:img.shape[1] - b] = 255
        pts = cv2.goodFeaturesToTrack(img, self.cfg.top_k, self.quality, max(1, self.cfg.nms_radius_px),
                                      mask=mask, blockSize=3, useHarrisDetector=self.harris, k=0.04)
        xy = np.zeros((0, 2), np.float32) if pts is None else pts.reshape(-1, 2).astype(np.float32)
        score = np.linspace(1.0, 0.0, len(xy), dtype=np.float32)  # returned best first, scores not exposed
        return Detection(xy, score, detect_ms=1e3 * (time.perf_counter() - t0))


class OpenCvMethod:
    """An OpenCV Feature2D: keypoints by response (top_k, border, de-duplicated), optional descriptors."""

    def __init__(self, name: str, detector, describe: bool, norm: int | None, cfg: KeypointConfig = BENCH_KEYPOINTS):
        self.name, self.detector, self.has_descriptors, self.norm, self.cfg = name, detector, describe, norm, cfg

    def detect(self, image: np.ndarray) -> Detection:
        img = check_gray(image)
        t0 = time.perf_counter()
        kps = self.detector.detect(img, None)
        xy = np.array([k.pt for k in kps], np.float32).reshape(-1, 2)
        resp = np.array([k.response for k in kps], np.float32)
        keep = np.nonzero(_border_keep(xy, img.shape, self.cfg.border_px))[0]
        keep = keep[np.argsort(-resp[keep], kind="stable")]
        # SIFT repeats a location once per orientation: one point per location for repeatability.
        _, first = np.unique(np.round(xy[keep] * 4).astype(np.int64), axis=0, return_index=True)
        keep = keep[np.sort(first)][: self.cfg.top_k]
        kps = [kps[i] for i in keep]
        xy, resp = xy[keep], resp[keep]
        desc_xy = desc = None
        if self.has_descriptors:
            kps2, desc = self.detector.compute(img, kps)
            if desc is None or not kps2:
                desc_xy, desc = np.zeros((0, 2), np.float32), np.zeros((0, self.detector.descriptorSize()), np.uint8)
            else:
                desc_xy = np.array([k.pt for k in kps2], np.float32).reshape(-1, 2)
        return Detection(xy, resp, None, desc_xy, desc, 1e3 * (time.perf_counter() - t0))


def compare_models(items: list[str], option: str = "--compare-model") -> list[tuple[str, str]]:
    """``NAME=PATH`` values of a --compare-model option -> [(name, path)]: NAME letters, digits or _, PATH an
    existing file, each NAME once; InputError naming the value otherwise."""
    out: list[tuple[str, str]] = []
    for item in items:
        name, _, path = item.partition("=")
        if not name or not path or not name.replace("_", "").isalnum():
            raise InputError(f"{option} '{item}': expected NAME=PATH with NAME letters, digits or _")
        if not Path(path).is_file():
            raise InputError(f"{option} '{item}': {path} is not a file")
        if name in {n for n, _ in out}:
            raise InputError(f"{option} '{item}': NAME {name} is given twice")
        out.append((name, path))
    return out


def available_methods() -> tuple[str, ...]:
    """Method names this OpenCV build supports (BRISK may be missing)."""
    return tuple(m for m in ALL_METHODS if m != "brisk" or hasattr(cv2, "BRISK_create"))


def make_method(name: str, model_path: str | None = None, threads: int = 1, top_k: int = TOP_K,
                teacher: TeacherParams = TeacherParams(), selection: str = BENCH_KEYPOINTS.selection):
    """A benchmark method by name (see ALL_METHODS); fpc_net loads ``model_path`` or the shipped model.
    ``selection`` is the heatmap methods' peak selection (KEYPOINT_SELECTIONS)."""
    if selection not in KEYPOINT_SELECTIONS:
        raise InputError(f"selection: '{selection}' is not one of {', '.join(KEYPOINT_SELECTIONS)}")
    cfg = KeypointConfig(quantile=BENCH_KEYPOINTS.quantile, min_score=BENCH_KEYPOINTS.min_score,
                         nms_radius_px=BENCH_KEYPOINTS.nms_radius_px, top_k=top_k,
                         border_px=BENCH_KEYPOINTS.border_px, subpixel=BENCH_KEYPOINTS.subpixel,
                         selection=selection)
    scale = fpc_input_scale(name)
    if name == "fpc_net_paper":
        return HeatmapMethod(name, OnnxHeatmapModel(paper_model_path(), threads=threads), cfg)
    if scale is not None:
        return HeatmapMethod(name, OnnxHeatmapModel(model_path, threads=threads, input_scale=scale), cfg)
    if name == "classical":
        return HeatmapMethod(name, ClassicalHeatmap("shi"), cfg)
    if name == "teacher":
        return HeatmapMethod(name, TeacherHeatmap(teacher), cfg)
    if name in ("harris", "shi_tomasi"):
        return GoodFeaturesMethod(name == "harris", cfg)
    if name == "fast":
        return OpenCvMethod(name, cv2.FastFeatureDetector_create(threshold=10, nonmaxSuppression=True),
                            False, None, cfg)
    if name == "sift":
        return OpenCvMethod(name, cv2.SIFT_create(), True, cv2.NORM_L2, cfg)
    if name == "orb":
        # Asked for 2x top_k so the border / top-k selection still leaves top_k points.
        return OpenCvMethod(name, cv2.ORB_create(nfeatures=2 * top_k, fastThreshold=10), True,
                            cv2.NORM_HAMMING, cfg)
    if name == "brisk":
        if not hasattr(cv2, "BRISK_create"):
            raise InputError("method 'brisk': this OpenCV build has no BRISK")
        return OpenCvMethod(name, cv2.BRISK_create(thresh=20), True, cv2.NORM_HAMMING, cfg)
    raise InputError(f"method: '{name}' is not one of {', '.join(ALL_METHODS)}")
