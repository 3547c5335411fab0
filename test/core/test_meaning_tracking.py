"""core/tracking.py, patch_ncc on a tall image (H > W): the correlation is that of the centred patches (gain and
offset of the second image do not matter; a brute-force np.corrcoef agrees), and a patch is NaN exactly where it
leaves its own image's rows or columns."""
import numpy as np

from fpc_ros.core.tracking import patch_ncc

H, W, HALF = 100, 40, 3


def _images():
    rng = np.random.default_rng(7)
    a = (rng.random((H, W)) * 200).astype(np.uint8)
    b = np.clip(0.5 * a.astype(float) + 40 + rng.normal(0, 8, a.shape), 0, 255).astype(np.uint8)
    return a, b


def test_ncc_is_the_correlation_of_the_centred_patches():
    a, b = _images()
    xy0 = np.array([[10.0, 80.0], [30.2, 12.7], [20.0, 50.0]])
    xy1 = np.array([[11.0, 79.0], [30.0, 13.0], [20.0, 50.0]])
    got = patch_ncc(a, xy0, b, xy1, HALF)
    for k in range(3):
        x0, y0 = np.rint(xy0[k]).astype(int)
        x1, y1 = np.rint(xy1[k]).astype(int)
        pa = a[y0 - HALF:y0 + HALF + 1, x0 - HALF:x0 + HALF + 1].ravel().astype(float)
        pb = b[y1 - HALF:y1 + HALF + 1, x1 - HALF:x1 + HALF + 1].ravel().astype(float)
        assert abs(got[k] - np.corrcoef(pa, pb)[0, 1]) < 1e-9
    same = patch_ncc(a, xy0, (0.5 * a + 40).astype(np.uint8), xy0, HALF)   # gain and offset only
    np.testing.assert_allclose(same, 1.0, atol=2e-3)


def test_a_patch_is_nan_exactly_where_it_leaves_its_image():
    a, b = _images()
    xy = np.array([[20.0, H - 1 - HALF], [20.0, H - HALF], [W - 1 - HALF, 50.0], [W - HALF, 50.0], [HALF, HALF],
                   [HALF - 1, 50.0], [20.0, HALF - 1]])
    got = patch_ncc(a, xy, a, xy, HALF)
    np.testing.assert_allclose(got[[0, 2, 4]], 1.0, atol=1e-12)
    assert np.isnan(got[[1, 3, 5, 6]]).all()
    flat = np.full((H, W), 90, np.uint8)
    assert np.isnan(patch_ncc(a, xy[:1], flat, xy[:1], HALF)).all()
