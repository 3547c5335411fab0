"""Frame-to-frame association by spatial proximity (the paper's idea) with a motion prior.

Each tracked landmark is projected into the new left image with a predicted pose; it is then
associated with the nearest new keypoint within a radius, one-to-one (mutual nearest
neighbours, repeated on what is left). Optionally the predictions are first refined by
pyramidal Lucas-Kanade seeded at the prediction (``refine_klt``): the association itself stays
keypoint proximity, KLT only moves the centre of the search disc. Descriptor front ends use
``associate_descriptors`` instead (best descriptor within a disc around the prediction).
"""
from __future__ import annotations

import cv2
import numpy as np


def project(points_world: np.ndarray, T_cam_world: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """points (N, 3) world -> (xy (N, 2) float64 pixels, depth (N,) metres) in the camera of T_cam_world."""
    pc = points_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = K[0, 0] * pc[:, 0] / z + K[0, 2]
        y = K[1, 1] * pc[:, 1] / z + K[1, 2]
    return np.stack([x, y], axis=1), z


def _usable_predictions(pred_xy: np.ndarray, kp_xy: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    """Indices (K,) int64 of the finite predictions that ``valid`` (M,) bool allows; none when there are no
    predictions or no keypoints (nothing to associate)."""
    if len(pred_xy) == 0 or len(kp_xy) == 0:
        return np.zeros(0, np.int64)
    ok = np.isfinite(pred_xy).all(axis=1)
    if valid is not None:
        ok &= valid
    return np.nonzero(ok)[0]


def associate_proximity(pred_xy: np.ndarray, kp_xy: np.ndarray, radius_px: float,
                        valid: np.ndarray | None = None, rounds: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one nearest neighbours within a radius.

    pred_xy (M, 2) predicted landmark pixels, kp_xy (N, 2) new keypoints; valid (M,) bool masks
    predictions (behind the camera, outside the image). Mutual nearest pairs are taken, then the
    search repeats on the unmatched ones (``rounds`` times). Returns (landmark idx (K,), keypoint idx (K,)).
    """
    li = _usable_predictions(pred_xy, kp_xy, valid)
    if len(li) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    qi, pj, d = pairs_within(pred_xy[li].astype(np.float64), kp_xy.astype(np.float64), radius_px)
    out_l, out_k = [], []
    used_q, used_p = np.zeros(len(li), bool), np.zeros(len(kp_xy), bool)
    for _ in range(rounds):
        if len(qi) == 0:
            break
        # nearest keypoint of each prediction and nearest prediction of each keypoint, on the pair list
        # (boolean masks over the pair list: the sorted, unique intersection without a sort)
        near_q, near_p = _nearest_pairs(qi, d), _nearest_pairs(pj, d)
        mutual = np.nonzero(near_q & near_p)[0]
        if len(mutual) == 0:
            break
        a, b = qi[mutual], pj[mutual]
        out_l.append(li[a])
        out_k.append(b)
        used_q[a] = True
        used_p[b] = True
        keep = ~(used_q[qi] | used_p[pj])
        qi, pj, d = qi[keep], pj[keep], d[keep]
    if not out_l:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_l).astype(np.int64), np.concatenate(out_k).astype(np.int64)


#: pairs_within builds a table over its grid's cells up to this many cells per point, else binary search
DENSE_GRID_CELLS_PER_POINT = 32


def _nearest_pairs(owner: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(K,) bool over a pair list: the pair of each ``owner`` value with the smallest d (K,) (ties: the
    first in the list)."""
    o = np.lexsort((d, owner))
    so = owner[o]
    first = np.ones(len(o), bool)
    np.not_equal(so[1:], so[:-1], out=first[1:])
    out = np.zeros(len(o), bool)
    out[o[first]] = True
    return out


def pairs_within(q: np.ndarray, p: np.ndarray, radius_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pairs (query i, point j, distance) with |q_i - p_j| <= radius_px; q (M, 2), p (N, 2).

    A uniform grid of radius-sized cells: only the 3x3 cells around a query are searched, so the
    cost is O((M + N) * points per cell) instead of the O(M N) of a full distance matrix. The points
    are sorted by cell, so a query's 3x3 cells are three runs of them (a prefix-count table, or binary
    search on a fine grid). Pairs come by query, then cell (row-major 3x3), then point index.
    """
    empty = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    M = len(q)
    if M == 0 or len(p) == 0:
        return empty
    r = float(radius_px)
    lo = p.min(axis=0) - r
    gx = np.floor((p[:, 0] - lo[0]) / r).astype(np.int64)
    gy = np.floor((p[:, 1] - lo[1]) / r).astype(np.int64)
    nx, ny = int(gx.max()) + 2, int(gy.max()) + 2
    key = gy * nx + gx
    order = np.argsort(key, kind="stable")
    ks = key[order]
    fq = np.isfinite(q).all(axis=1)
    qq = np.where(fq[:, None], q, lo - 10 * r)
    qx = np.floor((qq[:, 0] - lo[0]) / r).astype(np.int64)
    qy = np.floor((qq[:, 1] - lo[1]) / r).astype(np.int64)
    # each query's 3x3 cells are three runs of consecutive keys (one per cell row), so three runs of
    # the sorted points; cells off the grid are left out (the grid's first and last columns are empty)
    x_lo, x_hi = np.maximum(qx - 1, 0), np.minimum(qx + 1, nx - 1)
    rows = qy[:, None] + np.arange(-1, 2)  # (M, 3)
    ok = (rows >= 0) & (rows < ny) & (fq & (x_lo <= x_hi))[:, None]
    k_lo, k_hi = (rows * nx + x_lo[:, None])[ok], (rows * nx + x_hi[:, None])[ok]
    if nx * ny <= DENSE_GRID_CELLS_PER_POINT * len(p):
        cum = np.zeros(nx * ny + 1, np.int64)  # points in the cells before each key
        np.cumsum(np.bincount(ks, minlength=nx * ny), out=cum[1:])
        first, last = cum[k_lo], cum[k_hi + 1]
    else:  # a fine grid: binary search instead of a table over every cell
        first, last = np.searchsorted(ks, k_lo, side="left"), np.searchsorted(ks, k_hi, side="right")
    count = last - first
    total = int(count.sum())
    if total == 0:
        return empty
    qi = np.repeat(np.nonzero(ok)[0], count)  # the query of each candidate (ok is row-major: by query)
    starts = np.cumsum(count) - count
    cand = order[np.arange(total) - np.repeat(starts - first, count)]
    dx, dy = qq[qi, 0] - p[cand, 0], qq[qi, 1] - p[cand, 1]
    d2 = dx * dx + dy * dy
    hit = d2 <= r * r
    return qi[hit].astype(np.int64), cand[hit], np.sqrt(d2[hit])


def nearest_within(q: np.ndarray, p: np.ndarray, radius_px: float) -> tuple[np.ndarray, np.ndarray]:
    """For each query q (M, 2) the nearest point of p (N, 2) within radius_px: (index (M,) or -1, distance (M,))."""
    idx = np.full(len(q), -1, np.int64)
    dist = np.full(len(q), np.inf)
    qi, pj, d = pairs_within(q, p, radius_px)
    if len(qi):
        o = np.lexsort((d, qi))
        first = o[np.r_[True, qi[o][1:] != qi[o][:-1]]]
        idx[qi[first]], dist[qi[first]] = pj[first], d[first]
    return idx, dist


def refine_klt(prev_img: np.ndarray, cur_img: np.ndarray, prev_xy: np.ndarray, pred_xy: np.ndarray,
               window_px: int, levels: int, max_shift_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Move predictions pred_xy (M, 2) onto where pyramidal LK finds prev_xy's patches in cur_img.

    LK starts at the prediction (OPTFLOW_USE_INITIAL_FLOW). Returns (xy (M, 2), ok (M,) bool);
    a prediction LK loses or moves by more than max_shift_px keeps its original value with ok False.
    """
    M = len(pred_xy)
    out = pred_xy.astype(np.float64).copy()
    good = np.isfinite(pred_xy).all(axis=1) & np.isfinite(prev_xy).all(axis=1)
    if M == 0 or not good.any():
        return out, np.zeros(M, bool)
    idx = np.nonzero(good)[0]
    p0 = prev_xy[idx].astype(np.float32).reshape(-1, 1, 2)
    p1 = pred_xy[idx].astype(np.float32).reshape(-1, 1, 2).copy()
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
    p1, st, _err = cv2.calcOpticalFlowPyrLK(prev_img, cur_img, p0, p1, winSize=(window_px, window_px),
                                            maxLevel=levels, criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    p1 = p1.reshape(-1, 2).astype(np.float64)
    ok = st.reshape(-1).astype(bool) & np.isfinite(p1).all(axis=1)
    ok &= np.linalg.norm(p1 - pred_xy[idx], axis=1) <= max_shift_px
    res = np.zeros(M, bool)
    out[idx[ok]] = p1[ok]
    res[idx[ok]] = True
    return out, res


def pair_distances(d1: np.ndarray, d2: np.ndarray, i: np.ndarray, j: np.ndarray, norm: int) -> np.ndarray:
    """Descriptor distances of the pairs (i[k], j[k]): L2 for float descriptors, Hamming for binary."""
    if len(i) == 0:
        return np.zeros(0)
    if norm == cv2.NORM_HAMMING:
        x = np.bitwise_xor(d1[i], d2[j])
        return _POPCOUNT[x].sum(axis=1).astype(np.float64)
    diff = d1[i].astype(np.float32, copy=False) - d2[j].astype(np.float32, copy=False)
    return np.sqrt((diff * diff).sum(axis=1)).astype(np.float64)


_POPCOUNT = np.array([bin(v).count("1") for v in range(256)], np.uint8)


def associate_descriptors(pred_xy: np.ndarray, lm_desc: np.ndarray, kp_xy: np.ndarray, kp_desc: np.ndarray,
                          norm: int, radius_px: float, ratio: float,
                          valid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Descriptor association gated by a disc around the prediction; Lowe ratio; mutual best.

    Distances are computed only for the (landmark, keypoint) pairs inside the disc.
    Returns (landmark idx (K,), keypoint idx (K,)).
    """
    li = _usable_predictions(pred_xy, kp_xy, valid)
    qi, pj, _d = pairs_within(pred_xy[li].astype(np.float64), kp_xy.astype(np.float64), radius_px)
    if len(qi) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    qi = li[qi]
    dist = pair_distances(lm_desc, kp_desc, qi, pj, norm)
    # best and second best per landmark (ratio test), best landmark per keypoint (mutual)
    o = np.lexsort((dist, qi))
    qs, ds, ps = qi[o], dist[o], pj[o]
    first = np.r_[True, qs[1:] != qs[:-1]]
    fi = np.nonzero(first)[0]
    second = np.full(len(fi), np.inf)
    has2 = np.r_[fi[1:], len(qs)] - fi > 1
    second[has2] = ds[fi[has2] + 1]
    good = ds[fi] < ratio * second
    o2 = np.lexsort((dist, pj))
    first_p = o2[np.r_[True, pj[o2][1:] != pj[o2][:-1]]]
    kbest = np.full(len(kp_xy), -1, np.int64)
    kbest[pj[first_p]] = qi[first_p]
    L, K = qs[fi], ps[fi]
    mutual = kbest[K] == L
    sel = good & mutual
    return L[sel].astype(np.int64), K[sel].astype(np.int64)


def patch_ncc(img0: np.ndarray, xy0: np.ndarray, img1: np.ndarray, xy1: np.ndarray, half_px: int) -> np.ndarray:
    """Normalised cross-correlation (K,) of the (2 half_px + 1)^2 patches of img0 at xy0 (K, 2) and img1 at
    xy1 (K, 2) (pixels rounded to the nearest; images (H, W) uint8). NaN where a patch leaves its image,
    a point is not finite, or a patch is flat."""
    out = np.full(len(xy0), np.nan)
    ok = np.isfinite(xy0).all(axis=1) & np.isfinite(xy1).all(axis=1)
    p0, p1 = np.zeros((len(xy0), 2), np.int64), np.zeros((len(xy1), 2), np.int64)
    p0[ok], p1[ok] = np.rint(xy0[ok]).astype(np.int64), np.rint(xy1[ok]).astype(np.int64)
    for p, img in ((p0, img0), (p1, img1)):
        h, w = img.shape
        ok &= (p[:, 0] >= half_px) & (p[:, 0] < w - half_px) & (p[:, 1] >= half_px) & (p[:, 1] < h - half_px)
    idx = np.nonzero(ok)[0]
    if len(idx) == 0:
        return out
    o = np.arange(-half_px, half_px + 1)
    a = img0[p0[idx, 1, None, None] + o[None, :, None], p0[idx, 0, None, None] + o[None, None, :]].astype(np.float64)
    b = img1[p1[idx, 1, None, None] + o[None, :, None], p1[idx, 0, None, None] + o[None, None, :]].astype(np.float64)
    a = a.reshape(len(idx), -1)
    b = b.reshape(len(idx), -1)
    a -= a.mean(axis=1, keepdims=True)
    b -= b.mean(axis=1, keepdims=True)
    den = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        out[idx] = np.where(den > 1e-9, (a * b).sum(axis=1) / den, np.nan)
    return out
