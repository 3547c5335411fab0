"""The two generated worlds and the paths through them.

highway: the car world's road made wide and fast (20-30 m/s, turns at 20-30 deg/s) with its
       structure 20-150 m away (make_highway_world).
car:   a road with smooth turns (curvature smoothed piecewise constant, heading kept within
       +-80 deg of the start so the road never folds back on itself) and gentle slopes (grade
       < 5 %), flat cross-sections (road, sidewalks, verges), two rows of buildings per side
       with gaps, end walls, parked boxes and poles, a textured sky at infinity.
drone: a closed hall 14 x 10 x 5 m with panelled walls, floor and ceiling, boxes and pillars
       along the walls and low crates in the middle, below the flight volume.

World frame: x, y horizontal, z up. Every element comes from its own child of the seed, so a
longer sequence sees the same world and path as a shorter one with the same seed.
Paths return T_world_cam of the left (reference) camera's optical frame (x right, y down,
z forward) at times t (s).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpc_ros.datasets.textures import TextureBank, make_texture
from fpc_ros.datasets.world import Scene, SceneBuilder

#: columns: optical axes (x right, y down, z forward) expressed in forward-left-up axes
R_FLU_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

CAR_TEXTURES = ("asphalt", "panels", "blobs", "facade", "bricks", "rects", "facade", "bricks", "rects", "panels")
DRONE_TEXTURES = ("panels", "rects", "bricks", "blobs", "facade", "rects", "panels", "asphalt", "bricks", "blobs")


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def pose_from_ypr(p, yaw, pitch, roll) -> np.ndarray:
    """T_world_cam (4, 4) of a camera at p looking along a forward-left-up body yawed/pitched (nose down +)/rolled."""
    T = np.eye(4)
    T[:3, :3] = _rz(yaw) @ _ry(pitch) @ _rx(roll) @ R_FLU_CAM
    T[:3, 3] = p
    return T


def _children(seed: int, n: int) -> list[np.random.Generator]:
    return [np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(n)]


def _bank(styles, rng: np.random.Generator, size: int, sky: bool) -> tuple[TextureBank, int]:
    texs = [make_texture(st, np.random.default_rng(rng.integers(2 ** 63)), size) for st in styles]
    sky_id = -1
    if sky:
        t = make_texture("blobs", np.random.default_rng(rng.integers(2 ** 63)), size)
        texs.append(0.62 + 0.36 * t)
        sky_id = len(texs) - 1
    return TextureBank(texs), sky_id


# --------------------------------------------------------------------------------------- car
@dataclass
class Road:
    """Centre line sampled every ds metres from s0: position (N, 3), heading (N,) rad, grade angle (N,) rad."""

    s: np.ndarray
    xyz: np.ndarray
    heading: np.ndarray
    pitch: np.ndarray

    def at(self, s):
        """Interpolated (xyz (M, 3), heading (M,), pitch (M,), left normal (M, 3)) at arc lengths s (M,)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        xyz = np.stack([np.interp(s, self.s, self.xyz[:, i]) for i in range(3)], axis=1)
        h = np.interp(s, self.s, self.heading)
        p = np.interp(s, self.s, self.pitch)
        left = np.stack([-np.sin(h), np.cos(h), np.zeros_like(h)], axis=1)
        return xyz, h, p, left


def make_road(rng: np.random.Generator, length_m: float, s0: float = -80.0, ds: float = 0.5,
              straight_m=(40.0, 130.0), radius_m=(30.0, 70.0), angle_deg=(25.0, 85.0)) -> Road:
    """A smooth road: straights of straight_m, turns of radius_m through angle_deg, slopes from two
    long sinusoids (the defaults are the car world's)."""
    s = np.arange(s0, length_m + ds, ds)
    hills = [(rng.uniform(180, 420), rng.uniform(0.01, 0.022), rng.uniform(0, 2 * np.pi)) for _ in range(2)]
    kappa = np.zeros_like(s)
    pos, heading = 40.0, 0.0  # the first 120 m (from s0) are straight
    while pos < s[-1]:
        pos += rng.uniform(*straight_m)
        angle = np.radians(rng.uniform(*angle_deg)) * rng.choice([-1, 1])
        if abs(heading + angle) > np.radians(80):
            angle = -angle
        radius = rng.uniform(*radius_m)
        seg = abs(angle) * radius
        kappa[(s >= pos) & (s < pos + seg)] = np.sign(angle) / radius
        heading += angle
        pos += seg
    sig = 6.0 / ds  # smooth curvature onsets (clothoid-like transitions)
    g = np.arange(-int(3 * sig), int(3 * sig) + 1)
    ker = np.exp(-0.5 * (g / sig) ** 2)
    kappa = np.convolve(kappa, ker / ker.sum(), mode="same")
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * ds)])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (np.cos(psi[1:]) + np.cos(psi[:-1])) * ds)]) + s0
    y = np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(psi[1:]) + np.sin(psi[:-1])) * ds)])
    z = np.zeros_like(s)
    dz = np.zeros_like(s)
    for lam, grade, ph in hills:
        amp = grade * lam / (2 * np.pi)
        z += amp * np.sin(2 * np.pi * s / lam + ph)
        dz += grade * np.cos(2 * np.pi * s / lam + ph)
    return Road(s=s, xyz=np.stack([x, y, z], axis=1), heading=psi, pitch=np.arctan(dz))


@dataclass
class CarPath:
    """Forward motion along the road: speed v(t) = v0 + sum of slow sinusoids; small suspension motion."""

    road: Road
    v0: float
    dv: np.ndarray  # (2, 3) amplitude m/s, omega rad/s, phase
    wobble: np.ndarray  # (4, 3) for lateral offset, height, pitch, roll: amplitude, omega, phase
    lateral_m: float = -1.8
    height_m: float = 1.65

    def arc_length(self, t):
        t = np.asarray(t, dtype=float)
        s = self.v0 * t
        for a, w, ph in self.dv:
            s = s + (a / w) * (np.cos(ph) - np.cos(w * t + ph))
        return s

    def T_world_cam(self, t) -> np.ndarray:
        """(M, 4, 4) left-camera poses at times t (M,) seconds."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        xyz, h, p, left = self.road.at(self.arc_length(t))
        wob = [a * np.sin(w * t + ph) for a, w, ph in self.wobble]
        pos = xyz + (self.lateral_m + wob[0])[:, None] * left
        pos[:, 2] += self.height_m + wob[1]
        return np.stack([pose_from_ypr(pos[i], h[i], -p[i] + wob[2][i], wob[3][i]) for i in range(len(t))])


def make_car_world(seed: int, length_m: float, tex_size: int = 512) -> tuple[Scene, CarPath]:
    """The road world for a drive of about length_m metres, and the path along it."""
    r_road, r_tex, r_bl, r_br, r_path, *r_objs = _children(seed, 11)
    road = make_road(r_road, length_m + 200.0)
    bank, sky = _bank(CAR_TEXTURES, r_tex, tex_size, sky=True)
    b = SceneBuilder()
    # ground: flat cross-sections every 4 m, five strips (verge, sidewalk, road, sidewalk, verge)
    lat = np.array([-24.0, -9.0, -6.0, 6.0, 9.0, 24.0])
    strip_tex = [2, 1, 0, 1, 2]
    ss = np.arange(road.s[0], road.s[-1], 4.0)
    xyz, _, _, left = road.at(ss)
    texel = 0.02
    strip_group = [b.new_group() for _ in strip_tex]  # each strip is one continuous surface
    for i in range(len(ss) - 1):
        for j in range(5):
            pa, pb = xyz[i] + lat[j] * left[i], xyz[i] + lat[j + 1] * left[i]
            pc, pd = xyz[i + 1] + lat[j] * left[i + 1], xyz[i + 1] + lat[j + 1] * left[i + 1]
            uv = [q[:2] / texel for q in (pa, pb, pc, pd)]
            # counter-clockwise from above: forward, then left
            b.triangle(pa, pc, pb, strip_tex[j], uv[0], uv[2], uv[1], group=strip_group[j])
            b.triangle(pb, pc, pd, strip_tex[j], uv[1], uv[2], uv[3], group=strip_group[j])
    # buildings: a front row with gaps and a continuous back row, each side
    for side, rng in ((1.0, r_bl), (-1.0, r_br)):
        for row, (setback, gap_p, length, height) in enumerate(
                (((9.5, 14.0), 0.4, (8, 30), (5, 20)), ((19.0, 22.5), 0.0, (15, 40), (8, 26)))):
            s = road.s[0]
            while s < road.s[-1]:
                if rng.random() < gap_p:
                    s += rng.uniform(2, 10)
                L = rng.uniform(*length)
                if s + L > road.s[-1]:
                    break
                d, hgt = rng.uniform(*setback), rng.uniform(*height)
                tex, tx = int(rng.integers(3, len(CAR_TEXTURES))), rng.uniform(0.02, 0.03)
                gain = rng.uniform(0.8, 1.15)
                n = max(1, int(np.ceil(L / 4.0)))
                sq = np.linspace(s, s + L, n + 1)
                pts, _, _, lf = road.at(sq)
                base = pts + side * d * lf
                bottom = pts[:, 2].min() - 1.5
                top = pts[:, 2].max() + hgt
                u = rng.uniform(0, 4096)
                front = b.new_group()
                for k in range(n):
                    p0 = np.array([*base[k, :2], bottom])
                    p1 = np.array([*base[k + 1, :2], bottom])
                    e1, e2 = p1 - p0, np.array([0.0, 0.0, top - bottom])
                    if side > 0:  # visible side towards the road
                        b.quad(p0, e1, e2, tex, tx, uv0=(u, 0.0), gain=gain, group=front)
                    else:
                        # u runs the other way along -e1: mirror it so it stays continuous
                        b.quad(p1, -e1, e2, tex, tx, uv0=(-(u + np.linalg.norm(e1) / tx), 0.0), gain=gain,
                               group=front)
                    u += np.linalg.norm(e1) / tx
                depth = side * 8.0
                for k, sgn in ((0, -1.0), (n, 1.0)):  # end walls, facing along -/+ the road
                    p0 = np.array([*base[k, :2], bottom])
                    e1 = np.array([*(depth * lf[k, :2]), 0.0])
                    e2 = np.array([0.0, 0.0, top - bottom])
                    if sgn * side > 0:
                        b.quad(p0, e1, e2, tex, tx, uv0=(rng.uniform(0, 4096), 0.0), gain=0.9 * gain)
                    else:
                        b.quad(p0 + e1, -e1, e2, tex, tx, uv0=(rng.uniform(0, 4096), 0.0), gain=0.9 * gain)
                s += L
    # parked boxes by the kerb, poles and crates on the sidewalks
    r_iter = iter(r_objs)  # one generator per (kind, side): a longer road keeps the same prefix
    for kind, spacing, lateral, size in (
            ("parked", (6, 30), (4.6, 5.4), ((3.6, 4.8), (1.6, 1.9), (1.3, 1.7))),
            ("pole", (10, 35), (7.0, 8.5), ((0.2, 0.35), (0.2, 0.35), (3.0, 6.0))),
            ("crate", (15, 45), (6.5, 8.5), ((0.6, 2.5), (0.6, 2.0), (0.5, 2.2)))):
        for side in (1.0, -1.0):
            r_obj = next(r_iter)
            s = road.s[0] + r_obj.uniform(*spacing)
            while s < road.s[-1]:
                p, h, _, lf = road.at(s)
                c = p[0] + side * r_obj.uniform(*lateral) * lf[0]
                c[2] -= 0.2
                sz = np.array([r_obj.uniform(*size[0]), r_obj.uniform(*size[1]), r_obj.uniform(*size[2]) + 0.2])
                b.box(c, sz, h[0] + r_obj.uniform(-0.08, 0.08), int(r_obj.integers(1, len(CAR_TEXTURES))),
                      r_obj.uniform(0.008, 0.015), r_obj, gain=r_obj.uniform(0.7, 1.2))
                s += r_obj.uniform(*spacing)
    scene = b.build(bank, sky_tex=sky, sky_gain=1.0, max_range_m=100.0)
    path = CarPath(road=road, v0=r_path.uniform(9.0, 11.0),
                   dv=np.array([[r_path.uniform(0.6, 1.2), r_path.uniform(0.08, 0.15), r_path.uniform(0, 6.3)],
                                [r_path.uniform(0.2, 0.5), r_path.uniform(0.3, 0.6), r_path.uniform(0, 6.3)]]),
                   wobble=np.array([[0.25, r_path.uniform(0.1, 0.2), r_path.uniform(0, 6.3)],
                                    [0.01, r_path.uniform(2.0, 3.0), r_path.uniform(0, 6.3)],
                                    [np.radians(0.3), r_path.uniform(1.5, 2.5), r_path.uniform(0, 6.3)],
                                    [np.radians(0.2), r_path.uniform(1.0, 2.0), r_path.uniform(0, 6.3)]]))
    return scene, path


# ----------------------------------------------------------------------------------- highway
#: highway: speed (m/s) and yaw rate in the turns (deg/s); turn radius = speed / yaw rate
HIGHWAY_SPEED_MPS = (20.0, 30.0)
HIGHWAY_YAW_DEG_S = (20.0, 30.0)


def make_highway_world(seed: int, length_m: float, tex_size: int = 512) -> tuple[Scene, CarPath]:
    """Fast driving with far-field structure: a wide road at 20-30 m/s, turns at 20-30 deg/s, and
    buildings, hills and boxes standing 20-150 m from the road (little close structure but the road).

    The ground is one textured plane strip per side (the road, then verges out to 160 m); the
    structure is boxes of 6-60 m with their near face 20-150 m from the centre line."""
    r_road, r_tex, r_far, r_path, r_near = _children(seed, 5)
    v0 = r_path.uniform(*HIGHWAY_SPEED_MPS)
    # the path keeps v0 within +-1.5 m/s: radius = v / yaw rate gives the turn rates asked for
    yaw = np.radians(HIGHWAY_YAW_DEG_S)
    road = make_road(r_road, length_m + 300.0, s0=-200.0, ds=0.5, straight_m=(80.0, 220.0),
                     radius_m=(v0 / yaw[1], v0 / yaw[0]), angle_deg=(30.0, 80.0))
    bank, sky = _bank(CAR_TEXTURES, r_tex, tex_size, sky=True)
    b = SceneBuilder()
    lat = np.array([-160.0, -40.0, -14.0, -9.0, 9.0, 14.0, 40.0, 160.0])
    strip_tex = [2, 2, 1, 0, 1, 2, 2]
    texel = [0.12, 0.04, 0.02, 0.02, 0.02, 0.04, 0.12]
    ss = np.arange(road.s[0], road.s[-1], 6.0)
    xyz, _, _, left = road.at(ss)
    strip_group = [b.new_group() for _ in strip_tex]
    for i in range(len(ss) - 1):
        for j in range(len(strip_tex)):
            pa, pb = xyz[i] + lat[j] * left[i], xyz[i] + lat[j + 1] * left[i]
            pc, pd = xyz[i + 1] + lat[j] * left[i + 1], xyz[i + 1] + lat[j + 1] * left[i + 1]
            uv = [q[:2] / texel[j] for q in (pa, pb, pc, pd)]
            b.triangle(pa, pc, pb, strip_tex[j], uv[0], uv[2], uv[1], group=strip_group[j])
            b.triangle(pb, pc, pd, strip_tex[j], uv[1], uv[2], uv[3], group=strip_group[j])
    # far structure: boxes whose near face stands 20-150 m from the centre line, both sides
    s = road.s[0]
    while s < road.s[-1]:
        s += r_far.uniform(3.0, 12.0)
        side = r_far.choice([-1.0, 1.0])
        d = r_far.uniform(20.0, 150.0)
        p, h, _, lf = road.at(s)
        sz = np.array([r_far.uniform(6, 60), r_far.uniform(6, 40), r_far.uniform(4, 35) * (1 + d / 150.0)])
        c = p[0] + side * (d + sz[1] / 2) * lf[0]
        c[2] -= 1.0
        b.box(c, sz, h[0] + r_far.uniform(-0.5, 0.5), int(r_far.integers(3, len(CAR_TEXTURES))),
              r_far.uniform(0.04, 0.09), r_far, gain=r_far.uniform(0.75, 1.2))
    # a few posts beside the road (signs, lamps): the only close structure
    s = road.s[0]
    while s < road.s[-1]:
        s += r_near.uniform(25.0, 70.0)
        side = r_near.choice([-1.0, 1.0])
        p, h, _, lf = road.at(s)
        c = p[0] + side * r_near.uniform(10.0, 13.0) * lf[0]
        b.box(c, np.array([0.3, 0.3, r_near.uniform(5.0, 9.0)]), h[0], int(r_near.integers(1, len(CAR_TEXTURES))),
              0.01, r_near, gain=r_near.uniform(0.7, 1.2))
    scene = b.build(bank, sky_tex=sky, sky_gain=1.0, max_range_m=260.0)
    path = CarPath(road=road, v0=v0,
                   dv=np.array([[r_path.uniform(0.6, 1.0), r_path.uniform(0.08, 0.15), r_path.uniform(0, 6.3)],
                                [r_path.uniform(0.1, 0.4), r_path.uniform(0.3, 0.6), r_path.uniform(0, 6.3)]]),
                   wobble=np.array([[0.3, r_path.uniform(0.1, 0.2), r_path.uniform(0, 6.3)],
                                    [0.01, r_path.uniform(2.0, 3.0), r_path.uniform(0, 6.3)],
                                    [np.radians(0.3), r_path.uniform(1.5, 2.5), r_path.uniform(0, 6.3)],
                                    [np.radians(0.2), r_path.uniform(1.0, 2.0), r_path.uniform(0, 6.3)]]),
                   lateral_m=-5.0)
    return scene, path


# ------------------------------------------------------------------------------------- drone
ROOM = np.array([[-7.0, 7.0], [-5.0, 5.0], [0.0, 5.0]])


@dataclass
class DronePath:
    """Smooth 6-DoF flight: each of x, y, z, yaw, pitch, roll is an offset plus two sinusoids."""

    terms: np.ndarray  # (6, 2, 3): amplitude, omega rad/s, phase
    offset: np.ndarray  # (6,)

    def T_world_cam(self, t) -> np.ndarray:
        """(M, 4, 4) left-camera poses at times t (M,) seconds."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        q = self.offset[:, None] + np.einsum("ij,ijt->it", self.terms[..., 0],
                                             np.sin(self.terms[..., 1, None] * t + self.terms[..., 2, None]))
        return np.stack([pose_from_ypr(q[:3, i], q[3, i], q[4, i], q[5, i]) for i in range(len(t))])


def make_drone_world(seed: int, tex_size: int = 512) -> tuple[Scene, DronePath]:
    """The hall and a flight through it, clear of every obstacle (about 1 m and more)."""
    r_tex, r_wall, r_obj, r_path = _children(seed, 4)
    bank, _ = _bank(DRONE_TEXTURES, r_tex, tex_size, sky=False)
    b = SceneBuilder(light_dir=(0.3, 0.2, 1.0), ambient=0.6)
    (x0, x1), (y0, y1), (z0, z1) = ROOM
    nt = len(DRONE_TEXTURES)

    def panels(origin, ex, ey, nx, ny, texel):
        for i in range(nx):
            for j in range(ny):
                p = origin + ex * i / nx + ey * j / ny
                b.quad(p, ex / nx, ey / ny, int(r_wall.integers(0, nt)), texel * r_wall.uniform(0.8, 1.25),
                       uv0=tuple(r_wall.uniform(0, 4096, 2)), gain=r_wall.uniform(0.8, 1.15))

    X, Y, Z = np.array([x1 - x0, 0, 0]), np.array([0, y1 - y0, 0]), np.array([0, 0, z1 - z0])
    o = np.array([x0, y0, z0])
    panels(o, X, Y, 4, 3, 0.006)  # floor, seen from above
    panels(o + Z, Y, X, 2, 2, 0.01)  # ceiling, seen from below
    panels(o, Z, X, 2, 4, 0.007)  # wall y = y0, seen from +y
    panels(o + Y, X, Z, 4, 2, 0.007)  # wall y = y1
    panels(o, Y, Z, 3, 2, 0.007)  # wall x = x0
    panels(o + X, Z, Y, 2, 3, 0.007)  # wall x = x1
    # boxes and pillars in the band along the walls (outside |x| < 5, |y| < 3.5)
    for _ in range(16):
        sz = np.array([r_obj.uniform(0.4, 1.6), r_obj.uniform(0.4, 1.6), r_obj.uniform(0.4, 2.5)])
        if r_obj.random() < 0.5:
            c = np.array([r_obj.choice([-1, 1]) * r_obj.uniform(5.0 + sz.max() / 2, 6.9), r_obj.uniform(-4.5, 4.5), 0])
        else:
            c = np.array([r_obj.uniform(-6.5, 6.5), r_obj.choice([-1, 1]) * r_obj.uniform(3.5 + sz.max() / 2, 4.9), 0])
        b.box(c, sz, r_obj.uniform(-0.4, 0.4), int(r_obj.integers(0, nt)), r_obj.uniform(0.004, 0.008), r_obj,
              gain=r_obj.uniform(0.75, 1.2))
    for cx in (-5.6, 5.6):  # pillars
        b.box(np.array([cx, r_obj.uniform(-1, 1), 0]), np.array([0.5, 0.5, 5.0]), 0.0,
              int(r_obj.integers(0, nt)), 0.005, r_obj)
    for _ in range(7):  # low crates under the flight volume (its floor is 1.05 m)
        sz = np.array([r_obj.uniform(0.3, 1.0), r_obj.uniform(0.3, 1.0), r_obj.uniform(0.15, 0.55)])
        c = np.array([r_obj.uniform(-4.5, 4.5), r_obj.uniform(-3.0, 3.0), 0.0])
        b.box(c, sz, r_obj.uniform(0, np.pi), int(r_obj.integers(0, nt)), r_obj.uniform(0.003, 0.006), r_obj,
              gain=r_obj.uniform(0.75, 1.2))
    scene = b.build(bank, sky_tex=-1, max_range_m=40.0)
    u = r_path.uniform
    jit = lambda w: w * u(0.85, 1.15)
    terms = np.array([
        [[2.9, jit(0.22), u(0, 6.3)], [0.8, jit(0.57), u(0, 6.3)]],  # x: |x| <= 3.7
        [[1.9, jit(0.31), u(0, 6.3)], [0.5, jit(0.83), u(0, 6.3)]],  # y: |y| <= 2.4
        [[0.4, jit(0.40), u(0, 6.3)], [0.15, jit(1.1), u(0, 6.3)]],  # z: 1.05 .. 2.15
        [[1.3, jit(0.15), u(0, 6.3)], [0.35, jit(0.55), u(0, 6.3)]],  # yaw
        [[0.12, jit(0.35), u(0, 6.3)], [0.05, jit(1.3), u(0, 6.3)]],  # pitch (nose down +)
        [[0.12, jit(0.45), u(0, 6.3)], [0.04, jit(1.6), u(0, 6.3)]],  # roll
    ])
    path = DronePath(terms=terms, offset=np.array([0.0, 0.0, 1.6, u(-np.pi, np.pi), 0.12, 0.0]))
    return scene, path
