"""LandmarkMap: the landmarks StereoOdometry tracks, the keyframes they were seen at, and their observations.

The shape of KISS-ICP's VoxelHashMap: a small class with add, observe, prune, clear and read-only
views. Frames: positions are in the odometry world, pixels in the RECTIFIED left image, keyframe
poses T_world_rect (4, 4) map the rectified left camera at the keyframe into the world.

Per landmark (row i of every view): a unique id (never reused), world position, the pixel where it
was last observed, how many frames it has been missed since, its descriptor (descriptor front ends),
and from its birth keyframe: the keyframe id, the pixel there, the unit ray it was triangulated
along (world) and the stereo depth standard deviation there (metres).
Per keyframe: its id, pose, the left image where refine_measurements needs it, and its observations
of landmarks: landmark id -> left pixel (x, y) and right-image x (NaN where not measured).

A windowed bundle adjustment reads ``window(n)`` (the last n keyframes, their poses, the landmarks
they observe and the observations as flat arrays) and writes back with ``set_positions`` and
``set_keyframe_pose``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fpc_ros.errors import InputError


@dataclass
class Keyframe:
    """One keyframe. T_world_rect (4, 4); image (H, W) uint8 or None; observations: lm_ids (M,) int64,
    xy (M, 2) float64 rectified left pixels, x_right (M,) float64 rectified right x (NaN: not measured)."""

    id: int
    T_world_rect: np.ndarray
    image: np.ndarray | None = None
    lm_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    x_right: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class Window:
    """What a bundle adjustment over the last keyframes needs.

    kf_ids (K,) int64 oldest first; T_world_rect (K, 4, 4); lm_ids (L,) int64 of the landmarks those
    keyframes observe (still in the map) and xyz_world (L, 3) their positions; one row per observation:
    obs_kf (M,) index into kf_ids, obs_lm (M,) index into lm_ids, obs_xy (M, 2) rectified left pixels,
    obs_x_right (M,) rectified right x or NaN."""

    kf_ids: np.ndarray
    T_world_rect: np.ndarray
    lm_ids: np.ndarray
    xyz_world: np.ndarray
    obs_kf: np.ndarray
    obs_lm: np.ndarray
    obs_xy: np.ndarray
    obs_x_right: np.ndarray


def _readonly(a: np.ndarray | None) -> np.ndarray | None:
    if a is None:
        return None
    v = a.view()
    v.flags.writeable = False
    return v


class LandmarkMap:
    """Landmarks in the odometry world with their keyframes and observations (see the module docstring)."""

    def __init__(self):
        self._next_id = 0
        self._next_kf = 1
        self.clear()

    # --- changes -----------------------------------------------------------------------------
    def clear(self) -> None:
        """Forget every landmark and keyframe (ids keep increasing: none is ever reused)."""
        self._ids = np.zeros(0, np.int64)
        self._xyz = np.zeros((0, 3))
        self._xy = np.zeros((0, 2))
        self._missed = np.zeros(0, np.int64)
        self._desc = None
        self._kf = np.zeros(0, np.int64)
        self._kf_xy = np.zeros((0, 2))
        self._ray = np.zeros((0, 3))
        self._sigma_ray = np.zeros(0)
        self._keyframes: dict[int, Keyframe] = {}

    def add_keyframe(self, T_world_rect: np.ndarray, image: np.ndarray | None = None) -> int:
        """A new keyframe at pose T_world_rect (4, 4); ``image`` (H, W) uint8 kept while a landmark born
        there lives. Returns its id (1, 2, ... increasing)."""
        kf_id = self._next_kf
        self._next_kf += 1
        self._keyframes[kf_id] = Keyframe(kf_id, np.array(T_world_rect, np.float64), image)
        return kf_id

    def add(self, kf_id: int, xyz_world: np.ndarray, xy: np.ndarray, sigma_ray: np.ndarray,
            desc: np.ndarray | None = None, x_right: np.ndarray | None = None) -> np.ndarray:
        """Landmarks born at keyframe ``kf_id``: xyz_world (N, 3) metres, xy (N, 2) rectified left pixels
        there, sigma_ray (N,) standard deviation of its stereo position along the birth ray, metres, desc (N, D) or None, x_right (N,) or None.
        They count as observed there. Returns their ids (N,) int64."""
        kf = self._keyframe(kf_id)
        n = len(xyz_world)
        ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        xy = np.asarray(xy).astype(np.float64)
        self._ids = np.concatenate([self._ids, ids])
        self._xyz = np.vstack([self._xyz, xyz_world])
        self._xy = np.vstack([self._xy, xy])
        self._missed = np.concatenate([self._missed, np.zeros(n, np.int64)])
        self._kf = np.concatenate([self._kf, np.full(n, kf_id, np.int64)])
        self._kf_xy = np.vstack([self._kf_xy, xy])
        ray = xyz_world - kf.T_world_rect[:3, 3]
        self._ray = np.vstack([self._ray, ray / np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)])
        self._sigma_ray = np.concatenate([self._sigma_ray, sigma_ray])
        if desc is not None:
            self._desc = desc if self._desc is None or len(self._desc) == 0 else np.vstack([self._desc, desc])
        self.add_observations(kf_id, ids, xy, x_right)
        return ids

    def add_observations(self, kf_id: int, lm_ids: np.ndarray, xy: np.ndarray,
                         x_right: np.ndarray | None = None) -> None:
        """Keyframe ``kf_id`` saw landmarks lm_ids (M,) at xy (M, 2) rectified left pixels (x_right (M,) or NaN)."""
        kf = self._keyframe(kf_id)
        m = len(lm_ids)
        xr = np.full(m, np.nan) if x_right is None else np.asarray(x_right, np.float64)
        kf.lm_ids = np.concatenate([kf.lm_ids, np.asarray(lm_ids, np.int64)])
        kf.xy = np.vstack([kf.xy, np.asarray(xy, np.float64).reshape(m, 2)])
        kf.x_right = np.concatenate([kf.x_right, xr])

    def observe(self, rows: np.ndarray, xy: np.ndarray, desc: np.ndarray | None = None) -> None:
        """This frame saw the landmarks at ``rows`` (K,) (indices into the views) at xy (K, 2) rectified
        pixels (and desc (K, D)): their last pixel (and descriptor) is updated and their missed count
        zeroed; every other landmark is missed once more."""
        seen = np.zeros(len(self._xyz), bool)
        seen[rows] = True
        self._xy[rows] = xy
        if self._desc is not None and desc is not None:
            self._desc[rows] = desc
        self._missed = np.where(seen, 0, self._missed + 1)

    def prune(self, max_missed: int) -> None:
        """Drop landmarks missed on more than ``max_missed`` frames in a row, with their observations;
        a keyframe's image goes when no landmark born there remains, the keyframe when it observes none."""
        keep = self._missed <= max_missed
        if not keep.all():
            self._select(keep)
        born = set(self._kf.tolist())
        for kf in list(self._keyframes.values()):
            if kf.image is not None and kf.id not in born:
                kf.image = None
            if len(kf.lm_ids):
                sel = np.isin(kf.lm_ids, self._ids)
                if not sel.all():
                    kf.lm_ids, kf.xy, kf.x_right = kf.lm_ids[sel], kf.xy[sel], kf.x_right[sel]
            if not len(kf.lm_ids) and kf.id not in born:
                del self._keyframes[kf.id]

    def set_positions(self, lm_ids: np.ndarray, xyz_world: np.ndarray) -> None:
        """New world positions (N, 3) for landmarks lm_ids (N,) (a bundle adjustment's result)."""
        rows = self.rows(lm_ids)
        self._xyz[rows] = xyz_world

    def set_keyframe_pose(self, kf_id: int, T_world_rect: np.ndarray) -> None:
        """A new pose (4, 4) for keyframe ``kf_id``."""
        self._keyframe(kf_id).T_world_rect = np.array(T_world_rect, np.float64)

    # --- queries -----------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(len(self._ids))

    def rows(self, lm_ids: np.ndarray) -> np.ndarray:
        """Rows (N,) in the views of landmarks lm_ids (N,); InputError naming an id not in the map."""
        lm_ids = np.asarray(lm_ids, np.int64)
        rows = np.searchsorted(self._ids, lm_ids)  # ids are increasing along the rows
        bad = (rows >= len(self._ids)) | (self._ids[np.minimum(rows, max(len(self._ids) - 1, 0))] != lm_ids) \
            if len(self._ids) else np.ones(len(lm_ids), bool)
        if bad.any():
            raise InputError(f"landmark ids: {lm_ids[bad][:5].tolist()} are not in the map")
        return rows

    def keyframe(self, kf_id: int) -> Keyframe:
        """The keyframe ``kf_id`` (InputError when it was pruned or never made)."""
        return self._keyframe(kf_id)

    @property
    def keyframe_ids(self) -> list[int]:
        """Ids of the keyframes in the map, oldest first."""
        return sorted(self._keyframes)

    def observations(self, lm_id: int) -> dict[int, tuple[float, float, float]]:
        """Keyframe id -> (x, y, x_right) of landmark ``lm_id`` (x_right NaN where not measured)."""
        out = {}
        for k in self.keyframe_ids:
            kf = self._keyframes[k]
            hit = np.nonzero(kf.lm_ids == lm_id)[0]
            if len(hit):
                i = hit[0]
                out[k] = (float(kf.xy[i, 0]), float(kf.xy[i, 1]), float(kf.x_right[i]))
        return out

    def window(self, n: int) -> Window:
        """The last ``n`` keyframes, the landmarks they observe and all those observations (see Window)."""
        if int(n) < 1:
            raise InputError(f"window: n must be >= 1, got {n}")
        kfs = [self._keyframes[k] for k in self.keyframe_ids[-int(n):]]
        lm_ids = np.unique(np.concatenate([kf.lm_ids for kf in kfs])) if kfs else np.zeros(0, np.int64)
        if not kfs:
            return Window(np.zeros(0, np.int64), np.zeros((0, 4, 4)), lm_ids, np.zeros((0, 3)),
                          np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0))
        obs_kf = np.concatenate([np.full(len(kf.lm_ids), i, np.int64) for i, kf in enumerate(kfs)])
        obs_lm = np.searchsorted(lm_ids, np.concatenate([kf.lm_ids for kf in kfs]))
        return Window(np.array([kf.id for kf in kfs], np.int64), np.stack([kf.T_world_rect for kf in kfs]),
                      lm_ids, self._xyz[self.rows(lm_ids)].copy(), obs_kf, obs_lm,
                      np.vstack([kf.xy for kf in kfs]), np.concatenate([kf.x_right for kf in kfs]))

    # read-only views, one row per landmark
    ids = property(lambda self: _readonly(self._ids), doc="(N,) int64 landmark ids, increasing")
    xyz_world = property(lambda self: _readonly(self._xyz), doc="(N, 3) float64 world positions, metres")
    last_xy = property(lambda self: _readonly(self._xy), doc="(N, 2) float64 last observed rectified left pixel")
    missed = property(lambda self: _readonly(self._missed), doc="(N,) int64 frames missed since last observed")
    desc = property(lambda self: _readonly(self._desc), doc="(N, D) descriptors, or None (no descriptors)")
    birth_kf = property(lambda self: _readonly(self._kf), doc="(N,) int64 id of the keyframe of birth")
    birth_xy = property(lambda self: _readonly(self._kf_xy), doc="(N, 2) float64 rectified left pixel at birth")
    birth_ray = property(lambda self: _readonly(self._ray), doc="(N, 3) float64 unit ray at birth, world")
    birth_sigma_ray = property(lambda self: _readonly(self._sigma_ray), doc="(N,) float64 sigma along the birth ray (stereo), m")

    # --- internals -----------------------------------------------------------------------------
    def _keyframe(self, kf_id: int) -> Keyframe:
        kf = self._keyframes.get(int(kf_id))
        if kf is None:
            raise InputError(f"keyframe {kf_id}: not in the map (keyframes {self.keyframe_ids[-5:]} ...)")
        return kf

    def _select(self, keep: np.ndarray) -> None:
        self._ids, self._xyz, self._xy, self._missed = self._ids[keep], self._xyz[keep], self._xy[keep], self._missed[keep]
        self._kf, self._kf_xy = self._kf[keep], self._kf_xy[keep]
        self._ray, self._sigma_ray = self._ray[keep], self._sigma_ray[keep]
        if self._desc is not None:
            self._desc = self._desc[keep]
