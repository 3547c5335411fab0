"""Procedural textures and the texture bank against references written here: a per-texel loop over the mip
pyramid and the packed neighbourhoods, a per-sample trilinear lookup, and the documented value ranges."""
import numpy as np
import pytest

from fpc_ros.datasets.textures import STYLES, TextureBank, add_rects, add_windows, band_noise, make_texture


def _pyramid(tex, n_levels):
    """Mip levels by an explicit 2x2 loop, quantised to 8 bits as the bank stores them."""
    lvl = np.clip(np.asarray(tex, dtype=np.float64), 0.0, 1.0)
    out = []
    for _ in range(n_levels):
        out.append(np.rint(lvl * 255.0))
        s = lvl.shape[0] // 2
        nxt = np.zeros((s, s))
        for i in range(s):
            for j in range(s):
                nxt[i, j] = (lvl[2 * i, 2 * j] + lvl[2 * i + 1, 2 * j] + lvl[2 * i, 2 * j + 1]
                             + lvl[2 * i + 1, 2 * j + 1]) / 4.0
        lvl = nxt
    return out


def _bilinear_ref(q, u, v, level):
    """Bilinear tap at texel centres (x + 0.5) of one quantised level, wrapping; u, v in level-0 texels."""
    s = q.shape[0]
    x, y = u / 2.0 ** level - 0.5, v / 2.0 ** level - 0.5
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - x0, y - y0
    t = lambda yy, xx: q[yy % s, xx % s]
    top = t(y0, x0) * (1 - fx) + t(y0, x0 + 1) * fx
    bot = t(y0 + 1, x0) * (1 - fx) + t(y0 + 1, x0 + 1) * fx
    return (top * (1 - fy) + bot * fy) / 255.0


def _textures(size, n, seed=0):
    rng = np.random.default_rng(seed)
    # values a little outside [0, 1] too: the bank clips them
    return [rng.uniform(-0.05, 1.05, (size, size)).astype(np.float32) for _ in range(n)]


def test_bank_levels_and_packed_neighbourhoods():
    texs = _textures(16, 3)
    bank = TextureBank(texs)
    assert bank.size == 16 and bank.n_levels == 3  # 16, 8, 4
    assert bank.offsets.shape == (3, 3) and bank.packed.dtype == np.uint32
    assert bank.packed.size == 3 * (256 + 64 + 16)
    pos = 0
    for i, t in enumerate(texs):
        for lv, q in enumerate(_pyramid(t, 3)):
            s = q.shape[0]
            assert bank.offsets[i, lv] == pos
            block = bank.packed[pos:pos + s * s].reshape(s, s)
            for y in range(s):
                for x in range(s):
                    want = (int(q[y, x]) | int(q[y, (x + 1) % s]) << 8 | int(q[(y + 1) % s, x]) << 16
                            | int(q[(y + 1) % s, (x + 1) % s]) << 24)
                    assert int(block[y, x]) == want, (i, lv, y, x)
            pos += s * s


def test_bank_sample_is_trilinear_with_wrapping():
    texs = _textures(16, 3, seed=1)
    bank = TextureBank(texs)
    pyr = [_pyramid(t, 3) for t in texs]
    rng = np.random.default_rng(2)
    k = 300
    tex_id = rng.integers(0, 3, k)
    u = rng.uniform(-40.0, 60.0, k)
    v = rng.uniform(-40.0, 60.0, k)
    level = rng.uniform(-1.0, 3.5, k)  # below 0 and above the last level (2) too
    level[:6] = [0.0, 1.0, 2.0, 0.5, 1.5, 2.0]
    got = bank.sample(tex_id, u, v, level)
    assert got.shape == (k,)
    for j in range(k):
        lv = min(max(level[j], 0.0), 2.0)
        l0 = min(int(lv), 1)
        f = lv - l0
        a = _bilinear_ref(pyr[tex_id[j]][l0], u[j], v[j], l0)
        b = _bilinear_ref(pyr[tex_id[j]][l0 + 1], u[j], v[j], l0 + 1)
        assert got[j] == pytest.approx(a + (b - a) * f, abs=2e-5), (j, tex_id[j], u[j], v[j], level[j])


def test_bank_sample_at_texel_centres_reads_the_texel():
    t = _textures(8, 1, seed=4)[0]
    bank = TextureBank([t])
    ys, xs = np.mgrid[0:8, 0:8]
    got = bank.sample(np.zeros(64, np.int64), xs.ravel() + 0.5, ys.ravel() + 0.5, np.zeros(64))
    np.testing.assert_allclose(got, np.rint(np.clip(t, 0, 1).ravel() * 255) / 255, atol=1e-6)
    # one period further (and before) is the same texel
    got2 = bank.sample(np.zeros(64, np.int64), xs.ravel() + 8.5, ys.ravel() - 7.5, np.zeros(64))
    np.testing.assert_allclose(got2, got, atol=1e-6)


@pytest.mark.parametrize("shapes", [[(12, 12)], [(16, 16), (8, 8)], [(16, 8)], [(16, 16), (16, 8)]])
def test_bank_refuses_textures_of_other_sizes(shapes):
    with pytest.raises(ValueError, match="power-of-two"):
        TextureBank([np.zeros(s, np.float32) for s in shapes])


def test_band_noise_zero_mean_unit_std_and_in_band():
    rng = np.random.default_rng(5)
    n = band_noise(rng, 64, 1 / 32, 1 / 4)
    assert n.shape == (64, 64)
    assert abs(n.mean()) < 1e-12 and n.std() == pytest.approx(1.0, rel=1e-9)
    # the same white noise filtered: the spectrum ratio follows the band, a 1/f amplitude centred (in log
    # frequency) on sqrt(lo hi) = 1/sqrt(128)
    white = np.fft.fft2(np.random.default_rng(5).standard_normal((64, 64)))
    ratio = np.abs(np.fft.fft2(n)) / np.abs(white)
    f_centre, f_hi = 1 / np.sqrt(128.0), 0.25
    band = lambda f: np.exp(-4 * 0.5 * (np.log(f / f_centre) / np.log(8.0)) ** 2) / f
    # fr = 8/64 (index (8, 0)) and fr = 16/64 (index (16, 0)) against fr = 4/64 (index (0, 4))
    for (i, j), f in (((8, 0), 8 / 64), ((16, 0), f_hi)):
        assert ratio[i, j] / ratio[0, 4] == pytest.approx(band(f) / band(4 / 64), rel=1e-9)
    assert ratio[0, 0] < 1e-9


@pytest.mark.parametrize("style", STYLES)
def test_make_texture_range_and_spread(style):
    """At 64 texels, the smallest SyntheticConfig.texture_size (the rects style failed there with numpy's
    'high - low < 0': its small rectangles' upper size, size / 24, fell below their lower size, 3)."""
    a = make_texture(style, np.random.default_rng(7), 64)
    b = make_texture(style, np.random.default_rng(7), 64)
    assert a.dtype == np.float32 and a.shape == (64, 64)
    np.testing.assert_array_equal(a, b)
    assert a.min() >= 0.0 and a.max() <= 1.0
    # the 0.5 and 99.5 percentiles are mapped to 0.08 and 0.92
    lo, hi = np.percentile(a.astype(np.float64), [0.5, 99.5])
    assert lo == pytest.approx(0.08, abs=1e-6) and hi == pytest.approx(0.92, abs=1e-6)


def test_make_texture_refuses_an_unknown_style():
    with pytest.raises(ValueError, match="'grass' is not one of"):
        make_texture("grass", np.random.default_rng(0), 16)


def test_add_rects_blends_wrapped_rectangles():
    """One rectangle at a time, replayed from the same draws: h, w = int(exp(U(log min, log max))) + 1 texels at
    (y0, x0), wrapping, blended with alpha a towards 0.5 + contrast * U(-0.5, 0.5); nothing else changes."""
    s, contrast = 16, 0.8
    for seed in range(12):
        tex = np.full((s, s), 0.3)
        add_rects(tex, np.random.default_rng(seed), 1, 3, 12, contrast, alpha_range=(0.6, 1.0))
        r = np.random.default_rng(seed)
        h, w = (np.exp(r.uniform(np.log(3), np.log(12), 2)).astype(int) + 1)
        y0, x0 = r.integers(0, s, 2)
        a = r.uniform(0.6, 1.0)
        val = (1 - a) * 0.3 + a * (0.5 + contrast * r.uniform(-0.5, 0.5))
        want = np.full((s, s), 0.3)
        for y in range(y0, y0 + min(h, s)):
            for x in range(x0, x0 + min(w, s)):
                want[y % s, x % s] = val
        np.testing.assert_allclose(tex, want, rtol=0, atol=1e-12, err_msg=str(seed))
    # an upper size below the lower one (a small texture) gives rectangles of the lower size
    tex = np.zeros((s, s))
    add_rects(tex, np.random.default_rng(0), 1, 3, 2.5, 1.0, alpha_range=(1.0, 1.0))
    rows, cols = np.nonzero(tex != 0)
    assert len(set(rows)) == 4 and len(set(cols)) == 4


def test_add_windows_frame_pane_and_bar():
    """One window at a time, replayed from the same draws (size, place, frame width, frame tone, the pane's
    reflection noise and tone, whether a glazing bar): the frame's ring, the pane (its tone plus 0.08 x the
    reflections, tiled from the pane's corner) and the bar across the middle row(s), wrapping; nothing else."""
    s, contrast = 64, 0.7
    bars = 0
    for seed in range(10):
        tex = np.full((s, s), -1.0)
        add_windows(tex, np.random.default_rng(seed), 1, contrast)
        r = np.random.default_rng(seed)
        h, w = int(r.uniform(0.06, 0.2) * s), int(r.uniform(0.05, 0.15) * s)
        y0, x0 = (int(v) for v in r.integers(0, s, 2))
        f = max(2, int(r.uniform(0.06, 0.15) * min(h, w)))
        frame = 0.5 + contrast * r.uniform(0.1, 0.5)
        refl = band_noise(r, 64, 1 / 32, 1 / 4)
        pane = 0.5 - contrast * r.uniform(0.2, 0.5)
        bar = r.random() < 0.7
        bars += bar
        want = np.full((s, s), -1.0)
        for dy in range(h):
            for dx in range(w):
                inside = f <= dy < h - f and f <= dx < w - f
                want[(y0 + dy) % s, (x0 + dx) % s] = pane + 0.08 * refl[dy - f, dx - f] if inside else frame
        if bar:
            for dy in range(max(f // 2, 1)):
                for dx in range(w):
                    want[(y0 + h // 2 + dy) % s, (x0 + dx) % s] = 0.5 + contrast * 0.3
        np.testing.assert_allclose(tex, want, rtol=0, atol=1e-12, err_msg=str(seed))
    assert 0 < bars < 10  # both cases met
