"""A vectorised numpy ray caster for the worlds of world.py.

Per-pixel ray directions ``d = (x_n, y_n, 1)`` in the camera frame are computed once
per camera (for a distorted camera by undistorting every raw pixel with cv2.undistortPoints,
so the raw image is exactly what that camera sees), so the hit parameter ``t`` of a ray is the
z-depth. Rays are grouped in 16x16 tiles; each primitive facing the camera and inside the
range is projected, clipped at the near plane, and intersected only with the tiles its
polygon may touch (bounding box and edge tests in normalised coordinates), near to far,
skipping tiles already covered by nearer surfaces: a z-buffer over rays, run in layers so that
one numpy pass handles one (primitive, tile) pair of every tile. Textures are sampled
trilinearly from mip levels chosen by each ray's footprint. ``supersample`` s >= 2 re-renders
the pixels on surface boundaries with s x s sub-rays (edge-adaptive antialiasing; about 1.3x
the cost of s = 1). The depth map is the z-depth of the surface hit by each pixel centre's ray.
"""
from __future__ import annotations

import time

import cv2
import numpy as np

from fpc_ros.datasets.world import Scene

TILE = 16
NEAR_M = 0.05
EPS_BARY = 2e-5


def _normalised(K: np.ndarray, D: np.ndarray | None, pts: np.ndarray) -> np.ndarray:
    """Raw pixel positions (N, 2) -> normalised ray coordinates (N, 2) (exact iterative undistortion)."""
    if D is not None and np.any(np.asarray(D) != 0):
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
        return cv2.undistortPointsIter(pts.reshape(-1, 1, 2), K, np.asarray(D, dtype=np.float64), None, None,
                                       crit).reshape(-1, 2)
    return np.stack([(pts[:, 0] - K[0, 2]) / K[0, 0], (pts[:, 1] - K[1, 2]) / K[1, 1]], axis=1)


class RayGrid:
    """Per-pixel rays of one camera, tiled. K (3, 3), D distortion (plumb_bob) or None, image size.

    supersample s >= 2 adds s x s sub-pixel rays per pixel, used where the primitive seen
    changes within a pixel's 3 x 3 neighbourhood (edge-adaptive antialiasing).
    """

    def __init__(self, K: np.ndarray, D: np.ndarray | None, width: int, height: int, supersample: int = 1):
        s = int(supersample)
        self.width, self.height, self.ss = w, h, _ = int(width), int(height), s
        vv, uu = np.mgrid[0:h, 0:w]
        pts = np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64)
        xn = _normalised(K, D, pts)
        xg, yg = xn[:, 0].reshape(h, w), xn[:, 1].reshape(h, w)
        # footprint of one pixel in normalised coordinates (geometric mean of the two pixel axes)
        du = np.hypot(np.gradient(xg, axis=1), np.gradient(yg, axis=1))
        dv = np.hypot(np.gradient(xg, axis=0), np.gradient(yg, axis=0))
        self.fp_image = np.sqrt(du * dv).astype(np.float32).ravel()  # (H W,)
        # tiles of TILE x TILE rays; pad by repeating the last row / column
        ty, tx = -(-h // TILE), -(-w // TILE)
        r = np.minimum(np.arange(ty * TILE), h - 1).reshape(ty, TILE)
        c = np.minimum(np.arange(tx * TILE), w - 1).reshape(tx, TILE)
        rows = np.broadcast_to(r[:, None, :, None], (ty, tx, TILE, TILE)).reshape(ty * tx, TILE * TILE)
        colsi = np.broadcast_to(c[None, :, None, :], (ty, tx, TILE, TILE)).reshape(ty * tx, TILE * TILE)
        self.flat_index = rows * w + colsi  # (T, P) index into the image
        xt, yt = xg.ravel()[self.flat_index], yg.ravel()[self.flat_index]
        self.rays = np.stack([xt, yt, np.ones_like(xt)], axis=-1).astype(np.float32)  # (T, P, 3)
        self.fp = self.fp_image[self.flat_index]
        self.tile_bounds = np.stack([xt.min(1), xt.max(1), yt.min(1), yt.max(1)], axis=1)
        self.bounds = (xt.min(), xt.max(), yt.min(), yt.max())
        self.n_tiles = self.rays.shape[0]
        if s > 1:
            off = (np.arange(s) + 0.5) / s - 0.5
            oy, ox = np.meshgrid(off, off, indexing="ij")
            sub = (pts[:, None, :] + np.stack([ox.ravel(), oy.ravel()], axis=1)[None]).reshape(-1, 2)
            xs = _normalised(K, D, sub).astype(np.float32)
            self.sub_x = xs[:, 0].reshape(h * w, s * s)
            self.sub_y = xs[:, 1].reshape(h * w, s * s)


def _clip_near(poly: np.ndarray) -> np.ndarray:
    """Clip a convex polygon (M, 3) in the camera frame to z >= NEAR_M (Sutherland-Hodgman)."""
    out = []
    for i in range(len(poly)):
        p, q = poly[i], poly[(i + 1) % len(poly)]
        pin, qin = p[2] >= NEAR_M, q[2] >= NEAR_M
        if pin:
            out.append(p)
        if pin != qin:
            out.append(p + (q - p) * ((NEAR_M - p[2]) / (q[2] - p[2])))
    return np.array(out) if out else np.zeros((0, 3))


MAX_POLY = 6  # a triangle or parallelogram clipped by one plane has at most 5 corners


def _project(scene: Scene, idx: np.ndarray, R: np.ndarray, C: np.ndarray):
    """Projected convex polygons of primitives idx, clipped at the near plane.

    Returns (polys (n, MAX_POLY, 2) normalised coords, the last corner repeated as padding;
    zmin (n,) smallest z-depth of the clipped polygon, NaN when wholly behind the camera).
    """
    corners_c = (scene.corners[idx] - C) @ R  # (n, 4, 3) in the camera frame
    ordered = corners_c[:, [0, 1, 3, 2]]  # parallelogram corners in order around it
    tri = scene.is_tri[idx]
    ordered[tri] = corners_c[tri][:, [0, 1, 2, 2]]  # (p0, p0+e1, p0+e2, p0+e2): a triangle
    z = ordered[..., 2]
    polys = np.empty((len(idx), MAX_POLY, 2))
    zmin = z.min(axis=1)
    front = zmin >= NEAR_M
    pf = ordered[front]
    xy = pf[..., :2] / pf[..., 2:3]
    polys[front] = np.concatenate([xy, np.repeat(xy[:, -1:], MAX_POLY - 4, axis=1)], axis=1)
    for k in np.flatnonzero(~front):
        if z[k].max() <= NEAR_M:
            zmin[k] = np.nan
            continue
        poly = _clip_near(ordered[k, :3] if tri[k] else ordered[k])
        xy = poly[:, :2] / poly[:, 2:3]
        polys[k, : len(xy)] = xy
        polys[k, len(xy):] = xy[-1]
        zmin[k] = poly[:, 2].min()
    return polys, zmin


def _pairs(polys: np.ndarray, tb: np.ndarray, chunk: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """(primitive, tile) pairs where a convex polygon (MAX_POLY, 2) may touch a tile (bounds x0 x1 y0 y1)."""
    lo, hi = polys.min(axis=1), polys.max(axis=1)
    e = np.roll(polys, -1, axis=1) - polys  # (n, M, 2) edges
    area2 = np.sum(polys[..., 0] * np.roll(polys[..., 1], -1, axis=1) - np.roll(polys[..., 0], -1, axis=1)
                   * polys[..., 1], axis=1)
    e *= np.where(area2 >= 0, 1.0, -1.0)[:, None, None]  # counter-clockwise: inside is left of each edge
    out_p, out_t = [], []
    for c in range(0, len(polys), chunk):
        sl = slice(c, c + chunk)
        box = ((tb[None, :, 1] >= lo[sl, None, 0]) & (tb[None, :, 0] <= hi[sl, None, 0])
               & (tb[None, :, 3] >= lo[sl, None, 1]) & (tb[None, :, 2] <= hi[sl, None, 1]))
        p, t = np.nonzero(box)
        if p.size == 0:
            continue
        ex, ey = e[c + p, :, 0], e[c + p, :, 1]  # (m, M)
        px = np.where(-ey > 0, tb[t, 1, None], tb[t, 0, None])  # tile corner that is most inside
        py = np.where(ex > 0, tb[t, 3, None], tb[t, 2, None])
        v = polys[c + p]
        keep = np.all(ex * (py - v[..., 1]) - ey * (px - v[..., 0]) >= -1e-9, axis=1)
        out_p.append(c + p[keep])
        out_t.append(t[keep])
    if not out_p:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_p), np.concatenate(out_t)


class _Clock:
    def __init__(self, out):
        self.out, self.t = out, time.thread_time()

    def __call__(self, name):
        if self.out is not None:
            t = time.thread_time()
            self.out[name] = self.out.get(name, 0.0) + t - self.t
            self.t = t


def render_view(scene: Scene, T_world_cam: np.ndarray, grid: RayGrid, aniso_weight: float = 0.6,
                cull: bool = True, timings: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Render one view: (radiance (H, W) float32 in [0, 1], z-depth (H, W) float32 metres, inf for sky).

    cull=False tests every primitive in range against every tile (slow; the reference for tests).
    timings, when given, receives the CPU seconds (this thread) spent in each stage.
    """
    clock = _Clock(timings)
    R = np.asarray(T_world_cam, dtype=np.float64)[:3, :3]
    C = np.asarray(T_world_cam, dtype=np.float64)[:3, 3]
    # cull: facing the camera, within range, not wholly behind it
    facing = np.einsum("ij,ij->i", scene.normal, C - scene.p0) > 1e-9
    near = np.linalg.norm(scene.centre - C, axis=1) - scene.radius < scene.max_range_m
    idx = np.flatnonzero(facing & near)
    polys, zmin = _project(scene, idx, R, C)
    keep = ~np.isnan(zmin)
    idx, polys, zmin = idx[keep], polys[keep], zmin[keep]

    # per-primitive plane data in the camera frame, for rays d = (x, y, 1):
    # z = c0 / (n.d), a = (al.d) / (n.d), b = (be.d) / (n.d), al = c0 g1 - a0 n, be = c0 g2 - b0 n
    p0c = (scene.p0[idx] - C) @ R
    nc, g1c, g2c = scene.normal[idx] @ R, scene.g1[idx] @ R, scene.g2[idx] @ R
    c0 = np.einsum("ij,ij->i", nc, p0c)
    a0 = np.einsum("ij,ij->i", g1c, p0c)
    b0 = np.einsum("ij,ij->i", g2c, p0c)
    size = float(scene.bank.size)
    uv0 = scene.uv0[idx] - np.floor(scene.uv0[idx] / size) * size  # textures wrap: keep float32 exact
    tab = np.concatenate([nc, c0[:, None], c0[:, None] * g1c - a0[:, None] * nc, c0[:, None] * g2c - b0[:, None] * nc,
                          uv0, scene.uva[idx], scene.uvb[idx], scene.texels_per_m[idx, None],
                          scene.shade[idx, None]], axis=1).astype(np.float32)  # (n, 18)
    tabT = np.ascontiguousarray(tab.T)
    tex_ids = scene.tex[idx]
    tri = scene.is_tri[idx]

    # (primitive, tile) pairs in layers: within a tile, primitives near to far; one layer touches
    # each tile at most once, so a layer is one conflict-free vectorised z-buffer update
    tb = grid.tile_bounds
    clock('project')
    if cull:
        pp, pt = _pairs(polys, tb)
    else:
        pp, pt = (a.ravel() for a in np.meshgrid(np.arange(len(idx)), np.arange(len(tb)), indexing="ij"))
    order = np.lexsort((zmin[pp], pt))
    pp, pt = pp[order], pt[order]
    first = np.searchsorted(pt, pt, side="left")
    rank = np.arange(pt.size) - first
    by_rank = np.argsort(rank, kind="stable")
    bounds = np.searchsorted(rank[by_rank], np.arange(rank.max() + 2 if rank.size else 1))

    clock('pairs')
    T, P = grid.n_tiles, grid.rays.shape[1]
    # the far clip plane: nothing beyond z = max_range_m (the sky, at infinity, is behind it)
    zbuf = np.full((T, P), scene.max_range_m, dtype=np.float32)
    hit = np.full((T, P), -1, dtype=np.intp)  # index into idx
    tile_zmax = np.full(T, scene.max_range_m)
    rx, ry = grid.rays[..., 0], grid.rays[..., 1]
    one = np.float32(1 + EPS_BARY)
    with np.errstate(divide="ignore", invalid="ignore"):
        for L in range(len(bounds) - 1):
            sel = by_rank[bounds[L]:bounds[L + 1]]
            k, tiles = pp[sel], pt[sel]
            vis = tile_zmax[tiles] > (zmin[k] if cull else -np.inf)  # else hidden behind what is drawn
            k, tiles = k[vis], tiles[vis]
            if tiles.size == 0:
                continue
            x, y = rx[tiles], ry[tiles]
            c = tab[k, :, None]
            inv = 1.0 / (c[:, 0] * x + c[:, 1] * y + c[:, 2])
            t = c[:, 3] * inv
            a = (c[:, 4] * x + c[:, 5] * y + c[:, 6]) * inv
            b = (c[:, 7] * x + c[:, 8] * y + c[:, 9]) * inv
            zt = zbuf[tiles]
            m = (t > NEAR_M) & (t < zt) & (a >= -EPS_BARY) & (b >= -EPS_BARY)
            m &= np.where(tri[k, None], a + b <= one, (a <= one) & (b <= one))
            zt = np.where(m, t, zt)
            zbuf[tiles] = zt
            hit[tiles] = np.where(m, k[:, None], hit[tiles])
            tile_zmax[tiles] = zt.max(axis=1)

    clock('zbuffer')
    # shading of every ray's nearest hit (barycentrics recomputed in one pass) and the sky
    h = hit >= 0
    val = np.empty((T, P), dtype=np.float32)
    zt, val[h] = _shade(scene, tabT, tex_ids, hit[h], rx[h], ry[h], grid.fp[h], aniso_weight)
    zbuf[h] = zt
    zbuf[~h] = np.inf
    if not h.all():
        val[~h] = _sky(scene, R, rx[~h], ry[~h], grid.fp[~h])
    clock('shade')
    # back to the image
    n = grid.width * grid.height
    img = np.empty(n, dtype=np.float32)
    depth = np.empty(n, dtype=np.float32)
    img[grid.flat_index] = val  # padded tiles write duplicates of the edge rays: same values
    depth[grid.flat_index] = zbuf
    if grid.ss > 1:
        hit_img = np.empty(n, dtype=np.intp)
        hit_img[grid.flat_index] = hit
        grp = np.append(scene.group[idx], -1)  # hit -1 (sky) -> group -1
        _antialias_edges(scene, R, grid, tab, tabT, tex_ids, tri, hit_img, np.take(grp, hit_img), img, depth,
                         aniso_weight)
    clock('antialias')
    return img.reshape(grid.height, grid.width), depth.reshape(grid.height, grid.width)


def _shade(scene, tabT, tex_ids, kk, x, y, fp, aniso_weight):
    """z-depth (K,) and radiance (K,) of rays (x, y, 1) (K,) hitting local primitives kk (K,)."""
    # np.take on contiguous per-primitive columns: several times faster than fancy indexing
    col = [np.take(tabT[j], kk) for j in range(len(tabT))]
    with np.errstate(divide="ignore", invalid="ignore"):
        qn = col[0] * x + col[1] * y + col[2]
        inv = 1.0 / qn
        z = col[3] * inv
        a = (col[4] * x + col[5] * y + col[6]) * inv
        b = (col[7] * x + col[8] * y + col[9]) * inv
    u = col[10] + a * col[12] + b * col[14]
    v = col[11] + a * col[13] + b * col[15]
    # footprint: minor axis z * fp; the major axis is longer by 1 / (|d| cos(incidence)) = 1 / |n.d|
    aniso = 1.0 / np.maximum(np.abs(qn), np.float32(1e-3))
    lod = np.log2(np.maximum(z * fp * col[16], np.float32(1e-6))) + np.float32(aniso_weight) * np.log2(aniso)
    return z, scene.bank.sample(np.take(tex_ids, kk), u, v, lod) * col[17]


def _sky(scene, R, x, y, fp):
    """Radiance (K,) of rays (x, y, 1) (K,) that hit nothing: the sky texture by world direction, or black."""
    if scene.sky_tex < 0:
        return np.zeros(x.shape, dtype=np.float32)
    Rf = R.astype(np.float32)
    dw = [Rf[i, 0] * x + Rf[i, 1] * y + Rf[i, 2] for i in range(3)]  # world directions
    horiz = np.hypot(dw[0], dw[1])
    az = np.arctan2(dw[1], dw[0])
    el = np.arctan2(dw[2], horiz)
    size = scene.bank.size
    su, sv = (az / (2 * np.pi) + 0.5) * size, (0.5 - el / np.pi) * size
    lod = np.log2(np.maximum(fp / np.hypot(horiz, dw[2]) * size / np.pi, 1e-6))
    return scene.sky_gain * scene.bank.sample(np.full(su.shape, scene.sky_tex), su, sv, lod)


def _antialias_edges(scene, R, grid, tab, tabT, tex_ids, tri, hit_img, group_img, img, depth, aniso_weight):
    """Re-render, with s x s sub-pixel rays, the pixels whose 3 x 3 neighbourhood sees several surfaces.

    Each sub-ray is intersected with the primitives seen in that neighbourhood (a sub-pixel
    detail no pixel centre hits is missed); the pixel's radiance is the mean over its sub-rays.
    img (H W,) is updated in place; depth stays that of the pixel centre's ray.
    """
    w, h = grid.width, grid.height
    gp = np.pad(group_img.reshape(h, w), 1, mode="edge")
    centre = gp[1:-1, 1:-1]
    offsets = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    is_edge = np.zeros((h, w), dtype=bool)
    for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1)):  # a boundary marks the pixels on both sides of it
        is_edge |= gp[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] != centre
    edge = np.flatnonzero(is_edge)
    if edge.size == 0:
        return
    hp = np.pad(hit_img.reshape(h, w), 1, mode="edge").ravel()
    er, ec = edge // w + 1, edge % w + 1
    cand = np.stack([np.take(hp, (er + dy) * (w + 2) + ec + dx) for dy, dx in offsets], axis=1)  # (E, 9)
    cand = cand[:, [4, 0, 1, 2, 3, 5, 6, 7, 8]]  # the pixel's own primitive first
    for j in range(1, 9):  # each primitive once per pixel
        cand[:, j] = np.where((cand[:, j:j + 1] == cand[:, :j]).any(axis=1), -1, cand[:, j])
    x = np.take(grid.sub_x, edge, axis=0)  # (E, S)
    y = np.take(grid.sub_y, edge, axis=0)
    best = np.full(x.shape, scene.max_range_m, dtype=np.float32)
    best_k = np.full(x.shape, -1, dtype=np.intp)
    one = np.float32(1 + EPS_BARY)
    with np.errstate(divide="ignore", invalid="ignore"):
        for j in range(9):
            rows = np.flatnonzero(cand[:, j] >= 0)
            if rows.size == 0:
                continue
            kj = cand[rows, j]
            c = [np.take(tab[:, i], kj)[:, None] for i in range(10)]
            xr, yr, br = x[rows], y[rows], best[rows]
            inv = 1.0 / (c[0] * xr + c[1] * yr + c[2])
            t = c[3] * inv
            a = (c[4] * xr + c[5] * yr + c[6]) * inv
            b = (c[7] * xr + c[8] * yr + c[9]) * inv
            m = (t > NEAR_M) & (t < br) & (a >= -EPS_BARY) & (b >= -EPS_BARY)
            m &= np.where(np.take(tri, kj)[:, None], a + b <= one, (a <= one) & (b <= one))
            best[rows] = np.where(m, t, br)
            best_k[rows] = np.where(m, kj[:, None], best_k[rows])
    fp = np.broadcast_to(np.take(grid.fp_image, edge)[:, None], x.shape)
    hitm = best_k >= 0
    # a sub-ray that misses every candidate sees the sky if the sky is in the neighbourhood; else it
    # fell on a primitive smaller than a pixel (far ground): it takes the pixel centre's value. The sky is near when a
    # pixel of the 3 x 3 neighbourhood saw it (not cand < 0: cand's -1 also marks a primitive seen twice)
    sky_near = np.stack([np.take(hp, (er + dy) * (w + 2) + ec + dx) < 0 for dy, dx in offsets], axis=1).any(axis=1)[:, None]
    sky = ~hitm & sky_near
    val = np.broadcast_to(img[edge][:, None], x.shape).copy()
    _, val[hitm] = _shade(scene, tabT, tex_ids, best_k[hitm], x[hitm], y[hitm], fp[hitm], aniso_weight)
    if sky.any():
        val[sky] = _sky(scene, R, x[sky], y[sky], fp[sky])
    img[edge] = val.mean(axis=1)
