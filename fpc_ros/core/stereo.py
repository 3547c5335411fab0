"""Left/right association on the same rectified row, and triangulation.

Three ways to find a left keypoint's match, all followed by the same depth gates:
  * ``match_epipolar``: zero-normalised cross-correlation (ZNCC) of a square patch along the
    row of the right image over the disparity range, sub-pixel by a parabola through the three
    best scores, a uniqueness gap and a left-right consistency check. The network runs on the
    left image only.
  * ``match_keypoints``: candidates are right-image keypoints (from the right heatmap) within a
    row tolerance and the disparity range, scored by ZNCC, one-to-one. Needs the network on both.
  * ``match_descriptors``: SIFT/ORB descriptors on the epipolar band, Lowe ratio, mutual best.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fpc_ros.core.config import StereoConfig


@dataclass(frozen=True)
class StereoMatches:
    """index (M,) int64 into the left keypoints; disparity_px (M,) float64; points_cam (M, 3) float64
    metres in the rectified left camera frame; score (M,) float64 match quality (ZNCC or -distance)."""

    index: np.ndarray
    disparity_px: np.ndarray
    points_cam: np.ndarray
    score: np.ndarray

    def __len__(self) -> int:
        return int(self.index.shape[0])

    @staticmethod
    def empty() -> "StereoMatches":
        return StereoMatches(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)), np.zeros(0))


def triangulate(xy: np.ndarray, disparity_px: np.ndarray, K_rect: np.ndarray, baseline_m: float) -> np.ndarray:
    """Rectified stereo: xy (N, 2) left pixels, disparity (N,) px -> points (N, 3) metres, left camera."""
    fx, fy, cx, cy = K_rect[0, 0], K_rect[1, 1], K_rect[0, 2], K_rect[1, 2]
    z = fx * baseline_m / np.asarray(disparity_px, np.float64)
    x = (xy[:, 0].astype(np.float64) - cx) * z / fx
    y = (xy[:, 1].astype(np.float64) - cy) * z / fy
    return np.stack([x, y, z], axis=1)


def _gates(index, disp, score, xy, K_rect, baseline_m, cfg: StereoConfig) -> StereoMatches:
    if len(index) == 0:
        return StereoMatches.empty()
    pts = triangulate(xy[index], disp, K_rect, baseline_m)
    ok = (disp >= cfg.min_disparity_px) & (pts[:, 2] >= cfg.min_depth_m) & (pts[:, 2] <= cfg.max_depth_m)
    ok &= np.all(np.isfinite(pts), axis=1)
    return StereoMatches(index[ok].astype(np.int64), disp[ok], pts[ok], score[ok])


def refine_disparity(left: np.ndarray, right: np.ndarray, xy: np.ndarray, disparity_px: np.ndarray,
                     cfg: StereoConfig = StereoConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel disparity by Gauss-Newton on the right patch position (1-D Lucas-Kanade on the row).

    left, right (H, W) uint8 rectified; xy (N, 2) left pixels (the patch is centred on the nearest
    pixel, so the result is that pixel's disparity); disparity_px (N,) initial disparities.
    The right patch is sampled with linear interpolation along the row at x - d and matched to the
    left patch after a gain and offset correction (the ZNCC model), so no parabola through scores
    (and its pull towards integer disparities) is involved. Returns (disparity (N,) float64, ok (N,) bool):
    not ok when the patch leaves an image, is flat, or moves more than lk_max_shift_px.
    """
    h, w = left.shape
    r = cfg.patch_radius_px
    d0 = np.asarray(disparity_px, np.float64)
    n = len(d0)
    if n == 0:
        return d0.copy(), np.zeros(0, bool)
    xi = np.rint(xy[:, 0]).astype(np.int64)
    yi = np.rint(xy[:, 1]).astype(np.int64)
    ok = (xi >= r) & (xi < w - r) & (yi >= r) & (yi < h - r) & np.isfinite(d0)
    xi, yi = np.clip(xi, r, w - r - 1), np.clip(yi, r, h - r - 1)
    L = _patches(left, xi, yi, r).reshape(n, -1).astype(np.float64)
    L -= L.mean(axis=1, keepdims=True)
    ln = np.sqrt((L * L).sum(axis=1))
    ok &= ln > 1.0
    zl = L / np.maximum(ln, 1e-6)[:, None]
    o = np.arange(-r, r + 1)
    flat = right.ravel()
    rows = ((yi[:, None] + o) * w)[:, :, None]  # (N, P, 1) offsets of the patch rows in flat
    d = np.where(np.isfinite(d0), d0, 0.0)
    for _ in range(cfg.lk_iterations):
        xs = (xi - d)[:, None, None] + o[None, None, :]  # (N, 1, P) right columns of the patch
        x0 = np.floor(xs).astype(np.int64)
        ok &= (x0.min(axis=(1, 2)) >= 0) & (x0.max(axis=(1, 2)) <= w - 2)
        x0 = np.clip(x0, 0, w - 2)
        a = xs - x0
        at = rows + x0  # (N, P, P) flat indices: one take each, not two broadcast index arrays
        i0, i1 = flat.take(at).astype(np.float64), flat.take(at + 1).astype(np.float64)
        # linear interpolation along the row (rows are integer) and its exact derivative: OpenCV's
        # remap quantises positions to 1/32 px, and a central-difference gradient leaves a
        # measured +-0.02 px bias by fraction; this leaves < 0.01 px (test_disparity_bias.py)
        R = ((1 - a) * i0 + a * i1).reshape(n, -1)
        G = (i1 - i0).reshape(n, -1)
        Rc = R - R.mean(axis=1, keepdims=True)
        rn = np.sqrt((Rc * Rc).sum(axis=1))
        ok &= rn > 1.0
        e = Rc - rn[:, None] * zl  # the right patch minus the left one at the right's mean and contrast
        Gc = G - G.mean(axis=1, keepdims=True)
        den = (Gc * Gc).sum(axis=1)
        # d grows -> the sample moves left: de/dd = -G, so the Gauss-Newton step is +sum(G e) / sum(G^2)
        step = np.where(den > 1e-9, (Gc * e).sum(axis=1) / np.maximum(den, 1e-9), 0.0)
        d = d + np.clip(step, -0.5, 0.5)
        if np.all(np.abs(step[ok]) < 1e-3):
            break
    ok &= np.abs(d - d0) <= cfg.lk_max_shift_px
    return d, ok


def _patches(img: np.ndarray, xi: np.ndarray, yi: np.ndarray, r: int) -> np.ndarray:
    """(N, P, P) float32 patches centred on integer pixels (caller guarantees they fit)."""
    return _windows(img, yi - r, xi - r, 2 * r + 1, 2 * r + 1).astype(np.float32)


def _windows(img: np.ndarray, y0: np.ndarray, x0: np.ndarray, ph: int, pw: int) -> np.ndarray:
    """(N, ph, pw) copies of the windows of img whose top-left pixels are (y0, x0) (N,) (caller
    guarantees they fit): two index arrays into a strided view instead of (N, ph, pw) broadcast
    index arrays, ~10x less work for the same values."""
    return np.lib.stride_tricks.sliding_window_view(img, (ph, pw))[y0, x0]


def _zscore(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Patches (N, P, P) -> (zero-mean unit-norm patches, norm before normalising (N,))."""
    z = p - p.mean(axis=(1, 2), keepdims=True)
    n = np.sqrt((z * z).sum(axis=(1, 2)))
    return z / np.maximum(n, 1e-6)[:, None, None], n


def _scan(src: np.ndarray, dst_pad: np.ndarray, pad: int, xi, yi, d0: int, D: int, sign: int, r: int):
    """ZNCC of src patches at (xi, yi) against dst windows centred at xi + sign * d, d = d0..d0+D-1.

    dst_pad is dst padded by ``pad`` columns each side and r rows. Returns (N, D) float32 scores,
    -2 where the window leaves the real image, and the source patch norms (N,).
    """
    P = 2 * r + 1
    lz, lnorm = _zscore(_patches(src, xi, yi, r))
    # the strip's first column is the window of the largest offset in the direction of the scan
    if sign < 0:
        c0 = xi - (d0 + D - 1) - r
    else:
        c0 = xi + d0 - r
    L = D + P - 1
    strip = _windows(dst_pad, yi, c0 + pad, P, L).astype(np.float32)  # (N, P, D+P-1)
    n = len(xi)
    cross = np.zeros((n, D), np.float32)
    for q in range(P):
        cross += np.einsum("np,npd->nd", lz[:, :, q], strip[:, :, q:q + D])
    # column sums of the window rows and of their squares: integers < 2^24, exact in float32 in any
    # order; the running sums are the sequential float32 cumsum (a leading zero column)
    cs = np.zeros((n, L + 1), np.float32)
    cq = np.zeros((n, L + 1), np.float32)
    np.cumsum(strip.sum(axis=1), axis=1, out=cs[:, 1:])
    np.cumsum(np.einsum("npl,npl->nl", strip, strip), axis=1, out=cq[:, 1:])
    s1 = cs[:, P:] - cs[:, :-P]
    s2 = cq[:, P:] - cq[:, :-P]
    var = np.maximum(s2 - s1 * s1 / (P * P), 0)
    zncc = cross / np.maximum(np.sqrt(var), 1e-3)
    np.copyto(zncc, np.float32(-2), where=var < 1e-2)
    if sign < 0:
        zncc = np.ascontiguousarray(zncc[:, ::-1])  # column j of the strip is disparity d0 + D - 1 - j
    # windows partly outside the real image score nothing: the window centred at xi + sign * (d0 + j)
    # is inside for j in [lo, hi)
    W = dst_pad.shape[1] - 2 * pad
    if sign < 0:
        lo, hi = xi - d0 + r - W + 1, xi - d0 - r + 1
    else:
        lo, hi = r - xi - d0, W - r - xi - d0
    j = np.arange(D)
    np.copyto(zncc, np.float32(-2), where=(j < lo[:, None]) | (j >= hi[:, None]))
    return zncc, lnorm


def match_epipolar(left: np.ndarray, right: np.ndarray, xy: np.ndarray, K_rect: np.ndarray,
                   baseline_m: float, cfg: StereoConfig = StereoConfig()) -> StereoMatches:
    """left, right (H, W) uint8 rectified; xy (N, 2) left keypoints -> StereoMatches (ZNCC row search)."""
    h, w = left.shape
    r = cfg.patch_radius_px
    if len(xy) == 0:
        return StereoMatches.empty()
    xi = np.rint(xy[:, 0]).astype(np.int64)
    yi = np.rint(xy[:, 1]).astype(np.int64)
    inside = (xi >= r) & (xi < w - r) & (yi >= r) & (yi < h - r)
    idx = np.nonzero(inside)[0]
    if len(idx) == 0:
        return StereoMatches.empty()
    xi, yi = xi[idx], yi[idx]
    d0 = max(int(np.floor(cfg.min_disparity_px)) - 1, 0)
    d1 = int(np.ceil(cfg.max_disparity_px)) + 1
    D = d1 - d0 + 1
    pad = d1 + r + 1
    rpad = cv2.copyMakeBorder(right, r, r, pad, pad, cv2.BORDER_CONSTANT, value=0)
    score, lnorm = _scan(left, rpad, pad, xi, yi, d0, D, -1, r)
    best = np.argmax(score, axis=1)
    n = np.arange(len(idx))
    s0 = score[n, best]
    # uniqueness: best must beat everything more than one disparity away by a gap
    masked = score.copy()
    for k in (-1, 0, 1):
        masked[n, np.clip(best + k, 0, D - 1)] = -2
    s_second = masked.max(axis=1)
    ok = (s0 >= cfg.min_zncc) & (s0 - s_second >= cfg.uniqueness) & (lnorm > 1.0)
    ok &= (best > 0) & (best < D - 1)
    # sub-pixel: parabola through the best score and its neighbours
    sm = score[n, np.clip(best - 1, 0, D - 1)]
    sp = score[n, np.clip(best + 1, 0, D - 1)]
    with np.errstate(divide="ignore", invalid="ignore"):
        if cfg.subpixel == "equiangular":
            # two lines of equal and opposite slope through the best score and its neighbours
            den = 2 * (s0 - np.minimum(sm, sp))
            off = np.where(den > 0, (sp - sm) / den, 0.0)
        else:
            den = sm - 2 * s0 + sp
            off = np.where(den < 0, 0.5 * (sm - sp) / den, 0.0)
    ok &= (sm > -2) & (sp > -2)
    # the score index runs with the disparity: the offset is towards the better neighbour
    disp = d0 + best + np.clip(off, -0.5, 0.5)
    # left-right consistency: the right patch must find its way back to the left keypoint
    if np.any(ok):
        sel = np.nonzero(ok)[0]
        xr = xi[sel] - (d0 + best[sel])
        lpad = cv2.copyMakeBorder(left, r, r, pad, pad, cv2.BORDER_CONSTANT, value=0)
        xr_ok = (xr >= r) & (xr < w - r)
        back, _ = _scan(right, lpad, pad, np.clip(xr, r, w - r - 1), yi[sel], d0, D, +1, r)
        bbest = np.argmax(back, axis=1)
        consistent = xr_ok & (np.abs(bbest - best[sel]) <= cfg.lr_check_px)
        ok[sel[~consistent]] = False
    keep = np.nonzero(ok)[0]
    index, disp, s0 = _refined(left, right, xy, idx[keep], disp[keep].astype(np.float64),
                               s0[keep].astype(np.float64), cfg)
    return _gates(index, disp, s0, xy, K_rect, baseline_m, cfg)


def shift_disparities(m: StereoMatches, offset_px: float, xy: np.ndarray, K_rect: np.ndarray, baseline_m: float,
                      cfg: StereoConfig = StereoConfig()) -> StereoMatches:
    """The matches m of left keypoints xy (N, 2) with offset_px added to every disparity (a right camera's
    principal-point offset, core/bundle.py), triangulated and gated again as the matchers gate them."""
    if offset_px == 0.0:
        return m
    return _gates(m.index, m.disparity_px + offset_px, m.score, xy, K_rect, baseline_m, cfg)


def _refined(left, right, xy, index, disp, score, cfg: StereoConfig):
    """With stereo.subpixel = 'lk': (index, disparity, score) of the matches LK refines, others dropped."""
    if cfg.subpixel != "lk" or left is None or right is None or len(index) == 0:
        return index, disp, score
    d, ok = refine_disparity(left, right, xy[index], disp, cfg)
    return index[ok], d[ok], score[ok]


def _row_candidates(lxy: np.ndarray, rxy: np.ndarray, cfg: StereoConfig):
    """Pairs (i, j) of left/right points on the same row (within tolerance) and in the disparity range."""
    dy = np.abs(lxy[:, None, 1] - rxy[None, :, 1])
    dx = lxy[:, None, 0] - rxy[None, :, 0]
    m = (dy <= cfg.row_tolerance_px) & (dx >= cfg.min_disparity_px) & (dx <= cfg.max_disparity_px)
    return m


def match_keypoints(left: np.ndarray, right: np.ndarray, xy: np.ndarray, right_xy: np.ndarray,
                    K_rect: np.ndarray, baseline_m: float, cfg: StereoConfig = StereoConfig()) -> StereoMatches:
    """Left keypoints xy (N, 2) to right keypoints right_xy (M, 2) on the same row, ZNCC-scored, one-to-one."""
    h, w = left.shape
    r = cfg.patch_radius_px
    if len(xy) == 0 or len(right_xy) == 0:
        return StereoMatches.empty()

    def fit(p):
        xi, yi = np.rint(p[:, 0]).astype(np.int64), np.rint(p[:, 1]).astype(np.int64)
        return xi, yi, (xi >= r) & (xi < w - r) & (yi >= r) & (yi < h - r)

    lxi, lyi, lin = fit(xy)
    rxi, ryi, rin = fit(right_xy)
    li, ri = np.nonzero(lin)[0], np.nonzero(rin)[0]
    if len(li) == 0 or len(ri) == 0:
        return StereoMatches.empty()
    lz, ln = _zscore(_patches(left, lxi[li], lyi[li], r))
    rz, rn = _zscore(_patches(right, rxi[ri], ryi[ri], r))
    cand = _row_candidates(xy[li], right_xy[ri], cfg) & (ln[:, None] > 1.0) & (rn[None, :] > 1.0)
    zncc = np.einsum("apq,bpq->ab", lz, rz)
    zncc[~cand] = -2
    best = np.argmax(zncc, axis=1)
    n = np.arange(len(li))
    s0 = zncc[n, best]
    second = zncc.copy()
    second[n, best] = -2
    s2 = second.max(axis=1)
    back = np.argmax(zncc, axis=0)
    ok = (s0 >= cfg.min_zncc) & (s0 - s2 >= cfg.uniqueness) & (back[best] == n)
    keep = np.nonzero(ok)[0]
    disp = (xy[li[keep], 0] - right_xy[ri[best[keep]], 0]).astype(np.float64)
    index, disp, s0 = _refined(left, right, xy, li[keep], disp, s0[keep].astype(np.float64), cfg)
    return _gates(index, disp, s0, xy, K_rect, baseline_m, cfg)


def descriptor_match(d1: np.ndarray, d2: np.ndarray, norm: int, allowed: np.ndarray,
                     ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gated descriptor matching: (N, D), (M, D) descriptors, allowed (N, M) bool pairs.

    Best allowed match per query with Lowe's ratio against the second-best allowed one, kept
    when mutual (the train descriptor's best allowed query is the same). Brute force in
    OpenCV (cv2.BFMatcher with a mask). Returns (i (K,), j (K,), distance (K,)).
    """
    empty = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    if len(d1) == 0 or len(d2) == 0 or not allowed.any():
        return empty
    bf = cv2.BFMatcher(norm)
    mask = np.ascontiguousarray(allowed, np.uint8)
    d1, d2 = np.ascontiguousarray(d1), np.ascontiguousarray(d2)
    best = np.full(len(d1), -1, np.int64)
    dist = np.full(len(d1), np.inf)
    for q, ms in enumerate(bf.knnMatch(d1, d2, k=2, mask=mask)):
        if not ms:
            continue
        if len(ms) == 1 or ms[0].distance < ratio * ms[1].distance:
            best[q], dist[q] = ms[0].trainIdx, ms[0].distance
    back = np.full(len(d2), -1, np.int64)
    for m in bf.match(d2, d1, mask=np.ascontiguousarray(mask.T)):
        back[m.queryIdx] = m.trainIdx
    i = np.nonzero(best >= 0)[0]
    i = i[back[best[i]] == i]
    return i, best[i], dist[i]


def match_descriptors(xy: np.ndarray, desc: np.ndarray, right_xy: np.ndarray, right_desc: np.ndarray,
                      norm: int, K_rect: np.ndarray, baseline_m: float,
                      cfg: StereoConfig = StereoConfig(), left: np.ndarray | None = None,
                      right: np.ndarray | None = None) -> StereoMatches:
    """SIFT/ORB stereo: descriptor matching restricted to the epipolar band, ratio test, mutual best.

    With the rectified images (left, right) and stereo.subpixel = 'lk' the disparities are refined
    by refine_disparity (the keypoints' own positions are detected independently in each image)."""
    if len(xy) == 0 or len(right_xy) == 0:
        return StereoMatches.empty()
    i, j, d = descriptor_match(desc, right_desc, norm, _row_candidates(xy, right_xy, cfg), cfg.descriptor_ratio)
    disp = (xy[i, 0] - right_xy[j, 0]).astype(np.float64)
    i, disp, score = _refined(left, right, xy, i, disp, -d.astype(np.float64), cfg)
    return _gates(i, disp, score, xy, K_rect, baseline_m, cfg)
