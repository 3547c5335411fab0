"""Heatmap -> keypoints: quantile threshold, NMS, border margin, top-k and sub-pixel refinement."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fpc_ros.core.config import KeypointConfig
from fpc_ros.errors import InputError


@dataclass(frozen=True)
class Keypoints:
    """xy (N, 2) float32 pixels (x, y), best first; score (N,) float32 heatmap values."""

    xy: np.ndarray
    score: np.ndarray

    def __len__(self) -> int:
        return int(self.xy.shape[0])

    @staticmethod
    def empty() -> "Keypoints":
        return Keypoints(np.zeros((0, 2), np.float32), np.zeros((0,), np.float32))


def detect_keypoints(heatmap: np.ndarray, cfg: KeypointConfig = KeypointConfig(),
                     top_k: int | None = None) -> Keypoints:
    """heatmap (H, W) float32 -> Keypoints (at most ``top_k`` or cfg.top_k)."""
    if heatmap.ndim != 2 or heatmap.size == 0:
        raise InputError(f"heatmap must be a non-empty (H, W) array, got shape {heatmap.shape}")
    hm = np.ascontiguousarray(heatmap, dtype=np.float32)
    if not np.isfinite(hm).all():
        hm = np.nan_to_num(hm, nan=0.0, posinf=0.0, neginf=0.0)
    k = cfg.top_k if top_k is None else int(top_k)
    h, w = hm.shape
    b = cfg.border_px
    if h <= 2 * b or w <= 2 * b:
        return Keypoints.empty()
    # The quantile is taken over the usable area only; a sampled estimate keeps it cheap.
    inner = hm[b:h - b, b:w - b]
    sample = inner[::2, ::2].flatten()  # a copy, so the quantile may partition it in place
    thr = max(float(np.quantile(sample, cfg.quantile, overwrite_input=True)) if cfg.quantile > 0 else -np.inf,
              cfg.min_score)
    r = cfg.nms_radius_px
    if r > 0:
        win = 3 if cfg.selection == "greedy" else 2 * r + 1
        dil = cv2.dilate(hm, cv2.getStructuringElement(cv2.MORPH_RECT, (win, win)))
        peak = (hm >= dil) & (hm > thr)
    else:
        peak = hm > thr
    peak[:b, :] = False
    peak[h - b:, :] = False
    peak[:, :b] = False
    peak[:, w - b:] = False
    if cfg.selection == "greedy" and r > 0:
        peak = _greedy_top(hm, peak, float(r), k)
    ys, xs = nonzero_2d(peak)
    if len(xs) == 0:
        return Keypoints.empty()
    s = hm[ys, xs]
    if len(s) > k:
        sel = np.argpartition(-s, k - 1)[:k]
        ys, xs, s = ys[sel], xs[sel], s[sel]
    order = np.argsort(-s, kind="stable")
    ys, xs, s = ys[order], xs[order], s[order]
    xy = np.stack([xs, ys], axis=1).astype(np.float32)
    if cfg.subpixel:
        xy += _quadratic_offsets(hm, xs, ys)
        # the offset (<= 0.5 px) must not carry a point on the margin's edge into the margin
        np.clip(xy, [b, b], [w - 1 - b, h - 1 - b], out=xy)
    return Keypoints(xy, s.astype(np.float32))


def nonzero_2d(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """np.nonzero of an (H, W) bool mask, (rows, columns) in row-major order, through np.flatnonzero
    (numpy's 2-D nonzero costs ~15x more on a mostly-False image mask)."""
    return np.divmod(np.flatnonzero(mask), mask.shape[1])


#: rounds of the parallel greedy selection before the rest is dropped (chains of ever stronger
#: neighbours are short on real heatmaps)
GREEDY_MAX_ROUNDS = 64


def greedy_select(xs: np.ndarray, ys: np.ndarray, order: np.ndarray, min_dist_px: float) -> np.ndarray:
    """goodFeaturesToTrack's selection, computed in parallel: which points (xs, ys) (N,) int greedy
    selection takes when it visits them by ``order`` (N,) int (0 = strongest; all distinct) and skips any
    point closer than min_dist_px (Euclidean) to one already taken. Returns (N,) bool.

    Each round takes every remaining point with no stronger remaining point within min_dist_px (greedy
    takes it: nothing that could block it is left) and drops the points it blocks (all weaker, so greedy
    skips them); dropped points block nothing, as in greedy selection. Neighbours come from a grid of
    cells min_dist_px wide, so the cost is linear in N.
    """
    n = len(xs)
    if n == 0:
        return np.zeros(0, bool)
    cell = max(float(min_dist_px), 1.0)
    cx = (xs // cell).astype(np.int64) + 1
    cy = (ys // cell).astype(np.int64) + 1
    gw, gh = int(cx.max()) + 2, int(cy.max()) + 2
    key = cy * gw + cx
    srt = np.argsort(key, kind="stable")
    ks = key[srt]
    first = np.searchsorted(ks, ks, side="left")
    rank = np.empty(n, np.int64)
    rank[srt] = np.arange(n) - first
    slots = int(rank.max()) + 1
    table = np.full((gh, gw, slots), -1, np.int64)
    table[cy, cx, rank] = np.arange(n)
    nb = np.concatenate([table[cy + dy, cx + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=1)
    ok = nb >= 0
    nbc = np.where(ok, nb, 0)
    d2 = (xs[nbc] - xs[:, None]).astype(np.float64) ** 2 + (ys[nbc] - ys[:, None]).astype(np.float64) ** 2
    adj = ok & (nbc != np.arange(n)[:, None]) & (d2 < min_dist_px * min_dist_px)
    stronger = adj & (order[nbc] < order[:, None])
    remaining = np.ones(n, bool)
    taken = np.zeros(n, bool)
    for _ in range(GREEDY_MAX_ROUNDS):
        new = remaining & ~np.any(stronger & remaining[nbc], axis=1)
        taken |= new
        remaining &= ~new & ~np.any(adj & new[nbc], axis=1)
        if not remaining.any():
            break
    return taken


def _greedy_top(hm: np.ndarray, peak: np.ndarray, min_dist_px: float, k: int) -> np.ndarray:
    """The greedy selection's k strongest points as an (H, W) bool mask, exactly, from the strongest
    candidates only: whether a point is taken depends on stronger points alone, so greedy over the
    strongest m candidates takes the same first points as over all of them once it takes k (m doubles
    until it does)."""
    ys, xs = nonzero_2d(peak)
    s = hm[ys, xs]
    m = 2 * k
    while True:
        sel = np.argpartition(-s, m - 1)[:m] if m < len(s) else np.arange(len(s))
        o = np.empty(len(sel), np.int64)
        o[np.argsort(-s[sel], kind="stable")] = np.arange(len(sel))
        taken = greedy_select(xs[sel], ys[sel], o, min_dist_px)
        if m >= len(s) or int(taken.sum()) >= k:
            out = np.zeros_like(peak)
            out[ys[sel][taken], xs[sel][taken]] = True
            return out
        m *= 2


def _quadratic_offsets(hm: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Per-axis parabola vertex through the 3x3 neighbourhood, clipped to +-0.5 px. (N, 2)."""
    h, w = hm.shape
    x0, x1 = np.clip(xs - 1, 0, w - 1), np.clip(xs + 1, 0, w - 1)
    y0, y1 = np.clip(ys - 1, 0, h - 1), np.clip(ys + 1, 0, h - 1)
    c = hm[ys, xs]
    dx = hm[ys, x1] - hm[ys, x0]
    dy = hm[y1, xs] - hm[y0, xs]
    dxx = hm[ys, x1] + hm[ys, x0] - 2 * c
    dyy = hm[y1, xs] + hm[y0, xs] - 2 * c
    with np.errstate(divide="ignore", invalid="ignore"):
        ox = np.where(dxx < 0, -0.5 * dx / dxx, 0.0)
        oy = np.where(dyy < 0, -0.5 * dy / dyy, 0.0)
    return np.clip(np.stack([ox, oy], axis=1), -0.5, 0.5).astype(np.float32)
