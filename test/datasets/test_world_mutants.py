"""The generated worlds' primitives against hand-computed values: a parallelogram's and a triangle's dual basis,
normal, corners, bounding sphere and texel density, the fixed-light shade, surface groups, a box's faces (outward,
inward, with a bottom) and the dropping of degenerate patches."""
import numpy as np
import pytest

from fpc_ros.datasets.textures import TextureBank
from fpc_ros.datasets.world import Scene, SceneBuilder

BANK = TextureBank([np.full((8, 8), 0.5, np.float32)])


def _scene(builder, **kw):
    return builder.build(BANK, **kw)


def test_quad_and_triangle_geometry():
    b = SceneBuilder(light_dir=(0.0, 0.0, 2.0), ambient=0.5)
    b.quad((1.0, 2.0, 3.0), (2.0, 0.0, 0.0), (0.0, 4.0, 0.0), 0, 0.02, uv0=(5.0, 7.0), gain=0.8)
    b.triangle((0.0, 0.0, 0.0), (0.0, 0.0, 3.0), (0.0, 4.0, 0.0), 0, (1.0, 2.0), (4.0, 6.0), (11.0, 2.0))
    sc = _scene(b)
    assert len(sc) == 2 and sc.is_tri.tolist() == [False, True]
    assert sc.tex.dtype == np.int64 and sc.shade.dtype == np.float32 and sc.group.tolist() == [0, 1]
    # quad: uv per unit a and b are the edge lengths in texels
    np.testing.assert_allclose(sc.uv0[0], [5.0, 7.0])
    np.testing.assert_allclose(sc.uva[0], [100.0, 0.0])
    np.testing.assert_allclose(sc.uvb[0], [0.0, 200.0])
    np.testing.assert_allclose(sc.normal[0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(sc.corners[0], [[1, 2, 3], [3, 2, 3], [1, 6, 3], [3, 6, 3]])
    np.testing.assert_allclose(sc.centre[0], [2.0, 4.0, 3.0])
    assert sc.radius[0] == pytest.approx(np.sqrt(5.0))
    assert sc.texels_per_m[0] == pytest.approx(50.0)
    # shade: gain (ambient + (1 - ambient) max(0, n . light)), the light normalised: facing it, 0.8 * 1
    assert sc.shade[0] == pytest.approx(0.8)
    # triangle: e1 = p1 - p0 (z), e2 = p2 - p0 (y); normal z x y = -x (facing away from the light: ambient only)
    np.testing.assert_allclose(sc.e1[1], [0, 0, 3])
    np.testing.assert_allclose(sc.e2[1], [0, 4, 0])
    np.testing.assert_allclose(sc.uva[1], [3.0, 4.0])
    np.testing.assert_allclose(sc.uvb[1], [10.0, 0.0])
    np.testing.assert_allclose(sc.normal[1], [-1.0, 0.0, 0.0])
    assert sc.shade[1] == pytest.approx(0.5)
    np.testing.assert_allclose(sc.corners[1], [[0, 0, 0], [0, 0, 3], [0, 4, 0], [0, 0, 0]])
    np.testing.assert_allclose(sc.centre[1], [0.0, 1.0, 0.75])
    assert sc.radius[1] == pytest.approx(np.linalg.norm([0, 3.0, -0.75]))
    # texels per metre: sqrt(|uva| / |e1| * |uvb| / |e2|) = sqrt(5/3 * 10/4)
    assert sc.texels_per_m[1] == pytest.approx(np.sqrt(5 / 3 * 10 / 4), rel=1e-6)
    assert (sc.sky_tex, sc.sky_gain, sc.max_range_m) == (-1, 1.0, 150.0)


def test_dual_basis_recovers_the_patch_coordinates():
    rng = np.random.default_rng(0)
    b = SceneBuilder()
    for _ in range(20):
        b.quad(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), 0, 0.01)
    sc = _scene(b)
    a, c = rng.uniform(-1, 2, (2, 20))
    q = sc.p0 + a[:, None] * sc.e1 + c[:, None] * sc.e2
    np.testing.assert_allclose(np.einsum("ij,ij->i", sc.g1, q - sc.p0), a, atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,ij->i", sc.g2, q - sc.p0), c, atol=1e-9)
    n = np.cross(sc.e1, sc.e2)
    np.testing.assert_allclose(sc.normal, n / np.linalg.norm(n, axis=1)[:, None], atol=1e-12)
    for i in range(20):  # the bounding sphere: its radius reaches the farthest corner
        d = [np.linalg.norm(k - sc.centre[i]) for k in sc.corners[i]]
        assert sc.radius[i] == pytest.approx(max(d))


def test_shade_with_the_light_at_an_angle_and_the_default_light():
    b = SceneBuilder(light_dir=(3.0, 0.0, 4.0), ambient=0.25)
    b.quad((0, 0, 0), (1, 0, 0), (0, 1, 0), 0, 0.1, gain=2.0)  # up: n . l = 0.8
    b.quad((0, 0, 0), (0, 1, 0), (0, 0, 1), 0, 0.1)  # +x: n . l = 0.6
    b.quad((0, 0, 0), (0, 0, 1), (0, 1, 0), 0, 0.1)  # -x: n . l < 0, ambient
    sc = _scene(b)
    np.testing.assert_allclose(sc.shade, [2.0 * (0.25 + 0.75 * 0.8), 0.25 + 0.75 * 0.6, 0.25], rtol=1e-6)
    d = SceneBuilder()
    np.testing.assert_allclose(d.light, np.array([0.35, -0.25, 0.9]) / np.linalg.norm([0.35, -0.25, 0.9]))
    assert d.ambient == 0.55


def test_groups_shared_and_fresh():
    b = SceneBuilder()
    g = b.new_group()
    assert g == 0 and b.new_group() == 1
    b.quad((0, 0, 0), (1, 0, 0), (0, 1, 0), 0, 0.1, group=g)
    b.triangle((0, 0, 0), (1, 0, 0), (0, 1, 0), 0, (0, 0), (1, 0), (0, 1), group=g)
    b.quad((0, 0, 0), (1, 0, 0), (0, 1, 0), 0, 0.1)
    sc = _scene(b)
    assert sc.group.tolist() == [0, 0, 2] and sc.group.dtype == np.int64
    # a Scene made without groups gives every primitive its own
    z = np.zeros((2, 3))
    e1, e2 = np.array([[1.0, 0, 0]] * 2), np.array([[0, 1.0, 0]] * 2)
    sc = Scene(p0=z, e1=e1, e2=e2, is_tri=np.zeros(2, bool), tex=np.zeros(2, np.int64), uv0=np.zeros((2, 2)),
               uva=np.ones((2, 2)), uvb=np.ones((2, 2)), shade=np.ones(2, np.float32), bank=BANK)
    assert sc.group.tolist() == [0, 1]


@pytest.mark.parametrize("inward, bottom", [(False, False), (True, False), (False, True), (True, True)])
def test_box_faces(inward, bottom):
    b = SceneBuilder()
    yaw = 0.3
    b.box((1.0, -2.0, 0.5), (2.0, 1.0, 3.0), yaw, 0, 0.05, np.random.default_rng(0), inward=inward, bottom=bottom)
    sc = _scene(b)
    assert len(sc) == 5 + bottom and not sc.is_tri.any()
    centre = np.array([1.0, -2.0, 2.0])
    c, s = np.cos(yaw), np.sin(yaw)
    ax, ay, az = np.array([c, s, 0]), np.array([-s, c, 0]), np.array([0, 0, 1.0])
    # each face: its centre is half a size from the box's centre along its normal, which points out (in)
    half = {tuple(np.round(v, 9)): h for v, h in ((ax, 1.0), (-ax, 1.0), (ay, 0.5), (-ay, 0.5), (az, 1.5),
                                                  (-az, 1.5))}
    seen = []
    for i in range(len(sc)):
        n_out = -sc.normal[i] if inward else sc.normal[i]
        h = half[tuple(np.round(n_out, 9))]
        np.testing.assert_allclose(sc.centre[i], centre + h * n_out, atol=1e-9)
        seen.append(tuple(np.round(n_out, 6)))
    want = {tuple(np.round(v, 6)) for v in (ax, -ax, ay, -ay, az)} | ({tuple(np.round(-az, 6))} if bottom else set())
    assert set(seen) == want and len(seen) == len(want)
    # texture coordinates: texels at 0.05 m along each edge, random offsets in [0, 4096)
    np.testing.assert_allclose(np.linalg.norm(sc.uva, axis=1), np.linalg.norm(sc.e1, axis=1) / 0.05)
    np.testing.assert_allclose(np.linalg.norm(sc.uvb, axis=1), np.linalg.norm(sc.e2, axis=1) / 0.05)
    assert (sc.uv0 >= 0).all() and (sc.uv0 < 4096).all() and len(set(sc.uv0[:, 0])) == len(sc)


def test_build_drops_degenerate_patches():
    b = SceneBuilder()
    b.quad((0, 0, 0), (1, 0, 0), (2, 0, 0), 0, 0.1)  # parallel edges: no area
    b.quad((0, 0, 0), (1, 0, 0), (0, 1e-10, 0), 0, 0.1)  # area 1e-10, below 1e-9
    b.quad((0, 0, 0), (1, 0, 0), (0, 2e-9, 0), 0, 0.1, gain=0.5)  # area 2e-9, kept
    b.triangle((0, 0, 0), (1, 0, 0), (0, 1, 0), 0, (0, 0), (1, 0), (0, 1))
    sc = _scene(b, sky_tex=0, sky_gain=0.5, max_range_m=20.0)
    assert len(sc) == 2 and sc.is_tri.tolist() == [False, True]
    assert sc.group.tolist() == [2, 3]
    assert (sc.sky_tex, sc.sky_gain, sc.max_range_m) == (0, 0.5, 20.0)
