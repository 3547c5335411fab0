"""Rigid-body helpers and the Trajectory type shared by datasets, core and eval.

Convention: ``T_a_b`` (4, 4) maps points expressed in frame ``b`` into frame ``a``.
Quaternions are (w, x, y, z), unit norm, w >= 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fpc_ros.errors import InputError


def make_T(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Build a (4, 4) transform from a rotation (3, 3) and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=float).reshape(3)
    return T


def se3_inverse(T: np.ndarray) -> np.ndarray:
    """Invert (..., 4, 4) rigid transforms exactly (R^T, -R^T t)."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def quat_from_R(R: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) -> unit quaternion (w, x, y, z) with w >= 0."""
    R = np.asarray(R, dtype=float)
    tr = np.trace(R)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2]) * 2
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2]) * 2
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1]) * 2
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


#: a rotation read from a file: largest |R^T R - I| entry and largest | |q| - 1 | accepted. Files print
#: 6 or more digits (KITTI, EuRoC, TUM: under 1e-6); a matrix or quaternion scaled by 2 is off by 3 or 1
ROTATION_TOL = 1e-3


def rotation_problem(R: np.ndarray, tol: float = ROTATION_TOL) -> str | None:
    """Why the (3, 3) matrix ``R`` is no rotation ('R^T R differs from I by 3 (tolerance 0.001)'), or None."""
    R = np.asarray(R, dtype=float)
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if not err <= tol:
        return f"rotation is not orthonormal: R^T R differs from I by {err:.3g} (tolerance {tol:g})"
    if np.linalg.det(R) < 0:
        return "rotation is a reflection (det R = -1)"
    return None


def quat_problem(q, tol: float = ROTATION_TOL) -> str | None:
    """Why the quaternion ``q`` (any order) is not a unit quaternion ('norm 2 (tolerance 0.001)'), or None."""
    n = float(np.linalg.norm(np.asarray(q, dtype=float)))
    if not n > 1e-12:
        return f"quaternion {list(map(float, q))} has zero or non-finite norm"
    return None if abs(n - 1.0) <= tol else f"quaternion {list(map(float, q))} is not unit: norm {n:.6g} (tolerance {tol:g})"


def R_from_quat(q: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) -> rotation matrix (3, 3). Normalises the input."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-12:
        raise InputError(f"quaternion {q.tolist()} has zero or non-finite norm")
    w, x, y, z = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rotation_angle(R: np.ndarray) -> float:
    """Geodesic angle (rad) of a rotation matrix (3, 3)."""
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def slerp(q0: np.ndarray, q1: np.ndarray, u: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions (w, x, y, z), u in [0, 1]."""
    d = float(np.dot(q0, q1))
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + u * (q1 - q0)
        return q / np.linalg.norm(q)
    th = np.arccos(d)
    return (np.sin((1 - u) * th) * q0 + np.sin(u * th) * q1) / np.sin(th)


def interpolate_poses(stamps_ns: np.ndarray, T: np.ndarray, query_ns: np.ndarray) -> np.ndarray:
    """Interpolate poses (N, 4, 4) at stamps (N,) to query stamps (M,): lerp + slerp.

    Query stamps must lie within [stamps_ns[0], stamps_ns[-1]].
    """
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    query_ns = np.asarray(query_ns, dtype=np.int64)
    if len(stamps_ns) == 0:
        raise InputError("cannot interpolate an empty trajectory")
    if query_ns.min() < stamps_ns[0] or query_ns.max() > stamps_ns[-1]:
        raise InputError(
            f"query stamps [{query_ns.min()}, {query_ns.max()}] ns fall outside the trajectory "
            f"[{stamps_ns[0]}, {stamps_ns[-1]}] ns")
    out = np.empty((len(query_ns), 4, 4))
    idx = np.searchsorted(stamps_ns, query_ns, side="right") - 1
    idx = np.clip(idx, 0, len(stamps_ns) - 1)
    for k, (i, s) in enumerate(zip(idx, query_ns)):
        if i == len(stamps_ns) - 1 or s == stamps_ns[i]:
            out[k] = T[i]
            continue
        u = (s - stamps_ns[i]) / float(stamps_ns[i + 1] - stamps_ns[i])
        q = slerp(quat_from_R(T[i][:3, :3]), quat_from_R(T[i + 1][:3, :3]), u)
        t = (1 - u) * T[i][:3, 3] + u * T[i + 1][:3, 3]
        out[k] = make_T(R_from_quat(q), t)
    return out


@dataclass(frozen=True)
class Trajectory:
    """Poses over time. stamps_ns (N,) int64; T_world_cam (N, 4, 4) float64."""

    stamps_ns: np.ndarray
    T_world_cam: np.ndarray

    def __post_init__(self):
        s = np.asarray(self.stamps_ns, dtype=np.int64).reshape(-1)
        T = np.asarray(self.T_world_cam, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4) or T.shape[0] != s.shape[0]:
            raise InputError(f"Trajectory: T_world_cam must be (N, 4, 4) with N={len(s)}, got {T.shape}")
        if not np.all(np.isfinite(T)):
            raise InputError("Trajectory: T_world_cam holds NaN or inf")
        object.__setattr__(self, "stamps_ns", s)
        object.__setattr__(self, "T_world_cam", T)

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    @property
    def positions(self) -> np.ndarray:
        """Camera centres in world (N, 3), metres."""
        return self.T_world_cam[:, :3, 3]

    def path_length_m(self) -> float:
        """Total length of the polyline through the positions, metres."""
        if len(self) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())
