"""Configuration: frozen dataclasses with defaults and validation. YAML loading lives at the edges.

The VO pipeline's configuration grows here (StereoConfig, TrackingConfig, PoseConfig,
OdometryConfig); config/fpc_vo.yaml holds the same defaults.
"""
from __future__ import annotations

from dataclasses import dataclass

from fpc_ros.errors import InputError


def _check(cond: bool, name: str, msg: str) -> None:
    if not cond:
        raise InputError(f"{name}: {msg}")


KEYPOINT_SELECTIONS = ("nms", "greedy")


@dataclass(frozen=True)
class KeypointConfig:
    """Heatmap -> keypoints: quantile threshold, NMS, top-k, border margin, sub-pixel."""

    #: keep only pixels whose score is above this quantile of the heatmap (the paper's threshold)
    quantile: float = 0.9
    #: absolute floor on the score (probability), below which nothing is a keypoint
    min_score: float = 0.01
    #: non-maximum suppression radius in pixels (a (2r+1)^2 window)
    nms_radius_px: int = 3
    #: at most this many keypoints, best first
    top_k: int = 1000
    #: no keypoint closer than this to the image border
    border_px: int = 8
    #: refine positions with a quadratic fit of the 3x3 neighbourhood
    subpixel: bool = True
    #: peak selection: 'nms' (a peak is the maximum of its (2r+1)^2 window) or 'greedy'
    #: (goodFeaturesToTrack's: 3x3 maxima taken strongest first, each at least nms_radius_px away,
    #: Euclidean, from every one already taken, so a suppressed peak suppresses nothing)
    selection: str = "nms"

    def __post_init__(self):
        _check(self.selection in KEYPOINT_SELECTIONS, "keypoints.selection",
               f"'{self.selection}' is not one of {', '.join(KEYPOINT_SELECTIONS)}")
        _check(0.0 <= self.quantile < 1.0, "keypoints.quantile", f"must be in [0, 1), got {self.quantile}")
        _check(0.0 <= self.min_score <= 1.0, "keypoints.min_score", f"must be in [0, 1], got {self.min_score}")
        _check(0 <= self.nms_radius_px <= 32, "keypoints.nms_radius_px", f"must be in [0, 32], got {self.nms_radius_px}")
        _check(self.top_k >= 1, "keypoints.top_k", f"must be >= 1, got {self.top_k}")
        _check(self.border_px >= 0, "keypoints.border_px", f"must be >= 0, got {self.border_px}")


# --------------------------------------------------------------------------------------------
# VO pipeline configuration. config/fpc_vo.yaml holds exactly these defaults (a test checks it).
# --------------------------------------------------------------------------------------------
FRONTENDS = ("fpc_net", "classical", "sift", "orb")
#: allowed range of the FPC-Net input scale (OdometryConfig.input_scale, OnnxHeatmapModel)
INPUT_SCALE_RANGE = (0.25, 4.0)
STEREO_MODES = ("epipolar", "keypoints")
#: sub-pixel disparity: 'parabola' or 'equiangular' fit through the three best ZNCC scores
#: (epipolar mode only), or 'lk': Gauss-Newton on the right patch position (every stereo mode)
SUBPIXEL_MODES = ("parabola", "equiangular", "lk")
REFINE_MODES = ("none", "klt")
MEASURE_MODES = ("keypoint", "keyframe_lk")
LK_FAILED_MODES = ("drop", "keypoint")
LOST_MOTION = ("constant_velocity", "hold")


@dataclass(frozen=True)
class StereoConfig:
    """Left/right association on rectified rows and triangulation."""

    #: 'epipolar': ZNCC patch search along the row of the right image (network on the left only);
    #: 'keypoints': candidates are right-heatmap keypoints on the same row (network on both images)
    mode: str = "epipolar"
    #: disparity search range in pixels (rectified images)
    min_disparity_px: float = 1.0
    max_disparity_px: float = 160.0
    #: half size of the square matching patch (a (2r+1)^2 window)
    patch_radius_px: int = 3
    #: minimum zero-normalised cross-correlation of the best match
    min_zncc: float = 0.8
    #: the second-best cost (more than 1 px away) must be worse than best by this factor (ZNCC gap)
    uniqueness: float = 0.02
    #: left-right consistency: the back-match must land within this many pixels of the left keypoint
    lr_check_px: float = 1.0
    #: 'keypoints' mode: right keypoints within this many rows of the left keypoint are candidates
    row_tolerance_px: float = 1.5
    #: depth gates, metres
    min_depth_m: float = 0.3
    max_depth_m: float = 200.0
    #: descriptor front ends: Lowe ratio on the epipolar band
    descriptor_ratio: float = 0.8
    #: sub-pixel disparity (SUBPIXEL_MODES; core/stereo.py, docs/vo.md for the measured bias). 'lk' by
    #: default (issue 15): seed-3 drift parabola -> lk, highway FPC-Net 3.73 -> 2.35 %, classical 0.52 ->
    #: 0.38 %; drone clean rotation FPC-Net 0.0107 -> 0.0051, classical 0.0099 -> 0.0078 deg/m
    subpixel: str = "lk"
    #: 'lk': Gauss-Newton iterations, and the largest move from the initial disparity (else dropped)
    lk_iterations: int = 6
    lk_max_shift_px: float = 1.0

    def __post_init__(self):
        _check(self.mode in STEREO_MODES, "stereo.mode", f"must be one of {STEREO_MODES}, got '{self.mode}'")
        _check(self.min_disparity_px > 0, "stereo.min_disparity_px", f"must be > 0, got {self.min_disparity_px}")
        _check(self.max_disparity_px > self.min_disparity_px + 2, "stereo.max_disparity_px",
               f"must be > min_disparity_px + 2, got {self.max_disparity_px}")
        _check(1 <= self.patch_radius_px <= 15, "stereo.patch_radius_px", f"must be in [1, 15], got {self.patch_radius_px}")
        _check(-1.0 <= self.min_zncc < 1.0, "stereo.min_zncc", f"must be in [-1, 1), got {self.min_zncc}")
        _check(self.uniqueness >= 0, "stereo.uniqueness", f"must be >= 0, got {self.uniqueness}")
        _check(self.lr_check_px > 0, "stereo.lr_check_px", f"must be > 0, got {self.lr_check_px}")
        _check(self.row_tolerance_px >= 0, "stereo.row_tolerance_px", f"must be >= 0, got {self.row_tolerance_px}")
        _check(self.min_depth_m > 0, "stereo.min_depth_m", f"must be > 0, got {self.min_depth_m}")
        _check(self.max_depth_m > self.min_depth_m, "stereo.max_depth_m",
               f"must be > min_depth_m, got {self.max_depth_m}")
        _check(0 < self.descriptor_ratio <= 1, "stereo.descriptor_ratio", f"must be in (0, 1], got {self.descriptor_ratio}")
        _check(self.subpixel in SUBPIXEL_MODES, "stereo.subpixel",
               f"must be one of {SUBPIXEL_MODES}, got '{self.subpixel}'")
        _check(1 <= self.lk_iterations <= 50, "stereo.lk_iterations", f"must be in [1, 50], got {self.lk_iterations}")
        _check(self.lk_max_shift_px > 0, "stereo.lk_max_shift_px", f"must be > 0, got {self.lk_max_shift_px}")


@dataclass(frozen=True)
class TrackingConfig:
    """Frame-to-frame association by proximity with a motion prior, and the keyframe policy."""

    #: association radius around the constant-velocity prediction, pixels
    radius_px: float = 8.0
    #: radius around the zero-motion prediction (used when the first try fails), pixels
    fallback_radius_px: float = 30.0
    #: measured pixel of an associated landmark: 'keypoint' (the detection, the paper's way) or
    #: 'keyframe_lk' (the detection refined by LK of the landmark's keyframe patch, seeded there)
    refine_measurements: str = "keyframe_lk"
    lk_measure_window_px: int = 11
    #: 'keyframe_lk' only: a landmark whose LK refinement fails (or moves more than guided_radius_px)
    #: is 'drop'ped from the final pose refinement, or measured at its raw 'keypoint'. Mixing the raw
    #: detections with the LK-refined ones measured 0.0213 -> 0.0176 (clean) and 0.0390 -> 0.0162
    #: (noisy) deg/m rotation drift on the generated drone sequences when dropped (docs/vo.md)
    lk_failed: str = "drop"
    #: association + P3P rounds, each re-associating around the last pose (ICP-like), at most
    iterations: int = 4
    #: ... stopping when the landmarks' predicted pixels move less than this (median), pixels
    converged_px: float = 0.2
    #: after the last round, landmarks are re-projected and re-associated within this radius
    guided_radius_px: float = 2.5
    #: 'klt': refine each prediction with pyramidal Lucas-Kanade before the proximity association
    refine: str = "none"
    #: on frames without a motion prior (after (re-)initialisation) refine predictions with LK anyway
    bootstrap_klt: bool = True
    klt_window_px: int = 21
    klt_levels: int = 3
    #: LK results further than this from the prediction are not used, pixels
    klt_max_shift_px: float = 80.0
    #: descriptor front ends: matches are gated to this distance from the prediction, pixels
    descriptor_radius_px: float = 60.0
    #: descriptor front ends: Lowe ratio for temporal matches
    descriptor_ratio: float = 0.85
    #: a landmark not associated for more than this many consecutive frames is dropped
    max_missed_frames: int = 2
    #: a new keyframe (fresh stereo landmarks) when inliers fall below this fraction of the keyframe's
    keyframe_fraction: float = 0.6
    #: ... or below this absolute count
    keyframe_min_inliers: int = 80

    def __post_init__(self):
        _check(self.radius_px > 0, "tracking.radius_px", f"must be > 0, got {self.radius_px}")
        _check(self.fallback_radius_px >= self.radius_px, "tracking.fallback_radius_px",
               f"must be >= radius_px, got {self.fallback_radius_px}")
        _check(self.guided_radius_px > 0, "tracking.guided_radius_px", f"must be > 0, got {self.guided_radius_px}")
        _check(self.refine_measurements in MEASURE_MODES, "tracking.refine_measurements",
               f"must be one of {MEASURE_MODES}, got '{self.refine_measurements}'")
        _check(self.lk_failed in LK_FAILED_MODES, "tracking.lk_failed",
               f"must be one of {LK_FAILED_MODES}, got '{self.lk_failed}'")
        _check(5 <= self.lk_measure_window_px <= 41, "tracking.lk_measure_window_px",
               f"must be in [5, 41], got {self.lk_measure_window_px}")
        _check(1 <= self.iterations <= 20, "tracking.iterations", f"must be in [1, 20], got {self.iterations}")
        _check(self.converged_px > 0, "tracking.converged_px", f"must be > 0, got {self.converged_px}")
        _check(self.refine in REFINE_MODES, "tracking.refine", f"must be one of {REFINE_MODES}, got '{self.refine}'")
        _check(self.klt_window_px >= 5, "tracking.klt_window_px", f"must be >= 5, got {self.klt_window_px}")
        _check(0 <= self.klt_levels <= 6, "tracking.klt_levels", f"must be in [0, 6], got {self.klt_levels}")
        _check(self.klt_max_shift_px > 0, "tracking.klt_max_shift_px", f"must be > 0, got {self.klt_max_shift_px}")
        _check(self.descriptor_radius_px > 0, "tracking.descriptor_radius_px",
               f"must be > 0, got {self.descriptor_radius_px}")
        _check(0 < self.descriptor_ratio <= 1, "tracking.descriptor_ratio",
               f"must be in (0, 1], got {self.descriptor_ratio}")
        _check(0 <= self.max_missed_frames <= 100, "tracking.max_missed_frames",
               f"must be in [0, 100], got {self.max_missed_frames}")
        _check(0 < self.keyframe_fraction <= 1, "tracking.keyframe_fraction",
               f"must be in (0, 1], got {self.keyframe_fraction}")
        _check(self.keyframe_min_inliers >= 6, "tracking.keyframe_min_inliers",
               f"must be >= 6, got {self.keyframe_min_inliers}")


@dataclass(frozen=True)
class PoseConfig:
    """P3P inside RANSAC, Levenberg-Marquardt refinement, sanity gates."""

    ransac_iterations: int = 200
    ransac_reproj_px: float = 2.0
    ransac_confidence: float = 0.999
    #: inlier threshold of the final LM refinement on the guided re-association, pixels
    refine_inlier_px: float = 1.0
    #: fewer inliers than this -> the pose is rejected (LOST)
    min_inliers: int = 12
    #: pose jumps faster than these (from the frame stamps) are rejected as degenerate
    max_speed_mps: float = 40.0
    max_angular_deg_s: float = 360.0
    #: on LOST, the pose is 'constant_velocity' extrapolated or held ('hold')
    lost_motion: str = "constant_velocity"
    #: final refinement weighted by each landmark's stereo depth uncertainty (pose.refine_pose_depth_weighted):
    #: its disparity error disparity_sigma_px slides it along its ray; measurement_sigma_px is the pixel noise
    depth_weighting: bool = False
    disparity_sigma_px: float = 0.2
    measurement_sigma_px: float = 0.5

    def __post_init__(self):
        _check(self.ransac_iterations >= 1, "pose.ransac_iterations", f"must be >= 1, got {self.ransac_iterations}")
        _check(self.ransac_reproj_px > 0, "pose.ransac_reproj_px", f"must be > 0, got {self.ransac_reproj_px}")
        _check(0 < self.ransac_confidence < 1, "pose.ransac_confidence",
               f"must be in (0, 1), got {self.ransac_confidence}")
        _check(self.refine_inlier_px > 0, "pose.refine_inlier_px", f"must be > 0, got {self.refine_inlier_px}")
        _check(self.min_inliers >= 6, "pose.min_inliers", f"must be >= 6, got {self.min_inliers}")
        _check(self.max_speed_mps > 0, "pose.max_speed_mps", f"must be > 0, got {self.max_speed_mps}")
        _check(self.max_angular_deg_s > 0, "pose.max_angular_deg_s", f"must be > 0, got {self.max_angular_deg_s}")
        _check(self.disparity_sigma_px > 0, "pose.disparity_sigma_px", f"must be > 0, got {self.disparity_sigma_px}")
        _check(self.measurement_sigma_px > 0, "pose.measurement_sigma_px",
               f"must be > 0, got {self.measurement_sigma_px}")
        _check(self.lost_motion in LOST_MOTION, "pose.lost_motion",
               f"must be one of {LOST_MOTION}, got '{self.lost_motion}'")


@dataclass(frozen=True)
class OdometryConfig:
    """Everything StereoOdometry reads. One YAML file (config/fpc_vo.yaml) loads into it."""

    #: 'fpc_net' (default), 'classical' (Shi-Tomasi heatmap), 'sift', 'orb'
    frontend: str = "fpc_net"
    #: FPC-Net ONNX file; empty = the model shipped in fpc_ros/models/fpc_net.onnx
    model_path: str = ""
    #: onnxruntime execution provider: 'cpu' or 'cuda'
    providers: str = "cpu"
    #: threads for onnxruntime and OpenCV
    threads: int = 2
    #: fpc_net: the network runs on the image enlarged this much (finer localisation, cost ~ scale^2;
    #: core/heatmap.py, docs/vo.md). 1.0 = native resolution.
    input_scale: float = 1.0
    keypoints: KeypointConfig = KeypointConfig()
    stereo: StereoConfig = StereoConfig()
    tracking: TrackingConfig = TrackingConfig()
    pose: PoseConfig = PoseConfig()

    def __post_init__(self):
        _check(self.frontend in FRONTENDS, "frontend", f"must be one of {FRONTENDS}, got '{self.frontend}'")
        _check(self.providers in ("cpu", "cuda"), "providers", f"must be 'cpu' or 'cuda', got '{self.providers}'")
        _check(isinstance(self.model_path, str), "model_path", f"must be a string, got {self.model_path!r}")
        _check(1 <= self.threads <= 64, "threads", f"must be in [1, 64], got {self.threads}")
        lo, hi = INPUT_SCALE_RANGE
        _check(lo <= self.input_scale <= hi, "input_scale", f"must be in [{lo}, {hi}], got {self.input_scale}")
        for name, typ in (("keypoints", KeypointConfig), ("stereo", StereoConfig),
                          ("tracking", TrackingConfig), ("pose", PoseConfig)):
            _check(isinstance(getattr(self, name), typ), name, f"must be a {typ.__name__}")


# --- YAML edge ---------------------------------------------------------------------------------
ROS_NODE_NAME = "fpc_vo"
#: keys inside ros__parameters that belong to the ROS node, not the core (ignored here)
NODE_KEYS = ("node",)


def _from_dict(cls, data: dict, where: str, prefix: str = ""):
    """Build dataclass ``cls`` from a (nested) dict; unknown keys and wrong types -> InputError."""
    import dataclasses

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
    if not isinstance(doc, dict) or ROS_NODE_NAME not in doc:
        raise InputError(f"{p}: expected a top-level '{ROS_NODE_NAME}:' key (ROS params file form)")
    if set(doc) - {ROS_NODE_NAME}:
        raise InputError(f"{p}: unknown top-level key(s) {sorted(set(doc) - {ROS_NODE_NAME})}")
    node = doc[ROS_NODE_NAME] or {}
    if not isinstance(node, dict) or set(node) - {"ros__parameters"}:
        raise InputError(f"{p}: '{ROS_NODE_NAME}' must hold only 'ros__parameters'")
    return config_from_params(node.get("ros__parameters") or {}, str(p))


def config_to_params(cfg: OdometryConfig) -> dict:
    """OdometryConfig -> flat dict of dotted names ('keypoints.top_k') to values, for ROS parameters."""
    import dataclasses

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
