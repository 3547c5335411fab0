"""datasets/raycast.py on inputs where slips show: a camera with fx != fy, cx != cy and W != H, a rig turned by
a rotation that is not its own inverse and moved off the origin, and the sky seen through two differently
turned cameras along one world direction."""
import numpy as np
import pytest

from fpc_ros.core.geometry import make_T
from fpc_ros.datasets.raycast import RayGrid, _normalised, _sky, render_view
from fpc_ros.datasets.textures import TextureBank
from fpc_ros.datasets.world import SceneBuilder

W, H = 30, 18
FX, FY, CX, CY = 24.0, 15.0, 13.3, 9.6
K = np.array([[FX, 0, CX], [0, FY, CY], [0, 0, 1.0]])


def _rot(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    A = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * A + (1 - np.cos(angle)) * A @ A


R_WC = _rot((1.0, 2.0, 3.0), 0.6)  # R != R^T
C_W = np.array([4.0, -1.5, 2.0])


def test_pinhole_rays_use_fx_for_x_and_fy_for_y():
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    pts = np.stack([u.ravel(), v.ravel()], 1).astype(float)
    xn = _normalised(K, None, pts)
    np.testing.assert_allclose(xn[:, 0], (pts[:, 0] - CX) / FX)
    np.testing.assert_allclose(xn[:, 1], (pts[:, 1] - CY) / FY)
    g = RayGrid(K, None, W, H)
    # ray of image pixel (row r, column c): both tiles and the flat index agree with the pixel's position
    rays = np.empty((W * H, 3), np.float32)
    rays[g.flat_index.ravel()] = g.rays.reshape(-1, 3)
    np.testing.assert_allclose(rays[:, 0], (pts[:, 0] - CX) / FX, rtol=1e-6)
    np.testing.assert_allclose(rays[:, 1], (pts[:, 1] - CY) / FY, rtol=1e-6)
    np.testing.assert_allclose(g.fp_image, np.sqrt(1 / FX / FY), rtol=1e-6)  # geometric mean of the two axes


def _quad_in_camera(b, x0, x1, y0, y1, z, tex, R, C):
    """A quad spanning normalised x0..x1, y0..y1 at depth z in the camera (R, C), facing it, built in the world."""
    p0 = np.array([x0 * z, y0 * z, z])
    e1 = np.array([0.0, (y1 - y0) * z, 0.0])
    e2 = np.array([(x1 - x0) * z, 0.0, 0.0])
    b.quad(R @ p0 + C, R @ e1, R @ e2, tex, 0.01)


@pytest.mark.parametrize("cull", [True, False])
def test_a_turned_and_moved_camera_sees_its_quads_where_they_project(cull):
    b = SceneBuilder(light_dir=(0.0, 0.0, 1.0))
    _quad_in_camera(b, -0.45, 0.28, -0.33, 0.41, 3.0, 0, R_WC, C_W)
    _quad_in_camera(b, 0.05, 0.5, -0.6, -0.1, 1.5, 1, R_WC, C_W)  # nearer, overlapping the first
    bank = TextureBank([np.full((16, 16), v, np.float32) for v in (0.3, 0.8)])
    scene = b.build(bank, sky_tex=-1, max_range_m=20.0)
    img, depth = render_view(scene, make_T(R_WC, C_W), RayGrid(K, None, W, H), cull=cull)
    x = ((np.arange(W) - CX) / FX)[None, :]
    y = ((np.arange(H) - CY) / FY)[:, None]
    far = (x >= -0.45) & (x <= 0.28) & (y >= -0.33) & (y <= 0.41)
    near = (x >= 0.05) & (x <= 0.5) & (y >= -0.6) & (y <= -0.1)
    assert far.sum() > 50 and near.sum() > 20 and (far & near).sum() > 5 and (far & ~near).sum() > 20
    want = np.where(near, 1.5, np.where(far, 3.0, np.inf))
    np.testing.assert_allclose(depth, want, rtol=1e-5)
    assert (img[near] > img[far & ~near].max()).all() and (img[~(near | far)] == 0).all()


def test_a_quad_beyond_the_range_is_not_drawn_and_one_inside_it_is():
    for z, seen in ((9.5, True), (10.5, False)):
        b = SceneBuilder()
        _quad_in_camera(b, -0.2, 0.2, -0.2, 0.2, z, 0, R_WC, C_W)
        scene = b.build(TextureBank([np.full((16, 16), 0.5, np.float32)]), max_range_m=10.0)
        _, depth = render_view(scene, make_T(R_WC, C_W), RayGrid(K, None, W, H))
        assert np.isfinite(depth).any() == seen


def _sky_scene():
    v = np.linspace(0, 1, 64, dtype=np.float32)
    noise = np.random.default_rng(6).uniform(0, 0.5, (64, 64))
    tex = np.clip(0.5 * v[:, None] + noise, 0, 1).astype(np.float32)
    b = SceneBuilder()
    b.quad((100.0, 100.0, 100.0), (1.0, 0, 0), (0, 1.0, 0), 0, 0.1)  # far away, never in view here
    return b.build(TextureBank([tex]), sky_tex=0, sky_gain=0.8)


def test_the_sky_depends_on_the_world_direction_only():
    scene = _sky_scene()
    rng = np.random.default_rng(4)
    d_c = np.stack([rng.uniform(-0.6, 0.6, 40), rng.uniform(-0.6, 0.6, 40), np.ones(40)], 1)
    Q = _rot((0.3, -1.0, 0.4), 0.35)  # a second camera R2 = R Q: the same world ray is Q^T d in it
    d2 = d_c @ Q  # rows Q^T d
    assert (d2[:, 2] > 0.3).all()
    d2 = d2 / d2[:, 2:3]
    fp = np.full(40, 1e-7, np.float32)  # level 0 for both
    a = _sky(scene, R_WC, d_c[:, 0].astype(np.float32), d_c[:, 1].astype(np.float32), fp)
    b = _sky(scene, R_WC @ Q, d2[:, 0].astype(np.float32), d2[:, 1].astype(np.float32), fp)
    np.testing.assert_allclose(a, b, atol=3e-3)
    assert np.ptp(a) > 0.05  # the rays see different parts of the sky
    # a pixel's footprint fp (normalised units) spans the angle fp / |d| of its ray: the same world ray with
    # the same angular footprint reads the same (coarser) mip levels through either camera
    fp1 = np.full(40, 0.06, np.float32)
    fp2 = (0.06 * np.linalg.norm(d2, axis=1) / np.linalg.norm(d_c, axis=1)).astype(np.float32)
    a = _sky(scene, R_WC, d_c[:, 0].astype(np.float32), d_c[:, 1].astype(np.float32), fp1)
    b = _sky(scene, R_WC @ Q, d2[:, 0].astype(np.float32), d2[:, 1].astype(np.float32), fp2)
    np.testing.assert_allclose(a, b, atol=3e-3)


def test_up_is_the_top_of_the_sky_texture():
    from fpc_ros.datasets.scenes import pose_from_ypr

    rows = np.repeat(np.linspace(0.1, 0.9, 64, dtype=np.float32)[:, None], 64, axis=1)  # brighter downwards
    b = SceneBuilder()
    b.quad((100.0, 100.0, 100.0), (1.0, 0, 0), (0, 1.0, 0), 0, 0.1)
    scene = b.build(TextureBank([rows]), sky_tex=0, sky_gain=1.0)
    fp = np.full(1, 1e-7, np.float32)
    z = np.zeros(1, np.float32)
    seen = {}
    for el in (60.0, 20.0, -20.0, -60.0):  # the optical axis at that elevation (pitch is nose down +)
        R = pose_from_ypr(np.zeros(3), 0.7, -np.radians(el), 0.0)[:3, :3]
        seen[el] = float(_sky(scene, R, z, z, fp)[0])
    # elevation el looks at texture row (0.5 - el / 180) * 64: rows 0.1 + 0.8 * row / 63
    for el, v in seen.items():
        assert v == pytest.approx(0.1 + 0.8 * ((0.5 - el / 180) * 64 - 0.5) / 63, abs=0.01), el


def test_a_triangles_texture_coordinates_are_affine_in_its_two_edges():
    """Each pixel reads the texel uv0 + a (uv1 - uv0) + b (uv2 - uv0) of its barycentrics, with texture
    coordinates that mix u and v along both edges, at the mip level of its footprint."""
    F, C = 20.0, 19.5
    Kc = np.array([[F, 0, C], [0, F, C], [0, 0, 1.0]])
    rng = np.random.default_rng(8)
    tex = rng.uniform(0, 1, (32, 32)).astype(np.float32)
    bank = TextureBank([tex])
    uv0, uv1, uv2 = np.array([10.0, 3.0]), np.array([2.0, 30.0]), np.array([25.0, 12.0])
    b = SceneBuilder(light_dir=(0.0, 0.0, -1.0))  # facing the light: shade 1
    b.triangle((-1.0, -1.0, 2.0), (-1.0, 1.0, 2.0), (1.0, -1.0, 2.0), 0, uv0, uv1, uv2)
    scene = b.build(bank, sky_tex=-1)
    img, depth = render_view(scene, np.eye(4), RayGrid(Kc, None, 40, 40))
    xn = (np.arange(40) - C) / F
    x, y = np.meshgrid(xn, xn)
    a, bb = (2 * y + 1) / 2, (2 * x + 1) / 2  # p = p0 + a e1 + b e2, e1 = (0, 2, 0), e2 = (2, 0, 0)
    inside = (a > 0.02) & (bb > 0.02) & (a + bb < 0.98)
    uv = uv0 + a[inside][:, None] * (uv1 - uv0) + bb[inside][:, None] * (uv2 - uv0)
    tpm = np.sqrt(np.linalg.norm(uv1 - uv0) / 2 * np.linalg.norm(uv2 - uv0) / 2)
    lod = np.full(uv.shape[0], np.log2(2.0 * (1 / F) * tpm))  # z fp texels/m, seen head-on
    want = bank.sample(np.zeros(uv.shape[0], np.int64), uv[:, 0], uv[:, 1], lod)
    np.testing.assert_allclose(depth[inside], 2.0, rtol=1e-5)
    np.testing.assert_allclose(img[inside], want, atol=2e-3)


def test_a_floor_seen_at_a_slant_reads_coarser_mip_levels_by_its_anisotropy():
    """The footprint's mip level is log2(z fp texels/m) plus aniso_weight log2(1 / |n.d|): a floor seen at a
    slant (|n.d| < 1) is read from coarser levels than the distance alone gives."""
    F, C = 20.0, 19.5
    Kc = np.array([[F, 0, C], [0, F, C], [0, 0, 1.0]])
    tex = np.random.default_rng(9).uniform(0, 1, (64, 64)).astype(np.float32)
    bank = TextureBank([tex])
    texel = 0.05
    b = SceneBuilder()
    b.quad((-5.0, 1.0, -5.0), (10.0, 0.0, 0.0), (0.0, 0.0, 15.0), 0, texel, uv0=(3.0, 7.0))  # the floor y = 1
    scene = b.build(bank)
    img, depth = render_view(scene, np.eye(4), RayGrid(Kc, None, 40, 40), aniso_weight=0.6)
    xn = (np.arange(40) - C) / F
    x, y = np.meshgrid(xn, xn)
    with np.errstate(divide="ignore"):
        t = np.where(y > 0, 1.0 / y, np.inf)
    hit = (t < 9.0) & (np.abs(x * t) < 4.5)
    assert hit.sum() > 100
    X, Z = x[hit] * t[hit], t[hit]
    u = 3.0 + (X + 5.0) / texel
    v = 7.0 + (Z + 5.0) / texel
    lod = np.log2(Z * (1 / F) / texel) + 0.6 * np.log2(1.0 / y[hit])
    assert lod.max() - np.log2(Z * (1 / F) / texel).max() > 0.5  # the slant matters here
    want = bank.sample(np.zeros(hit.sum(), np.int64), u, v, lod) * scene.shade[0]
    np.testing.assert_allclose(depth[hit], Z, rtol=1e-5)
    np.testing.assert_allclose(img[hit], want, atol=3e-3)
