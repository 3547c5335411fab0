"""Descriptor-free initial alignment of two images from their keypoint heatmaps.

Proximity matching (a point of image 1 is associated with the nearest point of image 2) only
means something when the points are already close; under large viewpoint changes they are
not. This module estimates a first homography H0 (image 1 -> image 2) from the two heatmaps
alone, no descriptors and never the ground truth:

1. Both maps are shrunk to ``coarse_width`` pixels wide, blurred and standardised.
2. Global search over similarities: for each rotation (``angle_step_deg`` over +-``max_angle_deg``),
   scale (``scales``) and foreshortening (none, or x or y compressed by each of ``stretches``),
   map 1 is transformed about its centre onto map 2's centre and the best translation (within
   ``max_shift`` of the size) is found by normalised cross-correlation (cv2.matchTemplate,
   TM_CCOEFF_NORMED on zero-padded maps). The ``n_candidates`` best transforms are kept.
3. Each candidate is refined coarse-to-fine by ECC (cv2.findTransformECC, MOTION_HOMOGRAPHY)
   on the blurred maps of a small pyramid (``ecc_widths``); a level that does not converge
   keeps the previous estimate.

The caller (matching.py) then associates keypoints by proximity around each candidate, fits a
RANSAC homography, and keeps the candidate with the most inliers (the identity included), so a
wrong alignment costs nothing against the unaligned result.

Methods without a heatmap (FAST, Harris, ...) are aligned on a map of their keypoints
(unit impulses blurred the same way).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fpc_ros.errors import InputError


@dataclass(frozen=True)
class AlignConfig:
    """Knobs of the global similarity search and the ECC refinement."""

    #: width (pixels) of the maps in the global search
    coarse_width: int = 64
    #: Gaussian blur (pixels of the map being used) before correlation / ECC
    blur_sigma: float = 1.5
    max_angle_deg: float = 180.0
    angle_step_deg: float = 15.0
    scales: tuple[float, ...] = (0.35, 0.5, 0.71, 1.0, 1.41, 2.0, 2.8)
    #: foreshortening tried on top of each similarity: x or y compressed by each factor
    stretches: tuple[float, ...] = (0.6,)
    #: largest translation searched, fraction of the map size
    max_shift: float = 0.35
    #: how many of the best similarities go on to ECC and matching
    n_candidates: int = 6
    #: widths of the ECC pyramid levels, coarse to fine
    ecc_widths: tuple[int, ...] = (64, 128)
    ecc_iterations: int = 40
    ecc_eps: float = 1e-4

    def __post_init__(self):
        if self.coarse_width < 16:
            raise InputError(f"align.coarse_width: must be >= 16, got {self.coarse_width}")
        if self.angle_step_deg <= 0 or not self.scales or min(self.scales) <= 0:
            raise InputError("align: angle_step_deg must be > 0 and scales positive and non-empty")
        if self.n_candidates < 1:
            raise InputError(f"align.n_candidates: must be >= 1, got {self.n_candidates}")


def points_map(xy: np.ndarray, shape: tuple[int, int], score: np.ndarray | None = None) -> np.ndarray:
    """A (H, W) float32 map with each keypoint (N, 2) as an impulse (its score, or 1)."""
    m = np.zeros(shape, np.float32)
    if len(xy):
        ij = np.round(xy).astype(np.int64)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < shape[1]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[0])
        v = np.ones(len(xy), np.float32) if score is None else np.maximum(score, 1e-3).astype(np.float32)
        np.add.at(m, (ij[ok, 1], ij[ok, 0]), v[ok])
    return m


def _prep(m: np.ndarray, f: float, sigma: float) -> np.ndarray:
    """Resize by the factor f, blur, standardise (zero mean, unit deviation) -> float32. A map flat to float32
    rounding (a deviation under 1e-6 of its magnitude) gives zeros: nothing to align, not amplified rounding."""
    h, w = m.shape
    size = (max(8, int(round(w * f))), max(8, int(round(h * f))))
    small = cv2.resize(m.astype(np.float32), size, interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma)
    mean, sd = float(small.mean()), float(small.std())
    if sd <= 1e-6 * max(abs(mean), 1.0):
        return np.zeros_like(small, dtype=np.float32)
    return ((small - mean) / sd).astype(np.float32)


def _scale_H(H: np.ndarray, f: float) -> np.ndarray:
    """Express a homography between images scaled by f (both) at the other scale: S H S^-1."""
    S = np.diag([f, f, 1.0])
    G = S @ H @ np.linalg.inv(S)
    return G / G[2, 2]


def _similarity(angle_deg: float, scale: float, c1: tuple[float, float], c2: tuple[float, float],
                stretch: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    """(3, 3) rotation + scale (+ an axis stretch, applied first) about c1, moving c1 onto c2."""
    a = np.deg2rad(angle_deg)
    M = scale * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ np.diag(stretch)
    A = np.eye(3)
    A[:2, :2] = M
    A[:2, 2] = np.array(c2) - M @ np.array(c1)
    return A


def global_search(m1: np.ndarray, m2: np.ndarray, cfg: AlignConfig) -> list[tuple[float, np.ndarray]]:
    """Best similarities map1 -> map2 (both coarse, standardised): [(correlation, H (3, 3))], best first."""
    h1, w1 = m1.shape
    h2, w2 = m2.shape
    px, py = int(round(cfg.max_shift * w2)), int(round(cfg.max_shift * h2))
    # Maps are standardised (zero mean), so zero padding is neutral.
    padded = cv2.copyMakeBorder(m2, py, py, px, px, cv2.BORDER_CONSTANT, value=0)
    ones = np.ones_like(m1)
    c1, c2 = ((w1 - 1) / 2.0, (h1 - 1) / 2.0), ((w2 - 1) / 2.0, (h2 - 1) / 2.0)
    n_angles = max(1, int(round(2 * cfg.max_angle_deg / cfg.angle_step_deg)))
    if cfg.max_angle_deg >= 180:
        angles = [i * cfg.angle_step_deg - 180.0 for i in range(n_angles)]
    else:
        angles = list(np.arange(-cfg.max_angle_deg, cfg.max_angle_deg + 1e-9, cfg.angle_step_deg))
    stretches = [(1.0, 1.0)] + [st for f in cfg.stretches for st in ((f, 1.0), (1.0, f))]
    found = []
    for a in angles:
        for s, st in ((s, st) for s in cfg.scales for st in stretches):
            A = _similarity(a, s, c1, c2, st)
            warped = cv2.warpAffine(m1, A[:2], (w2, h2), flags=cv2.INTER_LINEAR)
            valid = cv2.warpAffine(ones, A[:2], (w2, h2), flags=cv2.INTER_NEAREST)
            if valid.sum() < 0.1 * w2 * h2:
                continue
            warped *= valid
            res = cv2.matchTemplate(padded, warped, cv2.TM_CCOEFF_NORMED)
            _, best, _, loc = cv2.minMaxLoc(res)
            T = np.array([[1.0, 0, loc[0] - px], [0, 1.0, loc[1] - py], [0, 0, 1.0]])
            found.append((float(best), T @ A))
    found.sort(key=lambda t: -t[0])
    return found[: cfg.n_candidates]


def ecc_refine(map1: np.ndarray, map2: np.ndarray, H0_full: np.ndarray, cfg: AlignConfig) -> np.ndarray:
    """Refine a full-resolution homography map1 -> map2 by ECC on a pyramid of blurred maps."""
    H = H0_full.copy()
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, cfg.ecc_iterations, cfg.ecc_eps)
    for width in cfg.ecc_widths:
        f = min(1.0, width / map1.shape[1])
        s1, s2 = _prep(map1, f, cfg.blur_sigma), _prep(map2, f, cfg.blur_sigma)
        W = _scale_H(H, f).astype(np.float32)
        try:
            # ECC's warp maps template (map 1) pixels to input (map 2) pixels, i.e. H_1to2.
            _, W = cv2.findTransformECC(s1, s2, W, cv2.MOTION_HOMOGRAPHY, crit, None, 1)
        except cv2.error:
            continue  # did not converge at this level: keep the estimate of the level before
        G = _scale_H(W.astype(np.float64), 1.0 / f)
        if np.all(np.isfinite(G)):
            H = G
    return H / H[2, 2]


def align_maps(map1: np.ndarray, map2: np.ndarray, cfg: AlignConfig = AlignConfig()) -> list[np.ndarray]:
    """Candidate homographies image 1 -> image 2 (full-resolution pixels) from two maps, best first."""
    f = min(1.0, cfg.coarse_width / map1.shape[1])
    s1, s2 = _prep(map1, f, cfg.blur_sigma), _prep(map2, f, cfg.blur_sigma)
    out = []
    for _, Hc in global_search(s1, s2, cfg):
        out.append(ecc_refine(map1, map2, _scale_H(Hc, 1.0 / f), cfg))
    return out
