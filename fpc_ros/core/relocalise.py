"""Relocalisation after a gap, with geometry alone: the map kept when tracking was lost, the poses to try.

When StereoOdometry loses track it keeps its landmark map (world positions, the keyframes that see
them, no descriptor needed) with the last good pose, motion and left image (``KeptMap``). A frame
without contrast or blurred (``sharpness_ratio`` against the last good image) is not tried. On every
other frame while lost it predicts the kept landmarks from a few candidate poses (``candidate_poses``:
the constant-velocity motion extrapolated over the time lost, the same turning left and right, the last
good pose held, the last keyframes' poses; when none gives a pose, the motion model turned by where the
images put its landmarks, ``voted_candidates``), associates them by proximity with the frame's keypoints
under radii that widen with the time lost (``radii_px``; the first LK-refined from the last good
image), and solves P3P-RANSAC, then the guided refinement (repeated until the pose stops moving) and
the gates of normal tracking, with the inliers' patches compared to the last good image's at the
scale the pose predicts (``scaled_patch_ncc``) (core/odometry.py). Poses from different candidates
must be one (``agree``, or each explaining the other's inliers): a repeated facade, a view that fits
more than one place, is refused. After ``max_lost_s`` without success the kept map is dropped and the
odometry re-initialises from stereo, as it did before relocalisation existed.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fpc_ros.core.config import RelocaliseConfig
from fpc_ros.core.geometry import rotation_angle, se3_inverse
from fpc_ros.core.landmarks import LandmarkMap
from fpc_ros.core.tracking import project


#: the relocalisation's knobs: OdometryConfig.relocalise (config/fpc_vo.yaml ``relocalise:``), or
#: StereoOdometry(..., relocalise=RelocaliseOptions(...))
RelocaliseOptions = RelocaliseConfig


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
    #: sharpness() of ``left`` (computed on first use)
    sharpness: tuple[float, float] | None = None


def sharpness(img: np.ndarray) -> tuple[float, float]:
    """(across the rows, along the columns): mean absolute difference of neighbouring pixels of the (H, W)
    image subsampled by 2, grey levels. Motion blur lowers the one across the blur's direction."""
    a = np.asarray(img[::2, ::2], np.float32)
    return float(np.abs(np.diff(a, axis=1)).mean()), float(np.abs(np.diff(a, axis=0)).mean())


def sharpness_ratio(img: np.ndarray, kept: KeptMap) -> float:
    """The smaller of ``img``'s two sharpness() values against those of the kept last good image (inf
    without one)."""
    if kept.left is None:
        return float("inf")
    if kept.sharpness is None:
        kept.sharpness = sharpness(kept.left)
    now = sharpness(img)
    return min(n / max(r, 1e-6) for n, r in zip(now, kept.sharpness))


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
    """Association radii (px) to try after ``lost_s`` seconds lost: the one widened by the time lost, then
    doubled up to max_radius_px; radius_px before them once the widened one is twice it or more (a motion
    model still right after a long gap predicts within the small radius, and a wide one pairs its
    landmarks with chance neighbours)."""
    r = min(opts.radius_px + opts.growth_px_per_s * max(lost_s, 0.0), opts.max_radius_px)
    out = [opts.radius_px, r] if r >= 2 * opts.radius_px else [r]
    while out[-1] < opts.max_radius_px:
        out.append(min(2 * out[-1], opts.max_radius_px))
    return out


def _followed(delta: np.ndarray, s: float, scale_motion) -> np.ndarray:
    """The relative motion delta (4, 4) repeated s times (s >= 0; the fraction scaled by scale_motion)."""
    T = np.eye(4)
    n = int(np.floor(s))
    for _ in range(n):
        T = T @ delta
    return T @ scale_motion(delta, s - n) if s - n > 1e-9 else T


def candidate_poses(kept: KeptMap, stamp_ns: int, opts: RelocaliseOptions, scale_motion) -> list[tuple[str, np.ndarray]]:
    """(name, T_world_rect (4, 4)) to predict the kept landmarks from: the constant-velocity motion over the
    time since the last good frame (when one is known), the same turning left and right once that turns
    turn_deg_per_s x t by ambiguity_deg or more, the last good pose held, the last keyframes'
    poses (newest first). ``scale_motion(delta, s)`` scales a relative motion on the manifold."""
    out = []
    if kept.delta is not None and kept.dt_prev_ns:
        s = (stamp_ns - kept.stamp_ns) / kept.dt_prev_ns
        out.append(("motion model", kept.T_world_rect @ scale_motion(kept.delta, s)))
        # a turn the motion model does not know (it began or changed while lost): the motion with its yaw rate
        # changed by -/+ turn_deg_per_s about the camera's vertical axis, followed over the time lost (an arc:
        # the heading turned by turn_deg_per_s x t at the end, the position off to that side)
        yaw = opts.turn_deg_per_s * (stamp_ns - kept.stamp_ns) * 1e-9
        if yaw >= opts.ambiguity_deg:
            for sign in (-1.0, 1.0):
                d = np.eye(4)
                d[:3, :3] = cv2.Rodrigues(np.array([0.0, sign * np.radians(yaw) / s, 0.0]))[0]
                out.append((f"motion model turned {sign * yaw:+.0f} deg",
                            kept.T_world_rect @ _followed(kept.delta @ d, s, scale_motion)))
    out.append(("last pose", kept.T_world_rect))
    for k in kept.map.keyframe_ids[::-1][:opts.keyframe_candidates]:
        out.append((f"keyframe {k}", kept.map.keyframe(k).T_world_rect))
    return out


def shift_votes(uv: np.ndarray, xy: np.ndarray, K: np.ndarray, image_size: tuple[int, int], max_shift_px: float,
                bin_px: float, max_roll_deg: float, n_peaks: int = 2,
                max_points: int = 200) -> list[tuple[float, int, float, float, float]]:
    """Where the predicted pattern of landmarks ``uv`` (N, 2) lies among the frame's keypoints ``xy`` (M, 2) in
    an image of ``image_size`` (W, H): the image-plane shift (du, dv) px and roll (deg, about the principal
    point of K) that bring more predictions near a keypoint than chance would. Every prediction-keypoint
    displacement of at most max_shift_px is voted into bins of bin_px (summed over 3 x 3 bins), for rolls
    from -max_roll_deg to +max_roll_deg in steps that move the image's corner by about 2 bin_px; a bin's
    chance count is the predictions that its shift keeps inside the image times the keypoints' density
    over the 3 x 3 bins. A camera turned while lost shifts the whole pattern. The shift is then taken to a
    pixel: the mean of the peak's displacements around their densest 5 x 5 px. Up to n_peaks (z, votes, du, dv, roll_deg) by z = (votes - chance) / sqrt(chance + 1), largest first, apart by more than 2 bins or
    a roll step; at most max_points predictions (evenly spaced) vote."""
    uv, xy = np.asarray(uv, np.float64).reshape(-1, 2), np.asarray(xy, np.float64).reshape(-1, 2)
    if len(uv) == 0 or len(xy) == 0 or max_shift_px <= 0 or bin_px <= 0:
        return []
    if len(uv) > max_points:
        uv = uv[np.linspace(0, len(uv) - 1, max_points).round().astype(int)]
    c = np.array([K[0, 2], K[1, 2]])
    r_max = max(float(np.abs(np.r_[uv - c, xy - c]).max()), bin_px)
    step = np.degrees(2 * bin_px / r_max)
    n_roll = int(np.floor(max(max_roll_deg, 0.0) / step))
    rolls = np.arange(-n_roll, n_roll + 1) * step
    nb = int(np.ceil(max_shift_px / bin_px))
    w, h = image_size
    wc, hc = int(np.ceil(w / bin_px)), int(np.ceil(h / bin_px))
    # the votes of a shift of (i, j) bins: the predictions' grid over the image widened by nb bins, correlated
    # with the keypoints' grid padded by 2 nb bins (each point in its bin; the 3 x 3 sum absorbs the rounding)
    grid_k = np.zeros((hc + 4 * nb, wc + 4 * nb), np.float32)
    kb = np.floor(xy / bin_px).astype(np.int64)
    kb = kb[(kb[:, 0] >= 0) & (kb[:, 0] < wc) & (kb[:, 1] >= 0) & (kb[:, 1] < hc)]
    np.add.at(grid_k, (kb[:, 1] + 2 * nb, kb[:, 0] + 2 * nb), 1.0)
    inside = np.zeros_like(grid_k)
    inside[2 * nb:2 * nb + hc, 2 * nb:2 * nb + wc] = 1.0
    density = len(kb) / float(wc * hc) * 9.0
    votes, zs, preds = [], [], []
    for roll in rolls:
        a = np.radians(roll)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        p = (uv - c) @ R.T + c
        grid_p = np.zeros((hc + 2 * nb, wc + 2 * nb), np.float32)
        pb = np.floor(p / bin_px).astype(np.int64) + nb
        pb = pb[(pb[:, 0] >= 0) & (pb[:, 0] < wc + 2 * nb) & (pb[:, 1] >= 0) & (pb[:, 1] < hc + 2 * nb)]
        np.add.at(grid_p, (pb[:, 1], pb[:, 0]), 1.0)
        box = dict(ddepth=-1, ksize=(3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT)
        v = cv2.boxFilter(cv2.matchTemplate(grid_k, grid_p, cv2.TM_CCORR), **box).astype(np.float64).T
        chance = cv2.matchTemplate(inside, grid_p, cv2.TM_CCORR).astype(np.float64).T * density
        votes.append(np.round(v))
        zs.append((v - chance) / np.sqrt(chance + 1.0))
        preds.append(p)
    V, Z = np.stack(votes), np.stack(zs)
    out = []
    for _ in range(n_peaks):
        r, i, j = np.unravel_index(int(np.argmax(Z)), Z.shape)
        z, n = float(Z[r, i, j]), int(V[r, i, j])
        if not np.isfinite(z):
            break
        # the peak's shift to a pixel: the densest 5 x 5 px of the displacements within 1.5 bins of its centre
        centre = np.array([(i - nb) * bin_px, (j - nb) * bin_px], np.float64)
        d = (xy[None, :, :] - preds[r][:, None, :]).reshape(-1, 2) - centre
        half = int(np.ceil(1.5 * bin_px))
        d = d[(np.abs(d) <= half).all(axis=1)]
        q = np.floor(d + 0.5).astype(np.int64) + half
        fine = np.bincount(q[:, 0] * (2 * half + 1) + q[:, 1], minlength=(2 * half + 1) ** 2)
        fine = cv2.boxFilter(fine.reshape(2 * half + 1, -1).astype(np.float32), -1, (5, 5), normalize=False,
                             borderType=cv2.BORDER_CONSTANT)
        best = np.array(np.unravel_index(int(np.argmax(fine)), fine.shape), np.float64) - half
        # ... and the mean of those within 2.5 px of it (a plateau of equal counts has its middle)
        near = d[(np.abs(d - best) <= 2.5).all(axis=1)]
        du, dv = centre + (near.mean(axis=0) if len(near) else best)
        out.append((z, n, float(du), float(dv), float(rolls[r])))
        Z[max(r - 1, 0):r + 2, max(i - 2, 0):i + 3, max(j - 2, 0):j + 3] = -np.inf
    return out


def shifted_pose(T_world_rect: np.ndarray, du: float, dv: float, roll_deg: float, K: np.ndarray) -> np.ndarray:
    """T_world_rect (4, 4) turned about its own centre so that what it sees moves by (du, dv) px and rolls by
    roll_deg about the principal point (shift_votes's peak; exact at the principal point)."""
    a, b, g = -np.arctan2(dv, K[1, 1]), np.arctan2(du, K[0, 0]), np.radians(roll_deg)
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    Rz = np.array([[np.cos(g), -np.sin(g), 0], [np.sin(g), np.cos(g), 0], [0, 0, 1]])
    D = np.eye(4)
    D[:3, :3] = (Rx @ Ry @ Rz).T  # camera coordinates after the turn: (Rx Ry Rz) X
    return T_world_rect @ D


def voted_candidates(xyz_world: np.ndarray, T_motion: np.ndarray, K: np.ndarray, image_size: tuple[int, int],
                     xy: np.ndarray, lost_s: float, opts: RelocaliseOptions, min_z: float,
                     min_votes: int) -> list[tuple[str, np.ndarray]]:
    """(name, T_world_rect (4, 4)): the motion model's pose T_motion turned by shift_votes's peaks of at least
    min_z and min_votes, for a turn it does not know: the landmarks xyz_world (N, 3) it predicts (in front,
    within the widest shift of the image) against the frame's keypoints xy (M, 2); shifts up to a turn of
    turn_deg_per_s x lost_s (at least ambiguity_deg, at most 45 deg), rolls up to half of it (a vehicle rolls
    less than it turns), bins of radius_px."""
    turn = np.radians(min(max(opts.turn_deg_per_s * lost_s, opts.ambiguity_deg), 45.0))
    max_shift = float(K[0, 0] * np.tan(turn))
    uv, depth = project(np.asarray(xyz_world, np.float64).reshape(-1, 3), se3_inverse(T_motion), K)
    w, h = image_size
    with np.errstate(invalid="ignore"):
        ok = (depth > 1e-3) & (uv[:, 0] > -max_shift) & (uv[:, 0] < w + max_shift) & \
            (uv[:, 1] > -max_shift) & (uv[:, 1] < h + max_shift)
    out = []
    for z, votes, du, dv, roll in shift_votes(uv[ok], xy, K, image_size, max_shift, opts.radius_px,
                                              0.5 * np.degrees(turn)):
        if votes < min_votes or z < min_z:
            break
        out.append((f"motion model turned ({du:+.0f}, {dv:+.0f}) px, roll {roll:+.1f} deg (z {z:.1f})",
                    shifted_pose(T_motion, du, dv, roll, K)))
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


def scaled_patch_ncc(img0: np.ndarray, xy0: np.ndarray, img1: np.ndarray, xy1: np.ndarray, scale: np.ndarray,
                     half_px: int) -> np.ndarray:
    """Normalised cross-correlation (K,) of img0's (2 half_px + 1)^2 patch at xy0 (K, 2) with img1's patch at
    xy1 (K, 2) sampled ``scale`` (K,) times as wide (bilinear): a landmark come closer by a factor Z0 / Z1
    appears that much larger. NaN where a patch leaves its image, a value is not finite, or a patch is flat."""
    xy0, xy1 = np.asarray(xy0, np.float64).reshape(-1, 2), np.asarray(xy1, np.float64).reshape(-1, 2)
    scale = np.asarray(scale, np.float64).reshape(-1)
    out = np.full(len(xy0), np.nan)
    ok = np.isfinite(xy0).all(axis=1) & np.isfinite(xy1).all(axis=1) & np.isfinite(scale) & (scale > 0)
    o = np.arange(-half_px, half_px + 1, dtype=np.float64)
    gx, gy = np.meshgrid(o, o)
    maps = []
    for img, xy, s in ((img0, xy0, np.ones(len(xy0))), (img1, xy1, scale)):
        h, w = img.shape
        s = np.where(ok, s, 1.0)
        mx = xy[:, 0, None, None] + s[:, None, None] * gx
        my = xy[:, 1, None, None] + s[:, None, None] * gy
        with np.errstate(invalid="ignore"):
            ok &= (mx.min(axis=(1, 2)) >= 0) & (mx.max(axis=(1, 2)) <= w - 1) & \
                (my.min(axis=(1, 2)) >= 0) & (my.max(axis=(1, 2)) <= h - 1)
        maps.append((img, mx, my))
    idx = np.nonzero(ok)[0]
    if len(idx) == 0:
        return out
    n = 2 * half_px + 1
    patches = []
    for img, mx, my in maps:
        v = cv2.remap(img, mx[idx].reshape(-1, n).astype(np.float32), my[idx].reshape(-1, n).astype(np.float32),
                      cv2.INTER_LINEAR)
        v = v.reshape(len(idx), -1).astype(np.float64)
        patches.append(v - v.mean(axis=1, keepdims=True))
    a, b = patches
    den = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        out[idx] = np.where(den > 1e-9, (a * b).sum(axis=1) / den, np.nan)
    return out
