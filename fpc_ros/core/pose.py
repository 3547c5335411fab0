"""Camera pose from 3D-2D matches: P3P inside RANSAC, Levenberg-Marquardt refinement, covariance."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fpc_ros.core.config import PoseConfig


@dataclass(frozen=True)
class PoseEstimate:
    """T_cam_world (4, 4); inliers (N,) bool over the input matches; reproj_error_px (RMS over inliers);
    ok False with a reason when no pose could be trusted."""

    T_cam_world: np.ndarray
    inliers: np.ndarray
    reproj_error_px: float
    ok: bool
    reason: str = ""


def _T(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, np.float64).reshape(3, 1))[0]
    T[:3, 3] = np.asarray(tvec, np.float64).reshape(3)
    return T


def _rt(T: np.ndarray):
    return cv2.Rodrigues(np.ascontiguousarray(T[:3, :3]))[0], np.ascontiguousarray(T[:3, 3].reshape(3, 1))


def reprojection_residuals(points_world: np.ndarray, xy: np.ndarray, T_cam_world: np.ndarray,
                           K: np.ndarray) -> np.ndarray:
    """(N, 2) residuals, projected minus observed, pixels (inf for points behind the camera)."""
    pc = points_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * pc[:, 0] / z + K[0, 2]
        v = K[1, 1] * pc[:, 1] / z + K[1, 2]
    r = np.stack([u, v], axis=1) - xy
    r[~(z > 1e-6)] = np.inf
    return r


def refine_pose(points_world: np.ndarray, xy: np.ndarray, K: np.ndarray, T_cam_world: np.ndarray) -> np.ndarray:
    """Levenberg-Marquardt (cv2.solvePnPRefineLM) of T_cam_world on matches (N >= 3) -> refined T."""
    rvec, tvec = _rt(T_cam_world)
    obj = np.ascontiguousarray(points_world, np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(xy, np.float64).reshape(-1, 1, 2)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-10)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, None, rvec, tvec, criteria=crit)
    return _T(rvec, tvec)


def _pose_jacobian(pc: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points pc (N, 3) -> (projection Jacobian d(u, v)/d(p_cam) (N, 2, 3), reprojection
    Jacobian (N, 2, 6) for the right perturbation T_world_cam * exp(delta), delta = (rho, omega))."""
    n = len(pc)
    X, Y, Z = pc[:, 0], pc[:, 1], pc[:, 2]
    fx, fy = K[0, 0], K[1, 1]
    Jp = np.zeros((n, 2, 3))
    Jp[:, 0, 0] = fx / Z
    Jp[:, 0, 2] = -fx * X / Z ** 2
    Jp[:, 1, 1] = fy / Z
    Jp[:, 1, 2] = -fy * Y / Z ** 2
    # p_cam' = exp(-delta) p_cam ~ p_cam - rho + p_cam x omega  ->  d/d(rho, omega) = [-I, [p]_x]
    Jd = np.zeros((n, 3, 6))
    Jd[:, :, :3] = -np.eye(3)
    Jd[:, 0, 4], Jd[:, 0, 5] = -Z, Y
    Jd[:, 1, 3], Jd[:, 1, 5] = Z, -X
    Jd[:, 2, 3], Jd[:, 2, 4] = -Y, X
    return Jp, np.einsum("nij,njk->nik", Jp, Jd)


def landmark_weights(Jp: np.ndarray, ray_cam: np.ndarray, sigma_depth_m: np.ndarray, sigma_px: float) -> np.ndarray:
    """(N, 2, 2) inverse covariances of the reprojection residuals of landmarks with uncertain depth.

    Jp (N, 2, 3) projection Jacobians d(u, v)/d(p_cam) (``_pose_jacobian``); ray_cam (N, 3) unit ray
    each landmark was triangulated along, rotated into the current camera; sigma_depth_m (N,) its
    depth standard deviation along that ray. A residual's covariance is sigma_px^2 I + s s^T with
    s = Jp ray sigma_depth_m, the pixel motion of a one-sigma slide along the ray; its inverse, by
    Sherman-Morrison: (I - s s^T / (sigma_px^2 + |s|^2)) / sigma_px^2.
    """
    s = np.einsum("nij,nj->ni", Jp, ray_cam) * np.asarray(sigma_depth_m, np.float64)[:, None]
    s2 = sigma_px ** 2
    ss = s[:, :, None] * s[:, None, :]
    return (np.eye(2)[None] - ss / (s2 + np.sum(s * s, axis=1))[:, None, None]) / s2


def refine_pose_depth_weighted(points_world: np.ndarray, xy: np.ndarray, K: np.ndarray, T_cam_world: np.ndarray,
                               ray_world: np.ndarray, sigma_depth_m: np.ndarray, sigma_px: float = 1.0,
                               iterations: int = 10) -> np.ndarray:
    """Gauss-Newton of T_cam_world with each landmark weighted by its depth uncertainty.

    points_world (N, 3), xy (N, 2) pixels; ray_world (N, 3) unit direction from the camera that
    triangulated each landmark; sigma_depth_m (N,) the standard deviation of its position along that
    ray (stereo: Z |X| sigma_d / (f b), i.e. the depth sigma Z^2 sigma_d / (f b) over the ray's cosine). A landmark's residual has the covariance sigma_px^2 I + s s^T,
    s = the pixel motion of a sigma_depth_m slide along its ray: far landmarks still fix the
    rotation (s is small for rotation-only motion) but weigh little along the directions in which
    their depth is unsure (stereo ORB-SLAM's close/far split, made continuous). -> refined T (4, 4).
    """
    T = np.array(T_cam_world, np.float64)
    P = np.asarray(points_world, np.float64)
    for _ in range(iterations):
        pc = P @ T[:3, :3].T + T[:3, 3]
        if not np.all(pc[:, 2] > 1e-6):
            break
        Jp, J = _pose_jacobian(pc, K)
        r = reprojection_residuals(P, xy, T, K)
        W = landmark_weights(Jp, ray_world @ T[:3, :3].T, sigma_depth_m, sigma_px)
        H = np.einsum("nai,nab,nbj->ij", J, W, J)
        g = np.einsum("nai,nab,nb->i", J, W, r)
        try:
            delta = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            break
        # T_world_cam <- T_world_cam exp(delta), i.e. T_cam_world <- exp(-delta) T_cam_world
        E = _T(-delta[3:], -delta[:3])
        T = E @ T
        if np.linalg.norm(delta) < 1e-10:
            break
    return T


def estimate_pose(points_world: np.ndarray, xy: np.ndarray, K: np.ndarray,
                  cfg: PoseConfig = PoseConfig()) -> PoseEstimate:
    """points (N, 3) world, xy (N, 2) rectified pixels -> PoseEstimate (P3P-RANSAC, then LM on inliers)."""
    n = len(points_world)
    fail = lambda why: PoseEstimate(np.eye(4), np.zeros(n, bool), float("inf"), False, why)
    if n < max(cfg.min_inliers, 4):
        return fail(f"too few temporal matches ({n} < {max(cfg.min_inliers, 4)})")
    obj = np.ascontiguousarray(points_world, np.float64).reshape(-1, 1, 3)
    img = np.ascontiguousarray(xy, np.float64).reshape(-1, 1, 2)
    if not (np.isfinite(obj).all() and np.isfinite(img).all()):
        return fail("non-finite matches")
    try:
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            obj, img, K, None, iterationsCount=cfg.ransac_iterations, reprojectionError=cfg.ransac_reproj_px,
            confidence=cfg.ransac_confidence, flags=cv2.SOLVEPNP_P3P)
    except cv2.error as e:  # degenerate configurations (all points on a line...) make OpenCV throw
        return fail(f"P3P-RANSAC failed: {str(e).strip().splitlines()[-1]}")
    if not ok or inl is None or len(inl) < cfg.min_inliers:
        return fail(f"too few P3P-RANSAC inliers ({0 if inl is None else len(inl)} < {cfg.min_inliers})")
    mask = np.zeros(n, bool)
    mask[inl.reshape(-1)] = True
    T = refine_pose(points_world[mask], xy[mask], K, _T(rvec, tvec))
    # re-score all matches with the refined pose (LM moves the pose; RANSAC's set may shift)
    res = np.linalg.norm(reprojection_residuals(points_world, xy, T, K), axis=1)
    mask = res <= cfg.ransac_reproj_px
    if mask.sum() < cfg.min_inliers:
        return fail(f"too few inliers after refinement ({int(mask.sum())} < {cfg.min_inliers})")
    T = refine_pose(points_world[mask], xy[mask], K, T)
    res = np.linalg.norm(reprojection_residuals(points_world, xy, T, K), axis=1)
    mask = res <= cfg.ransac_reproj_px
    rms = float(np.sqrt(np.mean(res[mask] ** 2))) if mask.any() else float("inf")
    if mask.sum() < cfg.min_inliers or not np.isfinite(T).all():
        return fail(f"too few inliers after refinement ({int(mask.sum())} < {cfg.min_inliers})")
    return PoseEstimate(T, mask, rms, True, "")


def pose_covariance(points_world: np.ndarray, xy: np.ndarray, T_cam_world: np.ndarray, K: np.ndarray,
                    ray_world: np.ndarray | None = None, sigma_depth_m: np.ndarray | None = None,
                    sigma_px: float = 1.0) -> np.ndarray:
    """(6, 6) covariance of the camera pose, (x, y, z, rx, ry, rz) in the camera frame.

    Gauss-Newton approximation with the reprojection Jacobian J for a right perturbation
    T_world_cam * exp(delta). Without ``ray_world``: sigma^2 (J^T J)^-1, sigma^2 from the residuals
    (2N - 6 dof), the landmarks taken as exact. With ray_world (N, 3) and sigma_depth_m (N,) (as for
    refine_pose_depth_weighted): (J^T W J)^-1 with W = landmark_weights, each residual's covariance
    sigma_px^2 I + s s^T (s: a one-sigma slide of the landmark along its triangulation ray), so the
    landmarks' stereo depth uncertainty enters; the residuals do not.
    """
    n = len(points_world)
    if n < 4:
        return np.full((6, 6), np.nan)
    pc = points_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    Jp, J = _pose_jacobian(pc, K)
    if ray_world is None:
        J = J.reshape(-1, 6)
        r = reprojection_residuals(points_world, xy, T_cam_world, K).reshape(-1)
        sigma2 = float(r @ r) / max(2 * n - 6, 1)
        H, scale = J.T @ J, sigma2
    else:
        W = landmark_weights(Jp, np.asarray(ray_world, np.float64) @ T_cam_world[:3, :3].T, sigma_depth_m, sigma_px)
        H, scale = np.einsum("nai,nab,nbj->ij", J, W, J), 1.0
    try:
        return np.linalg.inv(H) * scale
    except np.linalg.LinAlgError:
        return np.full((6, 6), np.nan)
