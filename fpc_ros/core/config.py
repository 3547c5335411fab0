"""Configuration: frozen dataclasses with defaults and validation. YAML loading lives at the edges.

Each setting is declared once, with ``setting(default, doc, ge=/gt=/le=/lt=, choices=)``: the default,
a one-line doc, its bounds and its allowed values live in the field's metadata. One generic validator
(``validate``, called by every ``__post_init__``) checks them; the ROS node builds its parameter
descriptors (description, range, choices) from the same metadata (fpc_ros/ros/params.py). Checks
that relate two fields (``max_depth_m > min_depth_m``) follow the generic ones in ``__post_init__``.
config/fpc_vo.yaml holds the same defaults (test/core/test_config.py checks it).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from fpc_ros.errors import InputError


def _check(cond: bool, name: str, msg: str) -> None:
    if not cond:
        raise InputError(f"{name}: {msg}")


@dataclass(frozen=True)
class Setting:
    """What a field declares besides its default: a doc, bounds (``lo``/``hi``, open or closed;
    None = unbounded) and, for strings, the allowed values."""

    doc: str
    lo: Any = None
    hi: Any = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] = ()

    def bounds_text(self) -> str:
        """'>= 1', '> 0', 'in [0, 1)'; '' when unbounded."""
        if self.lo is not None and self.hi is not None:
            return f"in {'(' if self.lo_open else '['}{self.lo}, {self.hi}{')' if self.hi_open else ']'}"
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {self.lo}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {self.hi}"
        return ""

    def problem(self, value, default) -> str | None:
        """Why ``value`` is refused ('must be > 0, got -1'), or None when it is accepted."""
        if self.choices:
            return None if value in self.choices else f"must be one of {self.choices}, got '{value}'"
        if isinstance(default, str):
            return None if isinstance(value, str) else f"must be a string, got {value!r}"
        if dataclasses.is_dataclass(default):
            typ = type(default)
            return None if isinstance(value, typ) else f"must be a {typ.__name__}"
        if isinstance(default, (int, float)) and not isinstance(default, bool):
            if not isinstance(value, (int, float)):  # bool is an int, as the comparisons always took it
                return f"must be a number, got {value!r}"
            # no setting means "off" at infinity (a bound of inf or a NaN makes every comparison
            # pass or fail silently: pose.ransac_reproj_px .inf counted every match an inlier)
            if not math.isfinite(value):
                return f"must be a finite number{' ' + self.bounds_text() if self.bounds_text() else ''}, got {value}"
        if self.lo is None and self.hi is None:
            return None
        if not isinstance(value, (int, float)):  # bool is an int, as the comparisons always took it
            return f"must be a number, got {value!r}"
        lo_ok = self.lo is None or (value > self.lo if self.lo_open else value >= self.lo)
        hi_ok = self.hi is None or (value < self.hi if self.hi_open else value <= self.hi)
        return None if lo_ok and hi_ok else f"must be {self.bounds_text()}, got {value}"


def setting(default, doc: str, *, ge=None, gt=None, le=None, lt=None, choices: tuple[str, ...] = ()):
    """A dataclass field declared once: ``default``, a one-line ``doc`` (the ROS parameter's
    description), bounds ``ge``/``gt`` (>=, >) and ``le``/``lt`` (<=, <), or the allowed ``choices``."""
    if (ge is not None and gt is not None) or (le is not None and lt is not None):
        raise ValueError("setting: give at most one lower (ge/gt) and one upper (le/lt) bound")
    meta = Setting(doc, ge if gt is None else gt, le if lt is None else lt, gt is not None, lt is not None,
                   tuple(choices))
    return dataclasses.field(default=default, metadata={"setting": meta})


def setting_of(f: dataclasses.Field) -> Setting:
    """The Setting a dataclass field declares (an InputError names a field declared without one)."""
    meta = f.metadata.get("setting")
    if meta is None:
        raise InputError(f"{f.name}: declared without setting(...)")
    return meta


def validate(obj, section: str = "") -> None:
    """Check every field of the config dataclass ``obj`` against its Setting; InputError
    '<section>.<field>: must be ...' for the first refused value, in declaration order."""
    for f in dataclasses.fields(obj):
        why = setting_of(f).problem(getattr(obj, f.name), f.default)
        if why:
            raise InputError(f"{section + '.' if section else ''}{f.name}: {why}")


def settings(cls, prefix: str = ""):
    """(dotted name, default, Setting) of every leaf setting of the config dataclass ``cls``, nested
    sections walked ('stereo.mode')."""
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(f.default):
            yield from settings(type(f.default), f"{prefix}{f.name}.")
        else:
            yield prefix + f.name, f.default, setting_of(f)


KEYPOINT_SELECTIONS = ("nms", "greedy")


@dataclass(frozen=True)
class KeypointConfig:
    """Heatmap -> keypoints: quantile threshold, NMS, top-k, border margin, sub-pixel."""

    quantile: float = setting(0.9, "keep only pixels whose score is above this quantile of the heatmap "
                              "(the paper's threshold)", ge=0, lt=1)
    min_score: float = setting(0.01, "absolute floor on the score (probability), below which nothing is a "
                               "keypoint", ge=0, le=1)
    nms_radius_px: int = setting(3, "non-maximum suppression radius in pixels (a (2r+1)^2 window)", ge=0, le=32)
    top_k: int = setting(1000, "at most this many keypoints, best first", ge=1)
    border_px: int = setting(8, "no keypoint closer than this to the image border, pixels", ge=0)
    subpixel: bool = setting(True, "refine positions with a quadratic fit of the 3x3 neighbourhood")
    selection: str = setting(
        "nms", "peak selection: 'nms' (a peak is the maximum of its (2r+1)^2 window) or 'greedy' "
        "(goodFeaturesToTrack's: 3x3 maxima taken strongest first, each at least nms_radius_px away, "
        "Euclidean, from every one already taken, so a suppressed peak suppresses nothing)",
        choices=KEYPOINT_SELECTIONS)

    def __post_init__(self):
        validate(self, "keypoints")


# --------------------------------------------------------------------------------------------
# VO pipeline configuration. config/fpc_vo.yaml holds exactly these defaults (a test checks it).
# --------------------------------------------------------------------------------------------
FRONTENDS = ("fpc_net", "classical", "sift", "orb")
#: allowed range of the FPC-Net input scale (OdometryConfig.input_scale, OnnxHeatmapModel)
INPUT_SCALE_RANGE = (0.25, 4.0)
STEREO_MODES = ("epipolar", "keypoints")
SUBPIXEL_MODES = ("parabola", "equiangular", "lk")
REFINE_MODES = ("none", "klt")
MEASURE_MODES = ("keypoint", "keyframe_lk")
LK_FAILED_MODES = ("drop", "keypoint")
LOST_MOTION = ("constant_velocity", "hold")
PROVIDERS = ("cpu", "cuda")
BUNDLE_LOSSES = ("huber", "cauchy")  # the same as fpc_ros.core.bundle.LOSSES (test_bundle checks)
BUNDLE_RIGHT_X = ("birth", "all")


@dataclass(frozen=True)
class StereoConfig:
    """Left/right association on rectified rows and triangulation."""

    mode: str = setting(
        "epipolar", "'epipolar': ZNCC patch search along the row of the right image (network on the left "
        "only); 'keypoints': candidates are right-heatmap keypoints on the same row (network on both images)",
        choices=STEREO_MODES)
    min_disparity_px: float = setting(1.0, "smallest disparity searched, pixels (rectified images)", gt=0)
    # > 0 is implied by the relation checked in __post_init__ (> min_disparity_px + 2)
    max_disparity_px: float = setting(160.0, "largest disparity searched, pixels (rectified images); more "
                                      "than min_disparity_px + 2", gt=0)
    patch_radius_px: int = setting(3, "half size of the square matching patch (a (2r+1)^2 window), pixels",
                                   ge=1, le=15)
    min_zncc: float = setting(0.8, "minimum zero-normalised cross-correlation of the best match", ge=-1, lt=1)
    uniqueness: float = setting(0.02, "the second-best cost (more than 1 px away) must be worse than best by "
                                "this factor (ZNCC gap)", ge=0)
    lr_check_px: float = setting(1.0, "left-right consistency: the back-match must land within this many "
                                 "pixels of the left keypoint", gt=0)
    row_tolerance_px: float = setting(1.5, "'keypoints' mode: right keypoints within this many rows of the "
                                      "left keypoint are candidates", ge=0)
    min_depth_m: float = setting(0.3, "nearest depth kept, metres", gt=0)
    # > 0 is implied by the relation checked in __post_init__ (> min_depth_m)
    max_depth_m: float = setting(200.0, "farthest depth kept, metres; more than min_depth_m", gt=0)
    descriptor_ratio: float = setting(0.8, "descriptor front ends: Lowe ratio on the epipolar band", gt=0, le=1)
    # 'lk' by default (issue 15): seed-3 drift parabola -> lk, highway FPC-Net 3.73 -> 2.35 %, classical
    # 0.52 -> 0.38 %; drone clean rotation FPC-Net 0.0107 -> 0.0051, classical 0.0099 -> 0.0078 deg/m
    # (core/stereo.py, docs/vo.md for the measured bias)
    subpixel: str = setting(
        "lk", "sub-pixel disparity: 'parabola' or 'equiangular' fit through the three best ZNCC scores "
        "(epipolar mode only), or 'lk': Gauss-Newton on the right patch position (every stereo mode)",
        choices=SUBPIXEL_MODES)
    lk_iterations: int = setting(6, "subpixel 'lk': Gauss-Newton iterations", ge=1, le=50)
    lk_max_shift_px: float = setting(1.0, "subpixel 'lk': largest move from the initial disparity, pixels "
                                     "(a match that moves more is dropped)", gt=0)

    def __post_init__(self):
        validate(self, "stereo")
        _check(self.max_disparity_px > self.min_disparity_px + 2, "stereo.max_disparity_px",
               f"must be > min_disparity_px + 2, got {self.max_disparity_px}")
        _check(self.max_depth_m > self.min_depth_m, "stereo.max_depth_m",
               f"must be > min_depth_m, got {self.max_depth_m}")


@dataclass(frozen=True)
class TrackingConfig:
    """Frame-to-frame association by proximity with a motion prior, and the keyframe policy."""

    radius_px: float = setting(8.0, "association radius around the constant-velocity prediction, pixels", gt=0)
    # > 0 is implied by the relation checked in __post_init__ (>= radius_px)
    fallback_radius_px: float = setting(30.0, "radius around the zero-motion prediction (used when the first "
                                        "try fails), pixels; at least radius_px", gt=0)
    refine_measurements: str = setting(
        "keyframe_lk", "measured pixel of an associated landmark: 'keypoint' (the detection, the paper's way) "
        "or 'keyframe_lk' (the detection refined by LK of the landmark's keyframe patch, seeded there)",
        choices=MEASURE_MODES)
    lk_measure_window_px: int = setting(11, "refine_measurements 'keyframe_lk': window of the LK refinement of "
                                        "each landmark's keyframe patch, pixels", ge=5, le=41)
    # Mixing the raw detections with the LK-refined ones measured 0.0213 -> 0.0176 (clean) and
    # 0.0390 -> 0.0162 (noisy) deg/m rotation drift on the generated drone sequences when dropped (docs/vo.md)
    lk_failed: str = setting(
        "drop", "'keyframe_lk' only: a landmark whose LK refinement fails (or moves more than "
        "guided_radius_px) is 'drop'ped from the final pose refinement, or measured at its raw 'keypoint'",
        choices=LK_FAILED_MODES)
    iterations: int = setting(4, "association + P3P rounds, each re-associating around the last pose "
                              "(ICP-like), at most", ge=1, le=20)
    converged_px: float = setting(0.2, "association + P3P rounds stop when the landmarks' predicted pixels "
                                  "move less than this (median), pixels", gt=0)
    guided_radius_px: float = setting(2.5, "after the last round, landmarks are re-projected and "
                                      "re-associated within this radius, pixels", gt=0)
    refine: str = setting("none", "'klt': refine each prediction with pyramidal Lucas-Kanade before the "
                          "proximity association; 'none': the prediction as it is", choices=REFINE_MODES)
    bootstrap_klt: bool = setting(True, "on frames without a motion prior (after (re-)initialisation) refine "
                                  "predictions with LK anyway")
    klt_window_px: int = setting(21, "'klt' refinement: Lucas-Kanade window size, pixels", ge=5)
    klt_levels: int = setting(3, "'klt' refinement: pyramid levels above the full image", ge=0, le=6)
    klt_max_shift_px: float = setting(80.0, "LK results further than this from the prediction are not used, "
                                      "pixels", gt=0)
    descriptor_radius_px: float = setting(60.0, "descriptor front ends: matches are gated to this distance "
                                          "from the prediction, pixels", gt=0)
    descriptor_ratio: float = setting(0.85, "descriptor front ends: Lowe ratio for temporal matches", gt=0, le=1)
    max_missed_frames: int = setting(2, "a landmark not associated for more than this many consecutive "
                                     "frames is dropped", ge=0, le=100)
    keyframe_fraction: float = setting(0.6, "a new keyframe (fresh stereo landmarks) when inliers fall below "
                                       "this fraction of the keyframe's", gt=0, le=1)
    keyframe_min_inliers: int = setting(80, "a new keyframe (fresh stereo landmarks) when inliers fall below "
                                        "this count", ge=6)

    def __post_init__(self):
        validate(self, "tracking")
        _check(self.fallback_radius_px >= self.radius_px, "tracking.fallback_radius_px",
               f"must be >= radius_px, got {self.fallback_radius_px}")


@dataclass(frozen=True)
class PoseConfig:
    """P3P inside RANSAC, Levenberg-Marquardt refinement, sanity gates."""

    ransac_iterations: int = setting(200, "P3P-RANSAC iterations (upper bound; fewer when the confidence is "
                                     "reached)", ge=1)
    ransac_reproj_px: float = setting(2.0, "P3P-RANSAC inlier threshold on the reprojection error, pixels", gt=0)
    ransac_confidence: float = setting(0.999, "P3P-RANSAC confidence that stops the iterations early", gt=0, lt=1)
    refine_inlier_px: float = setting(1.0, "inlier threshold of the final LM refinement on the guided "
                                      "re-association, pixels", gt=0)
    min_inliers: int = setting(12, "fewer inliers than this -> the pose is rejected (LOST)", ge=6)
    max_speed_mps: float = setting(40.0, "pose jumps faster than this (from the frame stamps) are rejected as "
                                   "degenerate, m/s", gt=0)
    max_angular_deg_s: float = setting(360.0, "pose rotations faster than this (from the frame stamps) are "
                                       "rejected as degenerate, deg/s", gt=0)
    lost_motion: str = setting("constant_velocity", "on LOST, the pose is 'constant_velocity' extrapolated or "
                               "held ('hold')", choices=LOST_MOTION)
    depth_weighting: bool = setting(False, "final refinement weighted by each landmark's stereo depth "
                                    "uncertainty (pose.refine_pose_depth_weighted)")
    covariance: str = setting("landmarks", "per-frame pose covariance: 'landmarks' (each residual sigma_px^2 I "
                              "+ s s^T, s a one-sigma slide of the landmark along its triangulation ray; "
                              "pose.pose_covariance) or 'residuals' (sigma^2 from the residuals, landmarks "
                              "exact)", choices=("landmarks", "residuals"))
    disparity_sigma_px: float = setting(0.2, "depth_weighting and covariance 'landmarks': disparity error of a "
                                        "landmark, pixels (slides it along its ray; 0.2: the RMS of the tracked "
                                        "landmarks' disparity errors under 1 px on the generated car, docs/vo.md)",
                                        gt=0)
    measurement_sigma_px: float = setting(0.5, "depth_weighting and covariance 'landmarks': pixel noise of a "
                                          "measurement, pixels (0.5: the inlier reprojection RMS on the generated "
                                          "sequences)", gt=0)

    def __post_init__(self):
        validate(self, "pose")


@dataclass(frozen=True)
class BundleConfig:
    """Windowed local bundle adjustment at keyframes (core/bundle.py; docs/vo.md)."""

    enabled: bool = setting(True, "at each new keyframe, refine the last window_keyframes keyframe poses (the "
                            "oldest fixed) and the landmarks they see; later frames track against the result")
    window_keyframes: int = setting(2, "keyframes in the window, the oldest one fixed (the gauge); 2: the "
                                    "newest keyframe and its landmarks against the one before", ge=2, le=50)
    iterations: int = setting(5, "most Levenberg-Marquardt steps per adjustment", ge=1, le=100)
    loss: str = setting("huber", "robust loss on each observation's pixel residual norm: 'huber' or 'cauchy'",
                        choices=BUNDLE_LOSSES)
    robust_scale_px: float = setting(1.0, "scale of the robust loss (Huber corner, Cauchy width), pixels", gt=0)
    right_x: str = setting("all", "right-image x residuals at every keyframe that observes a landmark ('all'; "
                           "a tracked landmark's stereo match there) or only at its birth keyframe ('birth'); "
                           "KITTI 06 ablation in docs/vo.md", choices=BUNDLE_RIGHT_X)
    estimate_right_cx: bool = setting(True, "self-calibrate the rectification's residual horizontal offset of the "
                                      "right camera (a disparity bias the same for every point, which makes the "
                                      "scale wrong by a factor growing with depth): measured at each keyframe on "
                                      "the last right_cx_window_keyframes keyframes, fused, and used for new "
                                      "landmarks and the adjustment once it is clear of right_cx_deadband_px")
    right_cx_window_keyframes: int = setting(3, "keyframes of the window the offset is measured on (longer "
                                             "tracks see more depth change)", ge=2, le=50)
    right_cx_sigma_px: float = setting(0.5, "prior standard deviation of the offset (the calibration's value, 0, "
                                       "is the prior mean), pixels", gt=0)
    right_cx_deadband_px: float = setting(0.07, "offsets the estimator cannot tell from its own error are not "
                                          "applied: it measures up to 0.047 px on generated sequences whose "
                                          "offset is 0 (docs/vo.md)", ge=0)

    def __post_init__(self):
        validate(self, "bundle")


@dataclass(frozen=True)
class RelocaliseConfig:
    """Relocalisation against the map kept while tracking is lost (core/relocalise.py; docs/vo.md,
    "Relocalisation after a gap"). StereoOdometry(..., relocalise=...) overrides this section."""

    enabled: bool = setting(True, "keep the map when tracking is lost and relocalise against it (false: "
                            "re-initialise from stereo at once)")
    max_lost_s: float = setting(3.0, "give up (drop the kept map, re-initialise from stereo at the coasting pose) "
                                "after this long lost, seconds", gt=0)
    max_failed_frames: int = setting(6, "... or after this many frames in a row with keypoints to try "
                                     "(>= pose.min_inliers candidates) that the kept map did not fit", ge=1)
    min_image_std: float = setting(4.0, "a frame whose left image's standard deviation is under this (grey levels) "
                                   "is not tried: black or covered (FPC-Net still puts a grid of keypoints there)",
                                   gt=0)
    min_sharpness_ratio: float = setting(0.4, "a frame whose left image's sharpness (mean absolute gradient across "
                                         "and along the rows, the smaller against the last good image's) is under "
                                         "this fraction is not tried: motion blur (generated 41 px blur: 0.18-0.26; "
                                         "sharp frames of a sequence: 0.75-1.3 of each other)", gt=0)
    radius_px: float = setting(8.0, "proximity radius of the first try, pixels; the time-widened radius and its "
                               "doublings follow", gt=0)
    growth_px_per_s: float = setting(10.0, "the radius widens by this for every second lost, pixels", ge=0)
    max_radius_px: float = setting(32.0, "widest association radius, pixels; at least radius_px", gt=0)
    klt_max_lost_s: float = setting(3.0, "the first radius's predictions are LK-refined from the last good image "
                                    "while lost at most this long, seconds", gt=0)
    min_inlier_fraction: float = setting(0.5, "a relocalised pose needs this fraction of its candidates as inliers "
                                         "(after the guided refinement) ...", gt=0, le=1)
    patch_max_lost_s: float = setting(1.0, "... or, while lost at most this long (seconds), inlier patches that "
                                      "match the last good image's (median NCC >= the tracking gate's)", gt=0)
    min_patch_inliers: int = setting(30, "... with at least this many inliers on that path", ge=1)
    max_accel_mps2: float = setting(10.0, "a relocalised position further from the motion model's than "
                                    "max(min_deviation_m, max_accel_mps2 t^2 / 2) after t s lost is refused", gt=0)
    min_deviation_m: float = setting(0.5, "the smallest deviation from the motion model allowed, metres", gt=0)
    keyframe_candidates: int = setting(2, "the last keyframes whose poses are candidates", ge=1)
    turn_deg_per_s: float = setting(10.0, "the motion model's prediction turned left and right about the camera's "
                                    "vertical axis by this times the time lost are candidates too (a turn begun "
                                    "or changed while lost), once that is ambiguity_deg or more; 0: none", ge=0)
    rounds: int = setting(1, "association + P3P rounds after the first, per try (each a P3P-RANSAC)", ge=0)
    polish_rounds: int = setting(3, "guided refinements repeated on a pose found (re-associating around the "
                                 "refined pose each time) until it stops moving", ge=0)
    ambiguity_m: float = setting(0.5, "two poses the images support (from different candidates) further apart "
                                 "than this are ambiguous: refused, metres", gt=0)
    ambiguity_deg: float = setting(3.0, "... or turned further apart than this, degrees", gt=0)
    max_landmarks: int = setting(4000, "about this many landmarks are kept (the most recently seen): the memory "
                                 "while lost", ge=1)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(f.default, int) and not isinstance(f.default, bool) and \
                    (isinstance(v, bool) or not isinstance(v, int) or setting_of(f).problem(v, f.default)):
                raise InputError(f"relocalise.{f.name}: must be an integer {setting_of(f).bounds_text()}, got {v!r}")
        validate(self, "relocalise")
        _check(self.max_radius_px >= self.radius_px, "relocalise.max_radius_px",
               f"must be >= radius_px {self.radius_px}, got {self.max_radius_px}")


@dataclass(frozen=True)
class OdometryConfig:
    """Everything StereoOdometry reads. One YAML file (config/fpc_vo.yaml) loads into it."""

    frontend: str = setting("fpc_net", "'fpc_net' (default), 'classical' (Shi-Tomasi heatmap), 'sift', 'orb'",
                            choices=FRONTENDS)
    model_path: str = setting("", "FPC-Net ONNX file; empty = the model shipped in fpc_ros/models/fpc_net.onnx")
    providers: str = setting("cpu", "onnxruntime execution provider: 'cpu' or 'cuda'", choices=PROVIDERS)
    threads: int = setting(1, "threads for onnxruntime and OpenCV (1: on a 2-core machine the node at camera rate, "
                           "beside a replayer and a recorder, processes more frames with 1 than with 2; docs/node.md)",
                           ge=1, le=64)
    input_scale: float = setting(1.0, "fpc_net: the network runs on the image enlarged this much (finer "
                                 "localisation, cost ~ scale^2; core/heatmap.py, docs/vo.md). 1.0 = native "
                                 "resolution.", ge=INPUT_SCALE_RANGE[0], le=INPUT_SCALE_RANGE[1])
    keypoints: KeypointConfig = setting(KeypointConfig(), "heatmap -> keypoints")
    stereo: StereoConfig = setting(StereoConfig(), "left/right association and triangulation")
    tracking: TrackingConfig = setting(TrackingConfig(), "frame-to-frame association and keyframes")
    pose: PoseConfig = setting(PoseConfig(), "P3P-RANSAC, refinement and gates")
    bundle: BundleConfig = setting(BundleConfig(), "windowed local bundle adjustment at keyframes")
    relocalise: RelocaliseConfig = setting(RelocaliseConfig(), "relocalisation against the map kept while lost")

    def __post_init__(self):
        validate(self)


# --- YAML edge ---------------------------------------------------------------------------------
ROS_NODE_NAME = "fpc_vo"
#: keys inside ros__parameters that belong to the ROS node, not the core (ignored here)
NODE_KEYS = ("node",)


def _from_dict(cls, data: dict, where: str, prefix: str = ""):
    """Build dataclass ``cls`` from a (nested) dict; unknown keys and wrong types -> InputError."""
    if not isinstance(data, dict):
        raise InputError(f"{where}: '{prefix.rstrip('.') or 'ros__parameters'}' must be a mapping, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if key not in fields:
            raise InputError(f"{where}: unknown key '{name}' (known: {sorted(prefix + k for k in fields)})")
        default = fields[key].default
        if dataclasses.is_dataclass(default):
            kwargs[key] = _from_dict(type(default), value, where, name + ".")
            continue
        kwargs[key] = _coerce(value, default, name, where)
    try:
        return cls(**kwargs)
    except InputError as e:
        raise InputError(f"{where}: {e}") from None


def _coerce(value, default, name: str, where: str):
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise InputError(f"{where}: {name}: expected true/false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"{where}: {name}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{where}: {name}: expected a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise InputError(f"{where}: {name}: expected a string, got {value!r}")
        return value
    return value


def config_from_params(params: dict, where: str = "parameters") -> OdometryConfig:
    """Nested dict (the content of ros__parameters, without the node block) -> OdometryConfig."""
    core = {k: v for k, v in params.items() if k not in NODE_KEYS}
    return _from_dict(OdometryConfig, core, where)


def load_config(path) -> OdometryConfig:
    """Read a ROS params file (``fpc_vo: ros__parameters: {...}``) into an OdometryConfig.

    A ``node:`` block inside ros__parameters belongs to the ROS node and is skipped here.
    Unknown keys, wrong types and invalid values raise InputError naming the key and the file.
    """
    from pathlib import Path

    import yaml  # YAML only at the edge; pyyaml is an install requirement

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: config file not found")
    try:
        doc = yaml.safe_load(p.read_text())
    except yaml.YAMLError as e:
        raise InputError(f"{p}: not valid YAML: {e}") from None
    if doc is None:
        return OdometryConfig()
    return config_from_params(params_block(doc, p), str(p))


#: top-level keys of a params file that name the node: '/**' (any node, any namespace: the shipped
#: presets, so they apply under a robot's namespace), '/**/fpc_vo', or the node's own name
NODE_KEYS_ACCEPTED = ("/**", f"/**/{ROS_NODE_NAME}", ROS_NODE_NAME, f"/{ROS_NODE_NAME}")


def params_block(doc, where) -> dict:
    """The ros__parameters mapping of a loaded params file ``doc`` (one top-level key of
    NODE_KEYS_ACCEPTED); InputError naming ``where`` otherwise."""
    keys = [k for k in NODE_KEYS_ACCEPTED if isinstance(doc, dict) and k in doc]
    if len(keys) != 1:
        raise InputError(f"{where}: expected a top-level '{ROS_NODE_NAME}:' key (or one of "
                         f"{list(NODE_KEYS_ACCEPTED[:2])}; ROS params file form)")
    if set(doc) - {keys[0]}:
        raise InputError(f"{where}: unknown top-level key(s) {sorted(set(doc) - {keys[0]})}")
    node = doc[keys[0]] or {}
    if not isinstance(node, dict) or set(node) - {"ros__parameters"}:
        raise InputError(f"{where}: '{keys[0]}' must hold only 'ros__parameters'")
    return node.get("ros__parameters") or {}


def config_to_params(cfg: OdometryConfig) -> dict:
    """OdometryConfig -> flat dict of dotted names ('keypoints.top_k') to values, for ROS parameters."""
    out = {}

    def walk(obj, prefix):
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if dataclasses.is_dataclass(v):
                walk(v, f"{prefix}{f.name}.")
            else:
                out[f"{prefix}{f.name}"] = v

    walk(cfg, "")
    return out


def params_to_config(flat: dict, where: str = "parameters") -> OdometryConfig:
    """Flat dotted dict (as config_to_params writes, e.g. from ROS parameters) -> OdometryConfig."""
    nested: dict = {}
    for key, value in flat.items():
        parts = key.split(".")
        d = nested
        for p in parts[:-1]:
            d = d.setdefault(p, {})
            if not isinstance(d, dict):
                raise InputError(f"{where}: '{key}' clashes with a scalar parameter")
        d[parts[-1]] = value
    return config_from_params(nested, where)
