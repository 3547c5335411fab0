"""Proximity association (one-to-one, radius), projection, LK refinement, descriptor gating."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.geometry import make_T
from fpc_ros.core.tracking import associate_descriptors, associate_proximity, project, refine_klt


def test_project_pinhole():
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    P = np.array([[0.0, 0.0, 5.0], [1.0, -1.0, 10.0], [0.0, 0.0, -1.0]])
    xy, z = project(P, make_T(np.eye(3), [0, 0, 0]), K)
    assert np.allclose(xy[:2], [[320, 240], [370, 190]]) and np.allclose(z, [5, 10, -1])


def test_proximity_is_one_to_one_within_radius():
    rng = np.random.default_rng(0)
    truth = rng.uniform(0, 600, (300, 2))
    kp = truth + rng.normal(0, 0.5, truth.shape)
    perm = rng.permutation(300)
    kp = kp[perm]
    li, kj = associate_proximity(truth, kp, 3.0)
    assert len(li) > 280
    assert len(np.unique(li)) == len(li) and len(np.unique(kj)) == len(kj)
    assert np.mean(perm[kj] == li) > 0.99
    # nothing within the radius -> nothing associated
    li, kj = associate_proximity(truth, kp + 1000.0, 3.0)
    assert len(li) == 0


def test_proximity_respects_valid_mask_and_nan():
    pred = np.array([[10.0, 10.0], [np.nan, 5.0], [50.0, 50.0]])
    kp = np.array([[10.5, 10.0], [5.0, 5.0], [50.0, 51.0]])
    li, kj = associate_proximity(pred, kp, 2.0, valid=np.array([True, True, False]))
    assert li.tolist() == [0] and kj.tolist() == [0]
    li, kj = associate_proximity(np.zeros((0, 2)), kp, 2.0)
    assert len(li) == 0


def test_klt_moves_a_wrong_prediction_onto_the_feature():
    rng = np.random.default_rng(1)
    img0 = cv2.GaussianBlur(rng.uniform(0, 255, (240, 320)).astype(np.float32), (0, 0), 2.0)
    img0 = cv2.normalize(img0, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    M = np.float32([[1, 0, 7.0], [0, 1, -4.0]])
    img1 = cv2.warpAffine(img0, M, (320, 240))
    p0 = rng.uniform(60, 220, (50, 2))
    pred = p0 + [3.0, 0.0]  # prediction 4-5 px off
    xy, ok = refine_klt(img0, img1, p0, pred, 21, 2, 30.0)
    assert ok.mean() > 0.9
    assert np.median(np.linalg.norm(xy[ok] - (p0[ok] + [7.0, -4.0]), axis=1)) < 0.1


def test_descriptors_gated_by_prediction():
    rng = np.random.default_rng(2)
    d = rng.integers(0, 256, (20, 32), dtype=np.uint8)
    xy = rng.uniform(0, 500, (20, 2))
    li, kj = associate_descriptors(xy, d, xy + 1.0, d, cv2.NORM_HAMMING, 5.0, 0.9)
    assert sorted(li.tolist()) == list(range(20)) and np.all(li == kj)
    li, _ = associate_descriptors(xy, d, xy + 100.0, d, cv2.NORM_HAMMING, 5.0, 0.9)
    assert len(li) == 0


def test_grid_nearest_equals_brute_force():
    from fpc_ros.core.tracking import nearest_within
    rng = np.random.default_rng(4)
    q = rng.uniform(-20, 660, (500, 2))
    p = rng.uniform(0, 640, (900, 2))
    q[:5] = np.nan
    idx, dist = nearest_within(q, p, 6.0)
    d = np.sqrt(((q[:, None] - p[None]) ** 2).sum(-1))
    d[np.isnan(d)] = np.inf
    ref = np.where(d.min(1) <= 6.0, d.argmin(1), -1)
    assert np.array_equal(idx, ref) and np.all(idx[:5] == -1)
    assert np.allclose(dist[idx >= 0], d.min(1)[idx >= 0])


def test_second_round_associates_what_the_first_left_over():
    """A's nearest keypoint X is taken by B (mutual); in the second round A gets Y, its next one."""
    pred = np.array([[0.0, 0.0], [1.5, 0.0]])       # A, B
    kp = np.array([[1.0, 0.0], [-1.5, 0.0]])        # X, Y
    li, kj = associate_proximity(pred, kp, 3.0)
    assert sorted(zip(li.tolist(), kj.tolist())) == [(0, 1), (1, 0)]
    li, kj = associate_proximity(pred, kp, 3.0, rounds=1)
    assert list(zip(li.tolist(), kj.tolist())) == [(1, 0)]
    # the second round still respects the radius
    li, kj = associate_proximity(pred, kp, 1.4)
    assert list(zip(li.tolist(), kj.tolist())) == [(1, 0)]


def test_project_with_fx_not_fy():
    K = np.array([[500.0, 0, 320], [0, 650, 240], [0, 0, 1]])
    xy, z = project(np.array([[1.0, -1.0, 10.0]]), make_T(np.eye(3), [0, 0, 0]), K)
    assert np.allclose(xy, [[370, 175]]) and np.allclose(z, [10])


def test_pairs_within_is_inclusive_at_the_radius_and_complete():
    from fpc_ros.core.tracking import pairs_within
    rng = np.random.default_rng(7)
    q = np.round(rng.uniform(0, 100, (200, 2)))
    p = np.round(rng.uniform(0, 100, (300, 2)))
    p[0] = q[0] + [3.0, 4.0]                          # exactly 5 px away
    i, j, d = pairs_within(q, p, 5.0)
    D = np.sqrt(((q[:, None] - p[None]) ** 2).sum(-1))
    ref = set(zip(*np.nonzero(D <= 5.0)))
    assert set(zip(i.tolist(), j.tolist())) == {(int(a), int(b)) for a, b in ref}
    assert (0, 0) in set(zip(i.tolist(), j.tolist()))
    np.testing.assert_allclose(d, D[i, j])


def test_empty_and_single_inputs_give_typed_empty_or_single_results():
    from fpc_ros.core.tracking import pair_distances, pairs_within
    kp = np.array([[10.0, 10.0], [50.0, 50.0]])
    for pred, k in ((np.zeros((0, 2)), kp), (kp, np.zeros((0, 2))), (np.array([[np.nan, 1.0]]), kp)):
        li, kj = associate_proximity(pred, k, 3.0)
        assert li.dtype == kj.dtype == np.int64 and li.shape == kj.shape == (0,)
        li, kj = associate_descriptors(pred, np.zeros((len(pred), 4), np.float32), k,
                                       np.zeros((len(k), 4), np.float32), cv2.NORM_L2, 3.0, 0.9)
        assert li.dtype == kj.dtype == np.int64 and li.shape == kj.shape == (0,)
    # one prediction, one keypoint
    li, kj = associate_proximity(np.array([[10.5, 10.0]]), kp[:1], 3.0)
    assert li.tolist() == [0] and kj.tolist() == [0]
    i, j, d = pairs_within(np.zeros((0, 2)), kp, 3.0)
    assert i.shape == j.shape == d.shape == (0,)
    assert pair_distances(np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0, int), np.zeros(0, int), cv2.NORM_L2).shape == (0,)


def test_valid_mask_does_not_revive_a_nan_prediction():
    pred = np.array([[np.nan, 10.0], [50.0, 50.0]])
    kp = np.array([[10.0, 10.0], [50.5, 50.0]])
    li, kj = associate_proximity(pred, kp, 3.0, valid=np.array([True, True]))
    assert li.tolist() == [1] and kj.tolist() == [1]


def test_pair_distances_equal_brute_force_for_float_and_binary_descriptors():
    from fpc_ros.core.tracking import pair_distances
    rng = np.random.default_rng(8)
    f1, f2 = rng.normal(size=(30, 128)).astype(np.float32), rng.normal(size=(40, 128)).astype(np.float32)
    b1, b2 = rng.integers(0, 256, (30, 32), dtype=np.uint8), rng.integers(0, 256, (40, 32), dtype=np.uint8)
    i, j = rng.integers(0, 30, 50), rng.integers(0, 40, 50)
    d = pair_distances(f1, f2, i, j, cv2.NORM_L2)
    np.testing.assert_allclose(d, np.linalg.norm(f1[i].astype(np.float64) - f2[j], axis=1), rtol=1e-5)
    assert d.dtype == np.float64
    h = pair_distances(b1, b2, i, j, cv2.NORM_HAMMING)
    ref = [int(np.unpackbits(np.bitwise_xor(b1[a], b2[b])).sum()) for a, b in zip(i, j)]
    assert h.tolist() == ref and h.dtype == np.float64
    # OpenCV agrees on both norms
    assert np.allclose(h, [cv2.norm(b1[a], b2[b], cv2.NORM_HAMMING) for a, b in zip(i, j)])


def test_descriptor_association_ratio_and_mutual_with_float_descriptors():
    rng = np.random.default_rng(9)
    d = rng.normal(size=(20, 64)).astype(np.float32)
    xy = np.stack([np.arange(20) * 30.0 + 10, np.full(20, 50.0)], axis=1)
    li, kj = associate_descriptors(xy, d, xy + 0.5, d + rng.normal(0, 0.01, d.shape).astype(np.float32),
                                   cv2.NORM_L2, 5.0, 0.8)
    assert sorted(li.tolist()) == list(range(20)) and np.array_equal(li, kj)
    # two keypoints in the disc with near-identical descriptors: the ratio test refuses both
    kp = np.array([[10.0, 50.0], [12.0, 50.0]])
    kd = np.stack([d[0], d[0] + 0.001]).astype(np.float32)
    q = (d[:1] + rng.normal(0, 0.05, d[:1].shape)).astype(np.float32)
    li, _ = associate_descriptors(xy[:1], q, kp, kd, cv2.NORM_L2, 5.0, 0.8)
    assert len(li) == 0
    li, kj = associate_descriptors(xy[:1], q, kp[:1], kd[:1], cv2.NORM_L2, 5.0, 0.8)   # alone, it is taken
    assert li.tolist() == [0] and kj.tolist() == [0]
    # one keypoint claimed by two landmarks: only its best landmark keeps it (mutual)
    lm = np.stack([d[0], d[0] + 0.3]).astype(np.float32)
    li, kj = associate_descriptors(np.array([[10.0, 50.0], [11.0, 50.0]]), lm, kp[:1], d[:1], cv2.NORM_L2, 5.0, 0.8)
    assert li.tolist() == [0] and kj.tolist() == [0]


# --- the grid search and the association rounds against their previous implementations, bit for bit ---

def _pairs_within_table(q, p, radius_px):
    """pairs_within before the sorted-run search (a (cells, max per cell) table and a 3x3 loop)."""
    empty = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    if len(q) == 0 or len(p) == 0:
        return empty
    r = float(radius_px)
    lo = p.min(axis=0) - r
    gx = np.floor((p[:, 0] - lo[0]) / r).astype(np.int64)
    gy = np.floor((p[:, 1] - lo[1]) / r).astype(np.int64)
    nx, ny = int(gx.max()) + 2, int(gy.max()) + 2
    key = gy * nx + gx
    order = np.argsort(key, kind="stable")
    ks = key[order]
    counts = np.bincount(ks, minlength=nx * ny)
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    table = np.full((nx * ny, int(counts.max())), -1, np.int64)
    table[ks, np.arange(len(ks)) - starts[ks]] = order
    fq = np.isfinite(q).all(axis=1)
    qq = np.where(fq[:, None], q, lo - 10 * r)
    qx = np.floor((qq[:, 0] - lo[0]) / r).astype(np.int64)
    qy = np.floor((qq[:, 1] - lo[1]) / r).astype(np.int64)
    cand = []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            cx, cy = qx + dx, qy + dy
            ok = (cx >= 0) & (cx < nx) & (cy >= 0) & (cy < ny) & fq
            t = table[np.where(ok, cy * nx + cx, 0)]
            t[~ok] = -1
            cand.append(t)
    cand = np.concatenate(cand, axis=1)
    d2 = ((qq[:, None, :] - p[np.maximum(cand, 0)]) ** 2).sum(axis=2)
    hit = (cand >= 0) & (d2 <= r * r)
    i, c = np.nonzero(hit)
    return i.astype(np.int64), cand[i, c], np.sqrt(d2[i, c])


def _associate_reference(pred_xy, kp_xy, radius_px, valid=None, rounds=2):
    """associate_proximity before the boolean-mask rounds (np.isin / np.intersect1d), on the table search."""
    from fpc_ros.core.tracking import _usable_predictions
    li = _usable_predictions(pred_xy, kp_xy, valid)
    if len(li) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    qi, pj, d = _pairs_within_table(pred_xy[li].astype(np.float64), kp_xy.astype(np.float64), radius_px)
    out_l, out_k = [], []
    for _ in range(rounds):
        if len(qi) == 0:
            break
        o = np.lexsort((d, qi))
        first_q = o[np.r_[True, qi[o][1:] != qi[o][:-1]]]
        o = np.lexsort((d, pj))
        first_p = o[np.r_[True, pj[o][1:] != pj[o][:-1]]]
        mutual = np.intersect1d(first_q, first_p)
        if len(mutual) == 0:
            break
        a, b = qi[mutual], pj[mutual]
        out_l.append(li[a])
        out_k.append(b)
        keep = ~(np.isin(qi, a) | np.isin(pj, b))
        qi, pj, d = qi[keep], pj[keep], d[keep]
    if not out_l:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_l).astype(np.int64), np.concatenate(out_k).astype(np.int64)


def _grid_case(seed, n_q=300, n_p=400):
    """Points on a half-pixel lattice (many equal distances: the pair order decides the ties), queries
    near them, NaN queries and queries far off the grid on every side (a key computed for them without
    the bounds would alias onto another cell row)."""
    rng = np.random.default_rng(seed)
    p = rng.integers(0, 2 * 300, (n_p, 2)) / 2.0
    q = p[rng.integers(0, n_p, n_q)] + rng.integers(-12, 13, (n_q, 2)) / 2.0
    q[:5] = np.nan
    q[5:9] = [[-5000.0, 50.0], [5000.0, 50.0], [50.0, -5000.0], [50.0, 5000.0]]
    q[9:12] = [[-1.0, 150.0], [p[:, 0].max() + 40.0, 10.0], [p[:, 0].min() - 12.0, p[0, 1]]]
    return q, p


@pytest.mark.parametrize("dense", [0, 10**9])
@pytest.mark.parametrize("radius", [0.7, 2.5, 10.0, 40.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pairs_within_equals_the_table_search_pair_for_pair(monkeypatch, dense, radius, seed):
    """Same pairs in the same order with the same distances, through the prefix-count table and through
    binary search (the pair order breaks distance ties in the association)."""
    import fpc_ros.core.tracking as trk
    monkeypatch.setattr(trk, "DENSE_GRID_CELLS_PER_POINT", dense)
    q, p = _grid_case(seed)
    got, ref = trk.pairs_within(q, p, radius), _pairs_within_table(q, p, radius)
    assert len(ref[0]) > 0
    for g, r in zip(got, ref):
        assert g.dtype == r.dtype
        np.testing.assert_array_equal(g, r)


@pytest.mark.parametrize("rounds", [1, 2, 3])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_associate_proximity_equals_its_previous_implementation(rounds, seed):
    q, p = _grid_case(seed)
    valid = np.random.default_rng(seed).random(len(q)) > 0.2
    for v in (None, valid):
        for radius in (2.5, 10.0):
            got, ref = associate_proximity(q, p, radius, v, rounds), _associate_reference(q, p, radius, v, rounds)
            assert len(ref[0]) > 0
            np.testing.assert_array_equal(got[0], ref[0])
            np.testing.assert_array_equal(got[1], ref[1])


def test_pairs_within_finds_nothing_as_typed_empty_arrays():
    """No query, no point, or nothing within the radius: (int64, int64, float64) empty arrays, as the pairs are."""
    from fpc_ros.core.tracking import pairs_within
    pts = np.array([[10.0, 10.0], [20.0, 15.0]])
    for q, p in ((np.zeros((0, 2)), pts), (pts, np.zeros((0, 2))), (pts, pts + 1000.0), (np.full((2, 2), np.nan), pts)):
        i, j, d = pairs_within(q, p, 3.0)
        assert len(i) == len(j) == len(d) == 0
        assert (i.dtype, j.dtype, d.dtype) == (np.int64, np.int64, np.float64)
