"""Stereo calibration in the form of ROS camera_info, its validation, and rectification.

A ``CameraCalibration`` holds exactly what sensor_msgs/CameraInfo holds (K, D,
distortion_model, R, P, width, height). A ``StereoCalibration`` pairs two of them; its
rectified geometry is read from the two P matrices, as a ROS stereo pipeline does:
P_left = [K' | 0], P_right = [K' | (-fx' * baseline, 0, 0)].

Both constructors also refuse a calibration no real camera has (check_camera_plausible, the baseline
range): every source of a calibration (calib.txt, sensor.yaml, camera_info in a bag or on a topic)
builds one of these, so every source meets the same bounds (docs/reliability.md lists them).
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


# --- plausibility: bounds no real stereo camera on a robot falls outside -------------------------
#: sane range of (rectified or undistorted focal length) / (raw focal length): outside it the
#: distortion coefficients do not describe the lens (k1 = 50 gives ~47x). One rule for every source:
#: each camera's K, D (CameraCalibration) and a raw pair's rectified P against its K (StereoCalibration).
FOCAL_RATIO_RANGE = (0.25, 4.0)
#: image width and height (px): smaller than a thermal core's 80x60 by 10x; the largest sensors sold are
#: ~15000 px wide
IMAGE_SIDE_RANGE_PX = (8, 32768)
#: focal length / image side (fx / width, fy / height): 0.02 is a pinhole field of view of 175 deg,
#: 100 one of 0.6 deg (a long telephoto); fx 1e-6 or 1e12 px are unit or exponent mistakes
FOCAL_PER_SIDE_RANGE = (0.02, 100.0)
#: fy / fx: the pixel aspect ratio (square pixels: 1; 2:1 binning or anamorphic optics stay inside)
PIXEL_ASPECT_RANGE = (0.5, 2.0)
#: the principal point lies inside the image grown by this fraction of its size on every side
#: (lenses put it near the centre; stereo rectification of verged cameras moves it, not by half an image)
PRINCIPAL_POINT_MARGIN = 0.5
#: rectified baseline (m): 1 mm is below the smallest endoscope and phone stereo pairs, 10 m above the
#: widest vehicle rigs; a baseline in mm taken as m (537 for 0.537) or a 700 km one is refused
BASELINE_RANGE_M = (1e-3, 10.0)
#: smallest baseline (m) accepted between two raw cameras before rectification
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
        check_camera_plausible(self)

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
        lo, hi = BASELINE_RANGE_M
        if not lo <= self.baseline_m <= hi:
            raise CalibrationError(
                f"right.P: baseline -P[0,3]/P[0,0] = {self.baseline_m:.6g} m is outside {lo:g}..{hi:g} m, the "
                "range of real stereo rigs (a baseline in mm, or P[0,3] not -fx' * baseline?)")
        for cam in (L, Rc):
            if not cam.is_rectified:
                _check_focal_ratio(f"{cam.name}.P", "rectified", float(cam.P[0, 0]), cam,
                                   "R, P and K do not describe one rectification of this camera")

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
        c = -Rm.T @ t.reshape(3)   # the right camera's centre in the left camera
        if abs(c[2]) > max(abs(c[0]), abs(c[1])):
            raise CalibrationError(f"T_right_left: the right camera is {abs(c[2]):.3g} m {'ahead of' if c[2] > 0 else 'behind'} "
                                   f"the left one and {float(np.hypot(c[0], c[1])):.3g} m beside it (centre "
                                   f"{np.round(c, 6).tolist()} m in the left camera); only side-by-side stereo is supported")
        for name, K in (("left.K", Kl), ("right.K", Kr)):
            if K[0, 0] <= 0 or K[1, 1] <= 0:
                raise CalibrationError(f"{name}: fx, fy must be > 0, got {K.ravel().tolist()}")
            check_intrinsics_plausible(name, K, *size)  # before OpenCV turns an absurd K into a NaN or a zoom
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


def _fov_deg(width: int, fx: float) -> float:
    return float(np.degrees(2 * np.arctan(width / (2 * fx)))) if fx > 0 else float("nan")


def _check_focal_ratio(field: str, what: str, fx_new: float, cam: CameraCalibration, why: str) -> None:
    """CalibrationError '<field>: <what> focal length fx' = ... is Nx the raw fx' outside FOCAL_RATIO_RANGE."""
    lo, hi = FOCAL_RATIO_RANGE
    fx = float(cam.K[0, 0])
    ratio = fx_new / fx
    if np.isfinite(ratio) and lo <= ratio <= hi:
        return
    raise CalibrationError(
        f"{field}: {what} focal length fx' = {fx_new:.0f} px is {ratio:.3g}x the raw fx {fx:.0f} px "
        f"(sane {lo:g}x..{hi:g}x; horizontal field of view {_fov_deg(cam.width, fx_new):.1f} deg): {why}")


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
    raise CalibrationError(
        f"{worst}.D: rectified focal length fx' = {fx_rect:.0f} px is {ratio:.3g}x the raw fx {float(Kl[0, 0]):.0f} px "
        f"(sane {lo:g}x..{hi:g}x; horizontal field of view {_fov_deg(size[0], fx_rect):.1f} deg): the distortion "
        f"coefficients {np.round(wd, 6).tolist()} do not describe this lens")


def check_camera_plausible(cam: CameraCalibration) -> None:
    """CalibrationError naming the field, the value and the bound when ``cam`` is no real camera: image
    size, focal lengths, pixel aspect and principal point of K and of P, and the distortion (an
    undistorted focal length within FOCAL_RATIO_RANGE of the raw one, no fold inside the image)."""
    for field, M in (("K", cam.K), ("P", cam.P[:, :3])):
        check_intrinsics_plausible(f"{cam.name}.{field}", M, cam.width, cam.height)
    if np.any(cam.D):
        _check_distortion(cam)


def check_intrinsics_plausible(field: str, M: np.ndarray, w: int, h: int) -> None:
    """The image size and the intrinsics ``M`` (3, 3) (K, or P's 3x3) part of check_camera_plausible;
    CalibrationError naming ``field`` ('left.K')."""
    lo, hi = IMAGE_SIDE_RANGE_PX
    if not (lo <= w <= hi and lo <= h <= hi):
        raise CalibrationError(f"{field.split('.')[0]}.width/height: {w}x{h} px is outside {lo}..{hi} px per side "
                               "(real camera sensors)")
    flo, fhi = FOCAL_PER_SIDE_RANGE
    alo, ahi = PIXEL_ASPECT_RANGE
    m = PRINCIPAL_POINT_MARGIN
    fx, fy, cx, cy = (float(M[0, 0]), float(M[1, 1]), float(M[0, 2]), float(M[1, 2]))
    for axis, f, side, side_name in (("fx", fx, w, "width"), ("fy", fy, h, "height")):
        if not flo * side <= f <= fhi * side:
            raise CalibrationError(
                f"{field}: {axis} = {f:.6g} px is outside {flo * side:.6g}..{fhi * side:.6g} px ({flo:g}..{fhi:g} "
                f"x the image {side_name} {side} px: a field of view between 0.6 and 175 deg)")
    if not alo <= fy / fx <= ahi:
        raise CalibrationError(f"{field}: fy / fx = {fy:.6g} / {fx:.6g} = {fy / fx:.3g} is outside {alo:g}..{ahi:g} "
                               "(the pixel aspect ratio of real sensors)")
    for axis, c, side in (("cx", cx, w), ("cy", cy, h)):
        if not -m * side <= c <= (1 + m) * side:
            raise CalibrationError(
                f"{field}: principal point {axis} = {c:.6g} px is outside {-m * side:g}..{(1 + m) * side:g} px "
                f"(the {w}x{h} image grown by {m:g} of its size on each side)")


def _check_distortion(cam: CameraCalibration) -> None:
    """The distortion part of check_camera_plausible (cam.D not all zero)."""
    why = f"the distortion coefficients {np.round(cam.D, 6).tolist()} do not describe this lens"
    try:
        f_und = _undistorted_focal((cam.width, cam.height), cam.K, cam.D, cam.distortion_model)
    except cv2.error:
        f_und = float("inf")
    _check_focal_ratio(f"{cam.name}.D", "undistorted", f_und, cam, why)
    fold = _fold_pixel(cam)
    if fold is not None:
        raise CalibrationError(
            f"{cam.name}.D: the distortion coefficients {np.round(cam.D, 6).tolist()} fold the image: going out from "
            f"the principal point, the lens model turns back at raw pixel ({fold[0]:.0f}, {fold[1]:.0f}), inside the "
            f"ellipse inscribed in the {cam.width}x{cam.height} image, so the pixels beyond it would be seen twice (a real lens maps its field "
            "of view one to one)")


#: fold search: rays from the principal point, samples per ray, and how far out (x the corners' radius)
FOLD_RAYS, FOLD_SAMPLES, FOLD_REACH = 24, 160, FOCAL_RATIO_RANGE[1]


def _fold_pixel(cam: CameraCalibration) -> tuple[float, float] | None:
    """The raw pixel (u, v) where projecting ever farther undistorted points stops moving outward while
    still inside the ellipse inscribed in the image (the distortion polynomial turns back: k1 = -50), or None."""
    K, w, h = cam.K, cam.width, cam.height
    c = np.array([K[0, 2], K[1, 2]])
    corners = (np.array([[0, 0], [w, 0], [0, h], [w, h]], float) - c) / [K[0, 0], K[1, 1]]
    reach = FOLD_REACH * float(np.linalg.norm(corners, axis=1).max())
    a = np.linspace(0, 2 * np.pi, FOLD_RAYS, endpoint=False)
    d = np.stack([np.cos(a), np.sin(a)], 1)                                   # (R, 2) ray directions
    t = np.linspace(0, reach, FOLD_SAMPLES)                                   # (S,) undistorted radii
    X = np.concatenate([d[:, None, :] * t[None, :, None], np.ones((FOLD_RAYS, FOLD_SAMPLES, 1))], 2).reshape(-1, 1, 3)
    try:
        if cam.distortion_model == "equidistant":
            px, _ = cv2.fisheye.projectPoints(X, np.zeros((3, 1)), np.zeros((3, 1)), K, cam.D.reshape(4, 1))
        else:
            px, _ = cv2.projectPoints(X, np.zeros(3), np.zeros(3), K, cam.D)
    except cv2.error:
        return None  # the focal-ratio check has judged these coefficients already
    px = px.reshape(FOLD_RAYS, FOLD_SAMPLES, 2)
    out = np.einsum("rsk,rk->rs", px - c, d * [K[0, 0], K[1, 1]] / np.hypot(*(d * [K[0, 0], K[1, 1]]).T)[:, None])
    # only the ellipse inscribed in the image around the principal point counts: the corners, where a
    # calibration has the least data, may hold a fold of a fitted polynomial that no pixel used relies on
    ax, ay = min(c[0], w - c[0]), min(c[1], h - c[1])
    if ax <= 0 or ay <= 0:
        return None
    inside = (((px[..., 0] - c[0]) / ax) ** 2 + ((px[..., 1] - c[1]) / ay) ** 2 <= 1) & np.isfinite(out)
    for r in range(FOLD_RAYS):
        n_in = int(np.argmin(inside[r])) if not inside[r].all() else FOLD_SAMPLES
        back = np.flatnonzero(np.diff(out[r, :n_in]) <= 0)
        if back.size:
            return float(px[r, back[0], 0]), float(px[r, back[0], 1])
    return None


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
