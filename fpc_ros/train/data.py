"""Training samples: crops of the labelled photos with their teacher masks (phase 1) and warped pairs (phase 2).

Photos are held in memory as gray uint8 at native size; the teacher keypoints are in the same
pixels, so the random scale + crop (+ flips, small rotation) is one affine map applied to both.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from fpc_ros.core.config import KeypointConfig
from fpc_ros.core.keypoints import detect_keypoints
from fpc_ros.train.augment import AugmentConfig, photometric
from fpc_ros.train.homography import HomographyConfig, inside, random_homography, warp_image, warp_points


TARGET_SOURCES = ("labels", "crop_harris")


@dataclass(frozen=True)
class CropConfig:
    """Geometry of a training crop. height, width: multiples of 32."""

    height: int = 224
    width: int = 320
    #: random scale of the photo before cropping, drawn log-uniformly
    scale_range: tuple[float, float] = (0.6, 1.3)
    max_rotation_deg: float = 10.0
    #: Gaussian sigma of the soft target blobs, pixels. 2 px is about the narrowest bump a single
    #: stride-4 cell makes after the bicubic x4 upsampling (see MODEL_CARD.md for the 1 px run).
    target_sigma_px: float = 2.0
    #: Gaussian blur (sigma, px) applied to the teacher's soft map; 0 keeps it sharp. A stride-4
    #: head can hold a map blurred by 1.5-2 px without losing its peaks (measured: Harris map
    #: blurred 1.5 px, stride-4 area-sampled and bicubic-upsampled keeps 0.743 repeatability vs
    #: 0.746 sharp at full resolution), while a sharp map it can only approximate.
    soft_blur_px: float = 0.0
    #: where the target's points come from: 'labels' (the teacher's keypoints on the native photo, carried
    #: by the crop's affine map) or 'crop_harris' (Harris on the crop itself, as the network sees it:
    #: corners at the crop's own scale, goodFeaturesToTrack's selection, crop_density points per pixel)
    target_source: str = "labels"
    crop_density: float = 1e-3
    crop_min_dist_px: int = 4

    def __post_init__(self):
        if self.target_source not in TARGET_SOURCES:
            raise ValueError(f"CropConfig.target_source: '{self.target_source}' is not one of "
                             f"{', '.join(TARGET_SOURCES)}")


#: phase-2 pair homographies (about those of the validation pairs)
PAIR_H = HomographyConfig(max_angle_deg=20.0, max_scale=1.25, max_perspective=0.1, max_translation=0.05)


def points_mask(xy: np.ndarray, height: int, width: int, sigma_px: float) -> np.ndarray:
    """Keypoints (N, 2) -> (H, W) float32 target: Gaussian blobs with peak 1 at each point."""
    m = np.zeros((height, width), np.float32)
    if len(xy):
        ix = np.clip(np.rint(xy[:, 0]).astype(int), 0, width - 1)
        iy = np.clip(np.rint(xy[:, 1]).astype(int), 0, height - 1)
        m[iy, ix] = 1.0
    if sigma_px <= 0:
        return m
    k = int(2 * round(3 * sigma_px) + 1)
    g = cv2.getGaussianKernel(k, sigma_px)
    peak = float(g.max()) ** 2
    return np.minimum(cv2.GaussianBlur(m, (k, k), sigma_px, borderType=cv2.BORDER_CONSTANT) / peak, 1.0)


def crop_harris_points(crop: np.ndarray, cfg: CropConfig) -> np.ndarray:
    """Harris corners of a crop (H, W) uint8 as the network sees it: (N, 2) float32, goodFeaturesToTrack's
    greedy minimum-distance selection of the strongest cfg.crop_density * H * W."""
    h, w = crop.shape
    r = np.maximum(cv2.cornerHarris(crop.astype(np.float32) * (1.0 / 255.0), 3, 3, 0.04), 0)
    k = max(1, int(round(cfg.crop_density * h * w)))
    floor = 1e-3 * float(r.max()) if r.size else 0.0
    kp = detect_keypoints(r, KeypointConfig(quantile=0.0, min_score=max(floor, 1e-12), nms_radius_px=cfg.crop_min_dist_px,
                                            top_k=k, border_px=4, subpixel=False, selection="greedy"))
    return kp.xy


def random_crop(image: np.ndarray, xy: np.ndarray, rng: np.random.Generator, cfg: CropConfig,
                soft: np.ndarray | None = None):
    """Random scale / rotation / flip / crop of image (H, W) uint8 and its keypoints (N, 2).

    Returns (crop, points) or, with a soft target map (H, W) uint8, (crop, points, soft crop float32 in [0, 1]).
    """
    h, w = image.shape
    ch, cw = cfg.height, cfg.width
    # The crop must fit in the scaled photo; portrait photos are transposed to landscape first.
    if h > w:
        image, xy = image.T.copy(), xy[:, ::-1].copy()
        soft = soft.T.copy() if soft is not None else None
        h, w = w, h
    s_min = max(ch / h, cw / w) * 1.05
    s = float(np.exp(rng.uniform(np.log(cfg.scale_range[0]), np.log(cfg.scale_range[1]))))
    s = max(s, s_min)
    a = rng.uniform(-cfg.max_rotation_deg, cfg.max_rotation_deg)
    # Rotation about the photo centre, then the crop window inside the scaled photo.
    M = cv2.getRotationMatrix2D((w / 2, h / 2), a, s)
    M[:, 2] += np.array([cw / 2, ch / 2]) - np.array([w / 2, h / 2])
    slack = np.array([max(0.0, (s * w - cw) / 2 * 0.8), max(0.0, (s * h - ch) / 2 * 0.8)])
    M[:, 2] += rng.uniform(-1, 1, 2) * slack
    if rng.random() < 0.5:  # horizontal flip
        M = np.array([[-1, 0, cw - 1], [0, 1, 0]]) @ np.vstack([M, [0, 0, 1]])
    crop = cv2.warpAffine(image, M, (cw, ch), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    pts = xy @ M[:, :2].T + M[:, 2] if len(xy) else np.zeros((0, 2))
    # Points whose source fell outside the photo are dropped (their pixels are reflections).
    src_ok = cv2.warpAffine(np.ones((h, w), np.uint8), M, (cw, ch), flags=cv2.INTER_NEAREST,
                            borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    keep = inside(pts, cw, ch)
    pts = pts[keep]
    if len(pts):
        ok = src_ok[np.clip(np.rint(pts[:, 1]).astype(int), 0, ch - 1),
                    np.clip(np.rint(pts[:, 0]).astype(int), 0, cw - 1)] > 0
        pts = pts[ok]
    if soft is None:
        return crop, pts.astype(np.float32)
    t = cv2.warpAffine(soft.astype(np.float32) * (1.0 / 255.0), M, (cw, ch), flags=cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return crop, pts.astype(np.float32), t * (src_ok > 0)


class TeacherCrops(Dataset):
    """Phase 1: (image (1, H, W) float32 in [0, 1], target (1, H, W) float32 in [0, 1]).

    The target is the teacher's soft map when ``soft_maps`` are given, else Gaussian blobs at its keypoints.
    """

    def __init__(self, images: list[np.ndarray], keypoints: list[np.ndarray], crop: CropConfig = CropConfig(),
                 augment: AugmentConfig | None = AugmentConfig(), seed: int = 0,
                 soft_maps: list[np.ndarray] | None = None):
        self.images, self.keypoints, self.crop, self.augment = images, keypoints, crop, augment
        self.soft_maps = soft_maps
        self.seed, self.epoch = seed, 0

    def __len__(self) -> int:
        return len(self.images)

    def _rng(self, i: int) -> np.random.Generator:
        return np.random.default_rng((self.seed, self.epoch, i))

    def _crop(self, i: int, rng: np.random.Generator):
        """(crop uint8, keypoints (N, 2), target (H, W) float32) of photo i."""
        if self.soft_maps is not None:
            img, pts, t = random_crop(self.images[i], self.keypoints[i], rng, self.crop, self.soft_maps[i])
            if self.crop.soft_blur_px > 0:
                t = cv2.GaussianBlur(t, (0, 0), self.crop.soft_blur_px, borderType=cv2.BORDER_CONSTANT)
            return img, pts, t
        img, pts = random_crop(self.images[i], self.keypoints[i], rng, self.crop)
        if self.crop.target_source == "crop_harris":
            pts = crop_harris_points(img, self.crop)
        return img, pts, points_mask(pts, self.crop.height, self.crop.width, self.crop.target_sigma_px)

    def __getitem__(self, i: int):
        rng = self._rng(i)
        img, pts, t = self._crop(i, rng)
        if self.augment is not None:
            img = photometric(img, rng, self.augment)
        return (torch.from_numpy(img.astype(np.float32) / 255.0)[None], torch.from_numpy(t)[None])


class WarpedPairs(TeacherCrops):
    """Phase 2: a crop and its warp by a random H (crop pixels -> warped pixels).

    Returns image1, target1, image2, target2 (1, H, W) each, valid2 (1, H, W) (pixels of view 2
    that come from inside view 1) and H (3, 3) float32.
    """

    def __init__(self, *args, pair_h: HomographyConfig = PAIR_H, **kwargs):
        super().__init__(*args, **kwargs)
        self.pair_h = pair_h

    def __getitem__(self, i: int):
        rng = self._rng(i)
        ch, cw = self.crop.height, self.crop.width
        img1, pts1, t1 = self._crop(i, rng)
        H = random_homography(rng, cw, ch, self.pair_h)
        img2 = warp_image(img1, H, cw, ch)
        valid2 = warp_image(np.ones((ch, cw), np.uint8), H, cw, ch, cv2.INTER_NEAREST)
        valid2 = cv2.erode(valid2, np.ones((5, 5), np.uint8))
        pts2 = warp_points(pts1, H)
        pts2 = pts2[inside(pts2, cw, ch)]
        if len(pts2):
            pts2 = pts2[valid2[np.rint(pts2[:, 1]).astype(int), np.rint(pts2[:, 0]).astype(int)] > 0]
        if self.augment is not None:
            img1 = photometric(img1, rng, self.augment)
            img2 = photometric(img2, rng, self.augment)
        sig = self.crop.target_sigma_px
        f = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))[None]
        t2 = (warp_image(t1, H, cw, ch) * valid2 if self.soft_maps is not None
              else points_mask(pts2, ch, cw, sig))
        return (f(img1 / 255.0), f(t1), f(img2 / 255.0), f(t2), f(valid2),
                torch.from_numpy(H.astype(np.float32)))


def synthetic_images(n: int, height: int = 256, width: int = 352, seed: int = 0) -> list[np.ndarray]:
    """Tiny generated photos (random rectangles, polygons, lines on noise) for tests."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        img = np.full((height, width), int(rng.integers(40, 200)), np.uint8)
        for _ in range(int(rng.integers(6, 14))):
            c = int(rng.integers(0, 256))
            if rng.random() < 0.5:
                p = rng.integers(0, [width, height], (2, 2))
                cv2.rectangle(img, tuple(map(int, p[0])), tuple(map(int, p[1])), c, -1)
            else:
                poly = rng.integers(0, [width, height], (int(rng.integers(3, 6)), 2)).astype(np.int32)
                cv2.fillPoly(img, [poly], c)
        img = cv2.GaussianBlur(img, (3, 3), 0.8)
        out.append(np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8))
    return out
