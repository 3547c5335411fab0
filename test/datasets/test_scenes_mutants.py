"""The generated worlds do not change unnoticed: the figures measured on the synthetic car, highway and drone
sequences (docs/results) hold for these worlds. Each world's primitive counts, texture ids, summed geometry,
texture coordinates, shading, texels and path poses are compared with the values of the worlds as they are;
a deliberate change to a generator updates them here (and the figures measured on it are re-measured)."""
import functools

import numpy as np
import pytest

from fpc_ros.datasets.scenes import make_car_world, make_drone_world, make_highway_world

WORLDS = {
    # len, triangles, sum(tex), max(group), sky_tex, |p0|, |e1|, |e2|, |uv0|, |uva|, |uvb|, shade, |T(0, 1, 2.5 s)|,
    # summed level-0..n texels (low byte of each packed texel)
    "car": (lambda: make_car_world(0, 60.0, tex_size=128),
            [1742, 840, 6156, 625, 10, 221534.91646052856, 11251.152313741582, 15508.68327273312, 8124230.386476601,
             560368.646916045, 727517.799463111, 1351.398216664791, 51.897610004520786, 33563511.0]),
    "highway": (lambda: make_highway_world(0, 60.0, tex_size=128),
                [1702, 1302, 4165, 406, 10, 343082.9018719774, 53088.217875352304, 49438.29284551782,
                 8791931.914828442, 910666.9648660141, 809986.4589215503, 1510.7952951788902, 113.66855646660616,
                 33563511.0]),
    "drone": (lambda: make_drone_world(0, tex_size=128),
              [169, 0, 752, 168, -1, 1288.2679696046002, 292.4847587159916, 296.0224744458455, 711408.4848443399,
               45848.36141755128, 46038.2216667443, 118.95076575875282, 26.75959992844612, 28111334.0]),
}


def _fingerprint(sc, path):
    T = path.T_world_cam(np.array([0.0, 1.0, 2.5]))
    return [len(sc), int(sc.is_tri.sum()), int(sc.tex.sum()), int(sc.group.max()), int(sc.sky_tex),
            float(np.abs(sc.p0).sum()), float(np.abs(sc.e1).sum()), float(np.abs(sc.e2).sum()),
            float(np.abs(sc.uv0).sum()), float(np.abs(sc.uva).sum()), float(np.abs(sc.uvb).sum()),
            float(sc.shade.astype(np.float64).sum()), float(np.abs(T).sum()),
            float((sc.bank.packed & 0xFF).astype(np.float64).sum())]


@functools.lru_cache(maxsize=None)
def _world(kind):
    return WORLDS[kind][0]()


@pytest.mark.parametrize("kind", sorted(WORLDS))
def test_the_world_is_the_one_the_figures_were_measured_on(kind):
    want = WORLDS[kind][1]
    got = _fingerprint(*_world(kind))
    assert got[:5] == want[:5]
    np.testing.assert_allclose(got[5:], want[5:], rtol=1e-9)


def test_texture_bank_sky_id():
    """The bank's sky id is Scene's 'no sky' value (-1) without a sky, else the index of the sky texture, added
    last: the blobs texture mapped into [0.62, 0.98]."""
    from fpc_ros.datasets.scenes import _bank

    bank, sky = _bank(("rects", "bricks"), np.random.default_rng(3), 16, sky=False)
    assert sky == -1 and type(sky) is int and bank.offsets.shape[0] == 2
    bank, sky = _bank(("rects", "bricks"), np.random.default_rng(3), 16, sky=True)
    assert sky == 2 and bank.offsets.shape[0] == 3
    level0 = (bank.packed[bank.offsets[2, 0]:bank.offsets[2, 0] + 256] & 0xFF) / 255.0
    assert level0.min() >= 0.62 - 1 / 255 and level0.max() <= 0.98 + 1 / 255 and level0.max() - level0.min() > 0.2


def test_render_ranges_and_sky():
    """Each world's far clip (car 100 m, highway 260 m: its structure stands up to 150 m from the road, drone
    40 m: a closed hall) and sky (a textured one at gain 1 outdoors, none indoors)."""
    for kind, rng_m, sky in (("car", 100.0, 10), ("highway", 260.0, 10), ("drone", 40.0, -1)):
        sc, _ = _world(kind)
        assert (sc.max_range_m, sc.sky_tex, sc.sky_gain) == (rng_m, sky, 1.0)
