"""tracking.py against references written here (issue 18, mutation benchmark).

Round-based mutual nearest neighbours and the gated ratio / mutual descriptor association as plain
loops on random points (no ties), and refine_klt against OpenCV's pyramidal LK called with the
documented settings (seeded at the prediction, 20 iterations or 0.03 px), its shift limit at the
exact boundary and its handling of non-finite input. Small inputs: this file is in the mutation
benchmark's list for tracking.py.
"""
import cv2
import numpy as np
import pytest

from fpc_ros.core.tracking import associate_descriptors, associate_proximity, pairs_within, project, refine_klt


def _reference_proximity(pred, kp, radius, valid, rounds):
    D = np.sqrt(((pred[:, None, :] - kp[None, :, :]) ** 2).sum(axis=2))
    ok = np.isfinite(pred).all(axis=1) & (True if valid is None else valid)
    D[~ok] = np.inf
    D[D > radius] = np.inf
    out = set()
    for _ in range(rounds):
        if not np.isfinite(D).any():
            break
        new = set()
        for i in range(len(pred)):
            if not np.isfinite(D[i]).any():
                continue
            j = int(np.argmin(D[i]))
            if int(np.argmin(D[:, j])) == i:
                new.add((i, j))
        if not new:
            break
        out |= new
        for i, j in new:
            D[i, :] = np.inf
            D[:, j] = np.inf
    return out


@pytest.mark.parametrize("seed,radius,rounds,masked", [(0, 6.0, 2, False), (1, 9.0, 1, False), (2, 9.0, 3, True),
                                                       (3, 4.0, 2, True)])
def test_proximity_equals_round_based_mutual_nearest(seed, radius, rounds, masked):
    rng = np.random.default_rng(seed)
    pred = rng.uniform(0, 80, (60, 2))
    kp = rng.uniform(0, 80, (70, 2))
    pred[::11] = np.nan
    valid = rng.random(60) > 0.2 if masked else None
    li, kj = associate_proximity(pred, kp, radius, valid=valid, rounds=rounds)
    assert li.dtype == np.int64 and kj.dtype == np.int64
    got = set(zip(li.tolist(), kj.tolist()))
    ref = _reference_proximity(pred, kp, radius, valid, rounds)
    assert len(got) == len(li) and got == ref and len(ref) > 10


def test_proximity_rounds_stop_when_nothing_is_mutual():
    # a chain A-X-B-Y... each prediction's nearest keypoint prefers the next prediction: one mutual pair
    # per round from the end of the chain
    pred = np.array([[0.0, 0], [2.0, 0], [4.2, 0], [6.6, 0]])
    kp = np.array([[1.1, 0], [3.2, 0], [5.5, 0]])
    for rounds in (1, 2, 3, 4):
        li, kj = associate_proximity(pred, kp, 10.0, rounds=rounds)
        assert set(zip(li.tolist(), kj.tolist())) == _reference_proximity(pred, kp, 10.0, None, rounds)
    # every keypoint is far: nothing at any round count
    li, _ = associate_proximity(pred, kp + 100, 10.0, rounds=5)
    assert len(li) == 0
    li, _ = associate_proximity(pred, kp, 10.0, valid=np.zeros(4, bool))
    assert li.shape == (0,) and li.dtype == np.int64


def _reference_descriptors(pred, lm, kp, kd, radius, ratio, valid):
    D = np.sqrt(((lm[:, None, :].astype(np.float64) - kd[None, :, :]) ** 2).sum(axis=2))
    dist = np.sqrt(((pred[:, None, :] - kp[None, :, :]) ** 2).sum(axis=2))
    ok = np.isfinite(pred).all(axis=1) & (True if valid is None else valid)
    inside = (dist <= radius) & ok[:, None]
    D[~inside] = np.inf
    out = set()
    for i in range(len(pred)):
        o = np.argsort(D[i])
        if not np.isfinite(D[i, o[0]]):
            continue
        j = int(o[0])
        second = D[i, o[1]] if len(o) > 1 else np.inf
        if D[i, j] < ratio * second and int(np.argmin(D[:, j])) == i:
            out.add((i, j))
    return out


@pytest.mark.parametrize("seed,ratio,masked", [(0, 0.8, False), (1, 0.95, True), (2, 0.6, False)])
def test_descriptor_association_equals_the_brute_force(seed, ratio, masked):
    rng = np.random.default_rng(seed)
    n = 50
    kp = rng.uniform(0, 60, (n, 2))
    kd = rng.normal(0, 1, (n, 8)).astype(np.float32)
    pred = kp + rng.normal(0, 2.0, kp.shape)
    lm = (kd + rng.normal(0, 0.6, kd.shape)).astype(np.float32)
    pred[::9] = np.nan
    valid = rng.random(n) > 0.25 if masked else None
    li, kj = associate_descriptors(pred, lm, kp, kd, cv2.NORM_L2, 7.0, ratio, valid=valid)
    got = set(zip(li.tolist(), kj.tolist()))
    ref = _reference_descriptors(pred, lm, kp, kd, 7.0, ratio, valid)
    assert len(got) == len(li) and got == ref and 5 < len(ref) < n - 5
    assert li.dtype == np.int64 and kj.dtype == np.int64


def test_descriptor_ratio_is_strict_and_single_candidates_pass():
    kp = np.array([[10.0, 10.0], [12.0, 10.0], [40.0, 40.0]])
    kd = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]], np.float32)
    kd[0] = [3.0, 0.0]   # distance 3 from the landmark
    kd[1] = [0.0, 4.0]   # distance 4: ratio 0.75 exactly
    lm = np.zeros((2, 2), np.float32)
    pred = np.array([[11.0, 10.0], [40.0, 41.0]])
    li, kj = associate_descriptors(pred, lm, kp, kd, cv2.NORM_L2, 5.0, 0.75)
    assert list(zip(li.tolist(), kj.tolist())) == [(1, 2)]  # 3 < 0.75 * 4 is false: landmark 0 refused
    li, kj = associate_descriptors(pred, lm, kp, kd, cv2.NORM_L2, 5.0, 0.76)
    assert sorted(zip(li.tolist(), kj.tolist())) == [(0, 0), (1, 2)]
    # the disc is inclusive: a keypoint exactly 5 px away is a candidate
    li, kj = associate_descriptors(np.array([[40.0, 35.0]]), lm[:1], kp, kd, cv2.NORM_L2, 5.0, 0.8)
    assert li.tolist() == [0] and kj.tolist() == [2]
    li, _ = associate_descriptors(np.array([[40.0, 34.9]]), lm[:1], kp, kd, cv2.NORM_L2, 5.0, 0.8)
    assert len(li) == 0


def test_descriptor_association_with_hamming():
    rng = np.random.default_rng(4)
    kd = rng.integers(0, 256, (12, 4), dtype=np.uint8)
    lm = kd.copy()
    lm[:, 0] ^= 1  # one bit off each
    kp = np.stack([np.arange(12) * 3.0, np.zeros(12)], axis=1)  # 3 px apart: several in each disc
    li, kj = associate_descriptors(kp, lm, kp, kd, cv2.NORM_HAMMING, 4.0, 0.8)
    assert sorted(li.tolist()) == list(range(12)) and np.array_equal(li, kj)


def _textured(seed=1, shape=(120, 160)):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, shape).astype(np.float32), (0, 0), 2.0)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)


def _klt_pair():
    img0 = _textured()
    img1 = cv2.warpAffine(img0, np.float32([[1, 0, 3.3], [0, 1, -2.1]]), (160, 120))
    rng = np.random.default_rng(2)
    p0 = rng.uniform(30, 90, (25, 2))
    pred = p0 + [1.0, -1.0] + rng.normal(0, 0.3, p0.shape)
    return img0, img1, p0, pred


@pytest.mark.parametrize("window,levels", [(21, 2), (11, 0), (15, 3)])
def test_klt_is_opencv_lk_seeded_at_the_prediction(window, levels):
    img0, img1, p0, pred = _klt_pair()
    xy, ok = refine_klt(img0, img1, p0, pred, window, levels, 50.0)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.03)
    p1, st, _ = cv2.calcOpticalFlowPyrLK(img0, img1, p0.astype(np.float32).reshape(-1, 1, 2),
                                         pred.astype(np.float32).reshape(-1, 1, 2).copy(),
                                         winSize=(window, window), maxLevel=levels, criteria=crit,
                                         flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
    p1 = p1.reshape(-1, 2).astype(np.float64)
    st = st.reshape(-1).astype(bool)
    assert ok.sum() > 20 and np.array_equal(ok, st)
    np.testing.assert_array_equal(xy[ok], p1[ok])
    np.testing.assert_array_equal(xy[~ok], pred[~ok])
    assert xy.dtype == np.float64 and ok.dtype == bool


def test_klt_shift_limit_is_inclusive_and_bad_points_keep_the_prediction():
    img0, img1, p0, pred = _klt_pair()
    xy, ok = refine_klt(img0, img1, p0, pred, 21, 2, 50.0)
    shift = np.linalg.norm(xy - pred, axis=1)
    k = int(np.argmax(np.where(ok, shift, 0)))
    lim = float(shift[k])
    xy2, ok2 = refine_klt(img0, img1, p0, pred, 21, 2, lim)
    assert ok2[k] and ok2.sum() == ok.sum()
    xy3, ok3 = refine_klt(img0, img1, p0, pred, 21, 2, np.nextafter(lim, 0))
    assert not ok3[k] and ok3.sum() == ok.sum() - 1 and np.array_equal(xy3[k], pred[k])
    # non-finite previous or predicted positions: not tracked, the prediction comes back as it was
    p0b, predb = p0.copy(), pred.copy()
    p0b[3, 0] = np.nan
    predb[5, 1] = np.inf
    xy4, ok4 = refine_klt(img0, img1, p0b, predb, 21, 2, 50.0)
    assert not ok4[3] and not ok4[5]
    assert np.isnan(xy4[3]).sum() == 0 and np.array_equal(xy4[3], pred[3]) and xy4[5, 1] == np.inf
    keep = np.ones(len(p0), bool)
    keep[[3, 5]] = False
    # the others are tracked as without the bad ones
    xy5, ok5 = refine_klt(img0, img1, p0[keep], pred[keep], 21, 2, 50.0)
    np.testing.assert_array_equal(ok4[keep], ok5)
    np.testing.assert_array_equal(xy4[keep], xy5)
    # nothing usable / nothing at all
    xy6, ok6 = refine_klt(img0, img1, p0[:2] * np.nan, pred[:2], 21, 2, 50.0)
    assert ok6.tolist() == [False, False] and np.array_equal(xy6, pred[:2])
    xy7, ok7 = refine_klt(img0, img1, np.zeros((0, 2)), np.zeros((0, 2)), 21, 2, 50.0)
    assert xy7.shape == (0, 2) and ok7.shape == (0,)
    # the input prediction is not modified in place
    before = pred.copy()
    refine_klt(img0, img1, p0, pred, 21, 2, 50.0)
    np.testing.assert_array_equal(pred, before)


def test_klt_lost_feature_is_not_ok():
    img0 = _textured()
    img1 = np.full_like(img0, 128)  # nothing to track: LK reports failure or lands anywhere
    p0 = np.array([[60.0, 60.0], [80.0, 50.0]])
    xy, ok = refine_klt(img0, img1, p0, p0 + 1.0, 21, 2, 1.0)
    assert not ok.any() and np.array_equal(xy, p0 + 1.0)


def test_project_rotation_translation_and_depth():
    K = np.array([[400.0, 0, 100], [0, 500, 80], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # world x -> camera -z, world z -> camera x
    T[:3, 3] = [0.5, -0.5, 4.0]
    xy, z = project(np.array([[-2.0, 1.5, 1.5]]), T, K)
    # camera point (1.5 + 0.5, 1.5 - 0.5, 2 + 4) = (2, 1, 6)
    np.testing.assert_allclose(z, [6.0], rtol=1e-15)
    np.testing.assert_allclose(xy, [[400 * 2 / 6 + 100, 500 * 1 / 6 + 80]], rtol=1e-15)


def test_pairs_within_handles_non_finite_queries_and_far_points():
    q = np.array([[np.nan, 0.0], [0.0, 0.0], [1e6, 1e6], [3.0, 4.0]])
    p = np.array([[0.0, 0.0], [3.0, 4.0], [100.0, 100.0]])
    i, j, d = pairs_within(q, p, 5.0)
    got = sorted(zip(i.tolist(), j.tolist(), d.tolist()))
    assert got == [(1, 0, 0.0), (1, 1, 5.0), (3, 0, 5.0), (3, 1, 0.0)]
    assert i.dtype == np.int64 and j.dtype == np.int64
    i, j, d = pairs_within(q, p[:0], 5.0)
    assert i.shape == j.shape == d.shape == (0,)


def test_proximity_default_is_two_rounds():
    pred = np.c_[[2.71, 3.78, 6.24, 7.59, 10.32, 12.4], np.zeros(6)]
    kp = np.c_[[1.6, 3.44, 4.5, 5.75, 8.09, 10.39], np.zeros(6)]
    two = {(0, 0), (1, 1), (2, 3), (3, 4), (4, 5)}
    assert set(zip(*[a.tolist() for a in associate_proximity(pred, kp, 10.0)])) == two
    assert _reference_proximity(pred, kp, 10.0, None, 2) == two
    assert set(zip(*[a.tolist() for a in associate_proximity(pred, kp, 10.0, rounds=3)])) == two | {(5, 2)}
    # no pair at all: typed empty results
    li, kj = associate_proximity(pred, kp + 100.0, 3.0)
    assert li.dtype == kj.dtype == np.int64 and li.shape == kj.shape == (0,)


def test_descriptors_use_the_given_norm():
    """Hamming and L2 disagree here: 0b10000000 is 1 bit but 128 levels from 0, 0b00000111 3 bits but 7."""
    lm = np.array([[0]], np.uint8)
    kd = np.array([[0b10000000], [0b00000111]], np.uint8)
    kp = np.array([[10.0, 10.0], [11.0, 10.0]])
    li, kj = associate_descriptors(np.array([[10.5, 10.0]]), lm, kp, kd, cv2.NORM_HAMMING, 3.0, 0.8)
    assert li.tolist() == [0] and kj.tolist() == [0]
    li, kj = associate_descriptors(np.array([[10.5, 10.0]]), lm, kp, kd, cv2.NORM_L2, 3.0, 0.8)
    assert li.tolist() == [0] and kj.tolist() == [1]


def test_nearest_within_reports_inf_for_no_neighbour():
    from fpc_ros.core.tracking import nearest_within
    idx, dist = nearest_within(np.array([[0.0, 0.0], [50.0, 50.0]]), np.array([[1.0, 0.0]]), 2.0)
    assert idx.tolist() == [0, -1] and idx.dtype == np.int64
    assert dist.dtype == np.float64 and dist.tolist() == [1.0, np.inf]


def test_klt_status_single_points_and_types():
    img0, img1, p0, pred = _klt_pair()
    # LK's own failure (status 0) with a finite position: a prediction far outside the image
    pr = pred.copy()
    pr[0] = [-30.0, 50.0]
    xy, ok = refine_klt(img0, img1, p0, pr, 21, 2, 1000.0)
    assert not ok[0] and np.array_equal(xy[0], pr[0]) and ok[1:].sum() > 20
    # one prediction alone is tracked
    xy1, ok1 = refine_klt(img0, img1, p0[1:2], pred[1:2], 21, 2, 50.0)
    assert ok1.tolist() == [ok[1]] == [True] and np.array_equal(xy1[0], xy[1])
    # float32 predictions: the result is float64 all the same; nothing usable: bool flags
    xy2, _ = refine_klt(img0, img1, p0, pred.astype(np.float32), 21, 2, 50.0)
    assert xy2.dtype == np.float64
    _, ok3 = refine_klt(img0, img1, p0[:2] * np.nan, pred[:2], 21, 2, 50.0)
    assert ok3.dtype == bool
