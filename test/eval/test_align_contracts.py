"""eval/align's small contracts: points_map puts each in-image keypoint at its rounded pixel with its score
(floored at 1e-3) or 1, float32, and drops those outside on any side; AlignConfig names a bad field."""
import numpy as np
import pytest

from fpc_ros.errors import InputError
from fpc_ros.eval.align import AlignConfig, points_map


def test_points_map_places_rounds_sums_and_floors():
    xy = np.array([[0.0, 0.0], [4.6, 2.4], [4.5, 2.0], [9.0, 5.0], [0.2, 5.4]])
    m = points_map(xy, (6, 10))
    assert m.dtype == np.float32 and m.shape == (6, 10)
    expect = np.zeros((6, 10), np.float32)
    for x, y in [(0, 0), (5, 2), (4, 2), (9, 5), (0, 5)]:
        expect[y, x] += 1
    np.testing.assert_array_equal(m, expect)
    s = points_map(xy[:2], (6, 10), score=np.array([0.5, 0.0]))
    assert s.dtype == np.float32 and s[0, 0] == np.float32(0.5) and s[2, 5] == np.float32(1e-3)
    assert points_map(np.zeros((0, 2)), (6, 10)).sum() == 0


@pytest.mark.parametrize("x, y", [(-1.0, 2.0), (10.0, 2.0), (3.0, -1.0), (3.0, 6.0), (-1.0, 6.0), (10.0, -1.0),
                                  (12.0, 2.0), (3.0, 9.0)])
def test_points_map_drops_a_keypoint_outside_on_any_side(x, y):
    m = points_map(np.array([[x, y], [2.0, 2.0]]), (6, 10), score=np.array([5.0, 1.0]))
    assert m.sum() == 1.0 and m[2, 2] == 1.0


@pytest.mark.parametrize("kw, text", [
    (dict(coarse_width=15), "align.coarse_width: must be >= 16, got 15"),
    (dict(angle_step_deg=0.0), "align: angle_step_deg must be > 0 and scales positive and non-empty"),
    (dict(scales=()), "align: angle_step_deg must be > 0 and scales positive and non-empty"),
    (dict(scales=(1.0, 0.0)), "align: angle_step_deg must be > 0 and scales positive and non-empty"),
    (dict(n_candidates=0), "align.n_candidates: must be >= 1, got 0"),
])
def test_align_config_names_the_bad_field(kw, text):
    with pytest.raises(InputError) as e:
        AlignConfig(**kw)
    assert str(e.value) == text


def test_align_config_accepts_its_smallest_values():
    c = AlignConfig(coarse_width=16, angle_step_deg=0.5, scales=(1e-3,), n_candidates=1)
    assert (c.coarse_width, c.angle_step_deg, c.scales, c.n_candidates) == (16, 0.5, (1e-3,), 1)


def test_prep_resizes_to_at_least_8_px_blurs_both_axes_alike_and_standardises():
    from fpc_ros.eval.align import _prep
    m = np.zeros((40, 60), np.float32)
    m[20, 30] = 1.0
    assert _prep(m, 0.05, 1.0).shape == (8, 8)                 # 3x2 px asked: 8 x 8 at least, each side
    assert _prep(np.zeros((100, 40), np.float32), 0.1, 1.0).shape == (10, 8)
    p = _prep(m, 1.0, 2.0)
    assert p.dtype == np.float32 and p.shape == (40, 60)
    assert abs(float(p.mean())) < 1e-6 and float(p.std()) == pytest.approx(1.0, rel=1e-5)
    assert p[20, 25] == pytest.approx(p[15, 30], rel=1e-5)     # the impulse spreads 5 px alike in x and y
    weak = 0.5 * (m + 1.0)                                     # deviation well under 1: still divided by it
    assert float(_prep(weak, 1.0, 2.0).std()) == pytest.approx(1.0, rel=1e-5)
    flat = _prep(np.full((40, 60), 3.0, np.float32), 1.0, 2.0)
    assert np.all(np.isfinite(flat)) and np.all(flat == 0)    # a flat map: zeros, not NaN
