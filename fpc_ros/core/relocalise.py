"""Relocalisation after a gap, with geometry alone: the map kept when tracking was lost, the poses to try.

When StereoOdometry loses track it keeps its landmark map (world positions, the keyframes that see
them, no descriptor needed) with the last good pose, motion and left image (``KeptMap``). On every
frame while lost it predicts the kept landmarks from a few candidate poses (``candidate_poses``: the
constant-velocity motion extrapolated over the time lost, the last good pose held, the last
keyframes' poses), associates them by proximity with the frame's keypoints under a radius that widens
with the time lost (``radii_px``; the first radius LK-refined from the last good image), and solves
P3P-RANSAC, then the same guided refinement and gates as normal tracking (core/odometry.py).
``agree`` refuses a relocalisation when two candidates lead to poses that disagree (a repeated
facade, a view that fits more than one place). After ``max_lost_s`` without success the kept map is
dropped and the odometry re-initialises from stereo, as it did before relocalisation existed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpc_ros.core.geometry import rotation_angle, se3_inverse
from fpc_ros.core.landmarks import LandmarkMap
from fpc_ros.errors import InputError


@dataclass(frozen=True)
class RelocaliseOptions:
    """The relocalisation's knobs (StereoOdometry(..., relocalise=...))."""

    #: keep the map when tracking is lost and relocalise against it (False: re-initialise at once)
    enabled: bool = True
    #: give up (drop the kept map, re-initialise from stereo) after this long lost, seconds
    max_lost_s: float = 3.0
    #: ... or after this many frames in a row that had keypoints to try (>= pose.min_inliers candidates)
    #: and failed: the images are back but the kept map does not fit them
    max_failed_frames: int = 6
    #: a frame whose left image has a standard deviation under this (grey levels) is not tried: a black or
    #: covered frame, on which FPC-Net still puts a grid of keypoints that a pose can be fitted to
    min_image_std: float = 4.0
    #: proximity radius of the first try, pixels; it widens by growth_px_per_s for every second lost, then
    #: doubles up to max_radius_px (nearest-neighbour association: a radius far above the prediction's
    #: error pairs landmarks with chance keypoints)
    radius_px: float = 8.0
    growth_px_per_s: float = 10.0
    max_radius_px: float = 32.0
    #: the first radius's predictions are LK-refined from the last good image while lost at most this long
    #: (seconds; an older image is another view, its LK moves good predictions away)
    klt_max_lost_s: float = 1.5
    #: a relocalised pose needs at least this fraction of its candidates as inliers (after the guided
    #: refinement): a pose fitted to chance neighbours of the predictions has fewer (0.14-0.37 on the
    #: generated sequences' jumps and long gaps)
    min_inlier_fraction: float = 0.5
    #: ... or, while lost at most patch_max_lost_s seconds, inlier patches that match the last good image's
    #: (median NCC >= the tracking gate's; an older image is another view and cannot judge them: generated
    #: car seed 5, FPC-Net, covered 1 s, 1.5 s lost: 30 of 65 with matching patches were 1.55 m off)
    patch_max_lost_s: float = 1.0
    #: ... and at least this many inliers on that path (fitted on two cases: generated car seed 4, FPC-Net,
    #: 0.5 s black: 19 inliers of 48 candidates with matching patches were 1.76 m off; the box scene of the
    #: tests, FPC-Net, 0.5 s black: 39 of 100, 0.10 m off)
    min_patch_inliers: int = 30
    #: a relocalised position further from the motion model's than max(min_deviation_m, max_accel_mps2 t^2 / 2)
    #: after t seconds lost is refused (generated car seed 3, FPC-Net, left covered 1 s: the last pose held,
    #: 10.3 m behind, matched 48 of 161 with matching patches: a still road looks the same at the same pixels)
    max_accel_mps2: float = 10.0
    min_deviation_m: float = 0.5
    #: the last keyframes whose poses are candidates
    keyframe_candidates: int = 2
    #: association + P3P rounds after the first, per try (tracking.iterations - 1 when tracking); each is a
    #: P3P-RANSAC, most of a lost frame's cost
    rounds: int = 1
    #: two accepted candidate poses further apart than this are ambiguous (refused), metres / degrees
    ambiguity_m: float = 0.5
    ambiguity_deg: float = 3.0
    #: about this many landmarks are kept (the most recently seen); bounds the memory while lost
    max_landmarks: int = 4000

    def __post_init__(self):
        for name in ("max_lost_s", "radius_px", "max_radius_px", "ambiguity_m", "ambiguity_deg", "klt_max_lost_s",
                     "min_inlier_fraction", "patch_max_lost_s", "min_image_std", "max_accel_mps2",
                     "min_deviation_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"relocalise.{name}: must be a finite number > 0, got {v!r}")
        v = self.growth_px_per_s
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
            raise InputError(f"relocalise.growth_px_per_s: must be a finite number >= 0, got {v!r}")
        for name in ("keyframe_candidates", "max_landmarks", "rounds", "max_failed_frames", "min_patch_inliers"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < (0 if name == "rounds" else 1):
                raise InputError(f"relocalise.{name}: must be an integer >= {0 if name == 'rounds' else 1}, "
                                 f"got {v!r}")
        if self.max_radius_px < self.radius_px:
            raise InputError(f"relocalise.max_radius_px: must be >= radius_px {self.radius_px}, "
                             f"got {self.max_radius_px}")


@dataclass
class KeptMap:
    """What tracking knew when it was lost. map: the landmarks (kept as they were); T_world_rect (4, 4) the
    last good pose, delta (4, 4) or None its last frame-to-frame motion over dt_prev_ns; left (H, W) uint8
    the last good rectified left image (the landmarks' last pixels are in it); stamp_ns its stamp;
    lost_since_ns the first lost frame's stamp; tries: frames tried so far; failed: frames in a row that
    had candidates and failed."""

    map: LandmarkMap
    T_world_rect: np.ndarray
    delta: np.ndarray | None
    dt_prev_ns: int | None
    left: np.ndarray | None
    stamp_ns: int
    lost_since_ns: int
    tries: int = 0
    failed: int = 0


def keep(lm: LandmarkMap, max_landmarks: int) -> LandmarkMap:
    """``lm`` bounded to about ``max_landmarks`` landmarks, the most recently seen (those missed as often
    as the last one kept stay too; keyframes and images go with their landmarks, LandmarkMap.prune).
    The map is changed in place and returned."""
    if len(lm) > max_landmarks:
        order = np.argsort(lm.missed, kind="stable")
        worst_kept = int(lm.missed[order[max_landmarks - 1]])
        lm.prune(worst_kept)
    return lm


def radii_px(lost_s: float, opts: RelocaliseOptions) -> list[float]:
    """Association radii (px) to try after ``lost_s`` seconds lost: the first widened by the time lost,
    then doubled up to max_radius_px."""
    r = min(opts.radius_px + opts.growth_px_per_s * max(lost_s, 0.0), opts.max_radius_px)
    out = [r]
    while out[-1] < opts.max_radius_px:
        out.append(min(2 * out[-1], opts.max_radius_px))
    return out


def candidate_poses(kept: KeptMap, stamp_ns: int, opts: RelocaliseOptions, scale_motion) -> list[tuple[str, np.ndarray]]:
    """(name, T_world_rect (4, 4)) to predict the kept landmarks from: the constant-velocity motion over the
    time since the last good frame (when one is known), the last good pose held, the last keyframes'
    poses (newest first). ``scale_motion(delta, s)`` scales a relative motion on the manifold."""
    out = []
    if kept.delta is not None and kept.dt_prev_ns:
        s = (stamp_ns - kept.stamp_ns) / kept.dt_prev_ns
        out.append(("motion model", kept.T_world_rect @ scale_motion(kept.delta, s)))
    out.append(("last pose", kept.T_world_rect))
    for k in kept.map.keyframe_ids[::-1][:opts.keyframe_candidates]:
        out.append((f"keyframe {k}", kept.map.keyframe(k).T_world_rect))
    return out


def pose_distance(Ta: np.ndarray, Tb: np.ndarray) -> tuple[float, float]:
    """(translation m, rotation deg) between two poses (4, 4)."""
    d = se3_inverse(Ta) @ Tb
    return float(np.linalg.norm(d[:3, 3])), float(np.degrees(rotation_angle(d[:3, :3])))


def agree(poses: list[np.ndarray], opts: RelocaliseOptions) -> bool:
    """True when every pair of the accepted poses (4, 4) lies within ambiguity_m and ambiguity_deg."""
    for i in range(len(poses)):
        for j in range(i + 1, len(poses)):
            dt, dr = pose_distance(poses[i], poses[j])
            if dt > opts.ambiguity_m or dr > opts.ambiguity_deg:
                return False
    return True
