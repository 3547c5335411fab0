"""The ray caster on worlds whose images are known by hand: a camera at the origin looking along +z at
fronto-parallel quads (depth = their distance, radiance = texture x shade, nearer ones hiding farther ones), a
triangle's half, a floor that reaches behind the camera (depth 1 / y_n: the near-plane clipping), the sky;
the pixel rays and footprints of a pinhole and of a distorted camera, and the near-plane clip."""
import math

import cv2
import numpy as np
import pytest

from fpc_ros.core.geometry import make_T
from fpc_ros.datasets.raycast import NEAR_M, TILE, RayGrid, _clip_near, _normalised, render_view
from fpc_ros.datasets.textures import TextureBank
from fpc_ros.datasets.world import SceneBuilder

W = H = 40
F, C = 20.0, 19.5
K = np.array([[F, 0, C], [0, F, C], [0, 0, 1.0]])
XN = (np.arange(W) - C) / F  # normalised x (and y) of each pixel centre


def _bank(*values):
    return TextureBank([np.full((16, 16), v, np.float32) for v in values])


def _texel(v):
    """The 8-bit texel the bank stores for a float32 texture value v."""
    return np.float32(np.rint(float(np.float32(v)) * 255.0) / 255.0)


def _front_quad(b, x0, x1, y0, y1, z, tex, **kw):
    """A quad at depth z over x0..x1, y0..y1 (camera = world frame), facing the camera (normal -z)."""
    b.quad((x0, y0, z), (0.0, y1 - y0, 0.0), (x1 - x0, 0.0, 0.0), tex, 0.01, **kw)


@pytest.mark.parametrize("cull", [True, False])
def test_fronto_parallel_quads_depth_radiance_and_occlusion(cull):
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0), ambient=0.5)  # the light behind the camera: shade = gain
    _front_quad(b, -1.0, 1.0, -1.0, 1.0, 2.0, 0, gain=0.9)  # spans x_n, y_n in [-0.5, 0.5]
    _front_quad(b, 0.0, 0.5, -0.5, 0.5, 1.0, 1)  # nearer: x_n in [0, 0.5], y_n in [-0.5, 0.5]
    scene = b.build(_bank(0.25, 0.75), sky_tex=-1)
    img, depth = render_view(scene, np.eye(4), RayGrid(K, None, W, H), cull=cull)
    assert img.shape == depth.shape == (H, W) and img.dtype == depth.dtype == np.float32
    far = (np.abs(XN)[None, :] <= 0.5) & (np.abs(XN)[:, None] <= 0.5)
    near = (XN[None, :] >= 0) & (XN[None, :] <= 0.5) & (np.abs(XN)[:, None] <= 0.5)
    want_d = np.where(near, 1.0, np.where(far, 2.0, np.inf))
    np.testing.assert_allclose(depth, want_d, rtol=1e-5)
    want_i = np.where(near, _texel(0.75), np.where(far, 0.9 * _texel(0.25), 0.0))
    np.testing.assert_allclose(img, want_i, atol=2e-6)


def test_a_triangle_covers_its_half_and_the_sky_is_its_texture():
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    # corners (-1, -1), (1, -1), (-1, 1) at z = 2, counter-clockwise seen from the camera
    b.triangle((-1.0, -1.0, 2.0), (-1.0, 1.0, 2.0), (1.0, -1.0, 2.0), 0, (0, 0), (0, 100), (100, 0))
    scene = b.build(_bank(0.5, 0.3), sky_tex=1, sky_gain=0.5)
    img, depth = render_view(scene, np.eye(4), RayGrid(K, None, W, H))
    x, y = XN[None, :], XN[:, None]
    inside = (x >= -0.5) & (y >= -0.5) & (x + y <= 0.0)
    assert inside.sum() > 100 and (~inside).sum() > 100
    np.testing.assert_allclose(depth[inside], 2.0, rtol=1e-5)
    assert np.isinf(depth[~inside]).all()
    np.testing.assert_allclose(img[inside], _texel(0.5), atol=2e-6)
    np.testing.assert_allclose(img[~inside], 0.5 * _texel(0.3), atol=2e-6)


def test_a_floor_behind_and_in_front_of_the_camera():
    b = SceneBuilder()
    b.quad((-5.0, 1.0, -5.0), (10.0, 0.0, 0.0), (0.0, 0.0, 15.0), 0, 0.01)  # y = 1 (below), z -5..10, normal -y
    scene = b.build(_bank(0.5))
    img, depth = render_view(scene, np.eye(4), RayGrid(K, None, W, H))
    for r in range(H):
        y = XN[r]
        t = 1.0 / y if y > 0 else np.inf
        hit = (t <= 10.0) & (np.abs(XN * t) <= 5.0)
        np.testing.assert_allclose(depth[r], np.where(hit, t, np.inf), rtol=1e-5, err_msg=str(r))
        assert (img[r][~hit] == 0).all() and (img[r][hit] > 0).all()


def test_pinhole_rays_tiles_and_footprint():
    g = RayGrid(K, None, 37, 21)
    ty, tx = -(-21 // TILE), -(-37 // TILE)
    assert g.n_tiles == ty * tx == 6 and g.rays.shape == (6, TILE * TILE, 3)
    # each tile's rays are the pixels of its 16 x 16 block, the last row / column repeated at the image's edge
    for t in range(g.n_tiles):
        r0, c0 = (t // tx) * TILE, (t % tx) * TILE
        rows = np.minimum(np.arange(r0, r0 + TILE), 20)
        cols = np.minimum(np.arange(c0, c0 + TILE), 36)
        want = (rows[:, None] * 37 + cols[None, :]).ravel()
        np.testing.assert_array_equal(g.flat_index[t], want)
        np.testing.assert_allclose(g.rays[t, :, 0], (want % 37 - C) / F, rtol=1e-6)
        np.testing.assert_allclose(g.rays[t, :, 1], (want // 37 - C) / F, rtol=1e-6)
        assert (g.rays[t, :, 2] == 1).all()
        np.testing.assert_allclose(g.tile_bounds[t], [g.rays[t, :, 0].min(), g.rays[t, :, 0].max(),
                                                      g.rays[t, :, 1].min(), g.rays[t, :, 1].max()])
    np.testing.assert_allclose(g.fp_image, 1.0 / F, rtol=1e-6)  # one pixel is 1 / f in normalised units
    np.testing.assert_allclose(g.bounds, [(0 - C) / F, (36 - C) / F, (0 - C) / F, (20 - C) / F], rtol=1e-6)


def test_supersampled_sub_rays():
    g = RayGrid(K, None, 20, 18, supersample=2)
    assert g.sub_x.shape == g.sub_y.shape == (20 * 18, 4)
    p = 5 * 20 + 7  # row 5, column 7
    np.testing.assert_allclose(sorted(g.sub_x[p]), np.array([6.75, 6.75, 7.25, 7.25]) / F - C / F, rtol=1e-6)
    np.testing.assert_allclose(sorted(g.sub_y[p]), np.array([4.75, 4.75, 5.25, 5.25]) / F - C / F, rtol=1e-6)
    assert not hasattr(RayGrid(K, None, 20, 18), "sub_x")


def test_distorted_rays_project_back_onto_their_pixels():
    D = np.array([-0.28, 0.07, 2e-4, 2e-5])
    pts = np.array([[0.0, 0.0], [39.0, 0.0], [13.0, 27.0], [39.0, 39.0]])
    xn = _normalised(K, D, pts)
    back, _ = cv2.projectPoints(np.hstack([xn, np.ones((4, 1))]), np.zeros(3), np.zeros(3), K, D)
    np.testing.assert_allclose(back.reshape(-1, 2), pts, atol=1e-6)
    assert np.abs(xn - (pts - C) / F).max() > 0.05  # really distorted
    np.testing.assert_allclose(_normalised(K, np.zeros(4), pts), (pts - C) / F)


def test_clip_near():
    sq = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, -1.0], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    out = _clip_near(sq)
    want = [[1.0, 0.0, NEAR_M], [1.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, NEAR_M]]
    np.testing.assert_allclose(out, want, atol=1e-12)
    assert _clip_near(sq * np.array([1, 1, -1]) - [0, 0, 2]).shape == (0, 3)  # wholly behind
    np.testing.assert_allclose(_clip_near(sq + [0, 0, 2]), sq + [0, 0, 2])  # wholly in front
    tri = np.array([[0.0, 0.0, 2.0], [1.0, 0.0, 2.0], [0.0, 1.0, 0.0]])
    out = _clip_near(tri)  # one corner behind: a quadrilateral
    assert len(out) == 4 and (out[:, 2] >= NEAR_M - 1e-12).all()


def test_a_moved_rig_in_a_moved_world_sees_the_same():
    """The two quads and the floor, world and camera moved by one rigid motion M: the same image and depth."""
    def world(M):
        b = SceneBuilder(light_dir=M[:3, :3] @ np.array([0.0, 0.0, -1.0]), ambient=0.5)
        tr = lambda p: M[:3, :3] @ np.asarray(p, float) + M[:3, 3]
        rot = lambda e: M[:3, :3] @ np.asarray(e, float)
        b.quad(tr((-1, -1, 2)), rot((0, 2, 0)), rot((2, 0, 0)), 0, 0.01, gain=0.9)
        b.quad(tr((0, -0.5, 1)), rot((0, 1, 0)), rot((0.5, 0, 0)), 1, 0.01)
        b.quad(tr((-5, 1, -5)), rot((10, 0, 0)), rot((0, 0, 15)), 0, 0.01)
        return b.build(_bank(0.25, 0.75), sky_tex=-1)

    M = make_T(cv2.Rodrigues(np.array([0.3, -0.5, 0.8]))[0], [4.0, -2.0, 7.0])
    grid = RayGrid(K, None, W, H)
    img0, d0 = render_view(world(np.eye(4)), np.eye(4), grid)
    img1, d1 = render_view(world(M), M, grid)
    assert np.isfinite(d0).sum() > 500
    np.testing.assert_allclose(d1, d0, rtol=1e-4)
    np.testing.assert_allclose(img1, img0, atol=1e-3)


@pytest.mark.parametrize("where", ["off_screen", "facing_away", "empty"])
def test_nothing_in_view_is_all_sky(where):
    b = SceneBuilder()
    if where == "off_screen":
        _front_quad(b, 10.0, 12.0, -1.0, 1.0, 2.0, 0)  # facing the camera, x_n 5..6: outside the image
    elif where == "facing_away":
        b.quad((-1.0, -1.0, 2.0), (2.0, 0.0, 0.0), (0.0, 2.0, 0.0), 0, 0.01)  # normal +z: its back seen
    else:
        b.quad((-1.0, -1.0, -2.0), (0.0, 2.0, 0.0), (2.0, 0.0, 0.0), 0, 0.01)  # behind the camera
    img, depth = render_view(b.build(_bank(0.5), sky_tex=-1), np.eye(4), RayGrid(K, None, W, H))
    assert np.isinf(depth).all() and (img == 0).all()


def test_a_quad_touching_tiles_at_their_last_ray_is_drawn_there():
    """Rays at exact binary fractions (f = 16, c = 19): the quad's top edge is the last ray row of the first tile
    row and its left edge the last ray column of the first tile column; culling must keep those tiles."""
    K16 = np.array([[16.0, 0, 19.0], [0, 16.0, 19.0], [0, 0, 1.0]])
    b = SceneBuilder()
    _front_quad(b, -0.5, 0.5, -0.5, 0.5, 2.0, 0)  # x_n, y_n in [-0.25, 0.25]: columns and rows 15..23
    scene = b.build(_bank(0.5))
    grid = RayGrid(K16, None, W, H)
    for cull in (True, False):
        _, depth = render_view(scene, np.eye(4), grid, cull=cull)
        hit = np.isfinite(depth)
        rows, cols = np.nonzero(hit)
        assert (rows.min(), rows.max(), cols.min(), cols.max()) == (15, 23, 15, 23), cull
        assert hit.sum() == 81


def test_far_texture_coordinates_wrap_exactly():
    """A texture offset of 2^20 periods changes nothing: the offset is taken off in float64 before float32 maths."""
    tex = np.random.default_rng(3).uniform(0.1, 0.9, (16, 16)).astype(np.float32)
    imgs = []
    for off in (0.0, 16.0 * 2 ** 20):
        b = SceneBuilder()
        _front_quad(b, -1.0, 1.0, -1.0, 1.0, 2.0, 0, uv0=(0.25 + off, 0.5 + off))
        imgs.append(render_view(b.build(TextureBank([tex])), np.eye(4), RayGrid(K, None, W, H))[0])
    assert np.ptp(imgs[0][np.isfinite(imgs[0]) & (imgs[0] > 0)]) > 0.05  # textured
    np.testing.assert_allclose(imgs[1], imgs[0], atol=1e-6)


def test_timings_name_every_stage():
    b = SceneBuilder()
    _front_quad(b, -1.0, 1.0, -1.0, 1.0, 2.0, 0)
    t = {}
    render_view(b.build(_bank(0.5)), np.eye(4), RayGrid(K, None, W, H, supersample=2), timings=t)
    assert sorted(t) == ["antialias", "pairs", "project", "shade", "zbuffer"]
    assert all(v >= 0 for v in t.values())


def test_the_sky_is_its_texture_by_world_direction():
    """Per sky ray: the world direction's azimuth and elevation index the sky texture (u = (az / 2 pi + 1/2)
    size, v = (1/2 - el / pi) size), at the mip level of the ray's angular footprint (the pixel footprint over
    |d|, in texels: size / pi per radian); a tilted, turned camera with a wide view."""
    size = 32
    sky = np.random.default_rng(8).uniform(0.1, 0.9, (size, size)).astype(np.float32)
    bank = TextureBank([np.full((size, size), 0.5, np.float32), sky])
    b = SceneBuilder()
    _front_quad(b, 50.0, 51.0, 50.0, 51.0, 2.0, 0)  # off screen: every ray sees the sky
    scene = b.build(bank, sky_tex=1, sky_gain=0.8)
    Kw = np.array([[12.0, 0, 19.5], [0, 12.0, 19.5], [0, 0, 1.0]])  # about 118 deg across
    T = make_T(cv2.Rodrigues(np.array([0.4, 0.2, -0.3]))[0], [1.0, 2.0, 3.0])
    grid = RayGrid(Kw, None, W, H)
    img, depth = render_view(scene, T, grid)
    assert np.isinf(depth).all()
    R = T[:3, :3]
    for r in range(0, H, 3):
        for c in range(0, W, 3):
            d = np.array([(c - 19.5) / 12.0, (r - 19.5) / 12.0, 1.0])
            w = R @ d
            az, el = math.atan2(w[1], w[0]), math.atan2(w[2], math.hypot(w[0], w[1]))
            lod = math.log2(max(grid.fp_image[r * W + c] / np.linalg.norm(d) * size / math.pi, 1e-6))
            want = 0.8 * bank.sample(np.array([1]), np.array([(az / (2 * math.pi) + 0.5) * size]),
                                     np.array([(0.5 - el / math.pi) * size]), np.array([lod]))[0]
            assert img[r, c] == pytest.approx(want, abs=2e-3), (r, c)


def test_supersampling_averages_the_sub_rays_at_an_edge():
    """s = 2: a pixel whose right sub-rays miss the quad's edge (x = 29.1 px, between the sub-rays at 28.75 and
    29.25) is half quad, half sky; its neighbour beyond the edge all sky; the quad is the scene's first
    primitive (index 0)."""
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    x1 = (29.1 - C) / F * 2.0  # at z = 2
    _front_quad(b, -1.0, x1, -1.0, 1.0, 2.0, 0, gain=0.9)
    scene = b.build(_bank(0.75, 0.25), sky_tex=1, sky_gain=1.0)
    img, _ = render_view(scene, np.eye(4), RayGrid(K, None, W, H, supersample=2))
    quad, sky = 0.9 * _texel(0.75), _texel(0.25)
    assert img[20, 27] == pytest.approx(quad, abs=2e-6) and img[20, 28] == pytest.approx(quad, abs=2e-6)
    assert img[20, 29] == pytest.approx((quad + sky) / 2, abs=2e-6)
    assert img[20, 30] == pytest.approx(sky, abs=2e-6)


def _px(u, z):
    """The world coordinate (camera = world frame) at depth z of pixel coordinate u (K above)."""
    return (u - C) / F * z


@pytest.mark.parametrize("side", [1, -1], ids=["top_left", "top_right"])
def test_supersampling_reaches_a_surface_only_a_top_corner_neighbour_sees(side):
    """s = 2: pixel (20, 20) sees the sky, its neighbour on the other side quad C (so it is an edge pixel) and only
    its top corner neighbour quad A (side 1: top-left, -1: its mirror image, top-right), whose corner (20 - 0.1
    side, 19.9 px) covers just the pixel's sub-ray on that side (20 - 0.25 side, 19.75): one quarter A, three
    quarters sky."""
    def x(u):
        return _px(20.0 + side * (u - 20.0), 2.0)

    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    (a0, a1), (c0, c1) = sorted((x(14.6), x(19.9))), sorted((x(20.6), x(26.0)))
    _front_quad(b, a0, a1, _px(14.6, 2.0), _px(19.9, 2.0), 2.0, 0)  # A
    _front_quad(b, c0, c1, _px(14.6, 2.0), _px(25.4, 2.0), 2.0, 1)  # C
    scene = b.build(_bank(0.75, 0.5, 0.25), sky_tex=2, sky_gain=1.0)
    img, depth = render_view(scene, np.eye(4), RayGrid(K, None, W, H, supersample=2))
    assert np.isinf(depth[20, 20]) and depth[19, 20 - side] == pytest.approx(2.0)
    assert depth[20, 20 + side] == pytest.approx(2.0)
    assert img[20, 20] == pytest.approx((_texel(0.75) + 3 * _texel(0.25)) / 4, abs=2e-6)


def test_supersampling_keeps_the_nearer_surface_when_a_farther_one_is_behind_it():
    """s = 2: quad A at z = 2 ends at x = 29.1 px in front of a wall B at z = 4 that fills the view; pixel 29's left
    sub-rays hit A (B behind it), its right ones B: half and half; a pixel inside A stays A."""
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    _front_quad(b, -1.0, _px(29.1, 2.0), -1.0, 1.0, 2.0, 0)  # A
    _front_quad(b, -5.0, 5.0, -5.0, 5.0, 4.0, 1)  # B
    scene = b.build(_bank(0.75, 0.25), sky_tex=-1)
    img, depth = render_view(scene, np.eye(4), RayGrid(K, None, W, H, supersample=2))
    a, w = _texel(0.75), _texel(0.25)
    assert depth[20, 29] == pytest.approx(2.0) and depth[20, 30] == pytest.approx(4.0)
    assert img[20, 28] == pytest.approx(a, abs=2e-6) and img[20, 29] == pytest.approx((a + w) / 2, abs=2e-6)
    assert img[20, 30] == pytest.approx(w, abs=2e-6)


def test_the_rays_are_float32():
    """The per-camera rays (and sub-rays) are stored as float32: half the memory of float64 for every camera of a
    sequence, and the z-buffer's arithmetic is float32 (the depth map's type)."""
    g = RayGrid(K, None, W, H, supersample=2)
    assert g.rays.dtype == g.sub_x.dtype == g.sub_y.dtype == g.fp.dtype == np.float32


def test_a_sub_ray_in_a_crack_takes_the_pixel_centres_value_when_no_pixel_near_sees_the_sky():
    """s = 2: quads A (to x = 29.1 px) and B (from 29.4 px) side by side at z = 2 leave a crack no pixel centre sees;
    pixel 29's right sub-rays fall into it. No pixel of its 3 x 3 neighbourhood sees the sky, so they take the pixel
    centre's value (A), not the sky's; at the quads' top edge, where the sky is near, the crack is sky."""
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    _front_quad(b, -1.0, _px(29.1, 2.0), _px(10.0, 2.0), 1.0, 2.0, 0)  # A: rows from 10 px
    _front_quad(b, _px(29.4, 2.0), 2.0, _px(10.0, 2.0), 1.0, 2.0, 1)  # B
    scene = b.build(_bank(0.75, 0.5, 0.25), sky_tex=2)
    img, depth = render_view(scene, np.eye(4), RayGrid(K, None, W, H, supersample=2))
    a, bb, sky = _texel(0.75), _texel(0.5), _texel(0.25)
    assert np.isfinite(depth[11:30, 28:31]).all()
    assert img[20, 28] == pytest.approx(a, abs=2e-6) and img[20, 30] == pytest.approx(bb, abs=2e-6)
    assert img[20, 29] == pytest.approx(a, abs=2e-6)
    # row 10 (the quads' top edge, y = 10 px: its upper sub-rays see the sky): the crack sub-ray is sky there
    assert np.isinf(depth[9, 29]) and img[10, 29] == pytest.approx((a + 3 * sky) / 4, abs=2e-6)


def test_a_sub_ray_on_an_edge_shared_by_two_neighbours_takes_the_upper_one():
    """s = 2, one plane z = 2: pixel (20, 20) sees quad L (to x = 20.1 px); to its right quad T (y to 20.25 px) above
    quad U (y from 20.25 px). Its sub-ray (20.25, 20.25) lies on the T / U edge and hits both at the same depth: the
    tie goes to the first in the neighbourhood's reading order (top row first), T. Its other right sub-ray is T,
    its left ones L."""
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    z = 2.0
    _front_quad(b, _px(14.0, z), _px(20.1, z), _px(15.0, z), _px(25.0, z), z, 0)  # L
    _front_quad(b, _px(20.2, z), _px(26.0, z), _px(15.0, z), _px(20.25, z), z, 1)  # T
    _front_quad(b, _px(20.2, z), _px(26.0, z), _px(20.25, z), _px(25.0, z), z, 2)  # U
    scene = b.build(_bank(0.75, 0.5, 0.25), sky_tex=-1)
    img, _ = render_view(scene, np.eye(4), RayGrid(K, None, W, H, supersample=2))
    assert img[19, 21] == pytest.approx(_texel(0.5), abs=2e-6) and img[21, 21] == pytest.approx(_texel(0.25), abs=2e-6)
    assert img[20, 20] == pytest.approx((_texel(0.75) + _texel(0.5)) / 2, abs=2e-6)


@pytest.mark.parametrize("cull", [True, False])
def test_a_ray_on_an_edge_shared_at_the_same_depth_sees_the_surface_built_first(cull):
    """One plane z = 2: quad T over rows up to y = 20 px and quad U from y = 20 px; row 20's rays hit both at the
    same depth and see T, the first built (no supersampling)."""
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    _front_quad(b, -1.0, 1.0, _px(10.0, 2.0), _px(20.0, 2.0), 2.0, 0)  # T
    _front_quad(b, -1.0, 1.0, _px(20.0, 2.0), _px(30.0, 2.0), 2.0, 1)  # U
    img, _ = render_view(b.build(_bank(0.75, 0.25), sky_tex=-1), np.eye(4), RayGrid(K, None, W, H), cull=cull)
    np.testing.assert_allclose(img[[19, 20, 21], 20], [_texel(0.75), _texel(0.75), _texel(0.25)], atol=2e-6)


def test_the_sky_can_be_texture_0():
    """sky_tex = 0 (the bank's first texture) is a sky, not the black void (only a negative id is)."""
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    _front_quad(b, -1.0, 0.0, -1.0, 1.0, 2.0, 1)
    img, depth = render_view(b.build(_bank(0.25, 0.75), sky_tex=0, sky_gain=0.8), np.eye(4), RayGrid(K, None, W, H))
    sky = np.isinf(depth)
    assert sky.sum() > 100 and (~sky).sum() > 100
    np.testing.assert_allclose(img[sky], 0.8 * _texel(0.25), atol=2e-6)
    np.testing.assert_allclose(img[~sky], _texel(0.75), atol=2e-6)


def test_supersampling_a_floors_far_edge_and_a_triangles_long_side():
    """s = 2 on tilted and triangular surfaces. A floor y = 1 m below the camera ends at z = 1.9 m: pixel (30, 35)'s
    centre ray (z = 20 / 10.5) passes beyond it, its lower sub-rays (z = 20 / 10.75) hit it: half floor, half sky.
    A triangle x_n + y_n <= 0.0125 at z = 2: pixel (20, 19)'s sub-ray (19.25, 20.25) is the only one past its long side
    (sum 0.025): three quarters triangle."""
    b = SceneBuilder()
    b.quad((-5.0, 1.0, 0.5), (10.0, 0.0, 0.0), (0.0, 0.0, 1.4), 0, 0.01)  # the floor, normal -y
    scene = b.build(_bank(0.5, 0.25), sky_tex=1)
    img, depth = render_view(scene, np.eye(4), RayGrid(K, None, W, H, supersample=2))
    assert np.isinf(depth[30, 35]) and depth[31, 35] == pytest.approx(20 / 11.5, rel=1e-5)
    floor = img[33, 35]
    assert floor > 0 and img[30, 35] == pytest.approx((floor + _texel(0.25)) / 2, abs=2e-6)
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    b.triangle((-1.0, -1.0, 2.0), (-1.0, 1.025, 2.0), (1.025, -1.0, 2.0), 0, (0, 0), (0, 100), (100, 0))
    img, depth = render_view(b.build(_bank(0.75, 0.25), sky_tex=1), np.eye(4), RayGrid(K, None, W, H, supersample=2))
    assert depth[20, 19] == pytest.approx(2.0) and np.isinf(depth[20, 20])
    assert img[20, 19] == pytest.approx((3 * _texel(0.75) + _texel(0.25)) / 4, abs=2e-6)


def test_the_sky_near_a_crack_is_looked_for_in_the_pixels_own_neighbourhood():
    """As the crack test above, with quad B starting lower (y = 18.5 px): the sky shows above B, up and to the right
    of pixel (20, 29), outside its 3 x 3 neighbourhood, which sees only A and B. Its crack sub-rays take A."""
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    _front_quad(b, -1.0, _px(29.1, 2.0), _px(10.0, 2.0), 1.0, 2.0, 0)  # A
    _front_quad(b, _px(29.4, 2.0), 2.0, _px(18.5, 2.0), 1.0, 2.0, 1)  # B
    scene = b.build(_bank(0.75, 0.5, 0.25), sky_tex=2)
    img, depth = render_view(scene, np.eye(4), RayGrid(K, None, W, H, supersample=2))
    assert np.isinf(depth[17, 32:35]).all() and np.isfinite(depth[19:22, 28:31]).all()
    assert img[20, 29] == pytest.approx(_texel(0.75), abs=2e-6)


def test_supersampling_reaches_a_strip_only_the_left_neighbours_see():
    """A strip Q (x 18.6 to 19.9 px, z = 2) before a wall (z = 3): of the pixels of row 20 only column 19's centre
    sees Q. Pixel (20, 20)'s left sub-rays (x = 19.75) hit it; its right ones the wall."""
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    _front_quad(b, -2.0, 2.0, -2.0, 2.0, 3.0, 1)  # the wall
    _front_quad(b, _px(18.6, 2.0), _px(19.9, 2.0), _px(10.0, 2.0), _px(30.0, 2.0), 2.0, 0)  # Q
    scene = b.build(_bank(0.75, 0.5), sky_tex=-1)
    img, depth = render_view(scene, np.eye(4), RayGrid(K, None, W, H, supersample=2))
    assert depth[20, 19] == pytest.approx(2.0) and depth[20, 18] == pytest.approx(3.0) == depth[20, 20]
    assert img[20, 20] == pytest.approx((_texel(0.75) + _texel(0.5)) / 2, abs=2e-6)


def test_timings_are_the_cpu_seconds_between_the_stages(monkeypatch):
    """With a stand-in thread clock that advances 0.25 s a reading, every stage reported took 0.25 s (one reading
    after the previous stage's)."""
    import fpc_ros.datasets.raycast as rc
    ticks = iter(np.arange(1000) * 0.25 + 100.0)
    monkeypatch.setattr(rc.time, "thread_time", lambda: float(next(ticks)))
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    _front_quad(b, -1.0, 1.0, -1.0, 1.0, 2.0, 0)
    timings: dict = {}
    render_view(b.build(_bank(0.75), sky_tex=-1), np.eye(4), RayGrid(K, None, W, H), timings=timings)
    assert timings and all(v == 0.25 for v in timings.values()), timings


def test_a_texture_follows_the_quads_edges():
    """A fronto-parallel quad whose first edge runs down the image (texture u along it) and second across (v): a
    texture that varies along u only gives an image that varies down a column and not along a row."""
    grad = np.tile((np.arange(16, dtype=np.float32) + 0.5) / 16, (16, 1))  # value by column (u)
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    b.quad((-1.0, -1.0, 2.0), (0.0, 2.0, 0.0), (2.0, 0.0, 0.0), 0, 0.2)  # 5 texels a metre: no minification
    img, _ = render_view(b.build(TextureBank([grad]), sky_tex=-1), np.eye(4), RayGrid(K, None, W, H))
    assert np.ptp(img[20, 11:29]) < 1e-6 and np.ptp(img[11:29, 20]) > 0.3  # the quad spans pixels 9.5 to 29.5


def test_timings_add_up_over_renders_into_one_dict(monkeypatch):
    """Two renders into the same timings dict: each stage holds the sum of both (0.25 s a reading each)."""
    import fpc_ros.datasets.raycast as rc
    ticks = iter(np.arange(1000) * 0.25)
    monkeypatch.setattr(rc.time, "thread_time", lambda: float(next(ticks)))
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))
    _front_quad(b, -1.0, 1.0, -1.0, 1.0, 2.0, 0)
    scene, timings = b.build(_bank(0.75), sky_tex=-1), {}
    for _ in range(2):
        render_view(scene, np.eye(4), RayGrid(K, None, W, H), timings=timings)
    assert timings and all(v == 0.5 for v in timings.values()), timings
