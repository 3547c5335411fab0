"""fpc_ros.eval.align helpers: impulse maps, similarities, homographies across scales, coarse maps (W != H)."""
import numpy as np
import pytest

from fpc_ros.eval import align


def test_points_map_puts_x_in_columns_y_in_rows_and_adds_repeats():
    xy = np.array([[7.4, 2.6], [7.0, 3.0], [0.0, 4.0], [11.6, 0.0], [-0.6, 1.0], [3.0, 4.6]])
    m = align.points_map(xy, (5, 12))
    assert m.shape == (5, 12)
    assert m[3, 7] == 2.0 and m[4, 0] == 1.0 and m.sum() == 3.0
    s = align.points_map(xy[:3], (5, 12), score=np.array([0.5, 0.0, 2.0]))
    assert s[3, 7] == pytest.approx(0.501) and s[4, 0] == 2.0      # a zero score still counts (1e-3)


def test_similarity_moves_c1_onto_c2_turning_counterclockwise_in_x_y():
    A = align._similarity(90.0, 2.0, (3.0, 1.0), (10.0, 20.0))
    p = lambda x, y: (A @ [x, y, 1.0])[:2]
    assert np.allclose(p(3, 1), [10, 20])
    assert np.allclose(p(4, 1), [10, 22])          # +x becomes +y (angle from x towards y), scale 2
    S = align._similarity(0.0, 1.0, (0.0, 0.0), (0.0, 0.0), stretch=(1.5, 1.0))
    assert np.allclose(S[:2, :2], np.diag([1.5, 1.0]))
    R = align._similarity(90.0, 1.0, (0.0, 0.0), (0.0, 0.0), stretch=(2.0, 1.0))
    assert np.allclose((R @ [1.0, 0, 1])[:2], [0, 2])   # stretched along x first, then turned


def test_scale_h_expresses_a_homography_at_another_scale():
    H = 2.0 * np.array([[1.1, 0.05, 8.0], [-0.03, 0.95, -4.0], [1e-4, 2e-4, 1.0]])   # not normalised
    f = 0.25
    G = align._scale_H(H, f)
    x = np.array([40.0, 24.0, 1.0])
    y = H @ x
    y = y[:2] / y[2]
    z = G @ np.array([f * x[0], f * x[1], 1.0])
    assert np.allclose(z[:2] / z[2], f * y)        # the small image's point maps to the small image's point
    assert G[2, 2] == pytest.approx(1.0)
    assert np.allclose(align._scale_H(G, 1 / f), H / H[2, 2])


def test_prep_resizes_width_and_height_by_f_and_standardises():
    m = np.zeros((60, 200), np.float32)
    m[10, 30] = m[40, 150] = 1.0
    s = align._prep(m, 0.5, 1.0)
    assert s.shape == (30, 100) and s.dtype == np.float32
    assert s.mean() == pytest.approx(0.0, abs=1e-5) and s.std() == pytest.approx(1.0, rel=1e-4)
    assert align._prep(m, 0.01, 1.0).shape == (8, 8)          # at least 8 x 8
    assert np.array_equal(align._prep(np.zeros((20, 30), np.float32), 1.0, 1.0), np.zeros((20, 30)))  # no points
    # a constant map that is not zero is as flat: zeros, not its float32 rounding blown up to unit deviation
    assert np.array_equal(align._prep(np.full((20, 30), 3.7, np.float32), 0.5, 1.0), np.zeros((10, 15)))
    tiny = np.zeros((20, 30), np.float32)
    tiny[10, 15] = 1e-4                                       # a faint point is still a point
    assert float(align._prep(tiny, 1.0, 1.0).std()) == pytest.approx(1.0, rel=1e-3)
