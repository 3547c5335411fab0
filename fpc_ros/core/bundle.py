"""Windowed local bundle adjustment over stereo keyframes.

The window is N keyframe poses and the landmarks they see. Each observation is a rectified stereo
measurement: the left pixel (x, y) and, where the stereo matcher found one, the right-image x, which
pins the depth (x_right = x_left - fx b / z + c; c is the right camera's residual principal-point
offset, StereoCamera.right_cx_offset_px, 0 for an exact rectification). Poses are 6-dof; the first ``n_fixed`` poses (the
oldest keyframe of the window) hold the gauge. The loss is robust (Huber or Cauchy on the pixel norm
of each observation's residual), minimised by Levenberg-Marquardt with iteratively re-weighted
normal equations, the landmarks eliminated by the Schur complement: the reduced camera system is
6 x (free poses) square (<= 60 x 60 for a 10-keyframe window), so one step costs a few dense
products over the observations. Pure numpy: no ROS, no torch, no scipy.

Measuring c (``BundleOptions.measure_right_cx``): with c held, the window's data are asked what c they
want, as the c component of one Gauss-Newton step of the system with c as one more unknown (shared
by every right-x residual; the poses free, the points eliminated). A bias c of the rectification
makes every disparity off by the same pixels, so depths are wrong by a factor that grows with depth and
the trajectory's scale with it (KITTI 06: about +0.13 px, the path 0.7 % long). A constant offset is
not a scale: a landmark seen in stereo at two depths tells them apart, so c is observable where the
camera moves along its view, and its information is small where it only rotates or stands still.
core/odometry.py fuses these measurements over keyframes (RightCxEstimate).

Frames: world is the odometry world; a pose is T_world_cam of the RECTIFIED left camera (x_world =
R x_cam + t); the right camera is the left one shifted by +baseline_m along its x axis.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fpc_ros.core.geometry import se3_inverse
from fpc_ros.errors import InputError

__all__ = ["StereoCamera", "BundleOptions", "BundleProblem", "BundleResult", "bundle_adjust", "RightCxEstimate",
           "stereo_residuals", "LOSSES"]

#: robust losses on the pixel norm s of one observation's residual, scale k:
#: huber rho = s^2/2 (s <= k), k (s - k/2) beyond; cauchy rho = k^2/2 log(1 + s^2/k^2)
LOSSES = ("huber", "cauchy")


@dataclass(frozen=True)
class StereoCamera:
    """Rectified stereo pair: left intrinsics (pixels) and baseline (metres, > 0).

    right_cx_offset_px: the right camera's principal point x minus the left's (pixels), 0 for an exact
    rectification; a residual one adds to every right-image x: x_right = x - fx b / z + offset.
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    right_cx_offset_px: float = 0.0

    def __post_init__(self):
        for name in ("fx_px", "fy_px", "cx_px", "cy_px", "baseline_m", "right_cx_offset_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v):
                raise InputError(f"StereoCamera.{name}: expected a finite number, got {v!r}")
        for name in ("fx_px", "fy_px", "baseline_m"):
            if getattr(self, name) <= 0:
                raise InputError(f"StereoCamera.{name}: must be > 0, got {getattr(self, name)}")

    @staticmethod
    def from_K(K_rect: np.ndarray, baseline_m: float, right_cx_offset_px: float = 0.0) -> "StereoCamera":
        """From a rectified (3, 3) camera matrix, the baseline in metres and the right camera's offset."""
        K = np.asarray(K_rect, dtype=np.float64)
        if K.shape != (3, 3):
            raise InputError(f"StereoCamera.from_K: K_rect must be (3, 3), got {K.shape}")
        return StereoCamera(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), float(baseline_m),
                            float(right_cx_offset_px))


@dataclass(frozen=True)
class BundleOptions:
    """Solver knobs. iterations: most LM steps (accepted or not); robust_scale_px: the loss's k."""

    iterations: int = 10
    loss: str = "huber"
    robust_scale_px: float = 1.0
    #: observations whose point lies closer than this in front of the camera are left out (weight 0)
    min_depth_m: float = 0.05
    #: initial Marquardt damping, relative to the normal equations' diagonal
    initial_damping: float = 1e-4
    #: stop when an accepted step lowers the robust cost by less than this fraction
    relative_tolerance: float = 1e-6
    #: also measure the right camera's offset at the solution (BundleResult.right_cx_measured_*)
    measure_right_cx: bool = False

    def __post_init__(self):
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, (int, np.integer)) \
                or self.iterations < 0:
            raise InputError(f"BundleOptions.iterations: expected an integer >= 0, got {self.iterations!r}")
        if not isinstance(self.measure_right_cx, (bool, np.bool_)):
            raise InputError(f"BundleOptions.measure_right_cx: expected a bool, got {self.measure_right_cx!r}")
        if self.loss not in LOSSES:
            raise InputError(f"BundleOptions.loss: expected one of {LOSSES}, got {self.loss!r}")
        for name in ("robust_scale_px", "min_depth_m", "initial_damping", "relative_tolerance"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v) or v <= 0:
                raise InputError(f"BundleOptions.{name}: expected a finite number > 0, got {v!r}")


@dataclass(frozen=True)
class BundleProblem:
    """One window. K poses, P points, M observations.

    T_world_cam (K, 4, 4) float64: rectified left camera of each keyframe in the world.
    points_world (P, 3) float64, metres. obs_pose (M,) int64 into the poses; obs_point (M,) int64 into
    the points; obs_xy (M, 2) float64 left pixels (x, y); obs_x_right (M,) float64 right-image x, NaN
    where the observation has no stereo match (then only x, y count). n_fixed: how many of the first
    poses are held (the gauge), 1 by default.
    """

    T_world_cam: np.ndarray
    points_world: np.ndarray
    obs_pose: np.ndarray
    obs_point: np.ndarray
    obs_xy: np.ndarray
    obs_x_right: np.ndarray
    n_fixed: int = 1

    def __post_init__(self):
        T = np.asarray(self.T_world_cam, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4) or len(T) == 0:
            raise InputError(f"BundleProblem.T_world_cam: expected (K >= 1, 4, 4), got {T.shape}")
        X = np.asarray(self.points_world, dtype=np.float64).reshape(-1, 3) \
            if np.size(self.points_world) == 0 else np.asarray(self.points_world, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != 3:
            raise InputError(f"BundleProblem.points_world: expected (P, 3), got {X.shape}")
        ip = np.asarray(self.obs_pose).reshape(-1)
        ix = np.asarray(self.obs_point).reshape(-1)
        xy = np.asarray(self.obs_xy, dtype=np.float64)
        xy = xy.reshape(-1, 2) if xy.size == 0 else xy
        xr = np.asarray(self.obs_x_right, dtype=np.float64).reshape(-1)
        m = len(ip)
        if xy.ndim != 2 or xy.shape != (m, 2) or len(ix) != m or len(xr) != m:
            raise InputError(f"BundleProblem: obs_pose {ip.shape}, obs_point {ix.shape}, obs_xy {xy.shape} and "
                             f"obs_x_right {xr.shape} must describe the same M observations ((M,), (M,), (M, 2), (M,))")
        for name, idx, n in (("obs_pose", ip, len(T)), ("obs_point", ix, len(X))):
            if m and (not np.issubdtype(idx.dtype, np.integer)):
                raise InputError(f"BundleProblem.{name}: expected integers, got dtype {idx.dtype}")
            if m and (idx.min() < 0 or idx.max() >= n):
                raise InputError(f"BundleProblem.{name}: indices must lie in [0, {n}), got [{idx.min()}, {idx.max()}]")
        for name, a in (("T_world_cam", T), ("points_world", X), ("obs_xy", xy)):
            if not np.all(np.isfinite(a)):
                raise InputError(f"BundleProblem.{name}: holds NaN or inf")
        if np.any(np.isinf(xr)):
            raise InputError("BundleProblem.obs_x_right: holds inf (NaN marks a missing right match)")
        R = T[:, :3, :3]
        if not np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-6) or not np.allclose(T[:, 3], [0, 0, 0, 1]):
            raise InputError("BundleProblem.T_world_cam: every pose must be a rigid transform (orthonormal R, last row 0 0 0 1)")
        if isinstance(self.n_fixed, bool) or not isinstance(self.n_fixed, (int, np.integer)) \
                or not 1 <= self.n_fixed <= len(T):
            raise InputError(f"BundleProblem.n_fixed: expected an integer in [1, {len(T)}], got {self.n_fixed!r}")
        object.__setattr__(self, "T_world_cam", T)
        object.__setattr__(self, "points_world", X)
        object.__setattr__(self, "obs_pose", ip.astype(np.int64))
        object.__setattr__(self, "obs_point", ix.astype(np.int64))
        object.__setattr__(self, "obs_xy", xy)
        object.__setattr__(self, "obs_x_right", xr)


@dataclass(frozen=True)
class BundleResult:
    """The refined window. T_world_cam (K, 4, 4), points_world (P, 3): as in the problem.

    weights (M,) in [0, 1]: each observation's final robust weight (0 where left out: behind the
    camera); residual_px (M,): its residual norm at the solution, pixels. cost: robust cost
    (sum of rho, px^2) before and after; iterations: LM steps tried; converged: stopped on the
    tolerance rather than the step limit; n_free_poses / n_free_points: what was optimised.
    right_cx_measured_px / right_cx_measured_info: with options.measure_right_cx, the right camera's
    offset the window's data want (px) and its information (1 / px^2, the robust weights' residual
    variance taken as the noise); NaN / 0 when not measured or not observable.
    """

    T_world_cam: np.ndarray
    points_world: np.ndarray
    weights: np.ndarray
    residual_px: np.ndarray
    cost_initial: float
    cost_final: float
    iterations: int
    converged: bool
    n_free_poses: int
    n_free_points: int
    timings_ms: dict = field(default_factory=dict)
    right_cx_measured_px: float = float("nan")
    right_cx_measured_info: float = 0.0


def _project(T_cw: np.ndarray, X: np.ndarray, ip: np.ndarray, ix: np.ndarray):
    """Points X[ix] into cameras T_cw[ip]: camera-frame points (M, 3)."""
    return (T_cw[ip, :3, :3] @ X[ix][:, :, None])[:, :, 0] + T_cw[ip, :3, 3]


def stereo_residuals(cam: StereoCamera, Xc: np.ndarray, xy: np.ndarray, x_right: np.ndarray) -> np.ndarray:
    """Predicted minus measured (M, 3) pixels: left x, left y, right x (0 where x_right is NaN).

    Xc (M, 3) points in the left camera frame, metres (z > 0 expected).
    """
    z = Xc[:, 2]
    u = cam.fx_px * Xc[:, 0] / z + cam.cx_px
    v = cam.fy_px * Xc[:, 1] / z + cam.cy_px
    ur = u - cam.fx_px * cam.baseline_m / z + cam.right_cx_offset_px
    r = np.stack([u - xy[:, 0], v - xy[:, 1], ur - np.nan_to_num(x_right)], axis=1)
    r[np.isnan(x_right), 2] = 0.0
    return r


def _robust(s: np.ndarray, loss: str, k: float):
    """rho(s) and the IRLS weight rho'(s)/s for residual norms s (M,)."""
    if loss == "huber":
        inside = s <= k
        rho = np.where(inside, 0.5 * s * s, k * (s - 0.5 * k))
        w = np.where(inside, 1.0, k / np.maximum(s, 1e-300))
    else:
        q = (s / k) ** 2
        rho = 0.5 * k * k * np.log1p(q)
        w = 1.0 / (1.0 + q)
    return rho, w


def _evaluate(cam, T_cw, X, pb: BundleProblem, opts: BundleOptions):
    """Residuals (M, 3), valid mask (M,), norms (M,), robust cost and weights at (T_cw, X)."""
    Xc = _project(T_cw, X, pb.obs_pose, pb.obs_point)
    valid = Xc[:, 2] > opts.min_depth_m
    Xc_safe = np.where(valid[:, None], Xc, [0.0, 0.0, 1.0])
    r = stereo_residuals(cam, Xc_safe, pb.obs_xy, pb.obs_x_right)
    r[~valid] = 0.0
    s = np.linalg.norm(r, axis=1)
    rho, w = _robust(s, opts.loss, opts.robust_scale_px)
    w = np.where(valid, w, 0.0)
    return Xc_safe, r, valid, s, float(np.sum(rho[valid])), w


def _jacobian_into(A: np.ndarray, cam: StereoCamera, Xc: np.ndarray, R_cw: np.ndarray, has_right: np.ndarray):
    """Write d residual / d [pose perturbation (6), point_world (3)] of every observation into
    A[:, :, :9] (A (M, 3, >= 9)), column by column (a batched matmul per term cost more here).

    The pose update is T_cw <- Exp(rho, phi) T_cw, so d Xc = rho + phi x Xc = [I, -[Xc]x] (rho, phi);
    d Xc / d point_world = R_cw (M, 3, 3). A row [p, q, c] of d pixel / d Xc gives the rotation
    columns [c y - q z, p z - c x, q x - p y] and the point columns p R0 + q R1 + c R2.
    """
    x, y, z = Xc[:, 0], Xc[:, 1], Xc[:, 2]
    iz = 1.0 / z
    fxz, fyz = cam.fx_px * iz, cam.fy_px * iz
    zero = np.zeros_like(z)
    rows = ((fxz, zero, -fxz * x * iz), (zero, fyz, -fyz * y * iz),
            (fxz, zero, -fxz * (x - cam.baseline_m) * iz))
    for k, (p, q, c) in enumerate(rows):
        A[:, k, 0], A[:, k, 1], A[:, k, 2] = p, q, c
        A[:, k, 3] = c * y - q * z
        A[:, k, 4] = p * z - c * x
        A[:, k, 5] = q * x - p * y
        A[:, k, 6:9] = p[:, None] * R_cw[:, 0] + q[:, None] * R_cw[:, 1] + c[:, None] * R_cw[:, 2]
    A[~has_right, 2, :9] = 0.0


def _exp_update(T_cw: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Left update of (F, 4, 4) poses by (F, 6) (translation, rotation vector)."""
    out = T_cw.copy()
    for i in range(len(d)):
        phi = d[i, 3:]
        th = float(np.linalg.norm(phi))
        Kx = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
        if th < 1e-12:
            R = np.eye(3) + Kx
        else:
            R = np.eye(3) + np.sin(th) / th * Kx + (1 - np.cos(th)) / th ** 2 * (Kx @ Kx)
        out[i, :3, :3] = R @ T_cw[i, :3, :3]
        out[i, :3, 3] = R @ T_cw[i, :3, 3] + d[i, :3]
    return out


def _free_sets(pb: BundleProblem, valid: np.ndarray):
    """Which poses and points the solver moves: poses after the gauge with a valid observation; points
    with a valid stereo observation or two valid observations (else their depth is unobservable)."""
    has_right = ~np.isnan(pb.obs_x_right)
    n_obs = np.bincount(pb.obs_point[valid], minlength=len(pb.points_world))
    n_st = np.bincount(pb.obs_point[valid & has_right], minlength=len(pb.points_world))
    free_pt = (n_st >= 1) | (n_obs >= 2)
    pose_obs = np.bincount(pb.obs_pose[valid], minlength=len(pb.T_world_cam))
    free_pose = pose_obs > 0
    free_pose[:pb.n_fixed] = False
    return free_pose, free_pt


class _Layout:
    """Index bookkeeping, built once per problem: observation -> free pose f / free point q (-1 when
    held), and the sort orders that sum observations per pose and per point (np.add.at is slow)."""

    def __init__(self, pb: BundleProblem, free_pose: np.ndarray, free_pt: np.ndarray, n_offset: int = 0):
        self.nf, self.nq = int(free_pose.sum()), int(free_pt.sum())
        self.nc = int(n_offset)   # 1: the right camera's offset is one more unknown
        fmap = np.full(len(free_pose), -1)
        fmap[free_pose] = np.arange(self.nf)
        qmap = np.full(len(free_pt), -1)
        qmap[free_pt] = np.arange(self.nq)
        self.f, self.q = fmap[pb.obs_pose], qmap[pb.obs_point]
        self.pose_ok, self.pt_ok = self.f >= 0, self.q >= 0
        self.by_pose = self._segments(self.f)
        self.by_point = self._segments(self.q)
        both = self.pose_ok & self.pt_ok
        self.both = np.nonzero(both)[0]
        key = self.q[both] * max(self.nf, 1) + self.f[both]
        self.pairs_unique = len(np.unique(key)) == len(key)

    @staticmethod
    def _segments(idx):
        """(order, starts, keys) of the observations with idx >= 0, grouped by idx."""
        sel = np.nonzero(idx >= 0)[0]
        order = sel[np.argsort(idx[sel], kind="stable")]
        s = idx[order]
        starts = np.flatnonzero(np.r_[True, s[1:] != s[:-1]]) if len(s) else np.zeros(0, np.int64)
        return order, starts, s[starts] if len(s) else np.zeros(0, np.int64)


def _sum_by(H: np.ndarray, seg, n: int) -> np.ndarray:
    order, starts, keys = seg
    out = np.zeros((n,) + H.shape[1:])
    if len(order):
        out[keys] = np.add.reduceat(H[order], starts, axis=0)
    return out


# Products here are batched matmuls over small blocks, never one large 2-D matmul: a threaded BLAS call
# on a (30 x 1600) @ (1600 x 30) product took 208 ms on this loaded 2-core machine (0.6 ms on one
# thread); the batched form never starts BLAS threads.
def _normal_equations(cam, T_cw, Xc, r, w, has_right, pb: BundleProblem, lay: _Layout):
    """IRLS-weighted Gauss-Newton blocks over the free variables: U (F, 6, 6), bp (F, 6),
    V (Q, 3, 3), bx (Q, 3), W (Q, 6 F + C, 3) (pose-point coupling, dense over the window's poses; C = 1
    with the right camera's offset as an unknown, its column last), extra: None, or the offset's (pose
    coupling (6 F,), its own diagonal, its gradient)."""
    sw = np.sqrt(w)
    A = np.empty((len(w), 3, 10))
    _jacobian_into(A, cam, Xc, T_cw[pb.obs_pose, :3, :3], has_right)
    A[:, :, 9] = r
    A *= sw[:, None, None]
    # only the blocks the solver needs, each summed over as few groups as it has (reduceat over 500
    # groups of a (M, 10, 10) array took 4 ms here, over 6 groups it is cheap)
    Hp = np.swapaxes(A[:, :, :6], 1, 2) @ A          # (M, 6, 10): pose rows of J^T [J r]
    Hq = np.swapaxes(A[:, :, 6:9], 1, 2) @ A[:, :, 6:]   # (M, 3, 4): point rows
    Up = _sum_by(Hp[:, :, [0, 1, 2, 3, 4, 5, 9]], lay.by_pose, lay.nf)
    Vq = _sum_by(Hq, lay.by_point, lay.nq)
    W = np.zeros((lay.nq, lay.nf, 6, 3))
    b = lay.both
    if lay.pairs_unique:
        W[lay.q[b], lay.f[b]] = Hp[b, :, 6:9]
    else:
        np.add.at(W, (lay.q[b], lay.f[b]), Hp[b, :, 6:9])
    W = W.reshape(lay.nq, 6 * lay.nf, 3)
    extra = None
    if lay.nc:
        # d (right x residual) / d offset = 1 where there is a right x; ac: that Jacobian, weighted
        ac = sw * has_right
        Wc = _sum_by(A[:, 2, 6:9] * ac[:, None], lay.by_point, lay.nq)            # (Q, 3)
        Upc = _sum_by(A[:, 2, :6] * ac[:, None], lay.by_pose, lay.nf)             # (F, 6)
        W = np.concatenate([W, Wc[:, None, :]], axis=1)
        extra = (Upc.reshape(-1), float(ac @ ac), float(ac @ A[:, 2, 9]))
    return Up[:, :, :6], Up[:, :, 6], Vq[:, :, :3], Vq[:, :, 3], W, extra


def _gram(A: np.ndarray, B: np.ndarray, chunk: int = 192) -> np.ndarray:
    """sum_p A[p] B[p]^T for A, B (P, n, 3) -> (n, n), as products over chunks of at most ``chunk``
    columns, each too small to start BLAS threads (one (30 x 1900) product: 33 ms here, chunks: 0.9 ms;
    einsum: 6 ms)."""
    n, k = A.shape[1], A.shape[0] * A.shape[2]
    S = np.zeros((n, n))
    if n == 0 or k == 0:
        return S
    a = np.swapaxes(A, 0, 1).reshape(n, k)
    b = np.swapaxes(B, 0, 1).reshape(n, k)
    for i in range(0, a.shape[1], chunk):
        S += a[:, i:i + chunk] @ b[:, i:i + chunk].T
    return S


def _reduced_system(U, bp, V, bx, W, extra, lam):
    """The damped reduced camera system S dc = -g over the free poses (6 F) and, with extra, the
    right camera's offset (the last row). Returns (S, g, Vinv)."""
    nf = len(U)
    eye6, eye3 = np.eye(6), np.eye(3)
    # Marquardt damping of both blocks (relative to their diagonals; a tiny floor keeps them invertible)
    Ud = U + lam * np.einsum("fii->fi", U)[:, :, None] * eye6 + 1e-12 * eye6
    Vinv = np.linalg.inv(V + lam * np.einsum("pii->pi", V)[:, :, None] * eye3 + 1e-12 * eye3)
    WV = W @ Vinv                                                # (Q, 6F + C, 3)
    S = -_gram(WV, W)
    for f in range(nf):
        S[6 * f:6 * f + 6, 6 * f:6 * f + 6] += Ud[f]
    g = -(WV @ bx[:, :, None]).sum(axis=0)[:, 0] if len(W) else np.zeros(len(S))
    g[:6 * nf] += bp.reshape(-1)
    if extra is not None:
        upc, ucc, bc = extra
        S[-1, :6 * nf] += upc
        S[:6 * nf, -1] += upc
        S[-1, -1] += ucc * (1.0 + lam) + 1e-12
        g[-1] += bc
    return S, g, Vinv


def _solve_schur(U, bp, V, bx, W, extra, lam):
    """One damped step: pose updates (6 F,) from the reduced camera system, then point updates (Q, 3)."""
    S, g, Vinv = _reduced_system(U, bp, V, bx, W, extra, lam)
    dc = np.linalg.solve(S, -g) if len(S) else np.zeros(0)
    rhs = bx[:, :, None] + np.swapaxes(W, 1, 2) @ np.broadcast_to(dc[:, None], (len(W), len(dc), 1))
    return dc, -(Vinv @ rhs)[:, :, 0]


def _measure_offset(camera, T_cw, Xc, r, w, s, valid, has_right, pb, free_pose, free_pt):
    """What the window's data say of the right camera's offset at (T_cw, points), with it held:
    (offset px, information 1 / px^2). The offset's part of one undamped Gauss-Newton step with the
    offset an unknown, the free poses free too and the points eliminated; its information 1 / (S^-1)_cc
    is scaled by the per-coordinate residual variance the robust weights leave (not 1 px^2)."""
    lay = _Layout(pb, free_pose, free_pt, n_offset=1)
    S, g, _ = _reduced_system(*_normal_equations(camera, T_cw, Xc, r, w, has_right, pb, lay), 0.0)
    dims = 2 * valid + (valid & has_right)
    dof = int(dims.sum()) - 6 * lay.nf - 3 * lay.nq - 1
    var = float(np.sum(w * s * s) / max(dof, 1))
    try:
        step = float(np.linalg.solve(S, -g)[-1])
        info = float(1.0 / np.linalg.inv(S)[-1, -1]) / max(var, 1e-6)
    except np.linalg.LinAlgError:
        return float("nan"), 0.0
    if not (np.isfinite(step) and np.isfinite(info) and info > 0):
        return float("nan"), 0.0
    return camera.right_cx_offset_px + step, info


def _triangulate(cam: StereoCamera, xy: np.ndarray, x_right: np.ndarray) -> np.ndarray:
    """Rectified stereo: left pixels xy (N, 2) and right x (N,) -> points (N, 3) in the left camera."""
    z = cam.fx_px * cam.baseline_m / (xy[:, 0] - x_right + cam.right_cx_offset_px)
    return np.stack([(xy[:, 0] - cam.cx_px) * z / cam.fx_px, (xy[:, 1] - cam.cy_px) * z / cam.fy_px, z], axis=1)


def bundle_adjust(problem: BundleProblem, camera: StereoCamera, options: BundleOptions = BundleOptions()) -> BundleResult:
    """Robust windowed stereo BA: refine the free poses and points of ``problem``; see the module doc.

    A point with a single stereo observation does not constrain any pose (its three residuals fit its
    three coordinates exactly, so it adds nothing to the reduced camera system): it is left out of the
    iterations and re-triangulated from its observation at the adjusted pose, its exact minimiser. In a
    window where most landmarks were born at one keyframe and never seen at another, this halves the work.
    """
    import time

    if not isinstance(problem, BundleProblem):
        raise InputError(f"bundle_adjust: problem must be a BundleProblem, got {type(problem).__name__}")
    if not isinstance(camera, StereoCamera):
        raise InputError(f"bundle_adjust: camera must be a StereoCamera, got {type(camera).__name__}")
    if not isinstance(options, BundleOptions):
        raise InputError(f"bundle_adjust: options must be BundleOptions, got {type(options).__name__}")
    t0 = time.perf_counter()
    pb, opts = problem, options
    T_cw = se3_inverse(pb.T_world_cam)
    cost0 = _evaluate(camera, T_cw, pb.points_world, pb, opts)[4]
    # single stereo observations (positive disparity, in front of the camera): closed form, not iterated
    Xc0 = _project(T_cw, pb.points_world, pb.obs_pose, pb.obs_point)
    n_obs = np.bincount(pb.obs_point, minlength=len(pb.points_world))
    single_obs = (n_obs[pb.obs_point] == 1) & ~np.isnan(pb.obs_x_right) \
        & (pb.obs_xy[:, 0] - np.nan_to_num(pb.obs_x_right) + camera.right_cx_offset_px > 0) \
        & (Xc0[:, 2] > opts.min_depth_m)
    single_pt = np.zeros(len(pb.points_world), bool)
    single_pt[pb.obs_point[single_obs]] = True
    keep_obs = ~single_pt[pb.obs_point]
    keep_pt = np.nonzero(~single_pt)[0]
    remap = np.full(len(pb.points_world), -1)
    remap[keep_pt] = np.arange(len(keep_pt))
    sub = BundleProblem(pb.T_world_cam, pb.points_world[keep_pt], pb.obs_pose[keep_obs],
                        remap[pb.obs_point[keep_obs]], pb.obs_xy[keep_obs], pb.obs_x_right[keep_obs], pb.n_fixed)
    T_cw, X_sub, iters, converged, free_pose, nq, measured = _levenberg_marquardt(sub, camera, opts, T_cw)
    X = pb.points_world.copy()
    X[keep_pt] = X_sub
    if single_obs.any():
        xc = _triangulate(camera, pb.obs_xy[single_obs], pb.obs_x_right[single_obs])
        T_wc = se3_inverse(T_cw[pb.obs_pose[single_obs]])
        X[pb.obs_point[single_obs]] = (T_wc[:, :3, :3] @ xc[:, :, None])[:, :, 0] + T_wc[:, :3, 3]
    _Xc, _r, _valid, s, cost, w = _evaluate(camera, T_cw, X, pb, opts)
    T_out = pb.T_world_cam.copy()   # fixed poses come back bit for bit
    T_out[free_pose] = se3_inverse(T_cw[free_pose])
    return BundleResult(
        T_world_cam=T_out, points_world=X, weights=w, residual_px=s, cost_initial=cost0, cost_final=cost,
        iterations=iters, converged=converged, n_free_poses=int(free_pose.sum()),
        n_free_points=nq + int(single_pt.sum()), timings_ms={"bundle": (time.perf_counter() - t0) * 1e3},
        right_cx_measured_px=measured[0], right_cx_measured_info=measured[1])


def _levenberg_marquardt(pb: BundleProblem, camera: StereoCamera, opts: BundleOptions, T_cw: np.ndarray):
    """The iterations: (T_cam_world (K, 4, 4), points (P, 3), steps tried, converged, free pose mask (K,),
    number of free points, (the measured offset, its information) or (NaN, 0))."""
    X = pb.points_world.copy()
    has_right = ~np.isnan(pb.obs_x_right)
    Xc, r, valid, s, cost, w = _evaluate(camera, T_cw, X, pb, opts)
    free_pose, free_pt = _free_sets(pb, valid)
    lay = _Layout(pb, free_pose, free_pt)
    nf = lay.nf
    lam, iters, converged = opts.initial_damping, 0, False
    n_iter = opts.iterations if (nf or lay.nq) and len(pb.obs_pose) else 0
    while iters < n_iter:
        ne = _normal_equations(camera, T_cw, Xc, r, w, has_right, pb, lay)
        accepted = False
        while iters < n_iter and not accepted:
            iters += 1
            try:
                dc, dxf = _solve_schur(*ne, lam)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            T_new = T_cw.copy()
            if nf:
                T_new[free_pose] = _exp_update(T_cw[free_pose], dc.reshape(nf, 6))
            X_new = X.copy()
            X_new[free_pt] += dxf
            ev = _evaluate(camera, T_new, X_new, pb, opts)
            # a step that drops observations (points pushed behind a camera) must not look cheaper
            if ev[4] < cost and int(ev[2].sum()) >= int(valid.sum()):
                rel = (cost - ev[4]) / max(cost, 1e-300)
                T_cw, X = T_new, X_new
                Xc, r, valid, s, cost, w = ev
                lam = max(lam / 10.0, 1e-12)
                accepted = True
                if rel < opts.relative_tolerance:
                    converged = True
            else:
                lam *= 10.0
                if lam > 1e8:
                    converged = True   # no descent direction left: at a minimum to working precision
                    break
        if converged or not accepted:
            break
    measured = (float("nan"), 0.0)
    if opts.measure_right_cx and bool((valid & has_right).any()):
        measured = _measure_offset(camera, T_cw, Xc, r, w, s, valid, has_right, pb, free_pose, free_pt)
    return T_cw, X, iters, bool(converged or n_iter == 0), free_pose, lay.nq, measured


class RightCxEstimate:
    """The right camera's offset, fused over windows: what the odometry applies, and why.

    Each keyframe's window gives a measurement (px) and its information (1 / px^2). Consecutive windows
    share keyframes, so each measurement's information is divided by ``overlap`` (the window's keyframes),
    and the measurements scatter more than their own information says (the windows' errors are not only
    pixel noise): the variance of the mean is scaled by the Birge ratio chi^2 / (n - 1) when it is over 1.
    A Gaussian prior at 0 (the calibration as given) of ``prior_sigma_px`` is the rest.

    ``applied_px`` is what the odometry uses: 0 until |mean| clears tau = max(deadband_px, 2 sigma), then
    the mean itself, until |mean| falls back under tau / 2 (hysteresis, so that a mean near tau does not
    switch the offset on and off from keyframe to keyframe). Applied in full, not shrunk: a measurement
    taken with an offset applied leans towards that offset, so an estimate applied in part holds itself
    down (KITTI 06, FPC-Net: the estimate stayed near 0.09 px with a shrunk offset applied, 0.12-0.13 px
    with the full one; shifting the right images says 0.145 px). The dead band is the estimator's own
    error where the offset is 0: on the generated sequences, whose disparity bias changes with disparity
    by a few hundredths of a pixel, it measures up to 0.047 px (docs/vo.md).
    """

    def __init__(self, prior_sigma_px: float = 0.5, deadband_px: float = 0.07, overlap: int = 3):
        for name, v in (("prior_sigma_px", prior_sigma_px), ("deadband_px", deadband_px), ("overlap", overlap)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not np.isfinite(v) \
                    or v < 0 or (v == 0 and name != "deadband_px"):
                raise InputError(f"RightCxEstimate.{name}: expected a finite number "
                                 f"{'>= 0' if name == 'deadband_px' else '> 0'}, got {v!r}")
        self.prior_sigma_px, self.deadband_px, self.overlap = float(prior_sigma_px), float(deadband_px), float(overlap)
        self.n = 0
        self._s0 = self._s1 = self._s2 = 0.0
        self.mean_px, self.sigma_px, self.applied_px = 0.0, self.prior_sigma_px, 0.0

    def add(self, offset_px: float, info: float) -> None:
        """One window's measurement; a NaN or non-positive information is ignored."""
        if not (np.isfinite(offset_px) and np.isfinite(info) and info > 0):
            return
        self.n += 1
        self._s0 += info
        self._s1 += info * offset_px
        self._s2 += info * offset_px * offset_px
        m = self._s1 / self._s0
        birge = max(1.0, max(self._s2 - self._s1 * m, 0.0) / (self.n - 1)) if self.n >= 3 else 1.0
        data_info = self._s0 / (birge * self.overlap)
        info_post = data_info + self.prior_sigma_px ** -2
        self.mean_px, self.sigma_px = data_info * m / info_post, float(np.sqrt(1.0 / info_post))
        tau = max(self.deadband_px, 2.0 * self.sigma_px)
        on = abs(self.mean_px) > (tau / 2 if self.applied_px != 0.0 else tau)
        self.applied_px = self.mean_px if on else 0.0
