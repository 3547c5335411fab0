"""StereoOdometry: the pipeline and its state (landmarks, keyframes, motion prior, LOST, reset).

step(): rectify -> left features (front end) -> [keyframe: stereo + triangulation] ->
predict landmarks with a constant-velocity prior -> proximity (or descriptor) association ->
P3P-RANSAC + LM -> guided re-association with the new pose -> LM -> gates -> covariance.

Frames: internally everything is in the RECTIFIED left camera (x_rect = R_left x_raw). The
odometry world is the raw left camera optical frame at the first frame, and FrameResult's
T_world_cam is the pose of the RAW left camera: T_world_raw = T_world_rect @ T_rect_raw.
Landmarks are kept in the world frame and keep the 3D position triangulated at the keyframe
where they were born, so per-frame errors do not accumulate between keyframes.
"""
from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.config import OdometryConfig, config_to_params, load_config  # noqa: F401 (re-exported)
from fpc_ros.core.frontends import Features, HeatmapFrontend, make_frontend
from fpc_ros.core.geometry import rotation_angle, se3_inverse
from fpc_ros.core.heatmap import check_gray
from fpc_ros.core.pose import (estimate_pose, pose_covariance, refine_pose, refine_pose_depth_weighted,
                               reprojection_residuals)
from fpc_ros.core.stereo import StereoMatches, match_descriptors, match_epipolar, match_keypoints
from fpc_ros.core.tracking import associate_descriptors, associate_proximity, project, refine_klt
from fpc_ros.errors import CalibrationError, InputError

__all__ = ["TrackingStatus", "FrameResult", "StereoOdometry", "FRONTEND_FIELDS", "OdometryConfig", "load_config",
           "config_to_params"]


class TrackingStatus(str, enum.Enum):
    """A step's tracking status. str-valued: ``status == "LOST"`` and JSON give the name."""

    INITIALIZING = "INITIALIZING"
    TRACKING = "TRACKING"
    LOST = "LOST"

    def __str__(self) -> str:
        return self.value


#: OdometryConfig fields make_frontend builds the front end from (besides keypoints, which re-wraps it)
FRONTEND_FIELDS = ("frontend", "model_path", "providers", "threads", "input_scale")


#: keypoint_state values
KP_NEW, KP_TRACKED, KP_INLIER = 0, 1, 2


@dataclass(frozen=True)
class FrameResult:
    """One step's output. T_world_cam (4, 4): raw left camera optical frame in the odometry world.

    covariance (6, 6): (x, y, z, rx, ry, rz) perturbation in the raw left camera frame.
    keypoints_xy (N, 2) float32, rectified left image; keypoint_state (N,) uint8 (0 new, 1 tracked,
    2 inlier); matches_xy (M, 2, 2) float32 (previous xy, current xy) of inlier tracks, rectified
    pixels; landmarks_cam (K, 3) float32: inlier landmarks in the current raw left camera frame, metres.
    """

    stamp_ns: int
    T_world_cam: np.ndarray
    status: TrackingStatus
    reason: str
    n_keypoints: int
    n_stereo: int
    n_candidates: int
    n_inliers: int
    reproj_error_px: float
    covariance: np.ndarray
    timings_ms: dict = field(default_factory=dict)
    keypoints_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    keypoint_state: np.ndarray = field(default_factory=lambda: np.zeros((0,), np.uint8))
    matches_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2), np.float32))
    landmarks_cam: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    heatmap: np.ndarray | None = None
    is_keyframe: bool = False


class _Lazy:
    """A value computed on first call (timed into timings[key], ms), then cached."""

    def __init__(self, fn, timings: dict, key: str):
        self._fn, self._timings, self._key, self._value = fn, timings, key, None

    def __call__(self):
        if self._value is None:
            t = time.perf_counter()
            self._value = self._fn()
            self._timings[self._key] = (time.perf_counter() - t) * 1e3
        return self._value


def _check_calibration(calib) -> None:
    """CalibrationError unless ``calib`` is a StereoCalibration with finite K, D, R, P."""
    if not isinstance(calib, StereoCalibration):
        raise CalibrationError(f"calib: expected a StereoCalibration, got {type(calib).__name__}")
    for cam in (calib.left, calib.right):
        for k in ("K", "D", "R", "P"):
            if not np.all(np.isfinite(getattr(cam, k))):
                raise CalibrationError(f"{cam.name}.{k}: holds NaN or inf")


def _frontend_for(frontend, old: OdometryConfig, new: OdometryConfig):
    """The front end for ``new``: ``frontend`` (built for ``old``) kept or re-wrapped when it can be."""
    if any(getattr(old, f) != getattr(new, f) for f in FRONTEND_FIELDS):
        return make_frontend(new)
    if getattr(frontend, "cfg", new.keypoints) == new.keypoints:
        return frontend
    if isinstance(frontend, HeatmapFrontend):
        return HeatmapFrontend(frontend.model, new.keypoints)
    return make_frontend(new)


def _scale_motion(delta: np.ndarray, s: float) -> np.ndarray:
    """Relative motion (4, 4) scaled by s on the manifold (rotation vector and translation)."""
    if abs(s - 1.0) < 1e-9:
        return delta
    rvec = cv2.Rodrigues(np.ascontiguousarray(delta[:3, :3]))[0] * s
    out = np.eye(4)
    out[:3, :3] = cv2.Rodrigues(rvec)[0]
    out[:3, 3] = delta[:3, 3] * s
    return out


class StereoOdometry:
    """Stereo visual odometry over rectified (or raw, rectified here) image pairs."""

    def __init__(self, calib: StereoCalibration, config: OdometryConfig = OdometryConfig(), frontend=None):
        _check_calibration(calib)
        if not isinstance(config, OdometryConfig):
            raise InputError(f"config: expected an OdometryConfig, got {type(config).__name__}")
        from fpc_ros.core.calibration import Rectifier

        self.calib, self.cfg = calib, config
        self.rectifier = Rectifier(calib)
        self._use_calibration(calib)
        self.frontend = frontend if frontend is not None else make_frontend(config)
        cv2.setNumThreads(int(config.threads))
        self._T_world_rect = self.T_raw_rect.copy()  # world = raw left camera at the first frame
        self._left_rect = None
        self._clear_state()

    def _use_calibration(self, calib: StereoCalibration) -> None:
        """Rectification maps and the rectified geometry of ``calib`` (checked already)."""
        self.calib = calib
        self._maps = None if calib.is_rectified else calib.rectification_maps()
        self.K = calib.K_rect
        self.baseline_m = calib.baseline_m
        # x_rect = R_left x_raw
        self.T_rect_raw = np.eye(4)
        self.T_rect_raw[:3, :3] = calib.left.R
        self.T_raw_rect = se3_inverse(self.T_rect_raw)

    # --- changes at run time ------------------------------------------------------------------
    def reconfigure(self, config: OdometryConfig, frontend=None) -> None:
        """Run on with a new configuration from the current pose (the trajectory continues).

        Tracking re-initialises from stereo on the next step, as after reset(). The front end is
        kept while the fields it is built from (FRONTEND_FIELDS) are unchanged: a heatmap front end
        whose keypoint settings changed is re-wrapped around the same model, any other change
        builds the one the new config names; ``frontend`` given is used as it is."""
        if not isinstance(config, OdometryConfig):
            raise InputError(f"config: expected an OdometryConfig, got {type(config).__name__}")
        if frontend is None:
            frontend = _frontend_for(self.frontend, self.cfg, config)
        self.cfg, self.frontend = config, frontend
        cv2.setNumThreads(int(config.threads))
        self._clear_state()

    def set_calibration(self, calib: StereoCalibration) -> None:
        """Run on with a new calibration (another size, intrinsics or baseline) from the current pose.

        T_world_cam (the raw left camera) is kept; tracking re-initialises on the next step."""
        _check_calibration(calib)
        T_world_cam = self.T_world_cam
        self._use_calibration(calib)
        self._T_world_rect = T_world_cam @ self.T_raw_rect
        self._left_rect = None
        self._clear_state()

    @property
    def left_rect(self) -> np.ndarray | None:
        """The last step's left image in the rectified geometry the keypoints live in: (H, W) uint8
        (the input itself when the calibration is rectified). None before the first step and after
        set_calibration(); kept by reset()."""
        return self._left_rect

    # --- state ------------------------------------------------------------------------------
    def _clear_state(self) -> None:
        d = 0
        self._lm_world = np.zeros((0, 3))
        self._lm_xy = np.zeros((0, 2))      # last observed pixel (rectified left)
        self._lm_missed = np.zeros(0, np.int64)
        self._lm_desc = None
        self._lm_kf = np.zeros(0, np.int64)      # keyframe id where each landmark was triangulated
        self._lm_kf_xy = np.zeros((0, 2))        # ... and its pixel there
        self._lm_ray = np.zeros((0, 3))          # ... the unit ray it was triangulated along (world)
        self._lm_sigma_z = np.zeros(0)           # ... and its depth standard deviation there, metres
        self._kf_images: dict[int, np.ndarray] = {}
        self._kf_id = 0
        self._kf_ref = None
        self._delta = None                    # T_prev_cur of the last tracked step (rectified frame)
        self._dt_prev_ns = None
        self._last_stamp = None
        self._prev_left = None
        self._reset_reason = ""
        del d

    def reset(self) -> None:
        """Forget landmarks and motion; the next step re-initialises from stereo at the current pose."""
        self._clear_state()

    @property
    def T_world_cam(self) -> np.ndarray:
        """Current pose (4, 4) of the raw left camera in the odometry world."""
        return self._T_world_rect @ self.T_rect_raw

    # --- one frame ---------------------------------------------------------------------------
    def step(self, stamp_ns: int, left: np.ndarray, right: np.ndarray, want_heatmap: bool = False) -> FrameResult:
        """One stereo pair (H, W) uint8 -> FrameResult. Raises InputError on unusable input."""
        t_start = time.perf_counter()
        timings: dict[str, float] = {}
        try:
            stamp_ns = int(stamp_ns)
        except (TypeError, ValueError):
            raise InputError(f"stamp_ns: expected an integer (nanoseconds), got {stamp_ns!r}") from None
        left = check_gray(left, "left image")
        right = check_gray(right, "right image")
        w, h = self.calib.image_size
        for name, img in (("left image", left), ("right image", right)):
            if img.shape != (h, w):
                raise InputError(f"{name}: is {img.shape[1]}x{img.shape[0]}, the calibration says {w}x{h}")
        reason_prefix = ""
        if self._last_stamp is not None and stamp_ns <= self._last_stamp:
            what = "went backwards" if stamp_ns < self._last_stamp else "did not advance"
            reason_prefix = (f"stamp {what}: {stamp_ns} ns after {self._last_stamp} ns; "
                             "odometry reset at the current pose; ")
            self.reset()
        dt_ns = None if self._last_stamp is None else stamp_ns - self._last_stamp

        t = time.perf_counter()
        # the right image is only needed on keyframes: rectify it on first use
        lrect = self._rectify(left, 0)
        rrect = _Lazy(lambda: self._rectify(right, 1), timings, "rectify_right")
        timings["rectify"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        feats = self.frontend(lrect)
        timings["frontend"] = (time.perf_counter() - t) * 1e3

        n_kp = len(feats)
        state = np.zeros(n_kp, np.uint8)
        out = dict(n_candidates=0, n_inliers=0, reproj=float("nan"), cov=np.full((6, 6), np.nan),
                   matches=np.zeros((0, 2, 2), np.float32), lm_cam=np.zeros((0, 3), np.float32), n_stereo=0)

        if len(self._lm_world) == 0:
            # (re-)initialise at the current pose
            T_prev = self._T_world_rect
            n_new = self._new_keyframe(lrect, rrect, feats, None, timings, out)
            if n_new >= self.cfg.pose.min_inliers:
                status, reason = TrackingStatus.INITIALIZING, f"initialised {n_new} landmarks from stereo"
            else:
                self._drop_map()
                status = TrackingStatus.LOST
                reason = (f"cannot initialise: {n_kp} keypoints, {out['n_stereo']} stereo matches "
                          f"(need {self.cfg.pose.min_inliers})")
            self._T_world_rect = T_prev
            is_kf = True
        else:
            status, reason, is_kf = self._track(lrect, rrect, feats, dt_ns, timings, out, state)

        self._last_stamp = stamp_ns
        if dt_ns is not None and status == TrackingStatus.TRACKING:
            self._dt_prev_ns = dt_ns
        self._prev_left = self._left_rect = lrect
        timings["total"] = (time.perf_counter() - t_start) * 1e3
        B = np.zeros((6, 6))
        B[:3, :3] = B[3:, 3:] = self.calib.left.R.T
        return FrameResult(
            stamp_ns=stamp_ns, T_world_cam=self.T_world_cam, status=status, reason=reason_prefix + reason,
            n_keypoints=n_kp, n_stereo=int(out["n_stereo"]), n_candidates=int(out["n_candidates"]),
            n_inliers=int(out["n_inliers"]), reproj_error_px=float(out["reproj"]),
            covariance=B @ out["cov"] @ B.T, timings_ms=timings, keypoints_xy=feats.xy.astype(np.float32),
            keypoint_state=state, matches_xy=out["matches"], landmarks_cam=out["lm_cam"],
            heatmap=feats.heatmap if want_heatmap else None, is_keyframe=is_kf)

    # --- pieces -------------------------------------------------------------------------------
    def _rectify(self, img: np.ndarray, side: int) -> np.ndarray:
        """Raw (H, W) uint8 -> rectified, with the maps of side 0 (left) or 1 (right); rectified input passes."""
        if self._maps is None:
            return img
        return cv2.remap(img, self._maps[2 * side], self._maps[2 * side + 1], cv2.INTER_LINEAR)

    def _drop_map(self) -> None:
        self._lm_world = np.zeros((0, 3))
        self._lm_xy = np.zeros((0, 2))
        self._lm_missed = np.zeros(0, np.int64)
        self._lm_desc = None
        self._lm_kf = np.zeros(0, np.int64)
        self._lm_kf_xy = np.zeros((0, 2))
        self._lm_ray = np.zeros((0, 3))
        self._lm_sigma_z = np.zeros(0)
        self._kf_images = {}

    def _stereo(self, lrect, rrect, feats: Features, timings) -> StereoMatches:
        right = rrect()  # timed as rectify_right
        t = time.perf_counter()
        cfg = self.cfg.stereo
        if self.frontend.uses_descriptors:
            rf = self.frontend(right)
            timings["frontend_right"] = (time.perf_counter() - t) * 1e3
            t = time.perf_counter()
            m = match_descriptors(feats.xy, feats.desc, rf.xy, rf.desc, self.frontend.norm, self.K,
                                  self.baseline_m, cfg, left=lrect, right=right)
        elif cfg.mode == "keypoints":
            rf = self.frontend(right)
            timings["frontend_right"] = (time.perf_counter() - t) * 1e3
            t = time.perf_counter()
            m = match_keypoints(lrect, right, feats.xy, rf.xy, self.K, self.baseline_m, cfg)
        else:
            m = match_epipolar(lrect, right, feats.xy, self.K, self.baseline_m, cfg)
        timings["stereo"] = (time.perf_counter() - t) * 1e3
        return m

    def _new_keyframe(self, lrect, rrect, feats: Features, used: np.ndarray | None, timings, out) -> int:
        """Triangulate left keypoints not already tracked (``used`` mask) and add them as landmarks."""
        m = self._stereo(lrect, rrect, feats, timings)
        out["n_stereo"] = len(m)
        sel = np.ones(len(m), bool) if used is None else ~used[m.index]
        idx, pts = m.index[sel], m.points_cam[sel]
        pw = pts @ self._T_world_rect[:3, :3].T + self._T_world_rect[:3, 3]
        self._lm_world = np.vstack([self._lm_world, pw])
        self._lm_xy = np.vstack([self._lm_xy, feats.xy[idx].astype(np.float64)])
        self._lm_missed = np.concatenate([self._lm_missed, np.zeros(len(idx), np.int64)])
        self._kf_id += 1
        self._lm_kf = np.concatenate([self._lm_kf, np.full(len(idx), self._kf_id, np.int64)])
        self._lm_kf_xy = np.vstack([self._lm_kf_xy, feats.xy[idx].astype(np.float64)])
        ray = pw - self._T_world_rect[:3, 3]
        self._lm_ray = np.vstack([self._lm_ray, ray / np.maximum(np.linalg.norm(ray, axis=1, keepdims=True), 1e-9)])
        # stereo depth error: dZ = Z^2 / (f b) dd
        sz = pts[:, 2] ** 2 * self.cfg.pose.disparity_sigma_px / (self.K[0, 0] * self.baseline_m)
        self._lm_sigma_z = np.concatenate([self._lm_sigma_z, sz])
        if self.cfg.tracking.refine_measurements == "keyframe_lk":
            self._kf_images[self._kf_id] = lrect
        if feats.desc is not None:
            self._lm_desc = feats.desc[idx] if self._lm_desc is None or len(self._lm_desc) == 0 \
                else np.vstack([self._lm_desc, feats.desc[idx]])
        self._kf_ref = None  # set by the first tracked frame after this keyframe
        return int(len(idx))

    def _predict(self, dt_ns) -> np.ndarray:
        """Constant-velocity prediction of T_world_rect (zero motion when no velocity is known)."""
        if self._delta is None:
            return self._T_world_rect
        s = 1.0 if (dt_ns is None or not self._dt_prev_ns) else dt_ns / self._dt_prev_ns
        return self._T_world_rect @ _scale_motion(self._delta, s)

    def _associate(self, T_cam_world, feats: Features, radius, lrect=None, klt=False):
        pred, z = project(self._lm_world, T_cam_world, self.K)
        w, h = self.calib.image_size
        valid = (z > 1e-3) & (pred[:, 0] > -radius) & (pred[:, 0] < w + radius) \
            & (pred[:, 1] > -radius) & (pred[:, 1] < h + radius)
        if self.frontend.uses_descriptors:
            return associate_descriptors(pred, self._lm_desc, feats.xy, feats.desc, self.frontend.norm,
                                         radius if klt is None  # guided: the small radius
                                         else max(radius, self.cfg.tracking.descriptor_radius_px),
                                         self.cfg.tracking.descriptor_ratio, valid)
        if klt and self._prev_left is not None:
            tc = self.cfg.tracking
            pred, _ok = refine_klt(self._prev_left, lrect, self._lm_xy, pred, tc.klt_window_px, tc.klt_levels,
                                   tc.klt_max_shift_px)
        return associate_proximity(pred, feats.xy, radius, valid)

    def _measure(self, li: np.ndarray, kj: np.ndarray, feats: Features, lrect: np.ndarray) -> np.ndarray:
        """Measured pixels (K, 2) of associated landmarks: the keypoints' positions, or with
        tracking.refine_measurements = 'keyframe_lk' those positions refined by single-level LK
        of each landmark's patch in the keyframe where it was triangulated (seeded at the keypoint).
        Where LK fails or moves more than guided_radius_px the row is NaN (tracking.lk_failed =
        'drop': left out of the pose refinement) or the keypoint's position ('keypoint')."""
        xy = feats.xy[kj].astype(np.float64)
        tc = self.cfg.tracking
        if tc.refine_measurements != "keyframe_lk":
            return xy
        out = xy.copy()
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01)
        kf = self._lm_kf[li]
        for k in np.unique(kf):
            sel = np.nonzero(kf == k)[0]
            p0 = self._lm_kf_xy[li[sel]].astype(np.float32).reshape(-1, 1, 2)
            p1 = xy[sel].astype(np.float32).reshape(-1, 1, 2).copy()
            p1, st, _e = cv2.calcOpticalFlowPyrLK(self._kf_images[int(k)], lrect, p0, p1,
                                                  winSize=(tc.lk_measure_window_px, tc.lk_measure_window_px),
                                                  maxLevel=0, criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
            p1 = p1.reshape(-1, 2).astype(np.float64)
            ok = st.reshape(-1).astype(bool) & np.isfinite(p1).all(axis=1)
            ok &= np.linalg.norm(p1 - xy[sel], axis=1) <= tc.guided_radius_px
            out[sel[ok]] = p1[ok]
            if tc.lk_failed == "drop":
                out[sel[~ok]] = np.nan
        return out

    def _solve(self, li, kj, feats):
        return estimate_pose(self._lm_world[li], feats.xy[kj].astype(np.float64), self.K, self.cfg.pose)

    def _plausible(self, T_world_rect_new, dt_ns) -> str:
        d = se3_inverse(self._T_world_rect) @ T_world_rect_new
        dt = max((dt_ns or 0) * 1e-9, 1e-3)
        v = np.linalg.norm(d[:3, 3]) / dt
        wdeg = np.degrees(rotation_angle(d[:3, :3])) / dt
        if v > self.cfg.pose.max_speed_mps:
            return f"pose jump rejected: {v:.1f} m/s > pose.max_speed_mps {self.cfg.pose.max_speed_mps}"
        if wdeg > self.cfg.pose.max_angular_deg_s:
            return f"pose jump rejected: {wdeg:.0f} deg/s > pose.max_angular_deg_s {self.cfg.pose.max_angular_deg_s}"
        return ""

    def _track(self, lrect, rrect, feats: Features, dt_ns, timings, out, state):
        tc, pc = self.cfg.tracking, self.cfg.pose
        T_pred = self._predict(dt_ns)
        # Without a motion prior (first frame after (re-)initialisation) the zero-motion guess can
        # be far off at speed, and nearest-neighbour association is biased towards its guess:
        # bootstrap with LK-refined predictions unless switched off.
        klt = tc.refine == "klt" or (self._delta is None and tc.bootstrap_klt)
        tries = [(T_pred, tc.radius_px, klt)]
        if self._delta is not None or tc.fallback_radius_px > tc.radius_px:
            tries.append((self._T_world_rect, tc.fallback_radius_px, klt))
        est, li, kj, why = None, None, None, "no landmarks"
        t_assoc = t_pose = 0.0
        for T_guess, radius, klt in tries:
            t0 = time.perf_counter()
            a, b = self._associate(se3_inverse(T_guess), feats, radius, lrect, klt)
            t1 = time.perf_counter()
            e = self._solve(a, b, feats)
            t_pose += time.perf_counter() - t1
            t_assoc += t1 - t0
            out["n_candidates"] = max(out["n_candidates"], len(a))
            if not e.ok:
                why = e.reason
                continue
            bad = self._plausible(se3_inverse(e.T_cam_world), dt_ns)
            if bad:
                why = bad
                continue
            est, li, kj = e, a, b
            break
        # ICP-like: proximity association is biased towards its prediction, so re-associate
        # around the new pose with the normal radius until the pose stops moving (in pixels)
        # (descriptor matches do not depend on the prediction beyond the gate: no rounds for them)
        rounds = 0 if est is None or self.frontend.uses_descriptors else tc.iterations - 1
        for _ in range(rounds):
            t0 = time.perf_counter()
            a, b = self._associate(est.T_cam_world, feats, tc.radius_px, lrect, False)
            t1 = time.perf_counter()
            e = self._solve(a, b, feats)
            t_pose += time.perf_counter() - t1
            t_assoc += t1 - t0
            if not e.ok or self._plausible(se3_inverse(e.T_cam_world), dt_ns):
                break
            p0, _ = project(self._lm_world[a], est.T_cam_world, self.K)
            p1, _ = project(self._lm_world[a], e.T_cam_world, self.K)
            shift = float(np.median(np.linalg.norm(p1 - p0, axis=1)))
            est, li, kj = e, a, b
            if shift < tc.converged_px:
                break
        T_prev = self._T_world_rect
        if est is None:
            timings["tracking"], timings["pose"] = t_assoc * 1e3, t_pose * 1e3
            # LOST: extrapolate (or hold), re-initialise from stereo there so tracking resumes next frame
            if pc.lost_motion == "constant_velocity":
                self._T_world_rect = T_pred
            self._drop_map()
            self._delta = None
            n_new = self._new_keyframe(lrect, rrect, feats, None, timings, out)
            if n_new < pc.min_inliers:
                self._drop_map()
            return TrackingStatus.LOST, f"{why}; re-initialised {n_new} landmarks", True

        # guided re-association around the estimated pose, then LM on everything that agrees
        t0 = time.perf_counter()
        a, b = self._associate(est.T_cam_world, feats, tc.guided_radius_px, lrect, None)
        meas = self._measure(a, b, feats, lrect) if len(a) else np.zeros((0, 2))
        t_assoc += time.perf_counter() - t0
        t1 = time.perf_counter()
        T_cw = est.T_cam_world
        meas_ransac = feats.xy[kj].astype(np.float64)
        inl = est.inliers
        if len(a) >= pc.min_inliers:
            P = self._lm_world[a]
            res = np.linalg.norm(reprojection_residuals(P, meas, T_cw, self.K), axis=1)
            m = res <= pc.refine_inlier_px
            if m.sum() >= max(pc.min_inliers, est.inliers.sum() // 2):
                if pc.depth_weighting:
                    T_g = refine_pose_depth_weighted(P[m], meas[m], self.K, T_cw, self._lm_ray[a][m],
                                                     self._lm_sigma_z[a][m], pc.measurement_sigma_px)
                else:
                    T_g = refine_pose(P[m], meas[m], self.K, T_cw)
                res = np.linalg.norm(reprojection_residuals(P, meas, T_g, self.K), axis=1)
                m = res <= pc.refine_inlier_px
                if m.sum() >= pc.min_inliers:
                    T_cw, li, kj, inl, meas_ransac = T_g, a, b, m, meas
        X_all = meas_ransac
        P, X = self._lm_world[li[inl]], X_all[inl]
        res = np.linalg.norm(reprojection_residuals(P, X, T_cw, self.K), axis=1)
        out["reproj"] = float(np.sqrt(np.mean(res ** 2)))
        out["cov"] = pose_covariance(P, X, T_cw, self.K)
        t_pose += time.perf_counter() - t1
        timings["tracking"], timings["pose"] = t_assoc * 1e3, t_pose * 1e3

        T_new = se3_inverse(T_cw)
        self._delta = se3_inverse(T_prev) @ T_new
        self._T_world_rect = T_new
        n_inl = int(inl.sum())
        out["n_inliers"] = n_inl
        out["n_candidates"] = max(out["n_candidates"], len(li))
        state[kj] = KP_TRACKED
        state[kj[inl]] = KP_INLIER
        prev_xy = self._lm_xy[li[inl]]
        out["matches"] = np.stack([prev_xy, X], axis=1).astype(np.float32)
        pc_rect = P @ T_cw[:3, :3].T + T_cw[:3, 3]
        out["lm_cam"] = (pc_rect @ self.calib.left.R).astype(np.float32)  # rect -> raw: R_left^T x

        # landmark bookkeeping: inliers observed now, others missed once more
        seen = np.zeros(len(self._lm_world), bool)
        seen[li[inl]] = True
        self._lm_xy[li[inl]] = X
        if self._lm_desc is not None and feats.desc is not None:
            self._lm_desc[li[inl]] = feats.desc[kj[inl]]
        self._lm_missed = np.where(seen, 0, self._lm_missed + 1)
        keep = self._lm_missed <= tc.max_missed_frames
        self._lm_world, self._lm_xy, self._lm_missed = self._lm_world[keep], self._lm_xy[keep], self._lm_missed[keep]
        self._lm_kf, self._lm_kf_xy = self._lm_kf[keep], self._lm_kf_xy[keep]
        self._lm_ray, self._lm_sigma_z = self._lm_ray[keep], self._lm_sigma_z[keep]
        if self._lm_desc is not None:
            self._lm_desc = self._lm_desc[keep]
        for k in [k for k in self._kf_images if k not in set(self._lm_kf.tolist())]:
            del self._kf_images[k]

        if self._kf_ref is None:
            self._kf_ref = n_inl
        is_kf = n_inl < max(tc.keyframe_fraction * self._kf_ref, tc.keyframe_min_inliers)
        if is_kf:
            used = np.zeros(len(feats), bool)
            used[kj[inl]] = True
            self._new_keyframe(lrect, rrect, feats, used, timings, out)
        return TrackingStatus.TRACKING, f"tracked {n_inl} inliers of {len(li)} candidates", is_kf
