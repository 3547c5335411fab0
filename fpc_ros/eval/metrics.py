"""Trajectory metrics with the field's reference definitions, and trajectory file IO.

- ``ate``: absolute trajectory error after Umeyama alignment (evo ``evo_ape -a [-s]``, translation part).
- ``rpe``: relative pose error over pairs ``delta`` frames or metres apart (evo ``evo_rpe``:
  ``E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)``, pairs picked on the estimate, translation part and rotation
  angle of the log map).
- ``kitti_devkit``: the KITTI odometry devkit (evaluate_odometry.cpp): segments of 100..800 m started
  every 10 frames, errors divided by the segment length, averaged over all segments.
- TUM (``stamp tx ty tz qx qy qz qw``, seconds) and KITTI (3x4 row-major per line) files.

test/eval/test_metrics.py checks ``ate`` and ``rpe`` against evo itself.
"""
from __future__ import annotations

from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from fpc_ros.core.fileio import write_text_atomic
from fpc_ros.core.geometry import R_from_quat, Trajectory, quat_from_R, quat_problem, rotation_problem
from fpc_ros.errors import DatasetError, InputError

KITTI_LENGTHS_M = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
KITTI_STEP_FRAMES = 10  # the devkit starts a segment every 10 frames (one second at 10 Hz)


# ---------------------------------------------------------------------------------------------- helpers
def _check_pair(est: Trajectory, gt: Trajectory, what: str) -> None:
    if len(est) != len(gt):
        raise InputError(f"{what}: estimate has {len(est)} poses but ground truth has {len(gt)}; "
                         f"call associate(est, gt, max_dt_ns) first")
    if len(est) == 0:
        raise InputError(f"{what}: empty trajectories")


def rotation_angle_rad(R: np.ndarray) -> np.ndarray:
    """Angle (rad) of the log map of rotations (..., 3, 3), as scipy's Rotation.from_matrix (evo).

    Like scipy, a matrix read from a text file that is slightly off orthonormal is first replaced by
    its nearest rotation (polar factor U V^T of the SVD); the angle is 2 atan2(|q_xyz|, |q_w|).
    """
    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    u, _, vt = np.linalg.svd(flat)
    d = np.sign(np.linalg.det(u @ vt))
    u[:, :, 2] *= d[:, None]
    Ro = u @ vt
    tr = np.trace(Ro, axis1=1, axis2=2)
    vee = np.stack([Ro[:, 2, 1] - Ro[:, 1, 2], Ro[:, 0, 2] - Ro[:, 2, 0], Ro[:, 1, 0] - Ro[:, 0, 1]], axis=1)
    # tan(angle/2) = |vee| / (1 + trace): exact near 0; near pi use |q_xyz| = sqrt(3 - tr) / 2 instead.
    small = 2.0 * np.arctan2(np.linalg.norm(vee, axis=1), 1.0 + tr)
    large = 2.0 * np.arctan2(np.sqrt(np.clip(3.0 - tr, 0.0, None)), np.sqrt(np.clip(1.0 + tr, 0.0, None)))
    out = np.where(tr > 0.0, small, large)
    return out.reshape(R.shape[:-2])


def _relative(Ta: np.ndarray, Tb: np.ndarray) -> np.ndarray:
    """Ta^-1 Tb for stacks (N, 4, 4) of rigid transforms (R^T as the inverse, like evo)."""
    Rt = np.swapaxes(Ta[:, :3, :3], 1, 2)
    out = np.zeros_like(Ta)
    out[:, :3, :3] = Rt @ Tb[:, :3, :3]
    out[:, :3, 3] = np.einsum("nij,nj->ni", Rt, Tb[:, :3, 3] - Ta[:, :3, 3])
    out[:, 3, 3] = 1.0
    return out


def _stats(err: np.ndarray) -> dict:
    return dict(rmse=float(np.sqrt(np.mean(err ** 2))), mean=float(np.mean(err)),
                median=float(np.median(err)), max=float(np.max(err)), std=float(np.std(err)))


# ---------------------------------------------------------------------------------------------- metrics
def align_umeyama(est_xyz: np.ndarray, gt_xyz: np.ndarray, with_scale: bool = False):
    """Least-squares (R, t, s) with gt ~= s R est + t (Umeyama 1991). Points (N, 3), metres."""
    x = np.asarray(est_xyz, dtype=float)
    y = np.asarray(gt_xyz, dtype=float)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise InputError(f"align_umeyama: need two (N, 3) point sets of equal shape, got {x.shape} and {y.shape}")
    n = len(x)
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    sigma_x = float(np.sum(xc ** 2)) / n
    cov = yc.T @ xc / n
    u, d, vt = np.linalg.svd(cov)
    # Rank test relative to the largest singular value (evo's absolute eps lets the rounding residue of a
    # straight line off the axes, ~1e-15, pass as a second direction: an arbitrary rotation about the line).
    if np.count_nonzero(d > max(float(d[0]) * 1e-12, np.finfo(d.dtype).eps)) < 2:
        raise InputError(f"align_umeyama: the {n} positions are (nearly) collinear or identical; "
                         f"alignment is not defined (use align='none')")
    S = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        S[2, 2] = -1.0
    R = u @ S @ vt
    s = float(np.trace(np.diag(d) @ S) / sigma_x) if with_scale else 1.0
    t = my - s * R @ mx
    return R, t, s


def align_trajectory(est: Trajectory, gt: Trajectory, align: str = "se3") -> tuple[Trajectory, float]:
    """Estimate mapped onto the ground truth by Umeyama alignment ('se3', 'sim3' or 'none'), and the scale."""
    if align not in ("se3", "sim3", "none"):
        raise InputError(f"align must be 'se3', 'sim3' or 'none', got {align!r}")
    _check_pair(est, gt, "align")
    if align == "none":
        return est, 1.0
    R, t, s = align_umeyama(est.positions, gt.positions, with_scale=(align == "sim3"))
    T = est.T_world_cam.copy()
    T[:, :3, 3] *= s
    A = np.eye(4)
    A[:3, :3], A[:3, 3] = R, t
    return Trajectory(est.stamps_ns, A @ T), s


def ate(est: Trajectory, gt: Trajectory, align: str = "se3") -> dict:
    """Absolute trajectory error (translation, metres) after alignment: rmse_m, mean_m, median_m, max_m, n."""
    aligned, s = align_trajectory(est, gt, align)
    err = np.linalg.norm(aligned.positions - gt.positions, axis=1)
    st = _stats(err)
    return dict(rmse_m=st["rmse"], mean_m=st["mean"], median_m=st["median"], max_m=st["max"],
                std_m=st["std"], n=int(len(err)), align=align, scale=s)


def rpe_pairs(T: np.ndarray, delta: float, unit: str = "frames", all_pairs: bool = False,
              rel_tol: float = 0.1) -> list[tuple[int, int]]:
    """Index pairs (i, j) as evo's filters: every ``delta`` frames, or every ``delta`` metres of path."""
    n = len(T)
    if unit == "frames":
        d = int(delta)
        if d != delta or d < 1:
            raise InputError(f"rpe: delta in frames must be a positive integer, got {delta}")
        if all_pairs:
            return [(i, i + d) for i in range(n - d)]
        ids = list(range(0, n, d))
        return list(zip(ids, ids[1:]))
    if unit != "m":
        raise InputError(f"rpe: unit must be 'frames' or 'm', got {unit!r}")
    if not delta > 0:
        raise InputError(f"rpe: delta in metres must be > 0, got {delta}")
    pos = T[:, :3, 3]
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    if all_pairs:
        dist = np.concatenate(([0.0], np.cumsum(steps)))
        pairs = []
        for i in range(n - 1):
            rest = dist[i + 1:] - dist[i]
            k = int(np.argmin(np.abs(rest - delta)))
            if abs(rest[k] - delta) <= delta * rel_tol:
                pairs.append((i, i + 1 + k))
        return pairs
    ids, path = [0], 0.0
    for i in range(1, n):
        path += float(steps[i - 1])
        if path >= delta:
            ids.append(i)
            path = 0.0
    return list(zip(ids, ids[1:]))


def rpe(est: Trajectory, gt: Trajectory, delta: float = 1, unit: str = "frames", all_pairs: bool = False,
        pairs_from_gt: bool = False) -> dict:
    """Relative pose error (evo): trans_rmse_m, rot_rmse_deg, n (+ means, medians, max).

    Pairs are chosen on the estimate as evo does by default (``pairs_from_gt`` picks them on the
    ground truth: evo's ``--pairs_from_reference``).
    """
    _check_pair(est, gt, "rpe")
    P, Q = est.T_world_cam, gt.T_world_cam
    pairs = rpe_pairs(Q if pairs_from_gt else P, delta, unit, all_pairs)
    if not pairs:
        raise InputError(f"rpe: delta = {delta} {unit} gives no pairs on a trajectory of {len(est)} poses "
                         f"and {Trajectory(est.stamps_ns, P).path_length_m():.2f} m")
    i, j = np.array(pairs).T
    E = _relative(_relative(Q[i], Q[j]), _relative(P[i], P[j]))
    te = np.linalg.norm(E[:, :3, 3], axis=1)
    re = np.degrees(rotation_angle_rad(E[:, :3, :3]))
    ts, rs = _stats(te), _stats(re)
    return dict(trans_rmse_m=ts["rmse"], rot_rmse_deg=rs["rmse"], n=int(len(pairs)),
                trans_mean_m=ts["mean"], trans_median_m=ts["median"], trans_max_m=ts["max"],
                rot_mean_deg=rs["mean"], rot_median_deg=rs["median"], rot_max_deg=rs["max"],
                delta=delta, unit=unit)


def kitti_devkit(est: Trajectory, gt: Trajectory, lengths_m=KITTI_LENGTHS_M,
                 step_frames: int = KITTI_STEP_FRAMES) -> dict | None:
    """KITTI odometry devkit: trans_pct (%), rot_deg_per_100m, n_segments; None when no segment fits.

    Distances along the ground truth; error pose = (P_f^-1 P_l)^-1 (Q_f^-1 Q_l); rotation error
    acos((trace - 1) / 2); both divided by the segment length and averaged over every segment.
    """
    _check_pair(est, gt, "kitti_devkit")
    P, Q = est.T_world_cam, gt.T_world_cam
    dist = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(Q[:, :3, 3], axis=0), axis=1))))
    t_err, r_err, seg = [], [], []
    for first in range(0, len(Q), step_frames):
        for length in lengths_m:
            beyond = np.nonzero(dist[first:] > dist[first] + length)[0]
            if len(beyond) == 0:
                continue
            last = first + int(beyond[0])
            d_gt = np.linalg.inv(Q[first]) @ Q[last]
            d_est = np.linalg.inv(P[first]) @ P[last]
            e = np.linalg.inv(d_est) @ d_gt
            c = 0.5 * (e[0, 0] + e[1, 1] + e[2, 2] - 1.0)
            r_err.append(np.arccos(max(min(c, 1.0), -1.0)) / length)
            t_err.append(np.linalg.norm(e[:3, 3]) / length)
            seg.append(length)
    if not seg:
        return None
    per_length = {}
    for length in lengths_m:
        sel = [k for k, s in enumerate(seg) if s == length]
        if sel:
            per_length[str(int(length))] = dict(
                trans_pct=float(100 * np.mean([t_err[k] for k in sel])),
                rot_deg_per_100m=float(100 * np.degrees(np.mean([r_err[k] for k in sel]))), n=len(sel))
    return dict(trans_pct=float(100 * np.mean(t_err)), rot_deg_per_100m=float(100 * np.degrees(np.mean(r_err))),
                n_segments=len(seg), per_length=per_length)


def associate(est: Trajectory, gt: Trajectory, max_dt_ns: int) -> tuple[Trajectory, Trajectory]:
    """Pairs of poses with nearest stamps within ``max_dt_ns`` (each ground-truth pose used once).

    Stamps of both must be increasing. Returns the matched estimate and ground truth, equal length.
    """
    for name, tr in (("estimate", est), ("ground truth", gt)):
        if len(tr) == 0:
            raise InputError(f"associate: {name} is empty")
        if np.any(np.diff(tr.stamps_ns) <= 0):
            raise InputError(f"associate: {name} stamps are not strictly increasing")
    gs = gt.stamps_ns
    k = np.clip(np.searchsorted(gs, est.stamps_ns), 1, len(gs) - 1) if len(gs) > 1 else np.zeros(len(est), int)
    if len(gs) > 1:
        left_closer = np.abs(est.stamps_ns - gs[k - 1]) <= np.abs(gs[k] - est.stamps_ns)
        k = np.where(left_closer, k - 1, k)
    dt = np.abs(gs[k] - est.stamps_ns)
    ok = dt <= max_dt_ns
    best: dict[int, int] = {}
    for i in np.nonzero(ok)[0]:
        g = int(k[i])
        if g not in best or dt[i] < dt[best[g]]:
            best[g] = int(i)
    if not best:
        raise InputError(
            f"associate: no stamps match within {max_dt_ns} ns (estimate {est.stamps_ns[0]}..{est.stamps_ns[-1]} ns, "
            f"ground truth {gs[0]}..{gs[-1]} ns)")
    ie = np.array(sorted(best.values()))
    ig = k[ie]
    return (Trajectory(est.stamps_ns[ie], est.T_world_cam[ie]), Trajectory(gs[ig], gt.T_world_cam[ig]))


# ---------------------------------------------------------------------------------------------- file IO


def _stamp_text(ns: int) -> str:
    sign = "-" if ns < 0 else ""
    s, frac = divmod(abs(int(ns)), 10 ** 9)
    return f"{sign}{s}.{frac:09d}"


def _rows(path: Path, n_fields: int, form: str):
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: trajectory file not found")
    for lineno, line in enumerate(path.read_text().splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = s.replace(",", " ").split()
        if len(fields) != n_fields:
            raise DatasetError(f"{path}:{lineno}: expected {n_fields} numbers ({form}), got {len(fields)}")
        yield lineno, fields


def write_tum(path, traj: Trajectory) -> Path:
    """Write ``stamp tx ty tz qx qy qz qw`` lines (stamp in seconds, 9 decimals), atomically."""
    lines = ["# timestamp tx ty tz qx qy qz qw"]
    for ns, T in zip(traj.stamps_ns, traj.T_world_cam):
        w, x, y, z = quat_from_R(T[:3, :3])
        t = T[:3, 3]
        lines.append(f"{_stamp_text(ns)} {t[0]:.9f} {t[1]:.9f} {t[2]:.9f} {x:.12f} {y:.12f} {z:.12f} {w:.12f}")
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_tum(path) -> Trajectory:
    """Read a TUM trajectory file (``#`` comments allowed; stamps strictly increasing)."""
    stamps, Ts = [], []
    for lineno, f in _rows(path, 8, "timestamp tx ty tz qx qy qz qw"):
        try:
            ns = int((Decimal(f[0]) * 10 ** 9).to_integral_value())
            v = [float(x) for x in f[1:]]
        except (InvalidOperation, ValueError):
            raise DatasetError(f"{path}:{lineno}: not a number in {' '.join(f)!r}") from None
        if not np.all(np.isfinite(v)):
            raise DatasetError(f"{path}:{lineno}: NaN or inf in {' '.join(f)!r}")
        if stamps and ns <= stamps[-1]:
            raise DatasetError(f"{path}:{lineno}: timestamp {f[0]} is not after the previous one")
        why = quat_problem(v[3:7])
        if why:
            raise DatasetError(f"{path}:{lineno}: {why} (expected qx qy qz qw of unit norm)")
        try:
            R = R_from_quat([v[6], v[3], v[4], v[5]])
        except InputError as e:
            raise DatasetError(f"{path}:{lineno}: {e}") from None
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, v[:3]
        stamps.append(ns)
        Ts.append(T)
    if not stamps:
        raise DatasetError(f"{path}: no poses in TUM file")
    return Trajectory(np.array(stamps, dtype=np.int64), np.array(Ts))


def write_kitti_poses(path, traj: Trajectory) -> Path:
    """Write KITTI poses (12 numbers per line: the 3x4 top of T_world_cam, row-major), atomically."""
    lines = [" ".join(f"{v:.9e}" for v in T[:3, :4].reshape(-1)) for T in traj.T_world_cam]
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_kitti_poses(path, stamps_ns=None) -> Trajectory:
    """Read KITTI poses; ``stamps_ns`` (N,) gives their times (default: the frame index 0..N-1)."""
    Ts = []
    for lineno, f in _rows(path, 12, "3x4 pose, row-major"):
        try:
            v = np.array([float(x) for x in f])
        except ValueError:
            raise DatasetError(f"{path}:{lineno}: not a number in {' '.join(f)!r}") from None
        if not np.all(np.isfinite(v)):
            raise DatasetError(f"{path}:{lineno}: NaN or inf in pose")
        T = np.eye(4)
        T[:3, :4] = v.reshape(3, 4)
        why = rotation_problem(T[:3, :3])
        if why:
            raise DatasetError(f"{path}:{lineno}: {why} (expected a 3x4 row-major rigid pose [R | t])")
        Ts.append(T)
    if not Ts:
        raise DatasetError(f"{path}: no poses in KITTI file")
    if stamps_ns is None:
        stamps_ns = np.arange(len(Ts), dtype=np.int64)
    stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
    if len(stamps_ns) != len(Ts):
        raise DatasetError(f"{path}: {len(Ts)} poses but {len(stamps_ns)} stamps given")
    return Trajectory(stamps_ns, np.array(Ts))
