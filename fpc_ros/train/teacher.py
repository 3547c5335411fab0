"""The teacher: homographic adaptation of a corner response, computed once and cached as npz.

For each training photo (native size, long side <= 640): warp it by N random homographies
(the first is the identity), compute the Shi-Tomasi (or Harris) response of each warp, warp the
responses back, average them where they are in view, then keep the stable peaks (NMS, top-K by
area). The labels are keypoints (x, y) in the photo's own pixels, so crops and rescales of the
photo carry them exactly.

CLI: fpc_make_labels --data ../shared/data/train --out cache/labels_shi.npz
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from fpc_ros.core import homography as core_homography
from fpc_ros.core.config import KeypointConfig
from fpc_ros.core.keypoints import detect_keypoints
from fpc_ros.datasets.photos import split_photos
from fpc_ros.errors import DatasetError, InputError, cli_main
from fpc_ros.train.homography import TEACHER_H


@dataclass(frozen=True)
class TeacherConfig:
    """Homographic adaptation settings."""

    #: 'shi' (cornerMinEigenVal) or 'harris'
    kind: str = "shi"
    #: number of homographies per image (the identity included)
    n_homographies: int = 24
    block_size: int = 3
    ksize: int = 3
    harris_k: float = 0.04
    #: keypoints per pixel kept (top-K = density * area); 1.5e-3 is ~460 at 640x480
    density: float = 1.5e-3
    nms_radius_px: int = 4
    border_px: int = 4
    #: peaks below this fraction of the image's 99th-percentile response are dropped (flat areas)
    rel_floor: float = 0.02
    seed: int = 0
    #: peak selection: 'nms' (max filter of radius nms_radius_px, then sub-pixel) or 'gftt' (OpenCV
    #: goodFeaturesToTrack's: 3x3 local maxima taken strongest first, each at least nms_radius_px
    #: (Euclidean) from every one already taken; integer pixels)
    selection: str = "nms"

    def __post_init__(self):
        if self.kind not in ("shi", "harris"):
            raise InputError(f"teacher.kind: '{self.kind}' is not 'shi' or 'harris'")
        if self.selection not in ("nms", "gftt"):
            raise InputError(f"teacher.selection: '{self.selection}' is not 'nms' or 'gftt'")
        if self.n_homographies < 1:
            raise InputError(f"teacher.n_homographies: must be >= 1, got {self.n_homographies}")


def corner_response(gray01: np.ndarray, cfg: TeacherConfig) -> np.ndarray:
    """Raw corner response (H, W) float32 of a [0, 1] float image, negatives clipped."""
    return core_homography.corner_response(gray01, cfg.kind, cfg.block_size, cfg.ksize, cfg.harris_k)


def adapted_response(image: np.ndarray, cfg: TeacherConfig, rng: np.random.Generator) -> np.ndarray:
    """image (H, W) uint8 -> homography-averaged corner response (H, W) float32."""
    return core_homography.adapted_response(image, cfg.n_homographies, TEACHER_H, rng, cfg.kind,
                                            cfg.block_size, cfg.ksize, cfg.harris_k)


def keypoints_from_response(resp: np.ndarray, cfg: TeacherConfig) -> tuple[np.ndarray, np.ndarray]:
    """Stable peaks of an adapted response: (xy (K, 2) float32, score (K,) float32), best first."""
    h, w = resp.shape
    k = max(16, int(round(cfg.density * h * w)))
    floor = cfg.rel_floor * float(np.percentile(resp, 99)) if resp.size else 0.0
    if cfg.selection == "gftt":
        kp = detect_keypoints(resp, KeypointConfig(quantile=0.0, min_score=0.0, nms_radius_px=cfg.nms_radius_px,
                                                   top_k=k, border_px=cfg.border_px, subpixel=False,
                                                   selection="greedy"))
        keep = kp.score > max(floor, 1e-12)
        return kp.xy[keep], kp.score[keep]
    kp = detect_keypoints(resp, KeypointConfig(quantile=0.0, min_score=0.0, nms_radius_px=cfg.nms_radius_px,
                                               top_k=k, border_px=cfg.border_px, subpixel=True))
    keep = kp.score > max(floor, 1e-12)
    return kp.xy[keep], kp.score[keep]


class TeacherDetector:
    """The teacher as a detector (for the validation comparison): gray -> adapted response map."""

    def __init__(self, cfg: TeacherConfig = TeacherConfig(), seed: int = 1):
        self.cfg, self.rng, self.name = cfg, np.random.default_rng(seed), f"teacher_ha_{cfg.kind}"

    def __call__(self, image: np.ndarray) -> np.ndarray:
        return adapted_response(image, self.cfg, self.rng)


def _config_key(cfg: TeacherConfig) -> str:
    return hashlib.sha1(repr(sorted(asdict(cfg).items())).encode()).hexdigest()[:12]


def soft_map(resp: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """Adapted response -> soft target (H, W) uint8: 255 * r / (r + r_K), r_K the weakest kept peak's response.

    Monotonic in the response, so its peaks and their ranking are the teacher's; the weakest
    kept keypoint sits at 0.5, the strong ones near 1, edges and texture below.
    """
    r_k = float(scores.min()) if len(scores) else float(np.percentile(resp, 99)) + 1e-12
    return np.rint(255.0 * resp / (resp + r_k)).astype(np.uint8)


def make_labels(photos: list[Path], cfg: TeacherConfig, progress: bool = True) -> dict[str, np.ndarray]:
    """Run the teacher on every photo; npz-ready arrays (names, offsets, xy, score, shapes, map_<i>)."""
    rng = np.random.default_rng(cfg.seed)
    names, offsets, xys, scores, shapes, maps = [], [0], [], [], [], {}
    for p in tqdm(photos, desc=f"teacher {cfg.kind} x{cfg.n_homographies}", disable=not progress):
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise DatasetError(f"{p}: cannot be read as an image")
        resp = adapted_response(img, cfg, rng)
        xy, s = keypoints_from_response(resp, cfg)
        maps[f"map_{len(names)}"] = soft_map(resp, s)
        names.append(p.name)
        xys.append(xy)
        scores.append(s)
        shapes.append(img.shape)
        offsets.append(offsets[-1] + len(xy))
    return {"names": np.array(names), "offsets": np.array(offsets, np.int64),
            "xy": np.concatenate(xys).astype(np.float32) if xys else np.zeros((0, 2), np.float32),
            "score": np.concatenate(scores).astype(np.float32) if scores else np.zeros((0,), np.float32),
            "shapes": np.array(shapes, np.int32).reshape(-1, 2),
            "config": np.array(repr(asdict(cfg))), "config_key": np.array(_config_key(cfg)), **maps}


def save_labels(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write the label cache atomically (temp file in the same folder, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    try:
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_labels(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Label cache -> {photo name: (xy (K, 2), score (K,))}."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: label cache not found (make it with fpc_make_labels)")
    try:
        z = np.load(path)
        names, off, xy, score = z["names"], z["offsets"], z["xy"], z["score"]
    except Exception as e:
        raise DatasetError(f"{path}: not a label cache written by fpc_make_labels ({e})") from e
    if len(off) != len(names) + 1 or off[-1] != len(xy):
        raise DatasetError(f"{path}: offsets ({len(off)}) do not match names ({len(names)}) and points ({len(xy)})")
    return {str(n): (xy[off[i]:off[i + 1]], score[off[i]:off[i + 1]]) for i, n in enumerate(names)}


def load_soft_maps(path: Path) -> dict[str, np.ndarray]:
    """Label cache -> {photo name: soft target (H, W) uint8}; DatasetError if the cache has none."""
    z = np.load(Path(path))
    names = [str(n) for n in z["names"]]
    if f"map_{len(names) - 1}" not in z.files:
        raise DatasetError(f"{path}: no soft target maps (written by an older fpc_make_labels; rerun it)")
    return {n: z[f"map_{i}"] for i, n in enumerate(names)}


@cli_main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="fpc_make_labels",
        description="Homographic-adaptation teacher labels for the training photos (train split only).",
        epilog="example: fpc_make_labels --data ../shared/data/train --out cache/labels_shi.npz --kind shi -n 24")
    ap.add_argument("--data", required=True, help="photo folder (its train split is labelled)")
    ap.add_argument("--out", required=True, help="output .npz label cache")
    ap.add_argument("--kind", default="shi", help="corner response: shi or harris (default shi)")
    ap.add_argument("-n", "--n-homographies", type=int, default=TeacherConfig.n_homographies)
    ap.add_argument("--selection", default=TeacherConfig.selection,
                    help="peak selection: nms (max filter) or gftt (goodFeaturesToTrack's greedy minimum "
                         "distance); default nms")
    ap.add_argument("--density", type=float, default=TeacherConfig.density,
                    help=f"keypoints per pixel (default {TeacherConfig.density:g})")
    ap.add_argument("--split", default="train", help="train, val or all (default train)")
    ap.add_argument("--limit", type=int, default=None, help="label only the first N photos (tests)")
    args = ap.parse_args(argv)
    # OpenCV's own thread pool thrashes on a shared, oversubscribed CPU; one thread per process.
    cv2.setNumThreads(1)
    if not (np.isfinite(args.density) and 0 < args.density < 0.1):
        raise InputError(f"--density: must be in (0, 0.1) keypoints per pixel, got {args.density}")
    cfg = TeacherConfig(kind=args.kind, n_homographies=args.n_homographies, selection=args.selection,
                        density=args.density)
    train, val = split_photos(args.data)
    photos = {"train": train, "val": val, "all": sorted(train + val)}.get(args.split)
    if photos is None:
        raise InputError(f"--split: '{args.split}' is not train, val or all")
    photos = photos[:args.limit] if args.limit else photos
    t0 = time.time()
    arrays = make_labels(photos, cfg)
    save_labels(Path(args.out), arrays)
    n = len(arrays["xy"])
    print(f"{args.out}: {len(photos)} photos, {n} keypoints ({n / max(1, len(photos)):.0f}/photo), "
          f"{cfg.kind} x{cfg.n_homographies}, {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
