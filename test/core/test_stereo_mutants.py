"""stereo.py against brute-force references written here (issue 18, mutation benchmark).

The ZNCC row search, its uniqueness gap, sub-pixel fits and left-right check, the keypoint mode and
the gated descriptor matching are recomputed with plain loops over small generated images and
compared match by match; the depth gates and the LK refinement's border and flatness rules on
exact boundary cases. Small inputs: this file is in the mutation benchmark's list for stereo.py.
"""
import cv2
import numpy as np
import pytest

from fpc_ros.core.config import StereoConfig
from fpc_ros.core.stereo import (StereoMatches, _gates, descriptor_match, match_descriptors, match_epipolar,
                                 match_keypoints, refine_disparity, triangulate)

FX, B = 100.0, 0.5
K = np.array([[FX, 0, 60.0], [0, 130.0, 20.0], [0, 0, 1]])
H, W = 40, 120


def _texture(x, y, seed=0, n=40):
    rng = np.random.default_rng(seed)
    out = np.zeros(np.broadcast(x, y).shape)
    for _ in range(n):
        f, a, ph = rng.uniform(0.03, 0.3), rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)
        out += np.cos(2 * np.pi * f * (np.cos(a) * x + np.sin(a) * y) + ph)
    return out


def _pair(disparity, seed=0, flat_cols=None):
    """Rectified uint8 pair of a fronto-parallel plane: right(x) = left(x + disparity)."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    tl, tr = _texture(x, y, seed), _texture(x + disparity, y, seed)
    lo, hi = tl.min(), tl.max()
    s = lambda t: np.clip(np.rint(30 + 190 * (t - lo) / (hi - lo)), 0, 255).astype(np.uint8)
    left, right = s(tl), s(tr)
    if flat_cols is not None:
        left[:, flat_cols[0]:flat_cols[1]] = 90
    return left, right


def _zncc(a, b):
    a, b = a.astype(np.float64).ravel(), b.astype(np.float64).ravel()
    a, b = a - a.mean(), b - b.mean()
    na, nb = np.sqrt(a @ a), np.sqrt(b @ b)
    if nb * nb < 1e-2:
        return -2.0
    return float(a @ b / max(na, 1e-6) / max(nb, 1e-3))


def _scores(src, dst, x, y, ds, sign, r):
    """ZNCC of src's patch at (x, y) with dst's patch at x + sign * d for each d (-2 off the image)."""
    p = src[y - r:y + r + 1, x - r:x + r + 1]
    out = []
    for d in ds:
        c = x + sign * d
        out.append(-2.0 if c - r < 0 or c + r >= dst.shape[1] else _zncc(p, dst[y - r:y + r + 1, c - r:c + r + 1]))
    return np.array(out)


def _reference_epipolar(left, right, xy, cfg):
    """match_epipolar written as loops: {keypoint index: (disparity, score)} before the depth gates."""
    r = cfg.patch_radius_px
    d0 = max(int(np.floor(cfg.min_disparity_px)) - 1, 0)
    ds = np.arange(d0, int(np.ceil(cfg.max_disparity_px)) + 2)
    out = {}
    for i, (fx, fy) in enumerate(xy):
        x, y = int(np.rint(fx)), int(np.rint(fy))
        if not (r <= x < W - r and r <= y < H - r):
            continue
        p = left[y - r:y + r + 1, x - r:x + r + 1].astype(np.float64)
        if np.sqrt(((p - p.mean()) ** 2).sum()) <= 1.0:
            continue
        s = _scores(left, right, x, y, ds, -1, r)
        b = int(np.argmax(s))
        if b == 0 or b == len(ds) - 1:
            continue
        far = np.delete(s, [b - 1, b, b + 1])
        if s[b] < cfg.min_zncc or s[b] - far.max() < cfg.uniqueness or s[b - 1] <= -2 or s[b + 1] <= -2:
            continue
        sm, s0, sp = s[b - 1], s[b], s[b + 1]
        if cfg.subpixel == "equiangular":
            den = 2 * (s0 - min(sm, sp))
            off = (sp - sm) / den if den > 0 else 0.0
        else:
            den = sm - 2 * s0 + sp
            off = 0.5 * (sm - sp) / den if den < 0 else 0.0
        xr = x - ds[b]
        if not (r <= xr < W - r):
            continue
        back = _scores(right, left, xr, y, ds, +1, r)
        if abs(int(np.argmax(back)) - b) > cfg.lr_check_px:
            continue
        out[i] = (ds[b] + np.clip(off, -0.5, 0.5), s0)
    return out


def _keypoints(seed=1, n=70):
    rng = np.random.default_rng(seed)
    xy = np.stack([rng.uniform(-2, W + 1, n), rng.uniform(-2, H + 1, n)], axis=1)
    # exact border cases: first and last columns / rows a patch fits in, and one past them
    edge = [[3, 20], [2, 20], [W - 4, 20], [W - 3, 20], [60, 3], [60, 2], [60, H - 4], [60, H - 3],
            [40.4, 19.6], [40.6, 19.4]]
    return np.vstack([xy, edge])


@pytest.mark.parametrize("sub,disp,cfg_kw", [
    ("parabola", 5.4, {}), ("equiangular", 5.4, {}), ("parabola", 9.7, {"min_disparity_px": 3.0}),
    ("equiangular", 3.2, {"uniqueness": 0.0, "min_zncc": 0.3, "patch_radius_px": 2}),
    ("parabola", 6.5, {"lr_check_px": 2.0, "min_zncc": 0.9, "min_disparity_px": 2.0}),
])
def test_epipolar_matches_the_brute_force_reference(sub, disp, cfg_kw):
    left, right = _pair(disp, flat_cols=(75, 90))
    # some right patches flat too: no score there
    right[:, 20:28] = 140
    xy = _keypoints()
    cfg = StereoConfig(subpixel=sub, max_disparity_px=14.0, **cfg_kw)
    ref = _reference_epipolar(left, right, xy, cfg)
    m = match_epipolar(left, right, xy, K, B, StereoConfig(**{**cfg.__dict__, "min_depth_m": 0.01}))
    assert len(ref) > 15 and len(ref) < len(xy) - 10  # the reference rejects some and keeps some
    assert m.index.tolist() == sorted(ref)
    np.testing.assert_allclose(m.disparity_px, [ref[i][0] for i in m.index], atol=2e-4)
    np.testing.assert_allclose(m.score, [ref[i][1] for i in m.index], atol=1e-4)
    assert m.index.dtype == np.int64 and m.disparity_px.dtype == np.float64 and m.score.dtype == np.float64
    np.testing.assert_allclose(m.points_cam, triangulate(xy[m.index], m.disparity_px, K, B), rtol=1e-12)


def test_epipolar_lk_refines_to_the_true_shift():
    left, right = _pair(6.3)
    xy = np.array([[x, y] for x in range(30, 100, 9) for y in range(8, 33, 8)], np.float64)
    m = match_epipolar(left, right, xy, K, B, StereoConfig(max_disparity_px=14.0))
    assert len(m) > 0.8 * len(xy)
    assert np.abs(m.disparity_px - 6.3).max() < 0.05
    par = match_epipolar(left, right, xy, K, B, StereoConfig(max_disparity_px=14.0, subpixel="parabola"))
    # a different estimate from the parabola: LK ran on these matches
    assert np.abs(m.disparity_px.mean() - 6.3) < np.abs(par.disparity_px.mean() - 6.3)


def test_epipolar_scan_respects_the_disparity_range():
    left, right = _pair(9.6)
    xy = np.array([[x, 20.0] for x in range(30, 100, 7)])
    ok = match_epipolar(left, right, xy, K, B, StereoConfig(subpixel="parabola", max_disparity_px=12.0))
    assert len(ok) > 5 and np.all(np.abs(ok.disparity_px - 9.6) < 0.3)
    # the true disparity beyond the range: the best is at the range's edge, and refused
    assert len(match_epipolar(left, right, xy, K, B, StereoConfig(subpixel="parabola", max_disparity_px=7.0))) == 0
    assert len(match_epipolar(left, right, xy, K, B, StereoConfig(subpixel="parabola", min_disparity_px=11.0,
                                                                  max_disparity_px=20.0))) == 0


def _reference_keypoints(left, right, xy, rxy, cfg):
    r = cfg.patch_radius_px

    def patch(img, p):
        x, y = int(np.rint(p[0])), int(np.rint(p[1]))
        if not (r <= x < W - r and r <= y < H - r):
            return None
        q = img[y - r:y + r + 1, x - r:x + r + 1].astype(np.float64)
        return None if np.sqrt(((q - q.mean()) ** 2).sum()) <= 1.0 else q

    S = np.full((len(xy), len(rxy)), -2.0)
    for i, p in enumerate(xy):
        for j, q in enumerate(rxy):
            a, b = patch(left, p), patch(right, q)
            dx, dy = p[0] - q[0], abs(p[1] - q[1])
            if a is not None and b is not None and dy <= cfg.row_tolerance_px and \
                    cfg.min_disparity_px <= dx <= cfg.max_disparity_px:
                S[i, j] = _zncc(a, b)
    out = {}
    for i in range(len(xy)):
        if patch(left, xy[i]) is None:
            continue
        j = int(np.argmax(S[i]))
        s2 = np.max(np.delete(S[i], j)) if len(rxy) > 1 else -2.0
        if S[i, j] >= cfg.min_zncc and S[i, j] - s2 >= cfg.uniqueness and int(np.argmax(S[:, j])) == i:
            out[i] = (xy[i, 0] - rxy[j, 0], S[i, j])
    return out


@pytest.mark.parametrize("cfg_kw", [{}, {"row_tolerance_px": 0.4, "min_zncc": 0.5}, {"uniqueness": 0.3}])
def test_keypoint_mode_matches_the_brute_force_reference(cfg_kw):
    left, right = _pair(7.0, flat_cols=(80, 92))
    rng = np.random.default_rng(4)
    xy = np.vstack([np.stack([rng.uniform(-1, W, 40), rng.uniform(-1, H, 40)], axis=1), [[W - 3, 20], [3, 20]]])
    # right keypoints: the true ones (some jittered in row), some random ones, some dropped
    rxy = xy - [7.0, 0.0]
    rxy[::4, 1] += 0.9
    rxy = np.vstack([rxy[::3] * 0 + rxy[::3], rxy[1::3], rng.uniform([0, 0], [W, H], (15, 2))])
    cfg = StereoConfig(subpixel="parabola", max_disparity_px=20.0, min_depth_m=0.01, **cfg_kw)
    ref = _reference_keypoints(left, right, xy, rxy, cfg)
    m = match_keypoints(left, right, xy, rxy, K, B, cfg)
    assert len(ref) > 5
    assert m.index.tolist() == sorted(ref)
    np.testing.assert_allclose(m.disparity_px, [ref[i][0] for i in m.index], rtol=1e-12)
    np.testing.assert_allclose(m.score, [ref[i][1] for i in m.index], atol=1e-4)
    # with 'lk' the same matches (those LK keeps) get the refined disparity: 7 px exactly here
    lk = match_keypoints(left, right, xy, rxy, K, B, StereoConfig(max_disparity_px=20.0, min_depth_m=0.01, **cfg_kw))
    assert set(lk.index.tolist()) <= set(ref) and len(lk) > 0
    # (left patches touching the flattened columns 80-91 have no exact partner in the right image)
    true = np.array([abs(ref[i][0] - 7.0) < 1e-9 and not 76 <= np.rint(xy[i, 0]) <= 95 for i in lk.index])
    assert true.sum() > 5
    np.testing.assert_allclose(lk.disparity_px[true], 7.0, atol=0.05)


def test_keypoint_mode_empty_inputs():
    left, right = _pair(7.0)
    one = np.array([[50.0, 20.0]])
    none = np.zeros((0, 2))
    for a, b in ((none, one), (one, none), (np.array([[1.0, 1.0]]), one), (one, np.array([[1.0, 1.0]]))):
        m = match_keypoints(left, right, a, b, K, B)
        assert len(m) == 0 and m.points_cam.shape == (0, 3)


def test_empty_matches_have_the_documented_shapes():
    e = StereoMatches.empty()
    assert len(e) == 0
    assert e.index.shape == (0,) and e.index.dtype == np.int64
    assert e.disparity_px.shape == (0,) and e.disparity_px.dtype == np.float64
    assert e.points_cam.shape == (0, 3) and e.points_cam.dtype == np.float64
    assert e.score.shape == (0,) and e.score.dtype == np.float64


def test_gates_keep_their_exact_boundaries():
    """z = fx b / d = 50 / d: disparities 1 (z 50), 2 (z 25), 0.5 (z 100), 0 (z inf)."""
    cfg = StereoConfig(min_disparity_px=1.0, min_depth_m=25.0, max_depth_m=50.0)
    xy = np.array([[60.0, 20.0], [70.0, 25.0], [80.0, 10.0], [90.0, 30.0], [10.0, 5.0]])
    index = np.array([4, 0, 1, 2, 3], np.int32)
    disp = np.array([1.0, 2.0, 0.5, 0.0, 1.5])
    score = np.array([0.9, 0.8, 0.7, 0.6, 0.5])
    with np.errstate(divide="ignore"):
        m = _gates(index, disp, score, xy, K, B, cfg)
    assert m.index.tolist() == [4, 0, 3] and m.index.dtype == np.int64
    np.testing.assert_array_equal(m.disparity_px, [1.0, 2.0, 1.5])
    np.testing.assert_array_equal(m.score, [0.9, 0.8, 0.5])
    np.testing.assert_allclose(m.points_cam[:, 2], [50.0, 25.0, 50 / 1.5], rtol=1e-15)
    # below the smallest disparity: refused even when the depth is inside the band
    m = _gates(np.array([0]), np.array([0.9]), np.array([1.0]), xy, K, 0.5 / 0.9 * 1.0,
               StereoConfig(min_disparity_px=1.0, min_depth_m=0.3, max_depth_m=200.0))
    assert len(m) == 0
    assert len(_gates(np.zeros(0, np.int64), np.zeros(0), np.zeros(0), xy, K, B, cfg)) == 0


def test_triangulate_hand_computed():
    # x = (u - cx) z / fx, y = (v - cy) z / fy, z = fx b / d
    p = triangulate(np.array([[70.0, 33.0]]), np.array([2.0]), K, B)
    np.testing.assert_allclose(p, [[(70 - 60) * 25 / 100, (33 - 20) * 25 / 130, 25.0]], rtol=1e-15)


def test_refine_disparity_border_and_flat_rules():
    """A patch needs rint(x) in [r, w - r) and rint(y) in [r, h - r); a flat left or right patch is refused."""
    left, right = _pair(-2.25)  # negative disparity: the right patch lies to the right, so x = r is possible
    r = 3
    xy = np.array([[r, 20], [r - 1, 20], [r - 0.6, 20], [W - r - 1 - 3, 20], [60, r], [60, r - 1], [60, H - r - 1],
                   [60, H - r], [60, H - r - 0.4]], np.float64)
    d, ok = refine_disparity(left, right, xy, np.full(len(xy), -2.0), StereoConfig(lk_max_shift_px=0.5))
    assert ok.tolist() == [True, False, False, True, True, False, True, False, False]
    np.testing.assert_allclose(d[ok], -2.25, atol=0.03)
    # the right patch leaves the image (its last column would be w - 1 + 1)
    xy = np.array([[W - r - 1, 20.0], [W - r - 4, 20.0]])
    _, ok = refine_disparity(left, right, xy, np.full(2, -2.0), StereoConfig())
    assert ok.tolist() == [False, True]
    # flat patches: left flat, or the right one flat where the left is textured
    lf, rf = left.copy(), right.copy()
    lf[:, 40:50] = 77
    rf[:, 90:100] = 77
    xy = np.array([[45.0, 20.0], [92.0, 20.0], [65.0, 20.0]])
    _, ok = refine_disparity(lf, rf, xy, np.full(3, -2.0), StereoConfig())
    assert ok.tolist() == [False, False, True]
    # a non-finite initial disparity is not ok (and gives a finite answer for the others)
    d, ok = refine_disparity(left, right, xy[2:], np.array([np.nan]), StereoConfig())
    assert not ok[0]


def test_refine_disparity_steps_and_shift_limit():
    left, right = _pair(4.4)
    xy = np.array([[x, y] for x in range(30, 100, 10) for y in (10, 20, 30)], np.float64)
    d1, ok1 = refine_disparity(left, right, xy, np.full(len(xy), 4.0), StereoConfig(lk_iterations=1))
    d6, ok6 = refine_disparity(left, right, xy, np.full(len(xy), 4.0), StereoConfig())
    assert ok6.all() and np.abs(d6 - 4.4).max() < 0.05
    # one Gauss-Newton step moves towards the truth from 0.4 px off, not all the way
    assert np.all(np.abs(d1 - 4.4) < 0.3) and np.abs(d1 - 4.4).min() > np.abs(d6 - 4.4).max()
    # steps are clipped to 0.5 px: from 2.4 px off, one step moves exactly 0.5
    d, _ = refine_disparity(left, right, xy, np.full(len(xy), 2.0), StereoConfig(lk_iterations=1, lk_max_shift_px=5))
    assert np.abs(d - 2.0).max() == 0.5 and np.sum(np.abs(d - 2.0) == 0.5) > len(xy) // 2
    # a move of exactly lk_max_shift_px is allowed: the clip makes it exactly 0.5
    d, ok = refine_disparity(left, right, xy, np.full(len(xy), 2.0), StereoConfig(lk_iterations=1,
                                                                                 lk_max_shift_px=0.5))
    assert np.all(ok[np.abs(d - 2.0) == 0.5]) and ok.sum() > len(xy) // 2


def _brute_descriptor_match(d1, d2, allowed, ratio):
    D = np.sqrt(((d1[:, None, :].astype(np.float64) - d2[None, :, :]) ** 2).sum(axis=2))
    D[~allowed] = np.inf
    out = []
    for i in range(len(d1)):
        o = np.argsort(D[i])
        if not np.isfinite(D[i, o[0]]):
            continue
        j = o[0]
        if len(o) > 1 and np.isfinite(D[i, o[1]]) and not D[i, j] < ratio * D[i, o[1]]:
            continue
        if np.argmin(D[:, j]) == i:
            out.append((i, j, D[i, j]))
    return out


@pytest.mark.parametrize("ratio", [0.8, 0.95])
def test_descriptor_match_is_the_gated_ratio_mutual_best(ratio):
    rng = np.random.default_rng(7)
    d2 = rng.normal(0, 1, (30, 16)).astype(np.float32)
    perm = rng.permutation(30)[:25]
    d1 = np.vstack([d2[perm] + rng.normal(0, 0.35, (25, 16)), rng.normal(0, 1, (10, 16))]).astype(np.float32)
    allowed = rng.random((35, 30)) < 0.5
    allowed[np.arange(25), perm] = True
    allowed[30] = False            # a query with no allowed pair
    allowed[31] = False
    allowed[31, 3] = True          # ... and one with a single one (no ratio test)
    i, j, dist = descriptor_match(d1, d2, cv2.NORM_L2, allowed, ratio)
    ref = _brute_descriptor_match(d1, d2, allowed, ratio)
    assert len(ref) > 10
    assert i.tolist() == [a for a, _, _ in ref] and j.tolist() == [b for _, b, _ in ref]
    np.testing.assert_allclose(dist, [c for _, _, c in ref], rtol=1e-5)
    assert i.dtype == np.int64 and j.dtype == np.int64
    e = descriptor_match(d1, d2, cv2.NORM_L2, np.zeros_like(allowed), ratio)
    assert all(len(x) == 0 for x in e) and e[0].dtype == np.int64 and e[1].dtype == np.int64
    assert all(len(x) == 0 for x in descriptor_match(d1[:0], d2, cv2.NORM_L2, allowed[:0], ratio))
    assert all(len(x) == 0 for x in descriptor_match(d1, d2[:0], cv2.NORM_L2, allowed[:, :0], ratio))


def test_match_descriptors_on_rows_with_and_without_lk():
    left, right = _pair(5.0)
    rng = np.random.default_rng(9)
    xy = np.stack([rng.uniform(20, 100, 20), rng.uniform(8, 32, 20)], axis=1)
    rxy = xy - [5.0, 0.0]
    rxy[5] = [10.0, 35.0]  # its true partner is off the row: no match for keypoint 5
    desc = rng.normal(0, 1, (20, 8)).astype(np.float32)
    rdesc = desc + rng.normal(0, 0.05, desc.shape).astype(np.float32)
    cfg = StereoConfig(subpixel="parabola", min_depth_m=0.01, max_disparity_px=30.0)
    m = match_descriptors(xy, desc, rxy, rdesc, cv2.NORM_L2, K, B, cfg)
    assert m.index.tolist() == [i for i in range(20) if i != 5]
    np.testing.assert_allclose(m.disparity_px, 5.0, rtol=1e-12)
    np.testing.assert_allclose(m.score, -np.linalg.norm(desc - rdesc, axis=1)[m.index], rtol=1e-5)
    # with images and 'lk' the disparities are refined (still 5 here: the shift is exact)
    rxy2 = rxy.copy()
    rxy2[:, 0] += 0.3  # the right keypoints detected 0.3 px off: LK moves them back
    lk = match_descriptors(xy, desc, rxy2, rdesc, cv2.NORM_L2, K, B, StereoConfig(min_depth_m=0.01,
                           max_disparity_px=30.0), left=left, right=right)
    assert len(lk) >= 12
    np.testing.assert_allclose(lk.disparity_px, 5.0, atol=0.05)
    assert len(match_descriptors(xy[:0], desc[:0], rxy, rdesc, cv2.NORM_L2, K, B, cfg)) == 0
    assert len(match_descriptors(xy, desc, rxy[:0], rdesc[:0], cv2.NORM_L2, K, B, cfg)) == 0


def _exact_descriptor_case():
    """Queries and trains built so that each rule of descriptor_match decides one query:
    0..5 true partners; 6 its nearest train (8) not allowed: it takes the allowed train 9, the next
    nearest; 7 no allowed train at all; 8 one allowed train (no ratio test: kept); 9 the best for
    train 5 overall but not allowed there (5 keeps its partner); 10 ambiguous between trains 6 and 7
    and the best allowed query of train 6 (refused by the ratio test, and not revived by a default)."""
    rng = np.random.default_rng(11)
    d2 = rng.normal(0, 1, (10, 12)).astype(np.float32)
    d2[7] = d2[6] + 0.01
    d2[9] = d2[8] + 0.5
    d1 = np.zeros((11, 12), np.float32)
    d1[:6] = d2[:6] + rng.normal(0, 0.1, (6, 12))
    d1[6] = d2[8] + 0.05
    d1[7] = rng.normal(0, 1, 12)
    d1[8] = d2[8] - 0.3
    d1[9] = d2[5] + 0.001
    d1[10] = d2[6] + 0.005
    allowed = np.ones((11, 10), bool)
    allowed[6, 8] = False
    allowed[7] = False
    allowed[8] = False
    allowed[8, 8] = True
    allowed[9, 5] = False
    allowed[:, 6] = False
    allowed[10, 6] = allowed[10, 7] = True
    return d1, d2, allowed


def test_descriptor_match_rules_one_query_each():
    d1, d2, allowed = _exact_descriptor_case()
    i, j, dist = descriptor_match(d1, d2, cv2.NORM_L2, allowed, 0.8)
    ref = _brute_descriptor_match(d1, d2, allowed, 0.8)
    assert list(zip(i.tolist(), j.tolist())) == [(a, b) for a, b, _ in ref]
    assert i.tolist() == [0, 1, 2, 3, 4, 5, 6, 8]
    assert j.tolist() == [0, 1, 2, 3, 4, 5, 9, 8]
    # one query, or one train: still matched
    i, j, _ = descriptor_match(d1[:1], d2, cv2.NORM_L2, allowed[:1], 0.8)
    assert i.tolist() == [0] and j.tolist() == [0]
    i, j, _ = descriptor_match(d1, d2[:1], cv2.NORM_L2, allowed[:, :1], 0.8)
    assert i.tolist() == [0] and j.tolist() == [0]


def test_descriptor_ratio_is_strict():
    """Distances exactly 3 and 4 (float32-exact): ratio 0.75 refuses (3 < 3 is false), 0.76 accepts."""
    d2 = np.zeros((2, 4), np.float32)
    d2[0, 0], d2[1, 1] = 3.0, 4.0
    d1 = np.zeros((1, 4), np.float32)
    allowed = np.ones((1, 2), bool)
    assert len(descriptor_match(d1, d2, cv2.NORM_L2, allowed, 0.75)[0]) == 0
    i, j, dist = descriptor_match(d1, d2, cv2.NORM_L2, allowed, 0.76)
    assert i.tolist() == [0] and j.tolist() == [0] and dist.tolist() == [3.0]


def test_descriptor_match_with_hamming():
    rng = np.random.default_rng(12)
    d2 = rng.integers(0, 256, (20, 32), dtype=np.uint8)
    d1 = d2[::-1].copy()
    flip = rng.integers(0, 32, (20, 3))
    for k in range(20):
        d1[k, flip[k]] ^= 0x11  # a few bits off each
    allowed = np.ones((20, 20), bool)
    i, j, dist = descriptor_match(d1, d2, cv2.NORM_HAMMING, allowed, 0.8)
    assert i.tolist() == list(range(20)) and j.tolist() == list(range(19, -1, -1))
    ham = [int(np.unpackbits(np.bitwise_xor(d1[a], d2[b])).sum()) for a, b in zip(i, j)]
    assert dist.tolist() == ham
    # match_descriptors passes its norm through
    xy = np.stack([np.arange(20) * 5.0 + 20, np.full(20, 20.0)], axis=1)
    m = match_descriptors(xy, d1, xy[::-1] - [3.0, 0.0], d2, cv2.NORM_HAMMING, K, B,
                          StereoConfig(subpixel="parabola", min_depth_m=0.01, max_disparity_px=200.0))
    assert m.index.tolist() == list(range(20)) and np.allclose(m.disparity_px, 3.0)
    np.testing.assert_array_equal(m.score, -np.array(ham, float))


def _bump_pair(pairs, bump=2):
    """Flat 90-gray images with one pixel raised by ``bump`` at each left / right position: patch norms
    sqrt(bump^2 48 / 49), just above 1 for bump 2; identical patches (ZNCC 1) at the given pairs."""
    left = np.full((H, W), 90, np.uint8)
    right = left.copy()
    for (xl, yl), (xr, yr) in pairs:
        left[yl, xl] += bump
        right[yr, xr] += bump
    return left, right


def test_keypoint_mode_exact_boundaries():
    r = 3
    # (left, right) pairs: right at x = r; both at y = r; disparity exactly min (1) and max (20);
    # rows exactly row_tolerance apart (the right keypoint's position is off, the patch is not)
    pairs = [((r + 7, 20), (r, 22)), ((40, r), (33, r)), ((60, 12), (59, 12)), ((90, 30), (70, 30))]
    left, right = _bump_pair(pairs)
    xy = np.array([p[0] for p in pairs], float)
    rxy = np.array([p[1] for p in pairs], float)
    rxy[0, 1] = 21.5  # 1.5 rows from its left keypoint, exactly the tolerance (its patch: rint(21.5) = 22)
    cfg = StereoConfig(subpixel="parabola", min_disparity_px=1.0, max_disparity_px=20.0, min_depth_m=0.01,
                       row_tolerance_px=1.5, uniqueness=0.0)
    m = match_keypoints(left, right, xy, rxy, K, B, cfg)
    assert m.index.tolist() == [0, 1, 2, 3]
    np.testing.assert_array_equal(m.disparity_px, [7.0, 7.0, 1.0, 20.0])
    m = match_keypoints(left, right, xy, rxy, K, B, StereoConfig(**{**cfg.__dict__, "row_tolerance_px": 1.4}))
    assert m.index.tolist() == [1, 2, 3]
    # a single left and right keypoint
    m = match_keypoints(left, right, xy[2:3], rxy[2:3], K, B, cfg)
    assert m.index.tolist() == [0] and m.disparity_px.tolist() == [1.0]
    # min_zncc exactly the score is enough
    s = float(m.score[0])
    assert len(match_keypoints(left, right, xy[2:3], rxy[2:3], K, B, StereoConfig(**{**cfg.__dict__,
                                                                                    "min_zncc": s}))) == 1


def test_descriptor_mode_single_keypoints_and_boundaries():
    desc = np.eye(4, dtype=np.float32)
    xy = np.array([[50.0, 20.0], [70.0, 10.0], [90.0, 30.0], [30.0, 25.0]])
    rxy = xy - [[1.0, 0.0], [20.0, 0.0], [5.0, 1.5], [5.0, 1.6]]  # min and max disparity; row 1.5 in, 1.6 out
    cfg = StereoConfig(subpixel="parabola", min_disparity_px=1.0, max_disparity_px=20.0, min_depth_m=0.01,
                       row_tolerance_px=1.5)
    m = match_descriptors(xy, desc, rxy, desc, cv2.NORM_L2, K, B, cfg)
    assert m.index.tolist() == [0, 1, 2] and m.disparity_px.tolist() == [1.0, 20.0, 5.0]
    m = match_descriptors(xy[:1], desc[:1], rxy[:1], desc[:1], cv2.NORM_L2, K, B, cfg)
    assert m.index.tolist() == [0]


def test_epipolar_uniqueness_refuses_a_periodic_texture_and_one_keypoint_is_enough():
    """A texture repeating every 6 px along the row: the best match has an equal twin 6 px away, so
    the uniqueness gap (0.02) refuses every keypoint; with no gap required they match."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    t = lambda xx: 120 + 60 * np.sin(2 * np.pi * xx / 6.0) + 40 * np.sin(2 * np.pi * y / 7.3)
    left, right = (np.clip(np.rint(t(x)), 0, 255).astype(np.uint8), np.clip(np.rint(t(x + 4.0)), 0, 255).astype(np.uint8))
    xy = np.array([[xx, 20.0] for xx in range(30, 100, 5)])
    cfg = StereoConfig(subpixel="parabola", max_disparity_px=14.0, min_depth_m=0.01)
    assert len(match_epipolar(left, right, xy, K, B, cfg)) == 0
    loose = match_epipolar(left, right, xy, K, B, StereoConfig(**{**cfg.__dict__, "uniqueness": 0.0}))
    assert len(loose) > 5
    # a single keypoint
    lt, rt = _pair(5.4)
    one = match_epipolar(lt, rt, np.array([[60.0, 20.0]]), K, B, StereoConfig(max_disparity_px=14.0))
    assert one.index.tolist() == [0] and abs(one.disparity_px[0] - 5.4) < 0.05
