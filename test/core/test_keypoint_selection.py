"""keypoints.selection = 'greedy': goodFeaturesToTrack's selection, computed in parallel, is exactly
the sequential greedy one (and OpenCV's on a corner response)."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.config import KeypointConfig
from fpc_ros.core.keypoints import detect_keypoints, greedy_select
from fpc_ros.errors import InputError


def sequential_greedy(xs, ys, order, r):
    taken = np.zeros(len(xs), bool)
    kept = []
    for i in np.argsort(order):
        if all((xs[i] - xs[j]) ** 2 + (ys[i] - ys[j]) ** 2 >= r * r for j in kept):
            kept.append(i)
            taken[i] = True
    return taken


@pytest.mark.parametrize("seed,r", [(0, 4.0), (1, 2.5), (2, 7.0), (3, 1.5)])
def test_parallel_greedy_equals_sequential(seed, r):
    rng = np.random.default_rng(seed)
    n = 600
    xs = rng.integers(0, 120, n)
    ys = rng.integers(0, 90, n)
    uniq = np.unique(ys * 1000 + xs, return_index=True)[1]     # distinct pixels, as heatmap peaks are
    xs, ys = xs[uniq], ys[uniq]
    order = rng.permutation(len(xs))
    got = greedy_select(xs, ys, order, r)
    ref = sequential_greedy(xs, ys, order, r)
    np.testing.assert_array_equal(got, ref)
    assert 0 < got.sum() < len(xs)


def test_suppressed_point_suppresses_nothing():
    # a chain a > b > c, 3 px apart, radius 4: greedy takes a, skips b (near a), takes c (near b only);
    # max-filter NMS (radius 4) keeps only a.
    hm = np.zeros((40, 40), np.float32)
    hm[20, 10], hm[20, 13], hm[20, 16] = 0.9, 0.8, 0.7
    greedy = detect_keypoints(hm, KeypointConfig(quantile=0.0, min_score=0.0, nms_radius_px=4, subpixel=False,
                                                 selection="greedy"))
    nms = detect_keypoints(hm, KeypointConfig(quantile=0.0, min_score=0.0, nms_radius_px=4, subpixel=False))
    np.testing.assert_array_equal(greedy.xy, [[10, 20], [16, 20]])
    np.testing.assert_array_equal(nms.xy, [[10, 20]])
    # exactly at the radius is allowed (OpenCV: closer than minDistance is suppressed)
    hm2 = np.zeros((40, 40), np.float32)
    hm2[20, 10], hm2[20, 14] = 0.9, 0.8
    g2 = detect_keypoints(hm2, KeypointConfig(quantile=0.0, min_score=0.0, nms_radius_px=4, subpixel=False,
                                              selection="greedy"))
    assert len(g2) == 2


def test_greedy_top_k_is_the_strongest_of_the_full_selection():
    rng = np.random.default_rng(5)
    hm = cv2.GaussianBlur(rng.random((120, 160)).astype(np.float32), (0, 0), 1.2)
    full = detect_keypoints(hm, KeypointConfig(quantile=0.0, min_score=0.0, nms_radius_px=3, top_k=100000,
                                               subpixel=False, selection="greedy"))
    for k in (10, 50, 200):
        top = detect_keypoints(hm, KeypointConfig(quantile=0.0, min_score=0.0, nms_radius_px=3, top_k=k,
                                                  subpixel=False, selection="greedy"))
        np.testing.assert_array_equal(top.xy, full.xy[:k])


def test_greedy_on_harris_matches_good_features_to_track():
    rng = np.random.default_rng(2)
    img = np.full((160, 200), 90, np.uint8)
    for _ in range(25):
        x, y = rng.integers(5, 180), rng.integers(5, 140)
        cv2.rectangle(img, (int(x), int(y)), (int(x + rng.integers(6, 30)), int(y + rng.integers(6, 30))),
                      int(rng.integers(0, 255)), -1)
    resp = cv2.cornerHarris(img.astype(np.float32), 3, 3, 0.04)
    kp = detect_keypoints(np.maximum(resp, 0), KeypointConfig(quantile=0.0, min_score=1e-9, nms_radius_px=4, top_k=60,
                                                              border_px=2, subpixel=False, selection="greedy"))
    ref = cv2.goodFeaturesToTrack(img, 60, 1e-3, 4, blockSize=3, useHarrisDetector=True, k=0.04)[:, 0]
    d = np.linalg.norm(kp.xy[:, None] - ref[None], axis=2)
    assert len(kp) > 40 and np.mean(d.min(axis=1) < 0.5) > 0.9


def test_bad_selection_is_an_error():
    with pytest.raises(InputError, match=r"keypoints.selection: must be one of \('nms', 'greedy'\), got 'best'"):
        KeypointConfig(selection="best")
