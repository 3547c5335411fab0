"""Stereo calibration in the form of ROS camera_info, its validation, and rectification.

A ``CameraCalibration`` holds exactly what sensor_msgs/CameraInfo holds (K, D,
distortion_model, R, P, width, height). A ``StereoCalibration`` pairs two of them; its
rectified geometry is read from the two P matrices, as a ROS stereo pipeline does:
P_left = [K' | 0], P_right = [K' | (-fx' * baseline, 0, 0)].
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from fpc_ros.errors import CalibrationError, InputError

#: distortion models understood, with the number of D coefficients each accepts
DISTORTION_MODELS = {
    "plumb_bob": (4, 5, 8),  # radial-tangential (k1 k2 p1 p2 [k3 [k4 k5 k6]])
    "rational_polynomial": (8,),
    "equidistant": (4,),  # fisheye k1..k4
}


#: sane range of (rectified or undistorted focal length) / (raw focal length): outside it the
#: distortion coefficients do not describe the lens (k1 = 50 gives ~135x)
FOCAL_RATIO_RANGE = (0.25, 4.0)
#: smallest baseline (m) accepted between two raw cameras
MIN_BASELINE_M = 1e-6


def _arr(name: str, value, shape) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64)
    if a.size != int(np.prod(shape)):
        raise CalibrationError(f"{name}: expected {int(np.prod(shape))} values (shape {shape}), got {a.size}")
    a = a.reshape(shape)
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f"{name}: holds NaN or inf: {a.ravel().tolist()}")
    return a


@dataclass(frozen=True)
class CameraCalibration:
    """One camera, as in sensor_msgs/CameraInfo. Pixels; K (3, 3), D (n,), R (3, 3), P (3, 4)."""

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    distortion_model: str
    R: np.ndarray
    P: np.ndarray
    name: str = "camera"

    def __post_init__(self):
        n = self.name
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise CalibrationError(f"{n}.width/height: must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        K = _arr(f"{n}.K", self.K, (3, 3))
        if K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1.0) > 1e-9:
            raise CalibrationError(f"{n}.K: fx, fy must be > 0 and K[2,2] = 1, got {K.ravel().tolist()}")
        model = str(self.distortion_model)
        if model not in DISTORTION_MODELS:
            raise CalibrationError(
                f"{n}.distortion_model: '{model}' is not one of {sorted(DISTORTION_MODELS)}")
        D = np.asarray(self.D, dtype=np.float64).reshape(-1)
        if D.size == 0:
            D = np.zeros(DISTORTION_MODELS[model][-1 if model != "plumb_bob" else 1])
        if D.size not in DISTORTION_MODELS[model]:
            raise CalibrationError(
                f"{n}.D: model '{model}' takes {DISTORTION_MODELS[model]} coefficients, got {D.size}")
        if not np.all(np.isfinite(D)):
            raise CalibrationError(f"{n}.D: holds NaN or inf: {D.tolist()}")
        R = _arr(f"{n}.R", self.R, (3, 3))
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise CalibrationError(f"{n}.R: not a rotation matrix: {R.ravel().tolist()}")
        P = _arr(f"{n}.P", self.P, (3, 4))
        if P[0, 0] <= 0 or P[1, 1] <= 0:
            raise CalibrationError(f"{n}.P: fx', fy' must be > 0, got {P.ravel().tolist()}")
        for k, v in (("K", K), ("D", D), ("R", R), ("P", P)):
            v.setflags(write=False)
            object.__setattr__(self, k, v)
        object.__setattr__(self, "distortion_model", model)

    @property
    def is_rectified(self) -> bool:
        """True when images need no remapping: no distortion, R = I and K equal to P's K."""
        return (not np.any(self.D)) and np.allclose(self.R, np.eye(3)) and np.allclose(self.K, self.P[:, :3])


@dataclass(frozen=True)
class StereoCalibration:
    """A rectified-or-raw stereo pair; the left camera is the reference (cam0)."""

    left: CameraCalibration
    right: CameraCalibration
    #: tolerance (px) on the agreement of the two rectified P matrices
    tol_px: float = field(default=1e-3)

    def __post_init__(self):
        L, Rc = self.left, self.right
        if (L.width, L.height) != (Rc.width, Rc.height):
            raise CalibrationError(
                f"right.width/height: {Rc.width}x{Rc.height} differs from left {L.width}x{L.height}")
        if np.abs(L.P[:, :3] - Rc.P[:, :3]).max() > self.tol_px:
            raise CalibrationError(
                "right.P: its 3x3 part must equal left.P's for a rectified pair, got "
                f"left {L.P[:, :3].ravel().tolist()} right {Rc.P[:, :3].ravel().tolist()}")
        if np.abs(L.P[:, 3]).max() > self.tol_px:
            raise CalibrationError(f"left.P: last column must be zero, got {L.P[:, 3].tolist()}")
        if abs(Rc.P[1, 3]) > self.tol_px or abs(Rc.P[2, 3]) > self.tol_px:
            raise CalibrationError(
                f"right.P: only horizontal stereo is supported (P[1,3] = P[2,3] = 0), got {Rc.P[:, 3].tolist()}")
        if not self.baseline_m > 0:
            raise CalibrationError(
                f"right.P: baseline -P[0,3]/P[0,0] must be > 0 m, got {self.baseline_m:.6g} m")

    # --- rectified geometry -------------------------------------------------------------
    @property
    def baseline_m(self) -> float:
        """Rectified baseline in metres, from the right P matrix."""
        return float(-self.right.P[0, 3] / self.right.P[0, 0])

    @property
    def K_rect(self) -> np.ndarray:
        """Intrinsics (3, 3) of the rectified images."""
        return self.left.P[:, :3].copy()

    @property
    def fx_px(self) -> float:
        return float(self.left.P[0, 0])

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.left.width, self.left.height

    @property
    def is_rectified(self) -> bool:
        return self.left.is_rectified and self.right.is_rectified

    # --- constructors -------------------------------------------------------------------
    @staticmethod
    def rectified(width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                  baseline_m: float) -> "StereoCalibration":
        """An already-rectified pair (KITTI style): D = 0, R = I, K = P[:, :3]."""
        K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
        P0 = np.hstack([K, np.zeros((3, 1))])
        P1 = P0.copy()
        P1[0, 3] = -fx * baseline_m
        cam = lambda P, n: CameraCalibration(width, height, K, np.zeros(5), "plumb_bob", np.eye(3), P, n)
        return StereoCalibration(cam(P0, "left"), cam(P1, "right"))

    @staticmethod
    def from_raw(width: int, height: int, K_left, D_left, K_right, D_right, T_right_left,
                 distortion_model: str = "plumb_bob") -> "StereoCalibration":
        """Raw intrinsics plus extrinsics -> camera_info-style calibration with R, P from rectification.

        T_right_left (4, 4) maps points in the left camera frame into the right one
        (OpenCV's stereoRectify R, T). Rectified intrinsics keep only valid pixels (alpha 0).
        """
        T = _arr("T_right_left", T_right_left, (4, 4))
        Kl, Kr = _arr("left.K", K_left, (3, 3)), _arr("right.K", K_right, (3, 3))
        Dl = np.asarray(D_left, dtype=np.float64).reshape(-1)
        Dr = np.asarray(D_right, dtype=np.float64).reshape(-1)
        Rm, t = np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3].reshape(3, 1))
        size = (int(width), int(height))
        if np.abs(Rm @ Rm.T - np.eye(3)).max() > 1e-6:
            raise CalibrationError(f"T_right_left: rotation part is not a rotation matrix: {Rm.ravel().tolist()}")
        if float(np.linalg.norm(t)) < MIN_BASELINE_M:
            raise CalibrationError(f"T_right_left: the two cameras are at the same position (baseline "
                                   f"{float(np.linalg.norm(t)):.3g} m); a stereo pair needs a baseline > 0")
        for name, K in (("left.K", Kl), ("right.K", Kr)):
            if K[0, 0] <= 0 or K[1, 1] <= 0:
                raise CalibrationError(f"{name}: fx, fy must be > 0, got {K.ravel().tolist()}")
        try:
            if distortion_model == "equidistant":
                R1, R2, P1, P2, _Q = cv2.fisheye.stereoRectify(
                    Kl, Dl.reshape(4, 1), Kr, Dr.reshape(4, 1), size, Rm, t, flags=cv2.CALIB_ZERO_DISPARITY,
                    balance=0.0, fov_scale=1.0)
            else:
                R1, R2, P1, P2, _Q, _r1, _r2 = cv2.stereoRectify(
                    Kl, Dl, Kr, Dr, size, Rm, t, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
        except cv2.error as e:
            raise CalibrationError(f"T_right_left / D: OpenCV cannot rectify this pair: "
                                   f"{str(e).strip().splitlines()[-1]}") from None
        if not (np.all(np.isfinite(P1)) and np.all(np.isfinite(P2))):
            raise CalibrationError("T_right_left / D: rectification gives NaN or inf (degenerate geometry)")
        _check_rectified_focal(size, Kl, Dl, Kr, Dr, P1, distortion_model)
        if abs(P2[0, 3]) < abs(P2[1, 3]):
            raise CalibrationError("T_right_left: the cameras are stacked vertically; only horizontal stereo is supported")
        left = CameraCalibration(width, height, Kl, Dl, distortion_model, R1, P1, "left")
        right = CameraCalibration(width, height, Kr, Dr, distortion_model, R2, P2, "right")
        return StereoCalibration(left, right)

    # --- rectification ------------------------------------------------------------------
    def rectification_maps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(map_left_x, map_left_y, map_right_x, map_right_y), each (H, W) float32, for cv2.remap."""
        maps = []
        for cam in (self.left, self.right):
            if cam.distortion_model == "equidistant":
                mx, my = cv2.fisheye.initUndistortRectifyMap(
                    cam.K, cam.D.reshape(4, 1), cam.R, cam.P[:, :3], (cam.width, cam.height), cv2.CV_32FC1)
            else:
                mx, my = cv2.initUndistortRectifyMap(
                    cam.K, cam.D, cam.R, cam.P[:, :3], (cam.width, cam.height), cv2.CV_32FC1)
            maps += [mx, my]
        return tuple(maps)


def _undistorted_focal(size, K, D, model: str) -> float:
    """fx of the undistorted image that keeps only valid pixels (alpha 0), one camera alone."""
    if model == "equidistant":
        return float(cv2.fisheye.estimateNewCameraMatrixForUndistortRectify(
            K, D.reshape(4, 1), size, np.eye(3), balance=0.0)[0, 0])
    return float(cv2.getOptimalNewCameraMatrix(K, D, size, 0.0)[0][0, 0])


def _check_rectified_focal(size, Kl, Dl, Kr, Dr, P1, model: str) -> None:
    """CalibrationError when the rectified focal length (so the field of view) is out of a sane range
    for the raw one: the distortion coefficients of the camera named do not describe its lens."""
    lo, hi = FOCAL_RATIO_RANGE
    fx_rect = float(P1[0, 0])
    ratio = fx_rect / float(Kl[0, 0])
    if lo <= ratio <= hi:
        return
    worst, wr, wd = "left", 1.0, Dl
    for name, K, D in (("left", Kl, Dl), ("right", Kr, Dr)):
        try:
            r = _undistorted_focal(size, K, D, model) / float(K[0, 0])
        except cv2.error:
            r = float("inf")
        if not np.isfinite(r) or abs(np.log(max(r, 1e-12))) > abs(np.log(max(wr, 1e-12))):
            worst, wr, wd = name, r, D
    fov = float(np.degrees(2 * np.arctan(size[0] / (2 * fx_rect)))) if fx_rect > 0 else float("nan")
    raise CalibrationError(
        f"{worst}.D: rectified focal length fx' = {fx_rect:.0f} px is {ratio:.3g}x the raw fx {float(Kl[0, 0]):.0f} px "
        f"(sane {lo:g}x..{hi:g}x; horizontal field of view {fov:.1f} deg): the distortion coefficients "
        f"{np.round(wd, 6).tolist()} do not describe this lens")


class Rectifier:
    """Rectifies raw stereo pairs with precomputed maps; passes rectified input through."""

    def __init__(self, calib: StereoCalibration):
        self.calib = calib
        self._maps = None if calib.is_rectified else calib.rectification_maps()

    def __call__(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """left, right (H, W) uint8 raw -> rectified (H, W) uint8."""
        w, h = self.calib.image_size
        for name, img in (("left", left), ("right", right)):
            if img.shape[:2] != (h, w):
                raise InputError(f"{name} image is {img.shape[1]}x{img.shape[0]}, calibration says {w}x{h}")
        if self._maps is None:
            return left, right
        mlx, mly, mrx, mry = self._maps
        return (cv2.remap(left, mlx, mly, cv2.INTER_LINEAR),
                cv2.remap(right, mrx, mry, cv2.INTER_LINEAR))
