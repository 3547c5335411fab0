"""eval/align.global_search tries every rotation of its grid, the last one included: a map rotated by
exactly the last candidate angle is found with a near-perfect correlation and that angle."""
import cv2
import numpy as np
import pytest

from fpc_ros.eval.align import AlignConfig, _similarity, global_search


def _blobs(seed=0, w=64, h=48):
    rng = np.random.default_rng(seed)
    m = np.zeros((h, w), np.float32)
    for x, y in zip(rng.uniform(12, w - 12, 14), rng.uniform(10, h - 10, 14)):
        m[int(y), int(x)] = 1.0
    m = cv2.GaussianBlur(m, (0, 0), 1.5)
    return ((m - m.mean()) / m.std()).astype(np.float32)


def _angle(H):
    return float(np.degrees(np.arctan2(H[1, 0], H[0, 0])))


@pytest.mark.parametrize("max_angle, step, angle", [(180.0, 15.0, 165.0), (180.0, 15.0, -180.0), (30.0, 15.0, 30.0),
                                                    (30.0, 15.0, -30.0), (45.0, 15.0, 0.0)])
def test_every_angle_of_the_grid_is_searched(max_angle, step, angle):
    m1 = _blobs()
    h, w = m1.shape
    c = ((w - 1) / 2.0, (h - 1) / 2.0)
    m2 = cv2.warpAffine(m1, _similarity(angle, 1.0, c, c)[:2], (w, h), flags=cv2.INTER_LINEAR)
    cfg = AlignConfig(max_angle_deg=max_angle, angle_step_deg=step, scales=(1.0,), stretches=(), n_candidates=3)
    best, H = global_search(m1, m2, cfg)[0]
    assert best > 0.95, best
    assert abs((_angle(H) - angle + 180.0) % 360.0 - 180.0) < 1e-6, (_angle(H), angle)


@pytest.mark.parametrize("angle, stretch, shift", [(0.0, (1.0, 1.0), (5.0, -3.0)), (15.0, (1.0, 1.0), (-7.0, 4.0)),
                                                   (0.0, (0.6, 1.0), (3.0, 2.0)), (-15.0, (1.0, 0.6), (0.0, -5.0))])
def test_the_whole_similarity_is_found_between_maps_of_different_sizes(angle, stretch, shift):
    """Rotation about the centres, the axis stretch and the shift, with map 2 larger than map 1."""
    m1 = _blobs(seed=3)
    h1, w1 = m1.shape
    w2, h2 = 80, 60
    c1, c2 = ((w1 - 1) / 2.0, (h1 - 1) / 2.0), ((w2 - 1) / 2.0, (h2 - 1) / 2.0)
    T = np.array([[1.0, 0, shift[0]], [0, 1.0, shift[1]], [0, 0, 1.0]])
    H_true = T @ _similarity(angle, 1.0, c1, c2, stretch)
    m2 = cv2.warpAffine(m1, H_true[:2], (w2, h2), flags=cv2.INTER_LINEAR)
    cfg = AlignConfig(max_angle_deg=30.0, angle_step_deg=15.0, scales=(1.0,), stretches=(0.6,), n_candidates=2)
    best, H = global_search(m1, m2, cfg)[0]
    assert best > 0.9, best
    np.testing.assert_allclose(H, H_true, atol=1e-6)
