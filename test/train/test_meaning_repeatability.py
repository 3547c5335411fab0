"""fpc_ros.train.repeatability: the symmetric repeatability against a brute-force count, and its helpers.

Images of different sizes, W != H, a homography with rotation, anisotropic scale and perspective, and
points on both sides of every bound.
"""
import cv2
import numpy as np
import pytest

from fpc_ros.train import repeatability as rp
from fpc_ros.train.data import synthetic_images

H12 = np.array([[0.95, -0.12, 6.0], [0.08, 1.1, -3.0], [2e-4, -1e-4, 1.0]])


def _warp(xy, H):
    p = np.c_[xy, np.ones(len(xy))] @ H.T
    return p[:, :2] / p[:, 2:]


def _reference(xy1, xy2, H, shape1, shape2, eps):
    (h1, w1), (h2, w2) = shape1, shape2
    a = [p for p in _warp(xy1, H) if 0 <= p[0] <= w2 - 1 and 0 <= p[1] <= h2 - 1]
    b = [q for q, p in zip(xy2, _warp(xy2, np.linalg.inv(H))) if 0 <= p[0] <= w1 - 1 and 0 <= p[1] <= h1 - 1]
    if not a and not b:
        return float("nan")
    m1 = sum(1 for p in a if b and min(np.hypot(*(p - q)) for q in b) <= eps)
    m2 = sum(1 for q in b if a and min(np.hypot(*(p - q)) for p in a) <= eps)
    return (m1 + m2) / (len(a) + len(b))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_repeatability_is_the_brute_force_count(seed):
    rng = np.random.default_rng(seed)
    shape1, shape2 = (40, 70), (58, 84)
    xy1 = rng.uniform([0, 0], [69, 39], (25, 2))
    # half of view 2's points near the warped view-1 points, the rest anywhere in view 2
    near = _warp(xy1[:12], H12) + rng.normal(0, 2.0, (12, 2))
    xy2 = np.vstack([near, rng.uniform([0, 0], [83, 57], (14, 2))])
    for eps in (1.0, 3.0):
        got = rp.repeatability(xy1, xy2, H12, shape1, shape2, eps)
        ref = _reference(xy1, xy2, H12, shape1, shape2, eps)
        assert got == pytest.approx(ref, rel=1e-12), eps
        assert 0.0 < got < 1.0


def test_a_point_exactly_eps_away_counts_and_nothing_shared_is_nan():
    H = np.eye(3)
    H[:2, 2] = [2.0, 1.0]
    xy1 = np.array([[3.0, 4.0]])
    xy2 = np.array([[5.0 + 3.0, 5.0]])      # warped xy1 is (5, 5): 3 px away
    assert rp.repeatability(xy1, xy2, H, (10, 20), (10, 20), eps_px=3.0) == 1.0
    assert rp.repeatability(xy1, xy2, H, (10, 20), (10, 20), eps_px=2.9) == 0.0
    far = np.array([[100.0, 100.0]])
    assert np.isnan(rp.repeatability(far, far, H, (10, 20), (10, 20)))
    assert rp.repeatability(xy1, far, H, (10, 20), (10, 20)) == 0.0


def test_fit_landscape_turns_portraits_clockwise_and_centre_crops():
    img = np.zeros((60, 40), np.uint8)
    img[0, 0] = 255                                   # top-left of a portrait
    out = rp.fit_landscape(img, 60, 40)
    assert out.shape == (40, 60)
    assert out[0, -1] == 255 and out[0, 0] == 0       # clockwise: the top-left goes to the top-right
    land = (np.arange(30 * 80).reshape(30, 80) % 251).astype(np.uint8)
    crop = rp.fit_landscape(land, 40, 30)             # same height: the width is cropped about the centre
    assert crop.shape == (30, 40) and np.array_equal(crop, land[:, 20:60])
    big = rp.fit_landscape(land, 160, 50)             # scaled up to cover both sizes
    assert big.shape == (50, 160)


def test_fast_detector_keeps_the_border_on_each_axis_and_the_strongest():
    img = synthetic_images(1, 60, 100, seed=4)[0]
    border = 12
    det = rp.fast_detector(threshold=20, top_k=1000, border_px=border)
    kp = det(img)
    allk = cv2.FastFeatureDetector_create(threshold=20, nonmaxSuppression=True).detect(img, None)
    ref = [k.pt for k in allk if border <= k.pt[0] < 100 - border and border <= k.pt[1] < 60 - border]
    assert 5 < len(ref) < len(allk)
    assert sorted(map(tuple, kp.tolist())) == sorted(ref)
    top = rp.fast_detector(threshold=20, top_k=5, border_px=border)(img)
    resp = {k.pt: k.response for k in allk}
    assert min(resp[tuple(p)] for p in top.tolist()) >= sorted((resp[p] for p in ref), reverse=True)[4]


def test_mean_repeatability_skips_pairs_with_nothing_shared():
    p = rp.ValPair("a", np.zeros((30, 40), np.uint8), np.zeros((30, 40), np.uint8), np.eye(3))
    calls = iter([np.array([[5.0, 5.0], [10.0, 10.0]]), np.array([[5.0, 5.0], [30.0, 20.0]]),
                  np.zeros((0, 2)), np.zeros((0, 2)),
                  np.array([[1.0, 1.0]]), np.array([[1.0, 1.0]]),
                  np.array([[2.0, 2.0]]), np.array([[20.0, 20.0]])])
    got = rp.mean_repeatability(lambda img: next(calls), [p, p, p, p])
    assert got == pytest.approx((0.5 + 1.0 + 0.0) / 3)      # a pair scoring 0 counts, an empty one not
    assert np.isnan(rp.mean_repeatability(lambda img: np.zeros((0, 2)), [p]))
