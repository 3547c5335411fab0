"""StereoOdometry: the pipeline and its state (landmark map, keyframes, motion prior, LOST, reset).

step(): rectify -> left features (front end) -> [no map: initialise from stereo] -> estimate
(predict landmarks with a constant-velocity prior, associate, P3P-RANSAC + LM, ICP-like rounds)
-> [no pose: on-lost] -> guided refinement (re-associate around the pose, LM, gates, covariance)
-> map update -> keyframe decision (stereo + triangulation of the new keypoints).

Frames: internally everything is in the RECTIFIED left camera (x_rect = R_left x_raw). The
odometry world is the raw left camera optical frame at the first frame, and FrameResult's
T_world_cam is the pose of the RAW left camera: T_world_raw = T_world_rect @ T_rect_raw.
Landmarks (core/landmarks.py) are kept in the world frame and keep the 3D position triangulated at
the keyframe where they were born, so per-frame errors do not accumulate between keyframes.
"""
from __future__ import annotations

import dataclasses
import enum
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from fpc_ros.core.bundle import BundleOptions, BundleProblem, RightCxEstimate, StereoCamera, bundle_adjust
from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.config import OdometryConfig, config_to_params, load_config  # noqa: F401 (re-exported)
from fpc_ros.core.frontends import Features, HeatmapFrontend, make_frontend
from fpc_ros.core.geometry import rotation_angle, se3_inverse
from fpc_ros.core.heatmap import check_gray
from fpc_ros.core.landmarks import LandmarkMap
from fpc_ros.core.relocalise import (KeptMap, RelocaliseOptions, agree, candidate_poses, keep, pose_distance,
                                     radii_px, scaled_patch_ncc, sharpness, sharpness_ratio, voted_candidates)
from fpc_ros.core.pose import (PoseEstimate, estimate_pose, pose_covariance, refine_pose, refine_pose_depth_weighted,
                               reprojection_residuals)
from fpc_ros.core.stereo import (StereoMatches, match_descriptors, match_epipolar, match_keypoints,
                                 shift_disparities)
from fpc_ros.core.tracking import associate_descriptors, associate_proximity, patch_ncc, project, refine_klt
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


#: a tracked pose is rejected (LOST) when the median NCC of its inliers' patches against the previous frame
#: is below this (generated car / drone / highway seed 3, 120 frames, both front ends: >= 0.86 on every tracked
#: frame, -0.33..0.19 on a pose fitted after the stream jumped back to earlier images; FPC-Net's keypoints on
#: a black frame, a grid, give a pose with no measurable patch)
MIN_PATCH_NCC = 0.5
#: ... measured on this many of the inliers at most, spread over them (the check's cost stays fixed)
NCC_SAMPLE = 48
#: half size of those patches, pixels (7 x 7)
NCC_HALF_PX = 3
#: a shift_votes peak becomes a relocalisation candidate from this z-score on (the best of random keypoints
#: against random predictions: 3.7-5.4 over 10 seeds; a turned drone's kept map after 2 s black: 13.6)
VOTE_MIN_Z = 6.0

#: keypoint_state values
KP_NEW, KP_TRACKED, KP_INLIER = 0, 1, 2


@dataclass(frozen=True)
class FrameResult:
    """One step's output. T_world_cam (4, 4): raw left camera optical frame in the odometry world.

    covariance (6, 6): (x, y, z, rx, ry, rz) perturbation in the raw left camera frame.
    keypoints_xy (N, 2) float32, rectified left image; keypoint_state (N,) uint8 (0 new, 1 tracked,
    2 inlier); matches_xy (M, 2, 2) float32 (previous xy, current xy) of inlier tracks, rectified
    pixels; landmarks_cam (K, 3) float32: inlier landmarks in the current raw left camera frame, metres.
    right_cx_offset_px: the right camera's self-calibrated offset in use (px; 0 until it is clear of
    the dead band, core/bundle.py RightCxEstimate); right_cx_estimate_px / right_cx_sigma_px: its
    running estimate and standard deviation.
    relocalised: this frame's pose was found against the map kept since tracking was lost (same odometry
    frame, core/relocalise.py); lost_s: seconds since the last tracked frame while lost (0 when tracking);
    n_relocalised / n_relocalise_given_up: this odometry's relocalisations so far, and the times it gave
    up and re-initialised (a new map from the extrapolated pose).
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
    right_cx_offset_px: float = 0.0
    right_cx_estimate_px: float = 0.0
    right_cx_sigma_px: float = 0.0
    relocalised: bool = False
    lost_s: float = 0.0
    n_relocalised: int = 0
    n_relocalise_given_up: int = 0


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


def _ncc_rows(rows: np.ndarray) -> np.ndarray:
    """Up to NCC_SAMPLE of ``rows``, spread evenly over them: the inliers whose patches are compared."""
    return rows[np.linspace(0, len(rows) - 1, min(NCC_SAMPLE, len(rows))).astype(np.int64)]


def _median_ncc(ncc: np.ndarray) -> tuple[bool, float]:
    """(patches match: median of the finite NCCs >= MIN_PATCH_NCC, that median or nan when none is finite)."""
    ncc = ncc[np.isfinite(ncc)]
    med = float(np.median(ncc)) if len(ncc) else float("nan")
    return bool(len(ncc) and med >= MIN_PATCH_NCC), med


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


@dataclass
class _Frame:
    """One step's working state, filled in by the stages; FrameResult is made from it.

    left (H, W) uint8 rectified; right: the rectified right image, computed on first use (keyframes);
    keypoint_state (N,) uint8 over feats; the counts and arrays are those of FrameResult."""

    stamp_ns: int
    dt_ns: int | None
    left: np.ndarray
    right: _Lazy
    feats: Features
    timings: dict
    keypoint_state: np.ndarray
    n_stereo: int = 0
    n_candidates: int = 0
    n_inliers: int = 0
    reproj_error_px: float = float("nan")
    cov: np.ndarray = field(default_factory=lambda: np.full((6, 6), np.nan))
    matches_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2), np.float32))
    landmarks_cam: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    t_assoc_s: float = 0.0
    t_pose_s: float = 0.0


@dataclass
class _Track:
    """A pose and the association behind it: T_cam_world (4, 4) rectified; li (K,) map rows, kj (K,)
    keypoint indices; inliers (K,) bool; xy (K, 2) float64 measured pixels (NaN: left out)."""

    T_cam_world: np.ndarray
    li: np.ndarray
    kj: np.ndarray
    inliers: np.ndarray
    xy: np.ndarray


class _ProximityAssociation:
    """Front ends without descriptors: the nearest keypoint to each predicted landmark (predictions
    LK-refined on request); stereo by the epipolar search or by right-image keypoints. Proximity is
    biased towards its prediction, so ``rounds`` ICP-like re-associations follow the estimate."""

    def __init__(self, frontend, cfg: OdometryConfig):
        self.frontend, self.cfg = frontend, cfg
        self.rounds = cfg.tracking.iterations - 1

    def stereo(self, left, right, feats: Features, K, baseline_m, timings) -> StereoMatches:
        t = time.perf_counter()
        if self.cfg.stereo.mode == "keypoints":
            rf = self.frontend(right)
            timings["frontend_right"] = (time.perf_counter() - t) * 1e3
            t = time.perf_counter()
            m = match_keypoints(left, right, feats.xy, rf.xy, K, baseline_m, self.cfg.stereo)
        else:
            m = match_epipolar(left, right, feats.xy, K, baseline_m, self.cfg.stereo)
        timings["stereo"] = (time.perf_counter() - t) * 1e3
        return m

    def temporal(self, pred, valid, feats: Features, radius, lm: LandmarkMap, prev_left, left, klt: bool):
        """(map rows (K,), keypoint indices (K,)) around predictions pred (M, 2) of the map's landmarks."""
        if klt and prev_left is not None:
            tc = self.cfg.tracking
            pred, _ok = refine_klt(prev_left, left, lm.last_xy, pred, tc.klt_window_px, tc.klt_levels,
                                   tc.klt_max_shift_px)
        return associate_proximity(pred, feats.xy, radius, valid)

    def guided(self, pred, valid, feats: Features, radius, lm: LandmarkMap):
        """As temporal(), around predictions from an estimated pose, within the small radius."""
        return associate_proximity(pred, feats.xy, radius, valid)


class _DescriptorAssociation:
    """SIFT / ORB: descriptor matches gated by a disc around the prediction, in time and in stereo.
    They do not depend on the prediction beyond the gate: no re-association rounds."""

    rounds = 0

    def __init__(self, frontend, cfg: OdometryConfig):
        self.frontend, self.cfg = frontend, cfg

    def stereo(self, left, right, feats: Features, K, baseline_m, timings) -> StereoMatches:
        t = time.perf_counter()
        rf = self.frontend(right)
        timings["frontend_right"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        m = match_descriptors(feats.xy, feats.desc, rf.xy, rf.desc, self.frontend.norm, K, baseline_m,
                              self.cfg.stereo, left=left, right=right)
        timings["stereo"] = (time.perf_counter() - t) * 1e3
        return m

    def temporal(self, pred, valid, feats: Features, radius, lm: LandmarkMap, prev_left, left, klt: bool):
        tc = self.cfg.tracking
        return self.guided(pred, valid, feats, max(radius, tc.descriptor_radius_px), lm)

    def guided(self, pred, valid, feats: Features, radius, lm: LandmarkMap):
        tc = self.cfg.tracking
        return associate_descriptors(pred, lm.desc, feats.xy, feats.desc, self.frontend.norm, radius,
                                     tc.descriptor_ratio, valid)


def _association(frontend, cfg: OdometryConfig):
    """The association strategy of ``frontend``: by descriptor or by proximity."""
    return (_DescriptorAssociation if frontend.uses_descriptors else _ProximityAssociation)(frontend, cfg)


class StereoOdometry:
    """Stereo visual odometry over rectified (or raw, rectified here) image pairs."""

    def __init__(self, calib: StereoCalibration, config: OdometryConfig = OdometryConfig(), frontend=None,
                 relocalise: RelocaliseOptions | None = None):
        _check_calibration(calib)
        if not isinstance(config, OdometryConfig):
            raise InputError(f"config: expected an OdometryConfig, got {type(config).__name__}")
        if relocalise is not None and not isinstance(relocalise, RelocaliseOptions):
            raise InputError(f"relocalise: expected a RelocaliseOptions, got {type(relocalise).__name__}")
        self._reloc_given = relocalise  # None: config.relocalise
        self.n_relocalised = self.n_relocalise_given_up = 0
        self._use_calibration(calib)
        self.cfg = config
        self.frontend = frontend if frontend is not None else make_frontend(config)
        self._assoc = _association(self.frontend, config)
        cv2.setNumThreads(int(config.threads))
        self.map = LandmarkMap()
        self._new_right_cx_estimate()
        self._T_world_rect = self.T_raw_rect.copy()  # world = raw left camera at the first frame
        self._left_rect = None
        self._clear_state()

    @property
    def reloc(self) -> RelocaliseOptions:
        """The relocalisation's options: StereoOdometry(..., relocalise=...) when given, else config.relocalise."""
        return self.cfg.relocalise if self._reloc_given is None else self._reloc_given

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
        old_bundle, self.cfg, self.frontend = self.cfg.bundle, config, frontend
        if (old_bundle.right_cx_sigma_px, old_bundle.right_cx_deadband_px, old_bundle.right_cx_window_keyframes) != \
                (config.bundle.right_cx_sigma_px, config.bundle.right_cx_deadband_px,
                 config.bundle.right_cx_window_keyframes):
            self._new_right_cx_estimate()
        self._assoc = _association(frontend, config)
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
        self._new_right_cx_estimate()   # another rig or rectification: its offset is not known
        self._clear_state()

    def _new_right_cx_estimate(self) -> None:
        bc = self.cfg.bundle
        self.right_cx = RightCxEstimate(bc.right_cx_sigma_px, bc.right_cx_deadband_px, bc.right_cx_window_keyframes)

    @property
    def right_cx_offset_px(self) -> float:
        """The right camera's principal-point offset (px) new landmarks and the adjustment use: the
        self-calibrated one (bundle.estimate_right_cx, RightCxEstimate.applied_px), else 0. Kept
        by reset() and reconfigure() (the rig is the same), restarted by set_calibration()."""
        return self.right_cx.applied_px if self.cfg.bundle.estimate_right_cx else 0.0

    @property
    def left_rect(self) -> np.ndarray | None:
        """The last step's left image in the rectified geometry the keypoints live in: (H, W) uint8
        (the input itself when the calibration is rectified). None before the first step and after
        set_calibration(); kept by reset()."""
        return self._left_rect

    # --- state ------------------------------------------------------------------------------
    def _clear_state(self) -> None:
        self.map.clear()
        self._kf_ref = None                   # inliers of the first tracked frame after the last keyframe
        self._delta = None                    # T_prev_cur of the last tracked step (rectified frame)
        self._dt_prev_ns = None
        self._last_stamp = None
        self._prev_left = None
        self._kept: KeptMap | None = None     # the map kept while lost (relocalisation), else None
        # the last relocalisation attempt's tries, for diagnosis: (candidate, radius px, inliers, candidates,
        # T_world_rect found or None, outcome: 'found', 'implausible: ...' or why it was refused)
        self.relocalise_tries: list[tuple] = []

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
        stamp_ns, left, right = self._check_input(stamp_ns, left, right)
        # a stamp that does not advance: start over at the current pose
        prefix = self._reset_on_stamp(stamp_ns)
        # rectify the left image, run the front end on it (the right image waits for a keyframe)
        frame = self._begin(stamp_ns, left, right)
        relocalised = False
        if self._kept is not None:
            # lost: relocalise against the kept map (or, after relocalise.max_lost_s, give up and start over)
            status, reason, is_kf, relocalised = self._relocalise(frame)
        elif len(self.map) == 0:
            # no map: initialise it from stereo at the current pose
            status, reason, is_kf = self._initialise(frame)
        else:
            # estimate, guided refinement, map update, keyframe decision (or on-lost)
            status, reason, is_kf = self._track(frame)
        # state carried to the next frame
        self._last_stamp = stamp_ns
        if frame.dt_ns is not None and status == TrackingStatus.TRACKING:
            self._dt_prev_ns = frame.dt_ns
        self._prev_left = self._left_rect = frame.left
        frame.timings["total"] = (time.perf_counter() - t_start) * 1e3
        lost_s = 0.0 if self._kept is None else (stamp_ns - self._kept.stamp_ns) * 1e-9
        return self._result(frame, status, prefix + reason, is_kf, want_heatmap, relocalised, lost_s)

    # --- stages -------------------------------------------------------------------------------
    def _check_input(self, stamp_ns, left, right) -> tuple[int, np.ndarray, np.ndarray]:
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
        return stamp_ns, left, right

    def _reset_on_stamp(self, stamp_ns: int) -> str:
        """Reset when the stamp went backwards or did not advance; the reason's prefix, or ''."""
        if self._last_stamp is None or stamp_ns > self._last_stamp:
            return ""
        what = "went backwards" if stamp_ns < self._last_stamp else "did not advance"
        prefix = (f"stamp {what}: {stamp_ns} ns after {self._last_stamp} ns; "
                  "odometry reset at the current pose; ")
        self.reset()
        return prefix

    def _begin(self, stamp_ns: int, left: np.ndarray, right: np.ndarray) -> _Frame:
        timings: dict[str, float] = {}
        t = time.perf_counter()
        lrect = self._rectify(left, 0)
        rrect = _Lazy(lambda: self._rectify(right, 1), timings, "rectify_right")
        timings["rectify"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        feats = self.frontend(lrect)
        timings["frontend"] = (time.perf_counter() - t) * 1e3
        dt_ns = None if self._last_stamp is None else stamp_ns - self._last_stamp
        return _Frame(stamp_ns, dt_ns, lrect, rrect, feats, timings, np.zeros(len(feats), np.uint8))

    def _initialise(self, f: _Frame) -> tuple[TrackingStatus, str, bool]:
        n_new = self._new_keyframe(f)
        if n_new >= self.cfg.pose.min_inliers:
            return TrackingStatus.INITIALIZING, f"initialised {n_new} landmarks from stereo", True
        self.map.clear()
        return TrackingStatus.LOST, (f"cannot initialise: {len(f.feats)} keypoints, {f.n_stereo} stereo matches "
                                     f"(need {self.cfg.pose.min_inliers})"), True

    def _track(self, f: _Frame) -> tuple[TrackingStatus, str, bool]:
        T_prev, T_pred = self._T_world_rect, self._predict(f.dt_ns)
        trk, why = self._estimate(f, T_pred)
        if trk is None:
            return self._on_lost(f, T_pred, why)
        trk = self._refine_guided(f, trk)
        why = self._blurred(f, trk) or self._contradicted(f, trk)
        if why:
            return self._on_lost(f, T_pred, why)
        self._report(f, trk)
        self._T_world_rect = se3_inverse(trk.T_cam_world)
        self._delta = se3_inverse(T_prev) @ self._T_world_rect
        seen_ids = self._update_map(f, trk)
        is_kf = self._keyframe_decision(f, trk, seen_ids)
        return TrackingStatus.TRACKING, f"tracked {f.n_inliers} inliers of {len(trk.li)} candidates", is_kf

    def _estimate(self, f: _Frame, T_pred: np.ndarray, tries=None, klt: bool | None = None,
                  dt_ns: int | None = None, rounds: int | None = None) -> tuple[_Track | None, str]:
        """Associate around the prediction (then, if that fails, the last pose) and solve; proximity
        association is biased towards its guess, so re-associate around the new pose with the
        normal radius until the pose stops moving (in pixels). (None, why) when no pose is trusted.
        Relocalisation passes its own ``tries`` [(T_world_rect guess, radius px)], ``klt`` and the
        ``dt_ns`` since the last good frame (the speed gates' interval) and fewer ``rounds``."""
        tc = self.cfg.tracking
        dt_ns = f.dt_ns if dt_ns is None else dt_ns
        # Without a motion prior (first frame after (re-)initialisation) the zero-motion guess can
        # be far off at speed, and nearest-neighbour association is biased towards its guess:
        # bootstrap with LK-refined predictions unless switched off.
        if klt is None:
            klt = tc.refine == "klt" or (self._delta is None and tc.bootstrap_klt)
        if tries is None:
            tries = [(T_pred, tc.radius_px)]
            if self._delta is not None or tc.fallback_radius_px > tc.radius_px:
                tries.append((self._T_world_rect, tc.fallback_radius_px))
        est, why = None, "no landmarks"
        for T_guess, radius in tries:
            e, li, kj = self._associate_and_solve(f, se3_inverse(T_guess), radius, klt)
            f.n_candidates = max(f.n_candidates, len(li))
            if not e.ok:
                why = e.reason
                continue
            why = self._plausible(se3_inverse(e.T_cam_world), dt_ns)
            if not why:
                est = (e, li, kj)
                break
        if est is None:
            return None, why
        for _ in range(self._assoc.rounds if rounds is None else min(rounds, self._assoc.rounds)):
            e, li, kj = self._associate_and_solve(f, est[0].T_cam_world, tc.radius_px, False)
            if not e.ok or self._plausible(se3_inverse(e.T_cam_world), dt_ns):
                break
            P = self.map.xyz_world[li]
            shift = float(np.median(np.linalg.norm(project(P, e.T_cam_world, self.K)[0]
                                                   - project(P, est[0].T_cam_world, self.K)[0], axis=1)))
            est = (e, li, kj)
            if shift < tc.converged_px:
                break
        e, li, kj = est
        return _Track(e.T_cam_world, li, kj, e.inliers, f.feats.xy[kj].astype(np.float64)), ""

    def _contradicted(self, f: _Frame, trk: _Track) -> str:
        """'' unless the images contradict the motion held: the patches of the inliers seen in the previous
        frame do not look like that frame's there (median NCC of up to NCC_SAMPLE of them under MIN_PATCH_NCC,
        or none measurable): a pose fitted to chance neighbours of the predictions, as when the stream jumps
        back to earlier images, or to keypoints on a frame without texture. Else why (the LOST reason).
        An inlier missed in the previous frame has its last position in an older image, not in that frame's:
        it is left out (after a relocalisation, the kept landmarks it did not see are such), and without
        an inlier seen there the patches cannot judge the pose ('')."""
        n_inl, n_cand = int(trk.inliers.sum()), max(f.n_candidates, len(trk.li), 1)
        seen = np.nonzero(trk.inliers & (self.map.missed[trk.li] == 0))[0]
        if self._prev_left is None or len(seen) == 0:
            return ""
        t = time.perf_counter()
        rows = _ncc_rows(seen)
        ncc = patch_ncc(self._prev_left, self.map.last_xy[trk.li[rows]], f.left, trk.xy[rows], NCC_HALF_PX)
        f.t_pose_s += time.perf_counter() - t
        match, med = _median_ncc(ncc)
        if match:
            return ""
        return (f"images contradict the motion held: the patches of {n_inl} inliers (of {n_cand} candidates) "
                f"do not match the previous frame's (median NCC {med:.2f} < {MIN_PATCH_NCC})")

    def _blurred(self, f: _Frame, trk: _Track) -> str:
        """'' unless a pose with fewer than relocalise.min_inlier_fraction of its candidates as inliers comes
        from a blurred image (sharpness under relocalise.min_sharpness_ratio of the previous frame's): motion
        blur smears the keypoints, the poses fitted to them drift and the map they update with them is
        poisoned. Else why (the LOST reason; the map is kept, the relocaliser waits for a sharp frame). Only
        such a pose pays for the check (two gradient means)."""
        n_cand = max(f.n_candidates, len(trk.li), 1)
        if self._prev_left is None or trk.inliers.sum() >= self.reloc.min_inlier_fraction * n_cand:
            return ""
        prev = sharpness(self._prev_left)
        ratio = min(n / max(r, 1e-6) for n, r in zip(sharpness(f.left), prev))
        if ratio >= self.reloc.min_sharpness_ratio:
            return ""
        return (f"the left image is blurred (sharpness {ratio:.2f} of the previous frame's < "
                f"{self.reloc.min_sharpness_ratio}; {int(trk.inliers.sum())} inliers of {n_cand} candidates)")

    def _on_lost(self, f: _Frame, T_pred: np.ndarray, why: str) -> tuple[TrackingStatus, str, bool]:
        """No pose: extrapolate (or hold); keep the map to relocalise against (relocalise.enabled, a map
        that can give a pose), else re-initialise from stereo there so tracking resumes next frame."""
        f.timings["tracking"], f.timings["pose"] = f.t_assoc_s * 1e3, f.t_pose_s * 1e3
        if self.reloc.enabled and len(self.map) >= self.cfg.pose.min_inliers and self._last_stamp is not None:
            self._kept = KeptMap(keep(self.map, self.reloc.max_landmarks), self._T_world_rect.copy(), self._delta,
                                 self._dt_prev_ns, self._prev_left, int(self._last_stamp), f.stamp_ns)
            self.map = LandmarkMap()
            self._coast(f.stamp_ns)
            return TrackingStatus.LOST, f"{why}; relocalising against the {len(self._kept.map)} landmarks kept", False
        if self.cfg.pose.lost_motion == "constant_velocity":
            self._T_world_rect = T_pred
        self.map.clear()
        self._delta = None
        n_new = self._new_keyframe(f)
        if n_new < self.cfg.pose.min_inliers:
            self.map.clear()
        return TrackingStatus.LOST, f"{why}; re-initialised {n_new} landmarks", True

    def _coast(self, stamp_ns: int) -> None:
        """While lost: the pose extrapolated from the kept motion over the time lost (or held)."""
        k = self._kept
        if self.cfg.pose.lost_motion == "constant_velocity" and k.delta is not None and k.dt_prev_ns:
            self._T_world_rect = k.T_world_rect @ _scale_motion(k.delta, (stamp_ns - k.stamp_ns) / k.dt_prev_ns)
        else:
            self._T_world_rect = k.T_world_rect.copy()

    def _relocalise(self, f: _Frame) -> tuple[TrackingStatus, str, bool, bool]:
        """One frame while lost: the kept landmarks predicted from each candidate pose, associated under
        the widening radii, P3P-RANSAC, guided refinement and the tracking gates; accepted when every
        candidate that gives a pose gives the same one. (status, reason, is_keyframe, relocalised)."""
        k = self._kept
        lost_s = (f.stamp_ns - k.stamp_ns) * 1e-9
        if lost_s > self.reloc.max_lost_s or k.failed >= self.reloc.max_failed_frames:
            self._coast(f.stamp_ns)  # the new map starts where the motion model puts this frame
            self._kept = None
            self.n_relocalise_given_up += 1
            status, reason, is_kf = self._initialise(f)
            fits = f", the last {k.failed} with keypoints the kept map did not fit" if k.failed else ""
            return status, (f"relocalisation gave up after {lost_s:.2f} s lost ({k.tries} frame{'' if k.tries == 1 else 's'} "
                            f"tried{fits}); "
                            f"{reason}"), is_kf, False
        k.tries += 1
        std = float(np.std(f.left[::4, ::4]))
        if std < self.reloc.min_image_std:
            # nothing to see (black, covered): no try, which FPC-Net's keypoints on such a frame would mislead
            self._coast(f.stamp_ns)
            k.failed = 0
            return TrackingStatus.LOST, (f"relocalising ({lost_s:.2f} s lost): the left image has no contrast "
                                         f"(std {std:.1f} < {self.reloc.min_image_std} grey levels)"), False, False
        sharp = sharpness_ratio(f.left, k)
        if sharp < self.reloc.min_sharpness_ratio:
            # motion blur: its keypoints are smeared, a pose fitted to them drifts off
            self._coast(f.stamp_ns)
            k.failed = 0
            return TrackingStatus.LOST, (f"relocalising ({lost_s:.2f} s lost): the left image is blurred (sharpness "
                                         f"{sharp:.2f} of the last good image's < {self.reloc.min_sharpness_ratio})"), \
                False, False
        # the attempts run on the kept state: its map, its last good pose (gates), its last good image (LK, NCC)
        self.map, self._T_world_rect, self._prev_left = k.map, k.T_world_rect, k.left
        found, implausible, why, n_tried = [], [], "no candidate pose", 0
        dt_ns = f.stamp_ns - k.stamp_ns
        cands = candidate_poses(k, f.stamp_ns, self.reloc, _scale_motion)
        T_motion = cands[0][1] if cands[0][0] == "motion model" else None
        self.relocalise_tries = []
        why, n_tried = self._try_candidates(f, k, cands, lost_s, dt_ns, T_motion, found, implausible, why)
        if not found and not implausible and T_motion is not None:
            # a turn the motion model does not know, found from the images: where the landmarks it predicts
            # lie among the frame's keypoints (shift_votes), the motion model turned to bring them there
            # a voted pose that a fixed candidate's widest radius already covered (within ambiguity_m of it,
            # turned less than that radius spans) was tried already: another RANSAC draw of the same guess
            # would only be another chance to fit chance neighbours
            span = dataclasses.replace(self.reloc, ambiguity_deg=float(
                np.degrees(np.arctan(self.reloc.max_radius_px / self.K[0, 0]))))
            tried = [T for _n, T in cands]
            cands = [(n, T) for n, T in self._voted_candidates(f, T_motion, lost_s)
                     if not any(agree([T, T0], span) for T0 in tried)]
            why, n_voted = self._try_candidates(f, k, cands, lost_s, dt_ns, T_motion, found, implausible, why,
                                                voted=True)
            n_tried = max(n_tried, n_voted)
        supported = found + implausible
        if found and not self._consistent([t for _n, _r, t in supported]):
            why = "ambiguous: " + ", ".join(f"{n} at {r:.0f} px" for n, r, _t in supported) + " give different poses"
            found = []
        if not found:
            n_tried = max(n_tried, f.n_candidates)
            k.failed = k.failed + 1 if n_tried >= self.cfg.pose.min_inliers else 0
            self.map = LandmarkMap()
            self._coast(f.stamp_ns)
            f.timings["tracking"], f.timings["pose"] = f.t_assoc_s * 1e3, f.t_pose_s * 1e3
            return TrackingStatus.LOST, f"relocalising ({lost_s:.2f} s lost): {why}", False, False
        # of poses that agree, the one that fits all of their inliers best (within guided_radius_px)
        name, r, trk = max(found, key=lambda x: (self._explained(x[2].T_cam_world, [t for _n, _r, t in found],
                                                                 self.cfg.tracking.guided_radius_px),
                                                 int(x[2].inliers.sum())))
        self._kept = None
        self.n_relocalised += 1
        self._report(f, trk)
        self._T_world_rect = se3_inverse(trk.T_cam_world)
        self._delta, self._kf_ref = None, None  # the next frame bootstraps its motion from this pose
        seen_ids = self._update_map(f, trk)
        is_kf = self._keyframe_decision(f, trk, seen_ids, adjust=False)
        return TrackingStatus.TRACKING, (f"relocalised after {lost_s:.2f} s lost ({name}, {r:.0f} px): "
                                         f"{f.n_inliers} inliers of {len(trk.li)} candidates"), is_kf, True

    def _voted_candidates(self, f: _Frame, T_motion: np.ndarray, lost_s: float) -> list[tuple[str, np.ndarray]]:
        """voted_candidates from the motion model's pose: peaks of VOTE_MIN_Z and pose.min_inliers votes."""
        return voted_candidates(self.map.xyz_world, T_motion, self.K, self.calib.image_size, f.feats.xy, lost_s,
                                self.reloc, VOTE_MIN_Z, self.cfg.pose.min_inliers)

    def _try_candidates(self, f: _Frame, k: KeptMap, cands: list, lost_s: float, dt_ns: int, T_motion, found: list,
                        implausible: list, why: str, voted: bool = False) -> tuple[str, int]:
        """Each candidate pose in turn under its radii (radii_px; the voted ones from radius_px, their shift
        known to a bin): association, P3P-RANSAC, polish, the acceptance gates. Poses accepted go to
        ``found``, those the motion gate refuses to ``implausible``. (why the last try failed, the most
        candidates any try had)."""
        n_tried = 0
        radii = radii_px(0.0, self.reloc) if voted else radii_px(lost_s, self.reloc)
        for name, T_cand in cands:
            # a candidate near a pose already found would only find it again
            if any(pose_distance(T_cand, se3_inverse(t.T_cam_world))[0] < self.reloc.ambiguity_m
                   for _n, _r, t in found + implausible):
                continue
            for i, r in enumerate(radii):
                n_tried, f.n_candidates = max(n_tried, f.n_candidates), 0
                trk, why = self._estimate(f, T_cand, [(T_cand, r)], klt=(i == 0 and lost_s <= self.reloc.klt_max_lost_s),
                                          dt_ns=dt_ns, rounds=self.reloc.rounds)
                if trk is None:
                    self.relocalise_tries.append((name, r, 0, f.n_candidates, None, why))
                    continue
                trk = self._polish(f, trk)
                n_inl, n_cand = int(trk.inliers.sum()), max(f.n_candidates, len(trk.li), 1)
                self.relocalise_tries.append((name, r, n_inl, n_cand, se3_inverse(trk.T_cam_world), ""))
                # n_inl >= pose.min_inliers: _estimate returns no pose with fewer, _polish none with fewer
                if n_inl < self.reloc.min_inlier_fraction * n_cand:
                    why = (f"{n_inl} inliers of {n_cand} candidates (< {self.reloc.min_inlier_fraction:.0%}, and "
                           f"patches judge only >= {self.reloc.min_patch_inliers} inliers within "
                           f"{self.reloc.patch_max_lost_s} s)")
                    mismatch = "" if lost_s > self.reloc.patch_max_lost_s or n_inl < self.reloc.min_patch_inliers \
                        else self._patches_mismatch(f, trk, k)
                    if lost_s > self.reloc.patch_max_lost_s or n_inl < self.reloc.min_patch_inliers or mismatch:
                        why = mismatch or why
                        self.relocalise_tries[-1] = self.relocalise_tries[-1][:5] + (why,)
                        continue
                if T_motion is not None:
                    dev = float(np.linalg.norm(se3_inverse(trk.T_cam_world)[:3, 3] - T_motion[:3, 3]))
                    bound = max(self.reloc.min_deviation_m, 0.5 * self.reloc.max_accel_mps2 * lost_s ** 2)
                    if dev > bound:
                        # the images support this pose, the motion does not: not accepted, yet it still
                        # makes any other pose found ambiguous (a repeated facade: one period on, or stopped)
                        why = (f"{dev:.2f} m from the motion model's position > {bound:.2f} m "
                               f"(relocalise.max_accel_mps2 {self.reloc.max_accel_mps2} over {lost_s:.2f} s)")
                        implausible.append((name, r, trk))
                        self.relocalise_tries[-1] = self.relocalise_tries[-1][:5] + ("implausible: " + why,)
                        break
                self.relocalise_tries[-1] = self.relocalise_tries[-1][:5] + ("found",)
                found.append((name, r, trk))
                break
        return why, n_tried

    def _explained(self, T_cam_world: np.ndarray, trks: list, tol_px: float) -> float:
        """Fraction of the inliers of ``trks`` (each landmark with its measurement) whose landmark, projected
        from T_cam_world (4, 4), lies within tol_px of that measurement."""
        li = np.concatenate([t.li[t.inliers] for t in trks])
        xy = np.concatenate([t.xy[t.inliers] for t in trks])
        if len(li) == 0:
            return 0.0
        uv, z = project(self.map.xyz_world[li], T_cam_world, self.K)
        with np.errstate(invalid="ignore"):
            ok = (z > 0) & (np.linalg.norm(uv - xy, axis=1) <= tol_px)
        return float(ok.mean())

    def _consistent(self, trks: list) -> bool:
        """True when the poses found from different candidates (those the motion gate refused included) are
        one: every two lie within relocalise.ambiguity_m / ambiguity_deg (agree), or each explains at least
        half of the other's inliers within tracking.radius_px (the same measurements, a pose that differs
        along a direction they hardly constrain: far landmarks and the travel direction). A view that fits
        two places (a repeated facade one period on, the generated scenes' periodic textures 10.3 m on) has two
        inlier sets that neither pose explains."""
        tol = self.cfg.tracking.radius_px
        for i in range(len(trks)):
            for j in range(i + 1, len(trks)):
                a, b = trks[i], trks[j]
                if agree([se3_inverse(a.T_cam_world), se3_inverse(b.T_cam_world)], self.reloc):
                    continue
                if min(self._explained(a.T_cam_world, [b], tol), self._explained(b.T_cam_world, [a], tol)) < 0.5:
                    return False
        return True

    def _patches_mismatch(self, f: _Frame, trk: _Track, k: KeptMap) -> str:
        """'' when the inliers' patches match the last good image's: up to NCC_SAMPLE of the inliers seen in
        the last good frame, this frame's patch sampled at the scale the pose predicts (the landmark's depth
        then over its depth now), median NCC >= MIN_PATCH_NCC. Else why."""
        rows = np.nonzero(trk.inliers & (self.map.missed[trk.li] == 0))[0]
        if len(rows) == 0:
            return "no inlier was seen in the last good frame (its patches cannot judge the pose)"
        rows = _ncc_rows(rows)
        X = self.map.xyz_world[trk.li[rows]]
        T0 = se3_inverse(k.T_world_rect)
        z0 = X @ T0[2, :3] + T0[2, 3]
        z1 = X @ trk.T_cam_world[2, :3] + trk.T_cam_world[2, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.clip(z0 / z1, 0.25, 4.0)
        ncc = scaled_patch_ncc(k.left, self.map.last_xy[trk.li[rows]], f.left, trk.xy[rows], scale, NCC_HALF_PX)
        match, med = _median_ncc(ncc)
        if match:
            return ""
        return (f"the patches of {len(rows)} inliers do not match the last good image's at the scale the pose "
                f"predicts (median NCC {med:.2f} < {MIN_PATCH_NCC})")

    def _polish(self, f: _Frame, trk: _Track) -> _Track:
        """The guided refinement repeated from its own result until the pose stops moving (at most
        relocalise.polish_rounds + 1 times): a pose found from a candidate metres off lands near the true one
        and each refinement, re-associating under guided_radius_px, brings in more of the landmarks; two
        candidates that found the same place then give the same pose (the agreement check)."""
        trk = self._refine_guided(f, trk)
        for _ in range(self.reloc.polish_rounds):
            new = self._refine_guided(f, trk)
            if new is trk:
                break
            dt, dr = pose_distance(se3_inverse(new.T_cam_world), se3_inverse(trk.T_cam_world))
            grew = int(new.inliers.sum()) > int(trk.inliers.sum())
            trk = new
            if dt < 1e-3 and dr < 0.01 and not grew:
                break
        return trk

    def _refine_guided(self, f: _Frame, trk: _Track) -> _Track:
        """Re-associate within guided_radius_px around the estimated pose, measure (keyframe LK), and
        refine by LM on everything that agrees; the estimate stands when too little does."""
        pc = self.cfg.pose
        t0 = time.perf_counter()
        li, kj = self._associate(f, trk.T_cam_world, self.cfg.tracking.guided_radius_px, None)
        meas = self._measure(li, kj, f.feats, f.left) if len(li) else np.zeros((0, 2))
        t1 = time.perf_counter()
        f.t_assoc_s += t1 - t0
        out = trk
        if len(li) >= pc.min_inliers:
            P = self.map.xyz_world[li]
            inl = np.linalg.norm(reprojection_residuals(P, meas, trk.T_cam_world, self.K), axis=1) <= pc.refine_inlier_px
            if inl.sum() >= max(pc.min_inliers, trk.inliers.sum() // 2):
                if pc.depth_weighting:
                    T = refine_pose_depth_weighted(P[inl], meas[inl], self.K, trk.T_cam_world,
                                                   self.map.birth_ray[li][inl], self.map.birth_sigma_ray[li][inl],
                                                   pc.measurement_sigma_px)
                else:
                    T = refine_pose(P[inl], meas[inl], self.K, trk.T_cam_world)
                inl = np.linalg.norm(reprojection_residuals(P, meas, T, self.K), axis=1) <= pc.refine_inlier_px
                if inl.sum() >= pc.min_inliers:
                    out = _Track(T, li, kj, inl, meas)
        f.t_pose_s += time.perf_counter() - t1
        return out

    def _report(self, f: _Frame, trk: _Track) -> None:
        """Fill the frame's counts, errors, covariance, keypoint states, matches and landmarks."""
        t = time.perf_counter()
        T_cw, inl = trk.T_cam_world, trk.inliers
        P, X = self.map.xyz_world[trk.li[inl]], trk.xy[inl]
        res = np.linalg.norm(reprojection_residuals(P, X, T_cw, self.K), axis=1)
        f.reproj_error_px = float(np.sqrt(np.mean(res ** 2)))
        if self.cfg.pose.covariance == "landmarks":  # the landmarks' stereo depth uncertainty (core/pose.py)
            rows = trk.li[inl]
            f.cov = pose_covariance(P, X, T_cw, self.K, self.map.birth_ray[rows], self.map.birth_sigma_ray[rows],
                                    self.cfg.pose.measurement_sigma_px)
        else:
            f.cov = pose_covariance(P, X, T_cw, self.K)
        f.t_pose_s += time.perf_counter() - t
        f.timings["tracking"], f.timings["pose"] = f.t_assoc_s * 1e3, f.t_pose_s * 1e3
        f.n_inliers = int(inl.sum())
        f.n_candidates = max(f.n_candidates, len(trk.li))
        f.keypoint_state[trk.kj] = KP_TRACKED
        f.keypoint_state[trk.kj[inl]] = KP_INLIER
        f.matches_xy = np.stack([self.map.last_xy[trk.li[inl]], X], axis=1).astype(np.float32)
        pc_rect = P @ T_cw[:3, :3].T + T_cw[:3, 3]
        f.landmarks_cam = (pc_rect @ self.calib.left.R).astype(np.float32)  # rect -> raw: R_left^T x

    def _update_map(self, f: _Frame, trk: _Track) -> np.ndarray:
        """Inliers observed now, the others missed once more; drop the long-missed. Returns the ids seen."""
        rows = trk.li[trk.inliers]
        seen_ids = self.map.ids[rows].copy()
        desc = f.feats.desc[trk.kj[trk.inliers]] if f.feats.desc is not None else None
        self.map.observe(rows, trk.xy[trk.inliers], desc)
        self.map.prune(self.cfg.tracking.max_missed_frames)
        return seen_ids

    def _keyframe_decision(self, f: _Frame, trk: _Track, seen_ids: np.ndarray, adjust: bool = True) -> bool:
        """A keyframe when the inliers fall under keyframe_fraction of the first tracked frame's (or
        keyframe_min_inliers): the keypoints not tracked are triangulated into new landmarks. ``adjust``
        False: no window adjustment at it (a relocalised frame: its window's other keyframe is from before
        the gap, far behind with few landmarks in common, and the adjustment pulled it off: 0.65 -> 2.98 m
        on the generated highway, seed 4, classical, 2 s black)."""
        tc = self.cfg.tracking
        if self._kf_ref is None:
            self._kf_ref = f.n_inliers
        if f.n_inliers >= max(tc.keyframe_fraction * self._kf_ref, tc.keyframe_min_inliers):
            return False
        self._new_keyframe(f, trk.kj[trk.inliers], seen_ids, trk.xy[trk.inliers])
        if self.cfg.bundle.enabled and adjust:
            self._adjust_window(f)
        return True

    def _adjust_window(self, f: _Frame) -> None:
        """Bundle adjustment over the last bundle.window_keyframes keyframes (the oldest held: the gauge)
        and the landmarks they observe, run at the keyframe just made. The keyframe poses and landmark
        positions are written back into the map, which later frames track against; the current pose
        (this keyframe's) becomes the adjusted one, and the motion prior follows it. Poses already
        published for earlier frames are not revised: the trajectory stays causal."""
        bc = self.cfg.bundle
        t = time.perf_counter()
        win, problem = self._window_problem(bc.window_keyframes)
        if problem is None:
            return
        cam = StereoCamera.from_K(self.K, self.baseline_m, self.right_cx_offset_px)
        res = bundle_adjust(problem, cam, BundleOptions(iterations=bc.iterations, loss=bc.loss,
                                                        robust_scale_px=bc.robust_scale_px))
        for i in range(1, len(win.kf_ids)):
            self.map.set_keyframe_pose(int(win.kf_ids[i]), res.T_world_cam[i])
        self.map.set_positions(win.lm_ids, res.points_world)
        T_new = res.T_world_cam[-1]
        if self._delta is not None:
            self._delta = self._delta @ se3_inverse(self._T_world_rect) @ T_new
        self._T_world_rect = T_new
        f.timings["bundle"] = (time.perf_counter() - t) * 1e3
        if bc.estimate_right_cx:
            self._measure_right_cx(f, cam)

    def _window_problem(self, n_keyframes: int):
        """(map window, BundleProblem) of the last n_keyframes keyframes, the oldest held; (window, None)
        when it holds fewer than 2 keyframes or no landmark."""
        win = self.map.window(n_keyframes)
        if len(win.kf_ids) < 2 or len(win.lm_ids) == 0:
            return win, None
        x_right = win.obs_x_right
        if self.cfg.bundle.right_x == "birth":
            birth = self.map.birth_kf[self.map.rows(win.lm_ids)][win.obs_lm] == win.kf_ids[win.obs_kf]
            x_right = np.where(birth, x_right, np.nan)
        return win, BundleProblem(win.T_world_rect, win.xyz_world, win.obs_kf, win.obs_lm, win.obs_xy, x_right)

    def _measure_right_cx(self, f: _Frame, cam: StereoCamera) -> None:
        """What the last right_cx_window_keyframes keyframes, as adjusted, say of the right camera's
        offset (one Gauss-Newton step, core/bundle.py), fused into self.right_cx."""
        t = time.perf_counter()
        bc = self.cfg.bundle
        _win, problem = self._window_problem(bc.right_cx_window_keyframes)
        if problem is None:
            return
        res = bundle_adjust(problem, cam, BundleOptions(iterations=0, loss=bc.loss, robust_scale_px=bc.robust_scale_px,
                                                        measure_right_cx=True))
        self.right_cx.add(res.right_cx_measured_px, res.right_cx_measured_info)
        f.timings["right_cx"] = (time.perf_counter() - t) * 1e3

    # --- pieces -------------------------------------------------------------------------------
    def _rectify(self, img: np.ndarray, side: int) -> np.ndarray:
        """Raw (H, W) uint8 -> rectified, with the maps of side 0 (left) or 1 (right); rectified input passes."""
        if self._maps is None:
            return img
        return cv2.remap(img, self._maps[2 * side], self._maps[2 * side + 1], cv2.INTER_LINEAR)

    def _new_keyframe(self, f: _Frame, tracked_kp: np.ndarray | None = None, tracked_ids: np.ndarray | None = None,
                      tracked_xy: np.ndarray | None = None) -> int:
        """A keyframe at the current pose: stereo on this frame; left keypoints not tracked (indices
        tracked_kp (K,), landmarks tracked_ids (K,) measured at tracked_xy (K, 2)) become landmarks."""
        feats = f.feats
        m = self._assoc.stereo(f.left, f.right(), feats, self.K, self.baseline_m, f.timings)
        f.n_stereo = len(m)
        x_right = np.full(len(feats), np.nan)  # right x of each stereo-matched left keypoint
        x_right[m.index] = feats.xy[m.index, 0] - m.disparity_px
        used = np.zeros(len(feats), bool)
        if tracked_kp is not None:
            used[tracked_kp] = True
        # new landmarks from the disparities the self-calibrated offset corrects (gated again); the right x
        # observations above stay as measured: the adjustment models the offset itself
        mc = shift_disparities(m, self.right_cx_offset_px, feats.xy, self.K, self.baseline_m, self.cfg.stereo)
        sel = ~used[mc.index]
        idx, pts = mc.index[sel], mc.points_cam[sel]
        T = self._T_world_rect
        kf = self.map.add_keyframe(T, f.left if self.cfg.tracking.refine_measurements == "keyframe_lk" else None)
        if tracked_kp is not None:
            d = tracked_xy[:, 0] - feats.xy[tracked_kp, 0]  # right x moves with the measured left x
            self.map.add_observations(kf, tracked_ids, tracked_xy, x_right[tracked_kp] + d)
        # stereo depth error dZ = Z^2 / (f b) dd; the point slides along its ray by dZ |X| / Z
        s_ray = pts[:, 2] * np.linalg.norm(pts, axis=1) * self.cfg.pose.disparity_sigma_px / (self.K[0, 0] * self.baseline_m)
        self.map.add(kf, pts @ T[:3, :3].T + T[:3, 3], feats.xy[idx], s_ray,
                     None if feats.desc is None else feats.desc[idx], x_right[idx])
        self._kf_ref = None  # set by the first tracked frame after this keyframe
        return int(len(idx))

    def _predict(self, dt_ns) -> np.ndarray:
        """Constant-velocity prediction of T_world_rect (zero motion when no velocity is known)."""
        if self._delta is None:
            return self._T_world_rect
        s = 1.0 if (dt_ns is None or not self._dt_prev_ns) else dt_ns / self._dt_prev_ns
        return self._T_world_rect @ _scale_motion(self._delta, s)

    def _associate(self, f: _Frame, T_cam_world, radius, klt: bool | None):
        """(map rows (K,), keypoint indices (K,)): landmarks predicted at T_cam_world matched within
        radius px; klt None: guided (around an estimated pose), else temporal (LK-refined if klt)."""
        pred, z = project(self.map.xyz_world, T_cam_world, self.K)
        w, h = self.calib.image_size
        valid = (z > 1e-3) & (pred[:, 0] > -radius) & (pred[:, 0] < w + radius) \
            & (pred[:, 1] > -radius) & (pred[:, 1] < h + radius)
        if klt is None:
            return self._assoc.guided(pred, valid, f.feats, radius, self.map)
        return self._assoc.temporal(pred, valid, f.feats, radius, self.map, self._prev_left, f.left, klt)

    def _associate_and_solve(self, f: _Frame, T_cam_world, radius, klt: bool) -> tuple[PoseEstimate, np.ndarray, np.ndarray]:
        t0 = time.perf_counter()
        li, kj = self._associate(f, T_cam_world, radius, klt)
        t1 = time.perf_counter()
        e = estimate_pose(self.map.xyz_world[li], f.feats.xy[kj].astype(np.float64), self.K, self.cfg.pose)
        f.t_assoc_s += t1 - t0
        f.t_pose_s += time.perf_counter() - t1
        return e, li, kj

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
        kf = self.map.birth_kf[li]
        for k in np.unique(kf):
            sel = np.nonzero(kf == k)[0]
            p0 = self.map.birth_xy[li[sel]].astype(np.float32).reshape(-1, 1, 2)
            p1 = xy[sel].astype(np.float32).reshape(-1, 1, 2).copy()
            p1, st, _e = cv2.calcOpticalFlowPyrLK(self.map.keyframe(k).image, lrect, p0, p1,
                                                  winSize=(tc.lk_measure_window_px, tc.lk_measure_window_px),
                                                  maxLevel=0, criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
            p1 = p1.reshape(-1, 2).astype(np.float64)
            ok = st.reshape(-1).astype(bool) & np.isfinite(p1).all(axis=1)
            ok &= np.linalg.norm(p1 - xy[sel], axis=1) <= tc.guided_radius_px
            out[sel[ok]] = p1[ok]
            if tc.lk_failed == "drop":
                out[sel[~ok]] = np.nan
        return out

    def _plausible(self, T_world_rect_new, dt_ns) -> str:
        """'' when the motion from the current pose is within the speed gates, else why not."""
        d = se3_inverse(self._T_world_rect) @ T_world_rect_new
        dt = max((dt_ns or 0) * 1e-9, 1e-3)
        v = np.linalg.norm(d[:3, 3]) / dt
        wdeg = np.degrees(rotation_angle(d[:3, :3])) / dt
        if v > self.cfg.pose.max_speed_mps:
            return f"pose jump rejected: {v:.1f} m/s > pose.max_speed_mps {self.cfg.pose.max_speed_mps}"
        if wdeg > self.cfg.pose.max_angular_deg_s:
            return f"pose jump rejected: {wdeg:.0f} deg/s > pose.max_angular_deg_s {self.cfg.pose.max_angular_deg_s}"
        return ""

    def _result(self, f: _Frame, status: TrackingStatus, reason: str, is_kf: bool, want_heatmap: bool,
                relocalised: bool = False, lost_s: float = 0.0) -> FrameResult:
        B = np.zeros((6, 6))
        B[:3, :3] = B[3:, 3:] = self.calib.left.R.T
        return FrameResult(
            stamp_ns=f.stamp_ns, T_world_cam=self.T_world_cam, status=status, reason=reason,
            n_keypoints=len(f.feats), n_stereo=int(f.n_stereo), n_candidates=int(f.n_candidates),
            n_inliers=int(f.n_inliers), reproj_error_px=float(f.reproj_error_px),
            covariance=B @ f.cov @ B.T, timings_ms=f.timings, keypoint_state=f.keypoint_state,
            keypoints_xy=f.feats.xy.astype(np.float32), matches_xy=f.matches_xy, landmarks_cam=f.landmarks_cam,
            heatmap=f.feats.heatmap if want_heatmap else None, is_keyframe=is_kf,
            right_cx_offset_px=self.right_cx_offset_px, right_cx_estimate_px=self.right_cx.mean_px,
            right_cx_sigma_px=self.right_cx.sigma_px, relocalised=relocalised, lost_s=float(lost_s),
            n_relocalised=self.n_relocalised, n_relocalise_given_up=self.n_relocalise_given_up)
