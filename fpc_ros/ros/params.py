"""ROS parameters of fpc_vo: the node's own (``node.*``) and every knob of the core's
OdometryConfig (flat dotted names from ``config_to_params``), each declared with a description and
a range; structural ones read-only.

Descriptions come from the ``#:`` comment above each dataclass field (the core documents every
knob that way); ranges from field metadata ``range=(lo, hi)`` when the core gives one, else from
``CORE_RANGES`` below. Values are checked twice: by the descriptor's range (rclpy) and by building
the frozen dataclass (the core's ``__post_init__``), whose InputError text becomes the refusal reason.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import re
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

from fpc_ros.core import config as cfgmod
from fpc_ros.errors import InputError

#: node.* parameters: name -> (default, description, range or None, read_only)
NODE_PARAMS: dict[str, tuple[Any, str, tuple | None, bool]] = {
    "node.input_namespace": (
        "stereo", "namespace (relative to the node's) of the input topics: "
        "<ns>/left/image_raw, <ns>/right/image_raw, <ns>/left/camera_info, <ns>/right/camera_info; "
        "'' for the node's namespace", None, True),
    "node.rectified_input": (
        False, "inputs are already rectified: subscribe to image_rect instead of image_raw and use only "
        "the P matrices of camera_info", None, True),
    "node.image_transport": (
        "raw", "'raw': sensor_msgs/Image on <ns>/{left,right}/image_raw; 'compressed': sensor_msgs/CompressedImage "
        "(jpeg, png) on <ns>/{left,right}/image_raw/compressed, decoded with OpenCV", None, True),
    "node.image_qos": (
        "sensor_data", "QoS of the image and camera_info subscriptions: 'sensor_data' (best effort, "
        "receives from any publisher) or 'reliable'", None, True),
    "node.qos_depth": (5, "history depth of the input subscriptions (messages)", (1, 100), True),
    "node.pair_tolerance_ms": (
        0.0, "largest left/right stamp difference that still pairs, ms (0: exact stamps)", (0.0, 1000.0), False),
    "node.queue": (
        "newest", "hand-off from the callbacks to the processing thread: 'newest' processes the newest pair and "
        "drops pairs that waited (live cameras: no backlog); 'all' processes every pair in stamp order "
        "(bag replay: nothing skipped, output lags when input is faster)", None, True),
    "node.queue_size": (200, "node.queue 'all': pairs that may wait; beyond it the oldest is dropped (counted)",
                        (1, 100000), True),
    "node.pair_buffer": (10, "unpaired messages kept per side while waiting for a partner", (1, 1000), True),
    "node.max_stamp_gap_s": (
        1.0, "a stamp this much newer than the previous one on its side resets pairing and odometry like a "
        "stamp going backwards (a restarted or looped stream), s; 0: only backwards jumps reset", (0.0, 3600.0), True),
    "node.odom_frame_id": ("odom", "frame of odom, pose and path headers", None, True),
    "node.base_frame_id": ("base_link", "child frame of odom (the body whose pose is published)", None, True),
    "node.camera_frame_id": (
        "", "frame of landmarks and overlays; '' uses the left image's header frame_id", None, True),
    "node.base_T_camera": (
        [0.0, 0.0, 0.0, -0.5, 0.5, -0.5, 0.5],
        "pose of the left camera optical frame in the base frame: x, y, z (m), qx, qy, qz, qw; "
        "default: same origin, REP-103 optical-to-body rotation", None, True),
    "node.publish_tf": (
        True, "broadcast odom -> base frame on /tf at the odometry rate and the camera mount on /tf_static "
        "(base -> left optical frame, left -> right optical frame); a base -> left camera chain already on "
        "/tf_static (a URDF) replaces node.base_T_camera. Needs tf2_msgs", None, True),
    "node.path_max_length": (1000, "poses kept in the path message (oldest dropped); 0 publishes no path",
                             (0, 1000000), False),
    "node.path_period_s": (0.5, "publish the path at most this often, s (0: every frame); only while subscribed "
                           "(a long path costs milliseconds to serialise)", (0.0, 60.0), False),
    "node.lost_covariance": (9999.0, "diagonal of the pose and twist covariance while tracking is lost",
                             (1.0, 1e12), False),
    "node.mono16_shift": (8, "mono16 input: gray = value >> shift (8 for full 16-bit range, 4 for 12-bit data)",
                          (0, 8), False),
    "node.diagnostics_period_s": (1.0, "period of /diagnostics messages, s", (0.1, 60.0), True),
}

#: ranges of core knobs that do not carry them as field metadata: dotted name -> (lo, hi).
#: The core's __post_init__ checks stay the authority (e.g. max_disparity_px > min + 2);
#: these closed intervals are what ROS tools show and what rclpy enforces first.
CORE_RANGES: dict[str, tuple] = {
    "threads": (1, 64),
    "keypoints.quantile": (0.0, 0.999),
    "keypoints.min_score": (0.0, 1.0),
    "keypoints.nms_radius_px": (0, 32),
    "keypoints.top_k": (1, 100000),
    "keypoints.border_px": (0, 512),
    "stereo.min_disparity_px": (0.1, 1000.0),
    "stereo.max_disparity_px": (3.0, 4000.0),
    "stereo.patch_radius_px": (1, 15),
    "stereo.min_zncc": (-1.0, 0.999),
    "stereo.uniqueness": (0.0, 2.0),
    "stereo.lr_check_px": (0.01, 100.0),
    "stereo.row_tolerance_px": (0.0, 20.0),
    "stereo.min_depth_m": (0.001, 1000.0),
    "stereo.max_depth_m": (0.01, 100000.0),
    "stereo.descriptor_ratio": (0.01, 1.0),
    "tracking.radius_px": (0.1, 500.0),
    "tracking.fallback_radius_px": (0.1, 1000.0),
    "tracking.guided_radius_px": (0.1, 100.0),
    "tracking.iterations": (1, 20),
    "tracking.converged_px": (0.001, 100.0),
    "tracking.klt_max_shift_px": (0.1, 2000.0),
    "tracking.klt_window_px": (5, 101),
    "tracking.klt_levels": (0, 6),
    "tracking.descriptor_radius_px": (0.1, 4000.0),
    "tracking.descriptor_ratio": (0.01, 1.0),
    "tracking.max_missed_frames": (0, 100),
    "tracking.keyframe_fraction": (0.01, 1.0),
    "tracking.keyframe_min_inliers": (6, 100000),
    "pose.ransac_iterations": (1, 100000),
    "pose.refine_inlier_px": (0.05, 100.0),
    "pose.ransac_reproj_px": (0.01, 100.0),
    "pose.ransac_confidence": (0.5, 0.999999),
    "pose.min_inliers": (6, 100000),
    "pose.max_speed_mps": (0.01, 10000.0),
    "pose.max_angular_deg_s": (0.1, 100000.0),
}

#: string knobs with a fixed set of values: shown in the descriptor's additional_constraints
CORE_CHOICES: dict[str, tuple[str, ...]] = {
    "frontend": cfgmod.FRONTENDS,
    "providers": ("cpu", "cuda"),
    "stereo.mode": cfgmod.STEREO_MODES,
    "tracking.refine": cfgmod.REFINE_MODES,
    "pose.lost_motion": cfgmod.LOST_MOTION,
}

#: descriptions of core knobs whose ``#:`` comment is missing or shared with another field
CORE_DESCRIPTIONS: dict[str, str] = {
    "pose.ransac_iterations": "P3P-RANSAC iterations (upper bound; fewer when the confidence is reached)",
    "pose.ransac_reproj_px": "P3P-RANSAC inlier threshold on the reprojection error, pixels",
    "pose.ransac_confidence": "P3P-RANSAC confidence that stops the iterations early",
    "tracking.klt_window_px": "'klt' refinement: Lucas-Kanade window size, pixels",
    "tracking.lk_measure_window_px": "refine_measurements 'keyframe_lk': window of the LK refinement of each "
                                     "landmark's keyframe patch, pixels",
    "tracking.klt_levels": "'klt' refinement: pyramid levels above the full image",
    "tracking.converged_px": "association + P3P rounds stop when the landmarks' predicted pixels move less "
                             "than this (median), pixels",
    "tracking.keyframe_min_inliers": "a new keyframe (fresh stereo landmarks) when inliers fall below this count",
}

#: core knobs that shape the pipeline's structure (model, threads): fixed at start-up (read-only)
CORE_READ_ONLY: tuple[str, ...] = ("frontend", "model_path", "providers", "threads")


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default value, description, range (lo, hi) or None, read-only flag."""

    name: str
    default: Any
    description: str
    range: tuple | None
    read_only: bool
    choices: tuple[str, ...] = ()


# --- values -----------------------------------------------------------------------------
def to_param_value(v: Any) -> Any:
    """A dataclass value -> a value ROS parameters can hold (tuples -> lists, None -> '')."""
    if v is None:
        return ""
    if isinstance(v, tuple):
        return [to_param_value(x) for x in v]
    return v


def from_param_value(v: Any, like: Any) -> Any:
    """A parameter value -> the type of the dataclass default ``like``."""
    if like is None:
        return None if v in ("", None) else v
    if isinstance(like, tuple):
        return tuple(v)
    if isinstance(like, bool):
        return bool(v)
    if isinstance(like, float) and isinstance(v, int) and not isinstance(v, bool):
        return float(v)
    return v


# --- dataclass introspection ------------------------------------------------------------
def field_docs(cls) -> dict[str, str]:
    """Field name -> the ``#:`` comment above it in ``cls``'s source; a comment also covers the
    fields right below it up to a blank line (``#: depth gates`` over min_depth_m and max_depth_m)."""
    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):
        return {}
    docs, buf, fresh = {}, [], False
    for ln in lines:
        s = ln.strip()
        if s.startswith("#:"):
            if not fresh:
                buf, fresh = [], True
            buf.append(s[2:].strip())
            continue
        fresh = False
        m = re.match(r"^([A-Za-z_]\w*)\s*:", s)
        if m and buf:
            docs[m.group(1)] = " ".join(buf)
        elif not m:
            buf = []
    return docs


def _walk(cfg, prefix: str = ""):
    """(dotted name, dataclasses.Field, owning class) for every leaf field of a nested dataclass."""
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            yield from _walk(v, prefix + f.name + ".")
        else:
            yield prefix + f.name, f, type(cfg)


def _with(cfg, name: str, value):
    """A copy of the nested frozen dataclass ``cfg`` with dotted ``name`` set (validation runs)."""
    head, _, rest = name.partition(".")
    return dataclasses.replace(cfg, **{head: _with(getattr(cfg, head), rest, value) if rest else value})


def _accepts(cfg, name: str, value) -> bool:
    try:
        _with(cfg, name, value)
        return True
    except (InputError, TypeError, ValueError):
        return False


def probe_range(cfg, name: str, default):
    """(lo, hi) of the values the core's validation accepts for one numeric knob, the others at their
    defaults: for knobs that carry no range of their own. Ints within +-1e6, floats within +-1e9."""
    is_int = isinstance(default, int)
    cap = 1e6 if is_int else 1e9
    ends = []
    for sign in (-1, 1):
        good, step, bad = default, 1 if is_int else max(abs(float(default)), 1e-3), None
        while abs(good + sign * step) <= cap:
            v = good + sign * step
            if _accepts(cfg, name, v):
                good, step = v, step * 2
            else:
                bad = v
                break
        if bad is None:
            good = sign * cap
            good = int(good) if is_int else float(good)
        else:
            for _ in range(60):  # bisect between the last accepted and the first refused value
                if (is_int and abs(bad - good) <= 1) or (not is_int and abs(bad - good) <= 1e-9 * max(1.0, abs(good))):
                    break
                mid = (good + bad) // 2 if is_int else 0.5 * (good + bad)
                good, bad = (mid, bad) if _accepts(cfg, name, mid) else (good, mid)
        if not is_int and good != 0:  # 6 significant digits: outwards when accepted (0.99999... -> 1), else inwards
            scale = 10.0 ** (math.floor(math.log10(abs(good))) - 5)
            out, inw = (math.floor, math.ceil) if sign < 0 else (math.ceil, math.floor)
            for nice in (round(out(good / scale) * scale, 12), round(inw(good / scale) * scale, 12)):
                if _accepts(cfg, name, nice):
                    good = nice
                    break
        ends.append(good)
    return tuple(ends)


def probe_choices(cfg, name: str, default: str) -> tuple[str, ...]:
    """The value set of a string knob: a tuple constant of fpc_ros.core.config holding the default
    whose members the core all accepts, when it refuses anything else; () when there is none."""
    if not isinstance(default, str) or _accepts(cfg, name, "\x00not a choice"):
        return ()
    for t in vars(cfgmod).values():
        if isinstance(t, tuple) and default in t and all(isinstance(x, str) for x in t) \
                and all(_accepts(cfg, name, x) for x in t):
            return t
    return ()


def core_param_specs(cfg, flat: dict[str, Any]) -> list[ParamSpec]:
    """ParamSpecs of the core knobs: ``flat`` is config_to_params(cfg)."""
    fields = {name: (f, owner) for name, f, owner in _walk(cfg)}
    docs_cache: dict[type, dict[str, str]] = {}
    out = []
    for name, value in flat.items():
        f, owner = fields.get(name, (None, None))
        desc, rng = "", None
        if f is not None:
            if owner not in docs_cache:
                docs_cache[owner] = field_docs(owner)
            desc = (f.metadata.get("description") or CORE_DESCRIPTIONS.get(name)
                    or docs_cache[owner].get(f.name, ""))
            rng = f.metadata.get("range")
        rng = rng if rng is not None else CORE_RANGES.get(name)
        if rng is None and isinstance(value, (int, float)) and not isinstance(value, bool):
            rng = probe_range(cfg, name, value)
        choices = CORE_CHOICES.get(name) or probe_choices(cfg, name, value)
        out.append(ParamSpec(name, to_param_value(value), desc or name, tuple(rng) if rng else None,
                             name in CORE_READ_ONLY, tuple(choices)))
    return out


def node_param_specs() -> list[ParamSpec]:
    return [ParamSpec(n, d, desc, r, ro) for n, (d, desc, r, ro) in NODE_PARAMS.items()]


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """ParameterDescriptor with description, read_only and a Floating/Integer range for numbers."""
    d = ParameterDescriptor(name=spec.name, description=spec.description, read_only=spec.read_only)
    if spec.choices:
        d.additional_constraints = "one of: " + ", ".join(spec.choices)
    if spec.range is not None and not isinstance(spec.default, bool):
        lo, hi = spec.range
        if isinstance(spec.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        elif isinstance(spec.default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
    return d


def check_base_T_camera(values) -> None:
    """node.base_T_camera must be 7 finite numbers with a non-zero quaternion."""
    v = list(values)
    if len(v) != 7 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
        raise InputError(f"parameter 'node.base_T_camera': expected 7 finite numbers x y z qx qy qz qw, got {v}")
    if math.sqrt(sum(x * x for x in v[3:])) < 1e-9:
        raise InputError(f"parameter 'node.base_T_camera': quaternion {v[3:]} has zero norm")


def check_node_value(name: str, value: Any) -> None:
    """Checks beyond the descriptor range; InputError with the reason."""
    if name == "node.image_qos" and value not in ("sensor_data", "reliable"):
        raise InputError(f"parameter 'node.image_qos': '{value}' is not 'sensor_data' or 'reliable'")
    if name == "node.image_transport" and value not in ("raw", "compressed"):
        raise InputError(f"parameter 'node.image_transport': '{value}' is not 'raw' or 'compressed'")
    if name == "node.queue" and value not in ("newest", "all"):
        raise InputError(f"parameter 'node.queue': '{value}' is not 'newest' or 'all'")
    if name == "node.base_T_camera":
        check_base_T_camera(value)
    for key in ("node.odom_frame_id", "node.base_frame_id"):
        if name == key and not str(value).strip():
            raise InputError(f"parameter '{key}': must not be empty")
