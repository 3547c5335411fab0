"""Sub-pixel stereo without pixel locking (issue 15): refine_disparity and stereo.subpixel.

An exactly shifted analytic texture checks the Gauss-Newton refinement against known sub-pixel
disparities; generated car frames check |mean error| < 0.05 px for true disparities 2-10 px
against the renderer's exact depth (fpc_ros.eval.disparity_bias, which docs/vo.md quotes).
"""
import numpy as np
import pytest

from fpc_ros.core.config import OdometryConfig, StereoConfig
from fpc_ros.core.stereo import match_epipolar, refine_disparity
from fpc_ros.errors import InputError

K = np.array([[400.0, 0, 160], [0, 400.0, 48], [0, 0, 1]])


def _texture(x: np.ndarray, y: np.ndarray, seed: int = 0) -> np.ndarray:
    """A smooth random texture evaluated exactly at any (x, y): a sum of band-limited sinusoids."""
    rng = np.random.default_rng(seed)
    out = np.zeros(np.broadcast(x, y).shape)
    for _ in range(60):
        f = rng.uniform(0.02, 0.25)
        a = rng.uniform(0, 2 * np.pi)
        out += np.cos(2 * np.pi * f * (np.cos(a) * x + np.sin(a) * y) + rng.uniform(0, 2 * np.pi))
    return out


def _pair(disparity: float, h: int = 96, w: int = 320):
    """Rectified uint8 pair of a fronto-parallel plane at a constant disparity (right x = left x - d)."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    t_left = _texture(x, y)
    t_right = _texture(x + disparity, y)
    lo, hi = t_left.min(), t_left.max()
    scale = lambda t: np.clip(np.rint(20 + 215 * (t - lo) / (hi - lo)), 0, 255).astype(np.uint8)
    return scale(t_left), scale(t_right)


def _grid(h=96, w=320, step=12, margin=24):
    ys, xs = np.mgrid[margin:h - margin:step, margin + 40:w - margin:step]
    return np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)


@pytest.mark.parametrize("frac", [0.0, 0.2, 0.35, 0.5, 0.65, 0.8])
def test_refine_disparity_recovers_known_subpixel_shift(frac):
    d_true = 6.0 + frac
    left, right = _pair(d_true)
    xy = _grid()
    d, ok = refine_disparity(left, right, xy, np.full(len(xy), np.rint(d_true)), StereoConfig(subpixel="lk"))
    assert ok.mean() > 0.95
    err = d[ok] - d_true
    assert abs(err.mean()) < 0.01, err.mean()
    assert np.abs(err).max() < 0.1, np.abs(err).max()  # single 7x7 patches of a uint8 texture


def test_lk_subpixel_removes_pixel_locking_of_the_parabola():
    """Errors of match_epipolar by fractional disparity: the parabola leans towards integers, LK does not."""
    xy = _grid()
    lean = {"parabola": [], "lk": []}
    for frac in (0.15, 0.3, 0.7, 0.85):
        left, right = _pair(8.0 + frac)
        toward = -1.0 if frac < 0.5 else 1.0  # direction of the nearest integer
        for mode in lean:
            m = match_epipolar(left, right, xy, K, 0.5, StereoConfig(subpixel=mode, min_zncc=0.5))
            assert len(m) > 0.8 * len(xy)
            lean[mode].append(toward * np.mean(m.disparity_px - (8.0 + frac)))
    assert np.mean(lean["parabola"]) > 0.02  # the bias this option removes (measured 0.03-0.05 px)
    assert np.abs(lean["lk"]).max() < 0.01, lean["lk"]


def test_refine_disparity_rejects_patches_off_the_image_and_big_moves():
    left, right = _pair(5.3)
    xy = np.array([[1.0, 40.0], [200.0, 40.0], [200.0, 40.0]], np.float32)
    d, ok = refine_disparity(left, right, xy, np.array([5.0, 5.0, 8.0]), StereoConfig(lk_max_shift_px=1.0))
    assert not ok[0]  # the patch leaves the left image
    assert ok[1] and abs(d[1] - 5.3) < 0.05
    assert not ok[2]  # started 2.7 px off: converges further than lk_max_shift_px, or not at all
    d, ok = refine_disparity(left, right, np.zeros((0, 2), np.float32), np.zeros(0))
    assert d.shape == (0,) and ok.shape == (0,)


def test_stereo_subpixel_config_is_validated():
    with pytest.raises(InputError, match=r"stereo.subpixel: must be one of \('parabola', 'equiangular', 'lk'\), "
                                         r"got 'cubic'"):
        StereoConfig(subpixel="cubic")
    with pytest.raises(InputError, match=r"stereo.lk_iterations: must be in \[1, 50\], got 0"):
        StereoConfig(lk_iterations=0)
    with pytest.raises(InputError, match=r"stereo.lk_max_shift_px: must be > 0, got 0"):
        StereoConfig(lk_max_shift_px=0.0)


@pytest.mark.parametrize("mode", ["epipolar", "keypoints"])
def test_disparity_unbiased_on_generated_scenes(mode):
    """True disparities 2-10 px (half-KITTI car frames, exact depth): |mean error| < 0.05 px.

    Mismatches (|error| >= 1 px, another texture element) are counted apart: below 1 %."""
    from fpc_ros.eval.disparity_bias import summary, measure

    cfg = OdometryConfig(frontend="classical", threads=1, stereo=StereoConfig(mode=mode, subpixel="lk"))
    e = measure(mode, cfg, size=(620, 188), seeds=(0,), frames=(0, 20))
    s = summary(e, 2.0, 10.0)
    print(s)
    assert s["n"] > 300
    assert s["outlier_pct"] < 1.0
    assert abs(s["mean_in"]) < 0.05
    assert s["rms_in"] < 0.15
