"""Generated sequences: SyntheticConfig's limits at their edges, its derived values (size, distortion, frame
period, label), the intrinsics scaled about the pixel corner, and the frame cache's byte budget; hand-computed
values, no rendering beyond a few tiny frames."""
import numpy as np
import pytest

from fpc_ros.datasets.synthetic import PRESETS, SyntheticConfig, _K, render_sequence
from fpc_ros.errors import InputError


@pytest.mark.parametrize("kw", [dict(width=16, height=16), dict(n_frames=1), dict(blur_sigma_px=0.0),
                                dict(blur_sigma_px=5.0), dict(noise_sigma=0.0), dict(brightness_jitter=0.0),
                                dict(brightness_jitter=0.999), dict(supersample=1), dict(supersample=4),
                                dict(texture_size=64), dict(kind="drone", distort=True),
                                dict(kind="car", distort=False)])
def test_config_limits_accept_their_edges(kw):
    SyntheticConfig(**kw)


@pytest.mark.parametrize("kw, text", [
    (dict(width=15, height=16), "width: must be >= 16 px, got 15"),
    (dict(width=16, height=15), "height: must be >= 16 px, got 15"),
    (dict(height=20), "width/height: give both or neither"),
    (dict(blur_sigma_px=-0.01), r"blur_sigma_px: must be in \[0, 5\] px"),
    (dict(blur_sigma_px=5.01), r"blur_sigma_px: must be in \[0, 5\] px"),
    (dict(brightness_jitter=1.0), r"brightness_jitter in \[0, 1\)"),
    (dict(brightness_jitter=-0.1), r"brightness_jitter in \[0, 1\)"),
    (dict(kind="highway", distort=True), "highway preset is a rectified pinhole pair"),
    (dict(supersample=5), "supersample: must be 1..4, got 5"),
    (dict(texture_size=32), "texture_size: must be a power of two >= 64, got 32"),
    (dict(texture_size=96), "texture_size: must be a power of two >= 64, got 96"),
])
def test_config_limits_refuse_beyond_them(kw, text):
    with pytest.raises(InputError, match=text):
        SyntheticConfig(**kw)


def test_derived_values():
    car = SyntheticConfig()
    assert car.size == (1241, 376) and car.period_ns == 100_000_000 and not car.distorted
    assert car.label == "synthetic_car_s0_1241x376_n100"
    d = SyntheticConfig(kind="drone", width=376, height=240, seed=3, n_frames=7)
    assert d.size == (376, 240) and d.period_ns == 50_000_000 and d.distorted
    assert d.label == "synthetic_drone_s3_376x240_n7"
    assert not SyntheticConfig(kind="drone", distort=False).distorted
    assert SyntheticConfig(kind="drone", distort=True).distorted
    assert SyntheticConfig(name="mine").label == "mine"
    assert SyntheticConfig(kind="highway").preset is PRESETS["highway"]


def test_intrinsics_scale_about_the_pixel_corner():
    # (c + 0.5) s - 0.5: the pixel centres' grid scales with the image
    K = _K((100.0, 80.0, 49.5, 29.5), 0.5, 0.25)
    np.testing.assert_allclose(K, [[50.0, 0.0, 24.5], [0.0, 20.0, 7.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(_K((100.0, 80.0, 49.5, 29.5), 1.0, 1.0), [[100, 0, 49.5], [0, 80, 29.5], [0, 0, 1]])


def test_the_frame_cache_keeps_what_its_byte_budget_holds():
    seq = render_sequence(SyntheticConfig(kind="drone", n_frames=3, width=32, height=20, texture_size=64,
                                          supersample=1))
    seq.cache_bytes = 2 * 2 * 32 * 20  # two frames' two images
    first = [seq.pair(i) for i in range(3)]
    assert sorted(seq._cache) == [0, 1]
    assert seq.pair(0)[0] is first[0][0]  # from the cache
    again = seq.pair(2)
    assert again[0] is not first[2][0]  # rendered afresh, the same image
    np.testing.assert_array_equal(again[0], first[2][0])
    assert first[0][0].shape == (20, 32) and first[0][0].dtype == np.uint8
