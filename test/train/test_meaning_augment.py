"""fpc_ros.train.augment: each photometric change alone (the others at probability 0) does what its name says."""
import dataclasses

import numpy as np
import pytest

from fpc_ros.train.augment import AugmentConfig, photometric

OFF = AugmentConfig(p_brightness=0, p_contrast=0, p_gamma=0, p_noise=0, p_blur=0, p_motion_blur=0, p_shade=0,
                    p_jpeg=0)


def _image(h=40, w=64):
    ys, xs = np.mgrid[0:h, 0:w]
    return (60 + 40 * np.sin(xs / 5.0) * np.cos(ys / 7.0) + xs).astype(np.uint8)


def test_nothing_on_is_the_image_itself():
    img = _image()
    assert np.array_equal(photometric(img, np.random.default_rng(0), OFF), img)


def test_brightness_adds_one_constant_within_its_range_of_either_sign():
    img = _image()
    cfg = dataclasses.replace(OFF, p_brightness=1.0, max_brightness=25.0)
    shifts = []
    for seed in range(8):
        d = photometric(img, np.random.default_rng(seed), cfg).astype(float) - img
        assert np.ptp(d) <= 1.0 and np.abs(d).max() <= 25.0
        shifts.append(d.mean())
    assert min(shifts) < -3 and max(shifts) > 3


def test_shade_darkens_along_a_linear_ramp_by_at_most_max_shade():
    img = np.full((40, 64), 200, np.uint8)
    cfg = dataclasses.replace(OFF, p_shade=1.0, max_shade=0.35)
    along_y = []
    for seed in range(6):
        f = photometric(img, np.random.default_rng(seed), cfg).astype(float) / 200.0
        assert f.max() == pytest.approx(1.0, abs=0.01)        # the ramp starts at 0: some pixel unchanged
        assert f.min() >= 1.0 - 0.35 - 0.01
        # linear in x and y
        ys, xs = np.mgrid[0:40, 0:64]
        A = np.c_[xs.ravel(), ys.ravel(), np.ones(xs.size)]
        res = f.ravel() - A @ np.linalg.lstsq(A, f.ravel(), rcond=None)[0]
        assert np.abs(res).max() < 0.01
        along_y.append(np.ptp(f[:, 32]))
    assert max(along_y) > 0.05            # the ramp's direction is any: some seeds shade along y

def test_noise_is_zero_mean_and_within_its_sigma():
    img = np.full((60, 80), 128, np.uint8)
    cfg = dataclasses.replace(OFF, p_noise=1.0, max_noise_sigma=6.0)
    sig = []
    for seed in range(6):
        d = photometric(img, np.random.default_rng(seed), cfg).astype(float) - 128
        assert abs(d.mean() + 0.5) < 0.3    # zero mean; the uint8 cast floors, which moves it by -0.5
        assert d.std() < 6.0 * 1.1
        sig.append(d.std())
    assert max(sig) > 1.0


@pytest.mark.parametrize("what", ["p_blur", "p_motion_blur"])
def test_blurs_keep_the_mean_and_lower_the_detail(what):
    img = _image(48, 72)
    cfg = dataclasses.replace(OFF, **{what: 1.0}, max_blur_sigma=1.2, max_motion_px=7)
    for seed in range(3):
        out = photometric(img, np.random.default_rng(seed), cfg).astype(float)
        core = (slice(8, -8), slice(8, -8))
        assert out[core].mean() == pytest.approx(img[core].astype(float).mean(), abs=1.0)
        assert np.abs(np.diff(out[core], axis=1)).mean() < np.abs(np.diff(img[core].astype(float), axis=1)).mean()


def test_jpeg_changes_the_image_a_little():
    img = _image()
    cfg = dataclasses.replace(OFF, p_jpeg=1.0)
    out = photometric(img, np.random.default_rng(0), cfg)
    assert out.shape == img.shape and out.dtype == np.uint8
    d = np.abs(out.astype(float) - img)
    assert 0 < d.mean() < 5
