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
