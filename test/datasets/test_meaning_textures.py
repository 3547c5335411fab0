"""datasets/textures.py: a texture wraps at its size along u and v independently (a lookup shifted by
different whole periods in u and in v, near or far from the origin, reads the same value), on textures that are
not symmetric."""
import numpy as np

from fpc_ros.datasets.textures import TextureBank


def test_lookups_wrap_independently_in_u_and_v():
    rng = np.random.default_rng(3)
    texs = [rng.uniform(0, 1, (32, 32)).astype(np.float32) for _ in range(2)]
    bank = TextureBank(texs)
    n = 200
    tid = rng.integers(0, 2, n)
    u, v = rng.uniform(0, 32, n), rng.uniform(0, 32, n)
    lvl = rng.uniform(0, bank.n_levels - 1, n)
    ref = bank.sample(tid, u, v, lvl)
    # far texture coordinates (a long road's texels): float32 alone would lose the fraction there
    for ku, kv in ((3, -2), (-5, 0), (0, 7), (40, 1), (0, 400_000), (-300_000, 5), (250_000, -250_000)):
        got = bank.sample(tid, u + ku * 32, v + kv * 32, lvl)
        np.testing.assert_allclose(got, ref, atol=2e-5, err_msg=f"{ku}, {kv}")
    # the texel centre (c + 0.5, r + 0.5) at level 0 reads row r (v), column c (u)
    r, c = 5, 21
    got = bank.sample(np.array([1]), np.array([c + 0.5 + 64.0]), np.array([r + 0.5 - 96.0]), np.zeros(1))
    assert abs(float(got[0]) - np.rint(texs[1][r, c] * 255) / 255) < 1e-6


def test_blobs_wider_than_half_a_small_texture_are_cut_to_it():
    from fpc_ros.datasets.textures import add_blobs

    tex = np.full((16, 16), 0.5)
    add_blobs(tex, np.random.default_rng(1), 4, 4.0, 6.0, 0.8)  # 3 sigma + 1 > 16 / 2: the window is 15 texels
    assert np.isfinite(tex).all() and np.abs(tex - 0.5).max() > 0.01
