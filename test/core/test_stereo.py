"""Stereo association on rectified rows: exact disparities on a generated pair, gates, empty input."""
import numpy as np
import pytest

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.config import StereoConfig
from fpc_ros.core.frontends import HeatmapFrontend
from fpc_ros.core.geometry import make_T
from fpc_ros.core.heatmap import ClassicalHeatmap
from fpc_ros.core.stereo import match_descriptors, match_epipolar, match_keypoints, triangulate
from fpc_ros.core.frontends import DescriptorFrontend

import vo_scene as scene

W, H, FX, B = 480, 300, 340.0, 0.12


@pytest.fixture(scope="module")
def pair():
    cal = StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B)
    tex = scene.textures(1)
    T = scene.trajectory(1)[0]
    left, depth = scene.render(T, cal.K_rect, (W, H), tex, want_depth=True)
    right = scene.render(T @ make_T(np.eye(3), [B, 0, 0]), cal.K_rect, (W, H), tex)
    return cal, left, right, depth


def _true_disparity(xy, depth):
    z = depth[np.rint(xy[:, 1]).astype(int), np.rint(xy[:, 0]).astype(int)]
    return FX * B / z


def test_triangulate_inverts_projection():
    K = np.array([[FX, 0, W / 2], [0, FX, H / 2], [0, 0, 1.0]])
    rng = np.random.default_rng(0)
    P = rng.uniform([-3, -2, 2], [3, 2, 30], (50, 3))
    xy = (P[:, :2] / P[:, 2:]) * FX + [W / 2, H / 2]
    d = FX * B / P[:, 2]
    assert np.allclose(triangulate(xy, d, K, B), P)


@pytest.mark.parametrize("mode", ["epipolar", "keypoints"])
def test_disparities_match_the_rendered_depth(pair, mode):
    cal, left, right, depth = pair
    fe = HeatmapFrontend(ClassicalHeatmap("shi"))
    fl = fe(left)
    if mode == "epipolar":
        m = match_epipolar(left, right, fl.xy, cal.K_rect, B)
    else:
        m = match_keypoints(left, right, fl.xy, fe(right).xy, cal.K_rect, B)
    assert len(m) > 0.4 * len(fl), (len(m), len(fl))
    err = np.abs(m.disparity_px - _true_disparity(fl.xy[m.index], depth))
    assert np.median(err) < (0.15 if mode == "epipolar" else 0.4), np.median(err)
    assert np.mean(err > 1.5) < 0.03
    assert len(np.unique(m.index)) == len(m)
    assert np.all(m.points_cam[:, 2] > 0)


def test_descriptor_stereo(pair):
    cal, left, right, depth = pair
    fe = DescriptorFrontend("sift")
    a, b = fe(left), fe(right)
    m = match_descriptors(a.xy, a.desc, b.xy, b.desc, fe.norm, cal.K_rect, B)
    assert len(m) > 100
    err = np.abs(m.disparity_px - _true_disparity(a.xy[m.index], depth))
    assert np.median(err) < 0.5


def test_depth_gates(pair):
    cal, left, right, _depth = pair
    fl = HeatmapFrontend(ClassicalHeatmap("shi"))(left)
    all_m = match_epipolar(left, right, fl.xy, cal.K_rect, B)
    near = match_epipolar(left, right, fl.xy, cal.K_rect, B, StereoConfig(max_depth_m=5.0))
    assert 0 < len(near) < len(all_m) and np.all(near.points_cam[:, 2] <= 5.0)


def test_textureless_and_empty_give_no_matches(pair):
    cal, left, _right, _depth = pair
    flat = np.full_like(left, 90)
    xy = np.array([[100.0, 100.0], [200.0, 150.0]], np.float32)
    assert len(match_epipolar(flat, flat, xy, cal.K_rect, B)) == 0
    assert len(match_epipolar(left, left, np.zeros((0, 2), np.float32), cal.K_rect, B)) == 0
    # keypoints at the border cannot hold a patch
    assert len(match_epipolar(left, left, np.array([[0.0, 0.0]], np.float32), cal.K_rect, B)) == 0


def _lr_scene(r=3, noise=10.0, seed=3):
    """Right image: one textured patch P at x = 100. Left image: P at x = 130 (disparity 30) and a
    noisy copy P' at x = 115 (disparity 15). P' finds P uniquely in the right image, but P's
    best match back in the left image is the exact copy at 130, not P'."""
    rng = np.random.default_rng(seed)
    P = rng.uniform(0, 255, (2 * r + 1, 2 * r + 1))
    Pn = np.clip(P + rng.normal(0, noise, P.shape), 0, 255)
    left = np.full((60, 240), 100, np.uint8)
    right = left.copy()
    y = 30
    right[y - r:y + r + 1, 100 - r:100 + r + 1] = P.astype(np.uint8)
    left[y - r:y + r + 1, 130 - r:130 + r + 1] = P.astype(np.uint8)
    left[y - r:y + r + 1, 115 - r:115 + r + 1] = Pn.astype(np.uint8)
    return left, right, np.array([[115.0, y], [130.0, y]])


def test_left_right_consistency_rejects_a_match_that_does_not_come_back():
    left, right, xy = _lr_scene()
    K = np.array([[FX, 0, 120], [0, FX, 30], [0, 0, 1.0]])
    m = match_epipolar(left, right, xy, K, B)
    assert m.index.tolist() == [1] and m.disparity_px[0] == pytest.approx(30.0, abs=0.05)
    # the scene does exercise the check: without it (any back-match accepted) P' is matched at 15 px
    loose = match_epipolar(left, right, xy, K, B, StereoConfig(lr_check_px=1000.0))
    assert loose.index.tolist() == [0, 1]
    assert loose.disparity_px[0] == pytest.approx(15.0, abs=0.3)


def test_triangulate_with_fx_not_fy():
    fx, fy, cx, cy = 340.0, 410.0, 231.0, 147.0
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    rng = np.random.default_rng(1)
    P = rng.uniform([-3, -2, 2], [3, 2, 30], (50, 3))
    xy = np.stack([fx * P[:, 0] / P[:, 2] + cx, fy * P[:, 1] / P[:, 2] + cy], axis=1)
    np.testing.assert_allclose(triangulate(xy, fx * B / P[:, 2], K, B), P, rtol=1e-12)


def test_disparities_with_fx_not_fy():
    """A rectified pair rendered with fy = 1.25 fx: disparities (and so depth) still follow fx."""
    fx, fy = FX, 1.25 * FX
    cal = StereoCalibration.rectified(W, H, fx, fy, W / 2, H / 2, B)
    assert cal.K_rect[0, 0] == fx and cal.K_rect[1, 1] == fy
    tex = scene.textures(1)
    T = scene.trajectory(1)[0]
    left, depth = scene.render(T, cal.K_rect, (W, H), tex, want_depth=True)
    right = scene.render(T @ make_T(np.eye(3), [B, 0, 0]), cal.K_rect, (W, H), tex)
    fl = HeatmapFrontend(ClassicalHeatmap("shi"))(left)
    m = match_epipolar(left, right, fl.xy, cal.K_rect, B)
    assert len(m) > 0.4 * len(fl)
    z = depth[np.rint(fl.xy[m.index, 1]).astype(int), np.rint(fl.xy[m.index, 0]).astype(int)]
    assert np.median(np.abs(m.disparity_px - fx * B / z)) < 0.15
    # 3D points: z = fx B / d, and they project back onto their keypoints through (fx, fy)
    P = m.points_cam
    np.testing.assert_allclose(P[:, 2], fx * B / m.disparity_px, rtol=1e-12)
    back = np.stack([fx * P[:, 0] / P[:, 2] + W / 2, fy * P[:, 1] / P[:, 2] + H / 2], axis=1)
    np.testing.assert_allclose(back, fl.xy[m.index], atol=1e-3)


# --- the strided-window gathers against the broadcast fancy indexing they replace, bit for bit ---

def _scan_fancy(src, dst_pad, pad, xi, yi, d0, D, sign, r):
    """stereo._scan before the strided-window gather (broadcast (N, P, D+P-1) index arrays, np.pad)."""
    P = 2 * r + 1
    o = np.arange(-r, r + 1)
    p = src[(yi[:, None] + o)[:, :, None], (xi[:, None] + o)[:, None, :]].astype(np.float32)
    z = p - p.mean(axis=(1, 2), keepdims=True)
    lnorm = np.sqrt((z * z).sum(axis=(1, 2)))
    lz = z / np.maximum(lnorm, 1e-6)[:, None, None]
    c0 = xi - (d0 + D - 1) - r if sign < 0 else xi + d0 - r
    cols = (c0 + pad)[:, None] + np.arange(D + P - 1)
    rows = (yi + r)[:, None] + np.arange(-r, r + 1)
    strip = dst_pad[rows[:, :, None], cols[:, None, :]].astype(np.float32)
    cross = np.zeros((len(xi), D), np.float32)
    for q in range(P):
        cross += np.einsum("np,npd->nd", lz[:, :, q], strip[:, :, q:q + D])
    cs = np.cumsum(np.pad(strip.sum(axis=1), ((0, 0), (1, 0))), axis=1)
    cq = np.cumsum(np.pad((strip * strip).sum(axis=1), ((0, 0), (1, 0))), axis=1)
    s1 = cs[:, P:] - cs[:, :-P]
    s2 = cq[:, P:] - cq[:, :-P]
    var = np.maximum(s2 - s1 * s1 / (P * P), 0)
    zncc = cross / np.maximum(np.sqrt(var), 1e-3)
    zncc[var < 1e-2] = -2
    if sign < 0:
        zncc = zncc[:, ::-1]
    centre = xi[:, None] + sign * (d0 + np.arange(D))[None, :]
    W_ = dst_pad.shape[1] - 2 * pad
    zncc[(centre - r < 0) | (centre + r >= W_)] = -2
    return np.ascontiguousarray(zncc), lnorm


def _assert_same_matches(a, b):
    for f in ("index", "disparity_px", "points_cam", "score"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("subpixel", ["parabola", "equiangular", "lk"])
@pytest.mark.parametrize("radius", [2, 3])
@pytest.mark.parametrize("bright", [False, True])
def test_epipolar_search_equals_the_fancy_index_gather(pair, monkeypatch, subpixel, radius, bright):
    """The same matches, disparities and scores bit for bit, with ~10x less gathering: a textured
    pair, keypoints everywhere (some too near a border for a patch), saturated and flat patches; the
    bright pair's running sums of squares pass 2^24, where float32 rounds (the order of the sums counts)."""
    import fpc_ros.core.stereo as st
    cal, left, right, _ = pair
    left, right = left.copy(), right.copy()
    if bright:
        left, right = 255 - (255 - left) // 3, 255 - (255 - right) // 3
    left[:20, :40] = 255  # flat: no variance
    right[:20, :] = 255
    rng = np.random.default_rng(5)
    xy = np.concatenate([rng.uniform(0, W, (500, 2)) * [1, H / W],
                         [[1.0, 1.0], [W - 1.0, H - 1.0], [10.0, 10.0], [30.0, 12.0]]]).astype(np.float32)
    cfg = StereoConfig(patch_radius_px=radius, subpixel=subpixel, max_disparity_px=150.0 if bright else 60.0,
                       min_zncc=0.5)
    got = st.match_epipolar(left, right, xy, cal.K_rect, B, cfg)
    monkeypatch.setattr(st, "_scan", _scan_fancy)
    ref = st.match_epipolar(left, right, xy, cal.K_rect, B, cfg)
    assert len(ref) > 100
    _assert_same_matches(got, ref)


@pytest.mark.parametrize("sign", [-1, 1])
@pytest.mark.parametrize("r,d0,D", [(3, 0, 100), (2, 4, 37), (3, 0, 182)])
def test_scan_scores_equal_the_fancy_index_gather(pair, sign, r, d0, D):
    """Every score of both scan directions, bit for bit, windows off either border of the image and flat
    windows included."""
    import cv2
    import fpc_ros.core.stereo as st
    _, left, right, _ = pair
    right = right.copy()
    right[:25] = 200  # flat windows: no variance, no score
    pad = d0 + D + r + 1
    dst_pad = cv2.copyMakeBorder(right, r, r, pad, pad, cv2.BORDER_CONSTANT, value=0)
    rng = np.random.default_rng(7)
    xi = np.concatenate([rng.integers(r, W - r, 300), [r, r + 1, W - r - 1, W - r - 2]])
    yi = np.concatenate([rng.integers(r, H - r, 300), [r, H - r - 1, r, H - r - 1]])
    got = st._scan(left, dst_pad, pad, xi, yi, d0, D, sign, r)
    ref = _scan_fancy(left, dst_pad, pad, xi, yi, d0, D, sign, r)
    assert (ref[0] == -2).any() and (ref[0] > 0.5).any()
    for g, e in zip(got, ref):
        assert g.dtype == e.dtype and g.flags.c_contiguous
        np.testing.assert_array_equal(g, e)


def _refine_fancy(left, right, xy, disparity_px, cfg):
    """stereo.refine_disparity before the flat-index gather (broadcast (N, P, P) row/column index arrays)."""
    h, w = left.shape
    r = cfg.patch_radius_px
    d0 = np.asarray(disparity_px, np.float64)
    n = len(d0)
    xi = np.rint(xy[:, 0]).astype(np.int64)
    yi = np.rint(xy[:, 1]).astype(np.int64)
    ok = (xi >= r) & (xi < w - r) & (yi >= r) & (yi < h - r) & np.isfinite(d0)
    xi, yi = np.clip(xi, r, w - r - 1), np.clip(yi, r, h - r - 1)
    o = np.arange(-r, r + 1)
    L = left[(yi[:, None] + o)[:, :, None], (xi[:, None] + o)[:, None, :]].astype(np.float32)
    L = L.reshape(n, -1).astype(np.float64)
    L -= L.mean(axis=1, keepdims=True)
    ln = np.sqrt((L * L).sum(axis=1))
    ok &= ln > 1.0
    zl = L / np.maximum(ln, 1e-6)[:, None]
    rows = (yi[:, None] + o)[:, :, None]
    d = np.where(np.isfinite(d0), d0, 0.0)
    for _ in range(cfg.lk_iterations):
        xs = (xi - d)[:, None, None] + o[None, None, :]
        x0 = np.floor(xs).astype(np.int64)
        ok &= (x0.min(axis=(1, 2)) >= 0) & (x0.max(axis=(1, 2)) <= w - 2)
        x0 = np.clip(x0, 0, w - 2)
        a = xs - x0
        i0, i1 = right[rows, x0].astype(np.float64), right[rows, x0 + 1].astype(np.float64)
        R = ((1 - a) * i0 + a * i1).reshape(n, -1)
        G = (i1 - i0).reshape(n, -1)
        Rc = R - R.mean(axis=1, keepdims=True)
        rn = np.sqrt((Rc * Rc).sum(axis=1))
        ok &= rn > 1.0
        e = Rc - rn[:, None] * zl
        Gc = G - G.mean(axis=1, keepdims=True)
        den = (Gc * Gc).sum(axis=1)
        step = np.where(den > 1e-9, (Gc * e).sum(axis=1) / np.maximum(den, 1e-9), 0.0)
        d = d + np.clip(step, -0.5, 0.5)
        if np.all(np.abs(step[ok]) < 1e-3):
            break
    ok &= np.abs(d - d0) <= cfg.lk_max_shift_px
    return d, ok


def test_disparity_refinement_equals_the_fancy_index_gather(pair):
    from fpc_ros.core.stereo import refine_disparity
    cal, left, right, depth = pair
    rng = np.random.default_rng(6)
    xy = np.concatenate([rng.uniform([0, 0], [W, H], (400, 2)), [[2.0, 2.0], [W - 2.0, 150.0]],
                         [[W - 4.0, 100.0 + k] for k in range(8)]])
    d = _true_disparity(np.clip(xy, 0, [W - 1, H - 1]), depth) + rng.uniform(-1.5, 1.5, len(xy))
    d[:3] = [np.nan, 400.0, -3.0]  # not finite, off the image to the left, off to the right
    d[-8:] = np.linspace(0.1, 0.9, 8)  # right patches whose last sample starts at column w - 2
    cfg = StereoConfig(patch_radius_px=3)
    got, ref = refine_disparity(left, right, xy, d, cfg), _refine_fancy(left, right, xy, d, cfg)
    assert ref[1].sum() > 200 and not ref[1][:3].any()
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
    d0, ok0 = refine_disparity(left, right, np.zeros((0, 2)), np.zeros(0), cfg)
    assert (d0.dtype, ok0.dtype, len(d0), len(ok0)) == (np.float64, np.bool_, 0, 0)
