"""Generated sequences: SyntheticConfig's limits at their edges, its derived values (size, distortion, frame
period, label), the intrinsics scaled about the pixel corner, the frame cache's byte budget, the image model
(blur, gain, offset, noise, clipping) and the progress bars; tiny frames only."""
import cv2
import numpy as np
import pytest

from fpc_ros.datasets.raycast import render_view
from fpc_ros.datasets.synthetic import PRESETS, SyntheticConfig, _K, render_sequence, write_sequence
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


@pytest.mark.parametrize("kind", ["car", "drone"])
def test_render_applies_blur_gain_offset_and_noise_as_documented(kind):
    """Each image is the radiance blurred (Gaussian, replicated border), times 255 g, plus o, plus noise, rounded
    and clipped to 0..255; g = 1 + J U(-1, 1) and o = 40 J U(-1, 1) per frame (and per camera), the noise
    sigma-scaled standard normals, all drawn from the generator seeded by (seed, frame, 1) in that order."""
    J, sigma, blur = 0.9, 2.0, 0.7
    w, h = (64, 20) if kind == "car" else (48, 32)  # the presets' aspect ratios
    seq = render_sequence(SyntheticConfig(kind=kind, n_frames=4, width=w, height=h, texture_size=64, seed=2,
                                          brightness_jitter=J, brightness_per_camera=True, noise_sigma=sigma,
                                          blur_sigma_px=blur, supersample=1))
    r = seq.renderer
    saturated = 0
    for i in range(4):
        f = seq.render(i)
        T_l = r.T_world_cam0[i]
        rad = [render_view(r.scene, T_l, r.grid_left)[0], render_view(r.scene, T_l @ r.T_left_right, r.grid_right)[0]]
        rng = np.random.default_rng([2, i, 1])
        gains = [(1 + J * rng.uniform(-1, 1), 40 * J * rng.uniform(-1, 1)) for _ in range(2)]
        for got, rd, (g, o) in zip((f.left, f.right), rad, gains):
            img = cv2.GaussianBlur(rd, (0, 0), blur, borderType=cv2.BORDER_REPLICATE) * np.float32(255.0 * g) \
                + np.float32(o)
            img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(sigma)
            want = np.clip(np.rint(img), 0, 255).astype(np.uint8)
            np.testing.assert_array_equal(got, want, err_msg=f"frame {i}")
            saturated += int((got == 255).sum())
    assert saturated > 0  # some pixels clipped at 255


def test_progress_bars_only_when_asked(tmp_path, capsys):
    for kind, layout, w in (("car", "kitti", 64), ("drone", "euroc", 32)):
        cfg = SyntheticConfig(kind=kind, n_frames=2, width=w, height=20, texture_size=64, supersample=1, seed=2)
        write_sequence(cfg, tmp_path / f"{kind}_quiet")
        assert capsys.readouterr().err == ""
        write_sequence(cfg, tmp_path / f"{kind}_bar", progress=True)
        err = capsys.readouterr().err
        assert f"{layout}: 100%" in err and "2/2" in err and "frame/s" in err
