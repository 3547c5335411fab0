"""keypoints.py against a per-pixel reference written here (issue 18, mutation benchmark).

detect_keypoints is recomputed with plain loops on small random heatmaps (no ties): threshold from
the sampled quantile of the usable area, (2r+1)^2 maximum or greedy selection, border margin, top-k,
order, per-axis parabola vertex and the clip into the margin. Small inputs: this file is in the
mutation benchmark's list for keypoints.py.
"""
import cv2
import numpy as np
import pytest

from fpc_ros.core.config import KeypointConfig
from fpc_ros.core.keypoints import Keypoints, _quadratic_offsets, detect_keypoints, greedy_select
from fpc_ros.errors import InputError


def _heatmap(h=36, w=44, seed=0, blur=1.0):
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), blur)


def _offset(f_m, f_0, f_p):
    """Vertex of the parabola through (-1, f_m), (0, f_0), (1, f_p), if it is a maximum, clipped to 0.5."""
    curv = f_m + f_p - 2 * f_0
    return float(np.clip(-0.5 * (f_p - f_m) / curv, -0.5, 0.5)) if curv < 0 else 0.0


def _reference(hm, cfg, k):
    h, w = hm.shape
    b, r = cfg.border_px, cfg.nms_radius_px
    inner = hm[b:h - b, b:w - b]
    thr = max(float(np.quantile(inner[::2, ::2].ravel(), cfg.quantile)) if cfg.quantile > 0 else -np.inf,
              cfg.min_score)
    win = 1 if cfg.selection == "greedy" else r
    cand = []
    for y in range(b, h - b):
        for x in range(b, w - b):
            v = hm[y, x]
            nb = hm[max(y - win, 0):y + win + 1, max(x - win, 0):x + win + 1]
            if v > thr and (r == 0 or v >= nb.max()):
                cand.append((-float(v), x, y))
    cand.sort(key=lambda c: (c[0], c[2], c[1]))  # strongest first, ties in raster order
    if cfg.selection == "greedy" and r > 0:
        kept = []
        for c in cand:
            if all((c[1] - q[1]) ** 2 + (c[2] - q[2]) ** 2 >= r * r for q in kept):
                kept.append(c)
        cand = kept
    cand = cand[:k]
    xy, s = [], []
    for v, x, y in cand:
        p = [float(x), float(y)]
        if cfg.subpixel:
            ox = _offset(hm[y, max(x - 1, 0)], hm[y, x], hm[y, min(x + 1, w - 1)])
            oy = _offset(hm[max(y - 1, 0), x], hm[y, x], hm[min(y + 1, h - 1), x])
            p = [min(max(x + ox, b), w - 1 - b), min(max(y + oy, b), h - 1 - b)]
        xy.append(p)
        s.append(-v)
    return np.array(xy, np.float64).reshape(-1, 2), np.array(s)


CASES = [
    ({}, None), ({"quantile": 0.0, "min_score": 0.0}, None), ({"nms_radius_px": 0, "quantile": 0.95}, None),
    ({"nms_radius_px": 1, "border_px": 0, "quantile": 0.5}, None), ({"nms_radius_px": 2, "top_k": 7}, None),
    ({"subpixel": False, "border_px": 3}, 5), ({"selection": "greedy", "nms_radius_px": 3, "quantile": 0.3}, None),
    ({"selection": "greedy", "nms_radius_px": 2, "top_k": 9, "border_px": 1}, None),
    ({"min_score": 0.52, "quantile": 0.2, "border_px": 2}, None),
]


@pytest.mark.parametrize("kw,top_k", CASES)
def test_detect_matches_the_per_pixel_reference(kw, top_k):
    hm = _heatmap(seed=len(str(kw)))
    cfg = KeypointConfig(**kw)
    kp = detect_keypoints(hm, cfg, top_k=top_k)
    xy, s = _reference(hm, cfg, cfg.top_k if top_k is None else top_k)
    assert len(xy) > 2
    assert kp.xy.dtype == np.float32 and kp.score.dtype == np.float32 and kp.xy.shape == (len(kp), 2)
    np.testing.assert_array_equal(kp.score, s.astype(np.float32))
    np.testing.assert_allclose(kp.xy, xy, atol=2e-6)


def test_a_peak_on_the_margin_edge_is_kept_and_clipped_into_the_margin():
    hm = np.zeros((20, 20), np.float32)
    hm[4, 4] = 1.0       # on the edge of a 4 px margin; its vertex leans outwards
    hm[4, 3] = hm[3, 4] = 0.9
    hm[3, 15] = 1.0      # inside the margin: never
    hm[15, 15] = 0.8     # a plain peak: no offset
    kp = detect_keypoints(hm, KeypointConfig(quantile=0.0, min_score=0.0, border_px=4, nms_radius_px=1))
    np.testing.assert_array_equal(kp.xy, [[4.0, 4.0], [15.0, 15.0]])
    np.testing.assert_array_equal(kp.score, np.float32([1.0, 0.8]))


def test_parabola_vertex_offsets_hand_computed():
    hm = np.zeros((9, 9), np.float32)
    hm[4, 3:6] = [0.5, 1.0, 0.75]   # x: curvature -0.75, slope 0.25 -> +1/6
    hm[3, 4], hm[5, 4] = 0.9, 0.2   # y: curvature -0.9, slope -0.7 -> -0.3889
    hm[1, 0:2] = [1.0, 0.5]         # x = 0, the image border: the left neighbour clips to the point itself
    hm[2, 0] = 0.2
    off = _quadratic_offsets(hm, np.array([4, 0]), np.array([4, 1]))
    assert off.dtype == np.float32
    np.testing.assert_allclose(off[0], [0.25 / 0.75 / 2, -0.7 / 0.9 / 2], rtol=1e-6)
    # x: f(-1) = f(0) = 1, f(1) = 0.5 -> -0.5; y: f(-1) = 0, f(0) = 1, f(1) = 0.2 -> 0.2 / 1.8 / 2
    np.testing.assert_allclose(off[1], [-0.5, 0.2 / 1.8 / 2], rtol=1e-6)
    # a convex or flat axis gets no offset; large offsets are clipped to 0.5
    hm2 = np.zeros((5, 5), np.float32)
    hm2[2, 1:4] = [1.0, 0.5, 1.0]
    hm2[1, 2], hm2[3, 2] = 0.5, 0.5
    np.testing.assert_array_equal(_quadratic_offsets(hm2, np.array([2]), np.array([2])), [[0.0, 0.0]])
    hm3 = np.zeros((5, 5), np.float32)
    hm3[2, 1:4] = [0.0, 1.0, 0.99]
    hm3[1, 2], hm3[3, 2] = 0.99, 0.0
    np.testing.assert_allclose(_quadratic_offsets(hm3, np.array([2]), np.array([2])), [[0.5 * 0.99 / 1.01, -0.5 * 0.99 / 1.01]], rtol=1e-6)
    hm3[2, 3], hm3[1, 2] = 1.0, 1.0  # vertex at 0.5: the clip holds
    hm3[2, 1], hm3[3, 2] = 0.1, 0.1
    np.testing.assert_allclose(_quadratic_offsets(hm3, np.array([2]), np.array([2])), [[0.5, -0.5]], rtol=1e-6)


def test_non_finite_values_count_as_zero():
    hm = _heatmap(seed=3)
    bad = hm.copy()
    bad[10, 10], bad[20, 30], bad[5, 5] = np.nan, np.inf, -np.inf
    ref = hm.copy()
    ref[10, 10] = ref[20, 30] = ref[5, 5] = 0.0
    cfg = KeypointConfig(quantile=0.5, border_px=2)
    a, b = detect_keypoints(bad, cfg), detect_keypoints(ref, cfg)
    np.testing.assert_array_equal(a.xy, b.xy)
    np.testing.assert_array_equal(a.score, b.score)
    assert len(a) > 3


def test_heatmap_too_small_for_the_margin_and_bad_shapes():
    cfg = KeypointConfig(border_px=5, quantile=0.0, min_score=0.0)
    hm = np.zeros((11, 30), np.float32)
    hm[5, 15] = 1.0
    assert len(detect_keypoints(hm, cfg)) == 1  # h = 11 > 2 * 5: one usable row
    assert len(detect_keypoints(hm[:10], cfg)) == 0
    assert len(detect_keypoints(hm.T[:, :10], cfg)) == 0
    for bad in (np.zeros((0, 5), np.float32), np.zeros(5, np.float32)):
        with pytest.raises(InputError, match=r"heatmap must be a non-empty \(H, W\) array, got shape \("):
            detect_keypoints(bad)
    # a float64 heatmap is read as float32
    kp = detect_keypoints(_heatmap(seed=4).astype(np.float64), KeypointConfig(quantile=0.5))
    assert kp.xy.dtype == np.float32 and kp.score.dtype == np.float32 and len(kp) > 0


def test_empty_keypoints_have_the_documented_shapes():
    e = Keypoints.empty()
    assert len(e) == 0 and e.xy.shape == (0, 2) and e.xy.dtype == np.float32
    assert e.score.shape == (0,) and e.score.dtype == np.float32
    e = detect_keypoints(np.zeros((30, 30), np.float32))
    assert e.xy.shape == (0, 2) and e.xy.dtype == np.float32 and e.score.dtype == np.float32


def test_greedy_select_edge_cases():
    assert greedy_select(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), 3.0).shape == (0,)
    # radius below one cell: points 1 px apart are both taken at radius 1 (not closer than 1)
    xs, ys = np.array([5, 6, 5, 40]), np.array([5, 5, 6, 40])
    np.testing.assert_array_equal(greedy_select(xs, ys, np.array([0, 1, 2, 3]), 1.0), [True, True, True, True])
    np.testing.assert_array_equal(greedy_select(xs, ys, np.array([0, 1, 2, 3]), 1.5), [True, False, False, True])
    np.testing.assert_array_equal(greedy_select(xs, ys, np.array([3, 1, 2, 0]), 1.5), [False, True, False, True])
    # a long chain, each point stronger than the next and 2 px apart, radius 3: every other point
    xs = np.arange(0, 80, 2)
    got = greedy_select(xs, np.zeros_like(xs), np.arange(len(xs)), 3.0)
    np.testing.assert_array_equal(got, np.arange(len(xs)) % 2 == 0)


def test_greedy_top_doubles_until_it_has_k():
    """Every strong peak has three weaker 3x3 maxima within the radius: the strongest 2 k candidates
    hold only k / 2 points greedy takes, so the candidate set must grow (and stay exact)."""
    hm = np.zeros((40, 80), np.float32)
    v = 1.0
    for y in (6, 18, 30):
        for x in range(4, 70, 6):
            hm[y, x] = v
            hm[y + 1, x + 2], hm[y - 1, x + 2], hm[y + 2, x - 1] = v - 1e-4, v - 2e-4, v - 3e-4
            v -= 1e-3
    cfg = KeypointConfig(quantile=0.0, min_score=0.0, nms_radius_px=3, border_px=2, subpixel=False,
                         selection="greedy", top_k=30)
    kp = detect_keypoints(hm, cfg)
    xy, s = _reference(hm, cfg, 30)
    assert len(kp) == 30 and np.all(kp.score > 0.9)
    np.testing.assert_array_equal(kp.xy, xy)
    np.testing.assert_array_equal(kp.score, s.astype(np.float32))


def test_ties_keep_raster_order_and_plateaus_count_once_in_greedy():
    """Pairs of equal peaks 2 px apart, each pair its own random value (so a sort must move them):
    the stable order keeps the first in raster order before the second; greedy (radius 3) takes the
    first of each pair, the window maximum (radius 1) both."""
    hm = np.zeros((60, 90), np.float32)
    rng = np.random.default_rng(13)
    pairs = []
    for y in range(5, 55, 6):
        for x in range(5, 80, 6):
            v = np.float32(rng.uniform(0.2, 1.0))
            hm[y, x] = hm[y, x + 2] = v
            pairs.append((-float(v), y, x))
    pairs.sort()
    cfg = dict(quantile=0.0, min_score=0.0, border_px=2, subpixel=False, top_k=10000)
    g = detect_keypoints(hm, KeypointConfig(nms_radius_px=3, selection="greedy", **cfg))
    assert g.xy.astype(int).tolist() == [[x, y] for _, y, x in pairs]
    n = detect_keypoints(hm, KeypointConfig(nms_radius_px=1, **cfg))
    assert n.xy.astype(int).tolist() == [p for _, y, x in pairs for p in ([x, y], [x + 2, y])]
    # max-filter NMS with radius 3: equal values in one window are all maxima (no greedy step)
    assert len(detect_keypoints(hm, KeypointConfig(nms_radius_px=3, **cfg))) == 2 * len(pairs)


def test_thresholds_are_strict_and_quantile_zero_means_no_quantile():
    hm = np.full((30, 30), 0.5, np.float32)
    hm[10, 10], hm[20, 20] = 0.75, 0.25
    # a plateau above min_score: every usable pixel is a maximum of its window and above 0 ...
    kp = detect_keypoints(hm, KeypointConfig(quantile=0.0, min_score=0.0, border_px=2, nms_radius_px=1,
                                             subpixel=False, top_k=10000))
    assert len(kp) == 26 * 26 - 8 - 1  # ... except the 8 neighbours of the 0.75 peak, and the 0.25 pit
    # quantile 0 is no quantile: the plateau at the heatmap's minimum is still above min_score 0
    hm2 = np.full((30, 30), 0.5, np.float32)
    hm2[10, 10] = 0.75
    assert len(detect_keypoints(hm2, KeypointConfig(quantile=0.0, min_score=0.0, border_px=2, nms_radius_px=1,
                                                    subpixel=False, top_k=10000))) == 26 * 26 - 8
    # min_score exactly a value: strictly above it only (with and without the window maximum)
    for r in (0, 1):
        kp = detect_keypoints(hm, KeypointConfig(quantile=0.0, min_score=0.5, border_px=2, nms_radius_px=r,
                                                 subpixel=False))
        assert kp.xy.tolist() == [[10.0, 10.0]]


def test_greedy_with_radius_zero_takes_every_pixel_above_the_threshold():
    hm = _heatmap(20, 24, seed=9)
    cfg = KeypointConfig(quantile=0.5, border_px=1, nms_radius_px=0, selection="greedy", subpixel=False,
                         top_k=10000)
    kp = detect_keypoints(hm, cfg)
    inner = hm[1:-1, 1:-1]
    thr = max(float(np.quantile(inner[::2, ::2].ravel(), 0.5)), cfg.min_score)
    assert len(kp) == int((inner > thr).sum()) > 100
    assert detect_keypoints(np.zeros((20, 20), np.float32), KeypointConfig(selection="greedy")).xy.shape == (0, 2)


@pytest.mark.parametrize("k", [13, 50, 97, 200, 333])
def test_top_k_of_many_candidates(k):
    hm = _heatmap(seed=12 + k)
    cfg = KeypointConfig(nms_radius_px=0, quantile=0.0, min_score=0.0, top_k=k, border_px=1)
    kp = detect_keypoints(hm, cfg)
    xy, s = _reference(hm, cfg, k)
    np.testing.assert_array_equal(kp.score, s.astype(np.float32))
    # equal scores (blurred float32 maps have a few) may come in either order: compare position sets
    a, b = np.lexsort((kp.xy[:, 0], kp.xy[:, 1], -kp.score)), np.lexsort((xy[:, 0], xy[:, 1], -s))
    np.testing.assert_allclose(kp.xy[a], xy[b], atol=2e-6)


def test_float64_heatmaps_are_compared_in_float32_and_neg_inf_counts_as_zero():
    hm = np.zeros((30, 30))
    hm[10, 10], hm[10, 11] = 0.5, 0.5 + 1e-12  # equal in float32: both maxima
    kp = detect_keypoints(hm, KeypointConfig(quantile=0.0, min_score=0.1, nms_radius_px=1, subpixel=False))
    assert sorted(kp.xy.tolist()) == [[10.0, 10.0], [11.0, 10.0]]
    hm = np.zeros((30, 30), np.float32)
    hm[15, 14:17] = [0.2, 0.9, 0.6]
    bad = hm.copy()
    bad[15, 13] = -np.inf   # beside the peak's left neighbour
    bad[14, 15] = -np.inf   # the peak's upper neighbour: read by the sub-pixel parabola
    ref = hm.copy()
    ref[14, 15] = ref[15, 13] = 0.0
    cfg = KeypointConfig(quantile=0.0, min_score=0.1, nms_radius_px=1, border_px=2)
    np.testing.assert_array_equal(detect_keypoints(bad, cfg).xy, detect_keypoints(ref, cfg).xy)


def test_margin_edges_on_every_side():
    cfg = KeypointConfig(quantile=0.0, min_score=0.0, border_px=4, nms_radius_px=1)
    hm = np.zeros((20, 24), np.float32)
    hm[15, 19] = 1.0                 # the last usable row and column (h - 1 - 4, w - 1 - 4)
    hm[15, 20] = hm[16, 19] = 0.9    # vertex leaning outwards
    kp = detect_keypoints(hm, cfg)
    np.testing.assert_array_equal(kp.xy, [[19.0, 15.0]])
    # too narrow for a 5 px margin on one axis only
    hm = np.zeros((30, 11), np.float32)
    hm[15, 5] = 1.0
    assert len(detect_keypoints(hm, KeypointConfig(border_px=5, quantile=0.5, min_score=0.0))) == 1
    for shape in ((30, 10), (10, 30)):
        assert len(detect_keypoints(np.ones(shape, np.float32), KeypointConfig(border_px=5, quantile=0.5))) == 0


def test_offsets_at_the_last_row_and_column_and_on_a_slope():
    hm = np.zeros((6, 7), np.float32)
    hm[5, 5:7] = [0.5, 1.0]    # x = w - 1: the right neighbour clips to the point itself
    hm[4, 6] = 0.25            # y = h - 1: the lower neighbour clips to the point itself
    off = _quadratic_offsets(hm, np.array([6]), np.array([5]))
    # x: f(-1) = 0.5, f(0) = f(1) = 1 -> +0.5; y: f(-1) = 0.25, f(0) = f(1) = 1 -> +0.5
    np.testing.assert_allclose(off, [[0.5, 0.5]])
    hm = np.zeros((5, 5), np.float32)
    hm[2, 1:4] = [0.2, 0.5, 0.8]   # a linear slope in x (no curvature): no offset, not an infinite one
    hm[1, 2], hm[3, 2] = 0.1, 0.3
    np.testing.assert_allclose(_quadratic_offsets(hm, np.array([2]), np.array([2])), [[0.0, -0.5 * 0.2 / -0.6]],
                               rtol=1e-6)
    assert greedy_select(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64), 3.0).dtype == bool
