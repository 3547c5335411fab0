import numpy as np
import pytest

from fpc_ros.core.config import KeypointConfig
from fpc_ros.core.heatmap import ClassicalHeatmap
from fpc_ros.core.keypoints import detect_keypoints
from fpc_ros.errors import InputError


def _blobs(points, shape=(120, 160), sigma=1.5):
    yy, xx = np.mgrid[: shape[0], : shape[1]].astype(np.float32)
    hm = np.zeros(shape, np.float32)
    for x, y, a in points:
        hm = np.maximum(hm, a * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * sigma ** 2)))
    return hm


def test_peaks_subpixel_order_and_topk():
    pts = [(40.3, 30.7, 0.9), (100.0, 60.0, 0.7), (120.6, 90.2, 0.5)]
    kp = detect_keypoints(_blobs(pts), KeypointConfig(quantile=0.5, min_score=0.1))
    assert len(kp) == 3
    np.testing.assert_allclose(kp.score, sorted(kp.score, reverse=True))
    np.testing.assert_allclose(kp.xy, [[p[0], p[1]] for p in pts], atol=0.15)
    assert len(detect_keypoints(_blobs(pts), KeypointConfig(quantile=0.5, min_score=0.1), top_k=2)) == 2


def test_nms_and_border():
    hm = _blobs([(40, 30, 0.9), (42, 30, 0.8), (3, 3, 1.0)])
    kp = detect_keypoints(hm, KeypointConfig(quantile=0.5, min_score=0.1, nms_radius_px=4, border_px=8))
    assert len(kp) == 1 and abs(kp.xy[0, 0] - 40) < 1.0


def test_uniform_and_bad_heatmaps():
    assert len(detect_keypoints(np.zeros((64, 64), np.float32))) == 0
    assert len(detect_keypoints(np.full((64, 64), 0.5, np.float32))) == 0  # no strict peak above quantile
    with pytest.raises(InputError, match="heatmap must be"):
        detect_keypoints(np.zeros((3, 4, 5), np.float32))
    with pytest.raises(KeyError if False else InputError, match="keypoints.quantile"):
        KeypointConfig(quantile=1.5)


def test_classical_heatmap_finds_square_corners():
    img = np.zeros((96, 128), np.uint8)
    img[30:70, 40:90] = 200
    hm = ClassicalHeatmap("shi")(img)
    assert hm.dtype == np.float32 and hm.shape == img.shape and 0 <= hm.min() and hm.max() <= 1
    kp = detect_keypoints(hm, KeypointConfig(quantile=0.9, top_k=4))
    corners = np.array([[40, 30], [89, 30], [40, 69], [89, 69]], np.float32)
    d = np.linalg.norm(kp.xy[:, None] - corners[None], axis=2).min(axis=1)
    assert len(kp) == 4 and d.max() < 2.0
    with pytest.raises(InputError, match="dtype uint8"):
        ClassicalHeatmap()(img.astype(np.float32))


def test_subpixel_vertex_is_exact_on_a_quadratic_peak():
    """On an exact paraboloid peak the per-axis parabola through the 3x3 neighbourhood is the peak
    itself: the sub-pixel position is its vertex (different curvature and offset on each axis)."""
    yy, xx = np.mgrid[:120, :160].astype(np.float64)
    peaks = [(40.3, 30.2), (100.0, 60.45), (120.7, 90.0)]
    hm = np.zeros((120, 160))
    for x0, y0 in peaks:
        hm = np.maximum(hm, 1.0 - 0.05 * (xx - x0) ** 2 - 0.2 * (yy - y0) ** 2)
    kp = detect_keypoints(hm.astype(np.float32), KeypointConfig(quantile=0.5, min_score=0.1))
    assert len(kp) == 3
    got = sorted(map(tuple, kp.xy.tolist()))
    np.testing.assert_allclose(got, sorted(peaks), atol=2e-3)
    plain = detect_keypoints(hm.astype(np.float32), KeypointConfig(quantile=0.5, min_score=0.1, subpixel=False))
    assert sorted(map(tuple, plain.xy.tolist())) == [(40.0, 30.0), (100.0, 60.0), (121.0, 90.0)]


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (9, 1), (37, 53)])
@pytest.mark.parametrize("fill", [0.0, 0.03, 0.5, 1.0])
def test_nonzero_2d_is_numpys_nonzero(shape, fill):
    from fpc_ros.core.keypoints import nonzero_2d
    mask = np.random.default_rng(int(fill * 100) + shape[1]).random(shape) < fill
    got, ref = nonzero_2d(mask), np.nonzero(mask)
    for g, r in zip(got, ref):
        assert g.dtype == r.dtype
        np.testing.assert_array_equal(g, r)


@pytest.mark.parametrize("shape,border", [((120, 160), 8), ((40, 1), 0), ((1, 50), 0), ((2, 2), 0)])
@pytest.mark.parametrize("selection", ["nms", "greedy"])
def test_detection_leaves_the_heatmap_unchanged(shape, border, selection):
    """The quantile partitions its sample in place: the sample must be a copy, whatever the shape."""
    hm = np.random.default_rng(3).random(shape).astype(np.float32)
    before = hm.copy()
    cfg = KeypointConfig(quantile=0.5, min_score=0.0, border_px=border, nms_radius_px=1, selection=selection)
    detect_keypoints(hm, cfg)
    np.testing.assert_array_equal(hm, before)


def test_threshold_is_the_quantile_of_the_sampled_inner_area():
    """Only peaks above the 0.9 quantile of the inner area's every other row and column (numpy's
    linear quantile) are kept: a staircase whose quantile is known exactly."""
    h, w, b = 64, 64, 8
    # distinct values: a peak everywhere with nms off; values rise with the row-major index
    hm = (np.arange(h * w, dtype=np.float32) / (h * w)).reshape(h, w)
    sample = hm[b:h - b, b:w - b][::2, ::2].ravel()
    thr = float(np.quantile(sample, 0.9))
    kp = detect_keypoints(hm, KeypointConfig(quantile=0.9, min_score=0.0, nms_radius_px=0, border_px=b,
                                             top_k=10**6, subpixel=False))
    inner = hm[b:h - b, b:w - b]
    assert len(kp) == int((inner > thr).sum()) > 0
    assert kp.score.min() > thr
