"""Supervision from geometry: image pairs whose every pixel's correspondence is known exactly.

Two sources, one sample format:

- **Rendered pairs** (:class:`GeoPairs`): frames of generated stereo sequences (car, highway, drone
  worlds of ``fpc_ros.datasets.synthetic``) whose surfaces carry real photos as textures. A pixel's
  correspondence in another frame (a later frame, the other camera, or both) comes from the
  renderer's exact z-depth and poses; it is invalid where the point leaves the other view or is
  hidden there (the other view's depth disagrees: an occlusion).
- **Real photos under homographies** (:class:`PhotoRepeatPairs`): a crop of a training photo and its
  warp by a random homography, both photometrically augmented independently.

Targets are *repeatable corners*: Harris corners found on each image as the network sees it
(goodFeaturesToTrack's selection), kept only where the other image has a Harris corner within
``repeat_eps_px`` of the true correspondence; corners without a partner become negatives, and
pixels without a valid correspondence carry no loss. The training step adds the network's own
peaks that are repeatable under the same correspondence (``losses.geometry_loss``), so the teacher
is a warm start and the geometry decides what a keypoint is.

Sample: (image1, target1, mask1, image2, target2, mask2) each (1, H, W) float32, and map12 (H, W, 2)
float32: the pixel (x, y) of image 2 that pixel (x, y) of image 1 shows, NaN where invalid.
"""
from __future__ import annotations

import copy
import io
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from fpc_ros.core.fileio import write_bytes_atomic
from fpc_ros.datasets.synthetic import SyntheticConfig, SyntheticRenderer
from fpc_ros.datasets.textures import TextureBank
from fpc_ros.errors import DatasetError, InputError
from fpc_ros.train.augment import AugmentConfig, photometric
from fpc_ros.train.data import PAIR_H, CropConfig, crop_harris_points, points_mask, random_crop
from fpc_ros.train.homography import random_homography, warp_image


@dataclass(frozen=True)
class GeoConfig:
    """What the rendered pairs are made of and how their targets are found."""

    #: a corner is repeatable when the other image has one this close to its true correspondence
    repeat_eps_px: float = 2.0
    #: a correspondence is occluded when the other view's depth is this much nearer (relative)
    occlusion_rel: float = 0.03
    #: largest frame gap of a temporal pair (a gap is drawn uniformly in 1..max_gap)
    max_gap: int = 4
    #: probability that the pair's second image is the other camera (stereo, or stereo + time)
    p_other_camera: float = 0.4
    #: pixels within this distance of the crop border carry no loss (the network's padding)
    border_px: int = 4


# --- rendering -----------------------------------------------------------------------------------
#: render sizes (width, height) per world: about 0.4x the presets, aspect kept, pinhole
RENDER_SIZES = {"car": (512, 160), "highway": (512, 160), "drone": (320, 224)}


def texture_of(bank: TextureBank, i: int) -> np.ndarray:
    """Level 0 of texture i of a bank as (size, size) float32 in [0, 1]."""
    n = bank.size * bank.size
    q = bank.packed[bank.offsets[i, 0]: bank.offsets[i, 0] + n] & np.uint32(0xFF)
    return (q.astype(np.float32) / 255.0).reshape(bank.size, bank.size)


def photo_bank(bank: TextureBank, keep: set[int], photos: list[np.ndarray], rng: np.random.Generator) -> TextureBank:
    """A bank like ``bank`` whose textures are random square crops of ``photos`` (gray uint8), except
    the ids in ``keep`` (the sky), which stay as they are."""
    size = bank.size
    texs = []
    for i in range(len(bank.offsets)):
        if i in keep:
            texs.append(texture_of(bank, i))
            continue
        p = photos[int(rng.integers(len(photos)))]
        s = min(p.shape)
        y0, x0 = int(rng.integers(p.shape[0] - s + 1)), int(rng.integers(p.shape[1] - s + 1))
        t = cv2.resize(p[y0:y0 + s, x0:x0 + s], (size, size), interpolation=cv2.INTER_AREA)
        texs.append(t.astype(np.float32) / 255.0)
    return TextureBank(texs)


def render_geo_sequence(kind: str, seed: int, n_frames: int, photos: list[np.ndarray], out: Path,
                        noise_sigma: float = 2.0, brightness_jitter: float = 0.15) -> Path:
    """Render one sequence with photo textures and write its images, depths, intrinsics and poses to
    ``out`` (npz): left/right (N, H, W) uint8, depth_left/depth_right (N, H, W) float16 m (inf: sky),
    K_left/K_right (3, 3), T_left/T_right (N, 4, 4) T_world_cam."""
    if kind not in RENDER_SIZES:
        raise InputError(f"render_geo_sequence: kind '{kind}' is not one of {sorted(RENDER_SIZES)}")
    w, h = RENDER_SIZES[kind]
    cfg = SyntheticConfig(kind=kind, n_frames=n_frames, width=w, height=h, seed=seed, noise_sigma=noise_sigma,
                          brightness_jitter=brightness_jitter, brightness_per_camera=True, distort=False)
    r = SyntheticRenderer(cfg)
    scene = copy.copy(r.scene)  # the world is cached per process: never change the cached one
    scene.bank = photo_bank(scene.bank, {scene.sky_tex} if scene.sky_tex >= 0 else set(), photos,
                            np.random.default_rng([seed, 7]))
    r.scene = scene
    frames = [r.render(i) for i in range(n_frames)]
    arrays = {
        "left": np.stack([f.left for f in frames]), "right": np.stack([f.right for f in frames]),
        "depth_left": np.stack([f.depth_left for f in frames]).astype(np.float16),
        "depth_right": np.stack([f.depth_right for f in frames]).astype(np.float16),
        "K_left": r.K0, "K_right": r.K1, "T_left": np.stack([f.T_world_left for f in frames]),
        "T_right": np.stack([f.T_world_right for f in frames]),
    }
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    write_bytes_atomic(out, buf.getvalue())
    return out


# --- correspondence ------------------------------------------------------------------------------
def correspondence(depth_a: np.ndarray, K: np.ndarray, T_world_a: np.ndarray, depth_b: np.ndarray,
                   T_world_b: np.ndarray, occlusion_rel: float = 0.03,
                   window: tuple[int, int, int, int] | None = None, K_b: np.ndarray | None = None) -> np.ndarray:
    """Where each pixel of view a lands in view b (pinhole; K of a, K_b of b, default K): (h, w, 2) float32
    pixels of b, NaN
    where a shows the sky, the point is behind b or outside it, or b sees something nearer there.

    window (x0, y0, w, h) restricts the output to that part of view a (default: all of it).
    """
    H, W = depth_a.shape
    x0, y0, ww, hh = window if window is not None else (0, 0, W, H)
    ys, xs = np.mgrid[y0:y0 + hh, x0:x0 + ww].astype(np.float64)
    z = depth_a[y0:y0 + hh, x0:x0 + ww].astype(np.float64)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    Kb = K if K_b is None else K_b
    T_ba = np.linalg.inv(T_world_b) @ T_world_a
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # the sky's depth is inf
        P = np.stack([(xs - cx) / fx * z, (ys - cy) / fy * z, z], -1)
        Q = P @ T_ba[:3, :3].T + T_ba[:3, 3]
        u = Kb[0, 0] * Q[..., 0] / Q[..., 2] + Kb[0, 2]
        v = Kb[1, 1] * Q[..., 1] / Q[..., 2] + Kb[1, 2]
        ok = np.isfinite(z) & (Q[..., 2] > 1e-3) & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
    iu = np.clip(np.rint(np.nan_to_num(u)), 0, W - 1).astype(np.int64)
    iv = np.clip(np.rint(np.nan_to_num(v)), 0, H - 1).astype(np.int64)
    zb = depth_b[iv, iu].astype(np.float64)
    # hidden in b when b's surface there is clearly nearer than the point
    ok &= ~(zb < Q[..., 2] * (1.0 - occlusion_rel))
    out = np.stack([u, v], -1).astype(np.float32)
    out[~ok] = np.nan
    return out


def invert_map(map12: np.ndarray, shape2: tuple[int, int]) -> np.ndarray:
    """The nearest-pixel inverse of a correspondence map: (h2, w2, 2) float32 pixels of view 1 (NaN: none)."""
    h2, w2 = shape2
    out = np.full((h2, w2, 2), np.nan, np.float32)
    ok = np.isfinite(map12[..., 0])
    ys, xs = np.nonzero(ok)
    u = np.rint(map12[ys, xs, 0]).astype(np.int64)
    v = np.rint(map12[ys, xs, 1]).astype(np.int64)
    inside = (u >= 0) & (u < w2) & (v >= 0) & (v < h2)
    out[v[inside], u[inside]] = np.stack([xs[inside], ys[inside]], -1)
    return out


def lookup(map12: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """map12 (h, w, 2) at points xy (N, 2) (nearest pixel): (N, 2), NaN outside or invalid."""
    if not len(xy):
        return np.zeros((0, 2), np.float32)
    h, w = map12.shape[:2]
    ix, iy = np.rint(xy[:, 0]).astype(np.int64), np.rint(xy[:, 1]).astype(np.int64)
    ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
    out = np.full((len(xy), 2), np.nan, np.float32)
    out[ok] = map12[iy[ok], ix[ok]]
    return out


def repeatable(xy1: np.ndarray, xy2: np.ndarray, map12: np.ndarray, eps_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Which points of view 1 have a point of view 2 within eps_px of their correspondence:
    (repeatable (N1,) bool, has_correspondence (N1,) bool)."""
    w12 = lookup(map12, xy1)
    has = np.isfinite(w12[:, 0])
    rep = np.zeros(len(xy1), bool)
    if has.any() and len(xy2):
        d = np.linalg.norm(w12[has][:, None, :] - xy2[None, :, :], axis=2)
        rep[np.flatnonzero(has)] = d.min(axis=1) <= eps_px
    return rep, has


def pair_targets(img1: np.ndarray, img2: np.ndarray, map12: np.ndarray, map21: np.ndarray, crop: CropConfig,
                 geo: GeoConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Repeatable-corner targets and loss masks of a pair: (t1, m1, t2, m2) (H, W) float32."""
    h, w = img1.shape
    xy1, xy2 = crop_harris_points(img1, crop), crop_harris_points(img2, crop)
    r1, _ = repeatable(xy1, xy2, map12, geo.repeat_eps_px)
    r2, _ = repeatable(xy2, xy1, map21, geo.repeat_eps_px)
    b = geo.border_px
    out = []
    for xy, r, m in ((xy1, r1, map12), (xy2, r2, map21)):
        t = points_mask(xy[r], h, w, crop.target_sigma_px)
        mask = np.isfinite(m[..., 0]).astype(np.float32)
        mask = cv2.erode(mask, np.ones((3, 3), np.uint8))  # the map's edges are where occlusion tests err
        mask[:b], mask[-b:], mask[:, :b], mask[:, -b:] = 0, 0, 0, 0
        out += [t, mask]
    return out[0], out[1], out[2], out[3]


def _tensor(a: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))


def _sample(img1, img2, t1, m1, t2, m2, map12):
    f = lambda a: _tensor(a)[None]
    return (f(img1 / 255.0), f(t1), f(m1), f(img2 / 255.0), f(t2), f(m2), _tensor(map12))


#: what render_geo_sequence writes, and GeoPairs reads
SEQUENCE_KEYS = {"left", "right", "depth_left", "depth_right", "K_left", "K_right", "T_left", "T_right"}


# --- datasets ------------------------------------------------------------------------------------
class GeoPairs(Dataset):
    """Pairs of crops of rendered frames (see the module docstring); ``length`` samples per epoch."""

    def __init__(self, files: list[Path], length: int, crop: CropConfig = CropConfig(), geo: GeoConfig = GeoConfig(),
                 augment: AugmentConfig | None = AugmentConfig(), seed: int = 0):
        if not files:
            raise DatasetError("GeoPairs: no rendered sequences given")
        self.seqs = []
        for p in files:
            try:
                with np.load(p) as z:
                    self.seqs.append({k: z[k] for k in z.files})
            except (OSError, ValueError, KeyError) as e:
                raise DatasetError(f"{p}: not a rendered sequence ({e})") from e
            s = self.seqs[-1]
            missing = sorted(SEQUENCE_KEYS - set(s))
            if missing:
                raise DatasetError(f"{p}: not a rendered sequence (no {', '.join(missing)}; "
                                   "python -m fpc_ros.train.geometry render writes them)")
            if s["left"].shape[1] < crop.height or s["left"].shape[2] < crop.width:
                raise DatasetError(f"{p}: frames {s['left'].shape[1:]} are smaller than the crop "
                                   f"{crop.height}x{crop.width}")
        self.length, self.crop, self.geo, self.augment = int(length), crop, geo, augment
        self.seed, self.epoch = seed, 0

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, i: int):
        rng = np.random.default_rng((self.seed, self.epoch, i, 3))
        s = self.seqs[int(rng.integers(len(self.seqs)))]
        n = len(s["left"])
        gap = int(rng.integers(0, min(self.geo.max_gap, n - 1) + 1))
        other = rng.random() < self.geo.p_other_camera or gap == 0
        a = int(rng.integers(0, n - gap))
        b = a + gap
        if rng.random() < 0.5:  # either direction in time
            a, b = b, a
        cam_a = "left" if rng.random() < 0.5 else "right"
        cam_b = ("right" if cam_a == "left" else "left") if other else cam_a
        ch, cw = self.crop.height, self.crop.width
        H, W = s["left"].shape[1:]
        x0, y0 = int(rng.integers(0, W - cw + 1)), int(rng.integers(0, H - ch + 1))
        win = (x0, y0, cw, ch)
        Ka, Kb = s[f"K_{cam_a}"], s[f"K_{cam_b}"]
        da, db = s[f"depth_{cam_a}"][a], s[f"depth_{cam_b}"][b]
        Ta, Tb = s[f"T_{cam_a}"][a], s[f"T_{cam_b}"][b]
        rel = self.geo.occlusion_rel
        map12 = correspondence(da, Ka, Ta, db, Tb, rel, win, K_b=Kb) - np.float32([x0, y0])
        map21 = correspondence(db, Kb, Tb, da, Ta, rel, win, K_b=Ka) - np.float32([x0, y0])
        for m in (map12, map21):  # correspondences outside the other crop have no partner there
            out = ~((m[..., 0] >= 0) & (m[..., 0] <= cw - 1) & (m[..., 1] >= 0) & (m[..., 1] <= ch - 1))
            m[out] = np.nan
        img1 = s[cam_a][a, y0:y0 + ch, x0:x0 + cw]
        img2 = s[cam_b][b, y0:y0 + ch, x0:x0 + cw]
        if rng.random() < 0.5:  # horizontal flip of both views (and of the maps' x)
            img1, img2 = img1[:, ::-1].copy(), img2[:, ::-1].copy()
            map12, map21 = map12[:, ::-1].copy(), map21[:, ::-1].copy()
            map12[..., 0] = cw - 1 - map12[..., 0]
            map21[..., 0] = cw - 1 - map21[..., 0]
        if self.augment is not None:
            img1, img2 = photometric(img1, rng, self.augment), photometric(img2, rng, self.augment)
        t1, m1, t2, m2 = pair_targets(img1, img2, map12, map21, self.crop, self.geo)
        return _sample(img1, img2, t1, m1, t2, m2, map12)


class PhotoRepeatPairs(Dataset):
    """Pairs of a photo crop and its warp by a random homography, with repeatable-corner targets."""

    def __init__(self, images: list[np.ndarray], crop: CropConfig = CropConfig(), geo: GeoConfig = GeoConfig(),
                 augment: AugmentConfig | None = AugmentConfig(), seed: int = 0):
        if not images:
            raise DatasetError("PhotoRepeatPairs: no photos given")
        self.images, self.crop, self.geo, self.augment = images, crop, geo, augment
        self.seed, self.epoch = seed, 0

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int):
        rng = np.random.default_rng((self.seed, self.epoch, i, 5))
        ch, cw = self.crop.height, self.crop.width
        img1, _ = random_crop(self.images[i], np.zeros((0, 2)), rng, self.crop)
        Hm = random_homography(rng, cw, ch, PAIR_H)
        img2 = warp_image(img1, Hm, cw, ch)
        ys, xs = np.mgrid[0:ch, 0:cw].astype(np.float64)
        p = np.stack([xs, ys, np.ones_like(xs)], -1) @ Hm.T
        map12 = (p[..., :2] / p[..., 2:3]).astype(np.float32)
        out = ~((map12[..., 0] >= 0) & (map12[..., 0] <= cw - 1) & (map12[..., 1] >= 0) & (map12[..., 1] <= ch - 1))
        map12[out] = np.nan
        q = np.stack([xs, ys, np.ones_like(xs)], -1) @ np.linalg.inv(Hm).T
        map21 = (q[..., :2] / q[..., 2:3]).astype(np.float32)
        out = ~((map21[..., 0] >= 0) & (map21[..., 0] <= cw - 1) & (map21[..., 1] >= 0) & (map21[..., 1] <= ch - 1))
        map21[out] = np.nan
        if self.augment is not None:
            img1, img2 = photometric(img1, rng, self.augment), photometric(img2, rng, self.augment)
        t1, m1, t2, m2 = pair_targets(img1, img2, map12, map21, self.crop, self.geo)
        return _sample(img1, img2, t1, m1, t2, m2, map12)


# --- command -------------------------------------------------------------------------------------
def _parse_seeds(text: str) -> list[int]:
    try:
        if "-" in text:
            lo, hi = (int(v) for v in text.split("-"))
            return list(range(lo, hi + 1))
        return [int(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"--seeds: expected A-B or A,B,C such as 100-105, got '{text}'") from None


def main(argv: list[str] | None = None) -> int:
    """python -m fpc_ros.train.geometry render: the rendered sequences phase 3 trains on."""
    import argparse
    import sys

    from tqdm import tqdm

    from fpc_ros.datasets.photos import split_photos
    from fpc_ros.errors import cli_main

    @cli_main
    def run(argv):
        ap = argparse.ArgumentParser(
            prog="python -m fpc_ros.train.geometry",
            description="Render stereo sequences textured with the training photos (train split), with exact "
                        "depth and poses, for fpc_train --phase 3 --geo-data.",
            epilog="example: python -m fpc_ros.train.geometry render --photos ../shared/data/train "
                   "--out cache/geo --seeds 100-103 --frames 40")
        ap.add_argument("command", choices=("render",))
        ap.add_argument("--photos", required=True, help="photo folder (only its train split is used)")
        ap.add_argument("--out", required=True, help="output folder (one .npz per world and seed)")
        ap.add_argument("--kinds", default="car,highway,drone")
        ap.add_argument("--seeds", default="100-103", help="world seeds, A-B or A,B,C (default 100-103)")
        ap.add_argument("--frames", type=int, default=40, help="frames per sequence (default 40)")
        args = ap.parse_args(argv)
        kinds = [k for k in args.kinds.split(",") if k]
        bad = [k for k in kinds if k not in RENDER_SIZES]
        if bad or not kinds:
            raise InputError(f"--kinds: '{args.kinds}' must name some of {', '.join(RENDER_SIZES)}")
        if not 2 <= args.frames <= 1000:
            raise InputError(f"--frames: must be in 2..1000, got {args.frames}")
        seeds = _parse_seeds(args.seeds)
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise InputError(f"--out {out}: exists and is not a folder")
        out.mkdir(parents=True, exist_ok=True)
        train, _ = split_photos(Path(args.photos))
        photos = [p for p in (cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in train) if p is not None]
        if not photos:
            raise DatasetError(f"--photos {args.photos}: no readable photos in its train split")
        jobs = [(k, s) for k in kinds for s in seeds]
        for k, s in tqdm(jobs, desc="render", unit="sequence"):
            path = out / f"{k}_s{s}_n{args.frames}.npz"
            if not path.is_file():
                render_geo_sequence(k, s, args.frames, photos, path)
        print(f"{len(jobs)} sequences in {out}")
        return 0

    return run(sys.argv[1:] if argv is None else argv)


if __name__ == "__main__":
    raise SystemExit(main())
