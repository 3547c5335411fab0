"""Random homographies, warping, and homographic adaptation of a corner response (numpy/OpenCV).

One implementation for the training teacher (fpc_ros/train) and the detector benchmark's teacher
row (fpc_ros/eval), which may not import each other. A homography maps pixels (x, y) of image 1
to image 2: p2 ~ H @ [x, y, 1].
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class HomographyConfig:
    """Ranges of the random homography, relative to the image size where it says so."""

    #: largest in-plane rotation, degrees
    max_angle_deg: float = 25.0
    #: scale drawn log-uniformly in [1/max_scale, max_scale]
    max_scale: float = 1.3
    #: largest perspective corner shift, fraction of the image size
    max_perspective: float = 0.12
    #: largest translation, fraction of the image size
    max_translation: float = 0.08


def random_homography(rng: np.random.Generator, width: int, height: int,
                      cfg: HomographyConfig = HomographyConfig()) -> np.ndarray:
    """A random (3, 3) float64 homography about the image centre for a width x height image."""
    w, h = float(width), float(height)
    src = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float64)
    # Perspective: shift each corner independently.
    dst = src + rng.uniform(-1, 1, (4, 2)) * cfg.max_perspective * np.array([w, h])
    P = cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32))
    c = np.array([w / 2, h / 2])
    a = np.deg2rad(rng.uniform(-cfg.max_angle_deg, cfg.max_angle_deg))
    s = float(np.exp(rng.uniform(-np.log(cfg.max_scale), np.log(cfg.max_scale))))
    t = rng.uniform(-1, 1, 2) * cfg.max_translation * np.array([w, h])
    ca, sa = np.cos(a) * s, np.sin(a) * s
    # Rotation + scale about the centre, then translation.
    A = np.array([[ca, -sa, c[0] - ca * c[0] + sa * c[1] + t[0]],
                  [sa, ca, c[1] - sa * c[0] - ca * c[1] + t[1]],
                  [0, 0, 1]])
    H = A @ P
    return H / H[2, 2]


def warp_points(xy: np.ndarray, H: np.ndarray) -> np.ndarray:
    """points (N, 2) pixels -> (N, 2) float64 warped by H."""
    if len(xy) == 0:
        return np.zeros((0, 2), np.float64)
    p = np.concatenate([np.asarray(xy, np.float64), np.ones((len(xy), 1))], axis=1) @ H.T
    return p[:, :2] / p[:, 2:3]


def inside(xy: np.ndarray, width: int, height: int, margin: float = 0.0) -> np.ndarray:
    """(N,) bool: points inside [margin, size - 1 - margin]."""
    return ((xy[:, 0] >= margin) & (xy[:, 0] <= width - 1 - margin)
            & (xy[:, 1] >= margin) & (xy[:, 1] <= height - 1 - margin))


def warp_image(image: np.ndarray, H: np.ndarray, width: int, height: int,
               interp: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Warp an image by H into a width x height canvas (zeros outside)."""
    return cv2.warpPerspective(image, H, (width, height), flags=interp, borderMode=cv2.BORDER_CONSTANT,
                               borderValue=0)


def corner_response(gray01: np.ndarray, kind: str, block_size: int = 3, ksize: int = 3,
                    harris_k: float = 0.04) -> np.ndarray:
    """Raw corner response (H, W) float32 of a [0, 1] float image, negatives clipped; kind 'shi'|'harris'."""
    if kind == "shi":
        r = cv2.cornerMinEigenVal(gray01, block_size, ksize=ksize)  # 3rd positional is dst
    else:
        r = cv2.cornerHarris(gray01, block_size, ksize, harris_k)
    return np.maximum(r, 0)


def adapted_response(image: np.ndarray, n_homographies: int, homographies: HomographyConfig,
                     rng: np.random.Generator, kind: str = "shi", block_size: int = 3, ksize: int = 3,
                     harris_k: float = 0.04) -> np.ndarray:
    """image (H, W) uint8 -> corner response averaged over n random homographies (the identity first).

    Each warp's response is zeroed near the warped border (the black fill makes false corners
    there), warped back and averaged where it was in view. Returns (H, W) float32.
    """
    h, w = image.shape
    img = image.astype(np.float32) * (1.0 / 255.0)
    acc = corner_response(img, kind, block_size, ksize, harris_k).astype(np.float64)
    cnt = np.ones((h, w), np.float64)
    ones = np.ones((h, w), np.float32)
    for _ in range(n_homographies - 1):
        H = random_homography(rng, w, h, homographies)
        valid = cv2.erode(warp_image(ones, H, w, h, cv2.INTER_NEAREST), np.ones((7, 7), np.uint8))
        r = corner_response(warp_image(img, H, w, h), kind, block_size, ksize, harris_k) * valid
        Hi = np.linalg.inv(H)
        acc += warp_image(r, Hi, w, h)
        cnt += warp_image(valid, Hi, w, h, cv2.INTER_NEAREST)
    return (acc / np.maximum(cnt, 1.0)).astype(np.float32)
