"""core/homography.py, adapted_response: each warp's response is taken back to the image by the inverse
warp and averaged only where that warp saw the pixel (its eroded in-view mask), so for exact warps
(whole-pixel shifts) the average is the image's own response everywhere, on a W != H image shifted
along both axes."""
import numpy as np
import pytest

import fpc_ros.core.homography as hg
from fpc_ros.core.homography import HomographyConfig, adapted_response, corner_response

W, H = 96, 64


def _image():
    rng = np.random.default_rng(5)
    img = (rng.random((H, W)) * 255).astype(np.uint8)
    img[:, W - 14:] = 0     # the content that leaves the canvas under the shift is black: no border effect there
    img[H - 14:, :] = 0
    return img


def _shift(dx, dy):
    return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("shifts", [[(7, 5)], [(7, 5), (3, 9)]])
@pytest.mark.parametrize("kind", ["shi", "harris"])
def test_exact_shifts_give_back_the_images_own_response(monkeypatch, shifts, kind):
    draws = iter(shifts)
    monkeypatch.setattr(hg, "random_homography", lambda rng, w, h, cfg=None: _shift(*next(draws)))
    img = _image()
    own = corner_response(img.astype(np.float32) / 255.0, kind)
    assert own[:, :12].max() > 1e-3 and own[:12, :].max() > 1e-3   # texture reaches the side the fill enters
    out = adapted_response(img, len(shifts) + 1, HomographyConfig(), np.random.default_rng(0), kind=kind)
    assert out.shape == (H, W) and out.dtype == np.float32
    np.testing.assert_allclose(out, own, rtol=1e-4, atol=1e-6)


def test_one_homography_is_the_plain_response_and_the_generator_is_used_per_extra_warp(monkeypatch):
    img = _image()
    own = corner_response(img.astype(np.float32) / 255.0, "shi")
    np.testing.assert_allclose(adapted_response(img, 1, HomographyConfig(), np.random.default_rng(0)), own,
                               rtol=1e-4, atol=1e-6)
    calls = []
    monkeypatch.setattr(hg, "random_homography", lambda rng, w, h, cfg=None: calls.append((w, h)) or _shift(2, 1))
    adapted_response(img, 4, HomographyConfig(), np.random.default_rng(0))
    assert calls == [(W, H)] * 3
