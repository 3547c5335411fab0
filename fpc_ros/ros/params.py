"""ROS parameters of fpc_vo: the node's own (``node.*``, declared here) and every setting of the
core's OdometryConfig (flat dotted names), each with a description, a range and, for strings, the
allowed values; structural ones read-only.

Core settings are declared once, in fpc_ros/core/config.py (``setting(default, doc, ge=, gt=, le=,
lt=, choices=)``): the descriptors are generated from that declaration, nothing is restated here.
A ROS range is closed: an open bound (``> 0``) is published as its end point and a missing one as
+-inf (floats) or the int64 limit (integers); the core's validation stays the authority and its
InputError text becomes the refusal reason (also for checks that relate two settings).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException, ParameterException

from fpc_ros.core import config as cfgmod
from fpc_ros.errors import InputError

INT64_MIN, INT64_MAX = -(2 ** 63), 2 ** 63 - 1


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default value, description, closed range (lo, hi) or None, read-only
    flag, allowed values, and the bounds as the refusal text says them ('>= 1', 'in [0, 32]')."""

    name: str
    default: Any
    description: str
    range: tuple | None
    read_only: bool
    choices: tuple[str, ...] = ()
    bounds: str = ""


def _node(name, default, description, range=None, read_only=True, choices=()):
    bounds = f"in [{range[0]}, {range[1]}]" if range else ""
    return name, ParamSpec(name, default, description, range, read_only, tuple(choices), bounds)


#: node.* parameters, declared once here: name -> ParamSpec
NODE_PARAMS: dict[str, ParamSpec] = dict([
    _node("node.input_namespace", "stereo",
          "namespace (relative to the node's) of the input topics: <ns>/left/image_raw, <ns>/right/image_raw, "
          "<ns>/left/camera_info, <ns>/right/camera_info; '' for the node's namespace"),
    _node("node.rectified_input", False,
          "inputs are already rectified: subscribe to image_rect instead of image_raw and use only the P "
          "matrices of camera_info"),
    _node("node.image_transport", "raw",
          "'raw': sensor_msgs/Image on <ns>/{left,right}/image_raw; 'compressed': sensor_msgs/CompressedImage "
          "(jpeg, png) on <ns>/{left,right}/image_raw/compressed, decoded with OpenCV",
          choices=("raw", "compressed")),
    _node("node.image_qos", "auto",
          "QoS of the image subscriptions: 'auto' (best effort until the publishers are seen, then reliable while "
          "every publisher of the topic is reliable: a best-effort reader loses large images a reliable driver "
          "would repeat), 'sensor_data' (best effort, receives from any publisher) or 'reliable'; camera_info "
          "follows 'sensor_data' or 'reliable' (best effort with 'auto')", choices=("auto", "sensor_data", "reliable")),
    _node("node.qos_depth", 5, "history depth of the input subscriptions (messages)", (1, 100)),
    _node("node.pair_tolerance_ms", 0.0,
          "largest left/right stamp difference that still pairs, ms (0: exact stamps)", (0.0, 1000.0), False),
    _node("node.queue", "newest",
          "hand-off from the callbacks to the processing thread: 'newest' processes the newest pair and drops "
          "pairs that waited (live cameras: no backlog); 'all' processes every pair in stamp order (bag replay: "
          "nothing skipped, output lags when input is faster)", choices=("newest", "all")),
    _node("node.queue_size", 200, "node.queue 'all': pairs that may wait; beyond it the oldest is dropped "
          "(counted)", (1, 100000)),
    _node("node.pair_buffer", 10, "unpaired messages kept per side while waiting for a partner", (1, 1000)),
    _node("node.max_stamp_gap_s", 1.0,
          "a stamp this much newer than the previous one on its side resets pairing and odometry like a stamp "
          "going backwards (a restarted or looped stream), s; 0: only backwards jumps reset", (0.0, 3600.0)),
    _node("node.frame_prefix", "auto",
          "put in front of every frame id the node publishes (odom, base, both optical frames) so that robots "
          "sharing one /tf keep separate trees: 'auto' takes the node's namespace ('/robot1' -> 'robot1/', the root "
          "namespace -> no prefix); any other value is used as given ('' for none; a trailing '/' is added)"),
    _node("node.odom_frame_id", "odom", "frame of odom, pose and path headers (node.frame_prefix goes in front)"),
    _node("node.base_frame_id", "base_link", "child frame of odom (the body whose pose is published; "
          "node.frame_prefix goes in front)"),
    _node("node.camera_frame_id", "", "left optical frame: frame of landmarks and overlays, child of the camera "
          "mount; '' uses the left image's header frame_id (node.frame_prefix goes in front)"),
    _node("node.right_camera_frame_id", "", "right optical frame (child of the left one on /tf_static); '' uses "
          "the right image's header frame_id (node.frame_prefix goes in front)"),
    _node("node.base_T_camera", [0.0, 0.0, 0.0, -0.5, 0.5, -0.5, 0.5],
          "pose of the left camera optical frame in the base frame: x, y, z (m), qx, qy, qz, qw; default: same "
          "origin, REP-103 optical-to-body rotation"),
    _node("node.publish_tf", True,
          "broadcast odom -> base frame on /tf at the odometry rate and the camera mount on /tf_static (base -> "
          "left optical frame, left -> right optical frame); a base -> left camera chain already on /tf_static "
          "(a URDF) replaces node.base_T_camera. Needs tf2_msgs"),
    _node("node.path_max_length", 1000, "poses kept in the path message (oldest dropped); 0 publishes no path",
          (0, 1000000), False),
    _node("node.path_period_s", 0.5, "publish the path at most this often, s (0: every frame); only while "
          "subscribed (a long path costs milliseconds to serialise)", (0.0, 60.0), False),
    _node("node.lost_covariance", 9999.0, "diagonal of the pose and twist covariance while tracking is lost",
          (1.0, 1e12), False),
    _node("node.mono16_shift", 8, "mono16 input: gray = value >> shift (8 for full 16-bit range, 4 for 12-bit "
          "data)", (0, 8), False),
    _node("node.diagnostics_period_s", 1.0, "period of /diagnostics messages, s", (0.1, 60.0)),
])

#: core settings that shape the pipeline's structure (model, threads): fixed at start-up (read-only)
CORE_READ_ONLY: tuple[str, ...] = ("frontend", "model_path", "providers", "threads")


def ros_range(default, setting: cfgmod.Setting) -> tuple | None:
    """The closed ROS range of a numeric setting: its bounds, open ones at their end point, missing
    ones at +-inf (floats) or the int64 limits (integers); None for strings and booleans."""
    if isinstance(default, bool) or not isinstance(default, (int, float)):
        return None
    if isinstance(default, float):
        return (-math.inf if setting.lo is None else float(setting.lo),
                math.inf if setting.hi is None else float(setting.hi))
    return (INT64_MIN if setting.lo is None else int(setting.lo), INT64_MAX if setting.hi is None else int(setting.hi))


def core_param_specs() -> list[ParamSpec]:
    """ParamSpecs of every core setting, generated from its declaration in fpc_ros/core/config.py."""
    return [ParamSpec(name, default, st.doc, ros_range(default, st), name in CORE_READ_ONLY, st.choices,
                      st.bounds_text())
            for name, default, st in cfgmod.settings(cfgmod.OdometryConfig)]


def node_param_specs() -> list[ParamSpec]:
    return list(NODE_PARAMS.values())


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """ParameterDescriptor with description, read_only, the choices and a Floating/Integer range for numbers."""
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


#: dotted names of the core settings, in declaration order
CORE_NAMES: tuple[str, ...] = tuple(name for name, _, _ in cfgmod.settings(cfgmod.OdometryConfig))


def declare_all(node) -> dict[str, Any]:
    """Declare node.* and every core setting on the rclpy ``node``; their values (overrides and params
    files applied). A wrong type, an out-of-range or a refused value raises InputError with the reason."""
    values = {}
    for spec in node_param_specs() + core_param_specs():
        try:
            p = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        except InvalidParameterTypeException as e:
            raise InputError(f"parameter '{spec.name}': wrong type ({e}); expected "
                             f"{type(spec.default).__name__} like the default {spec.default!r}") from None
        except (InvalidParameterValueException, ParameterException) as e:
            bounds = f" (must be {spec.bounds})" if spec.bounds else ""
            raise InputError(f"parameter '{spec.name}': value refused{bounds}: {e}") from None
        values[spec.name] = p.value
        if spec.name.startswith("node."):
            check_node_value(spec.name, p.value)
    return values


#: parameters rclpy itself reads (declared by rclpy or read from the overrides by it)
RCLPY_PARAMS = ("use_sim_time", "start_type_description_service")


def unknown_overrides(overrides, known) -> list[str]:
    """One warning line per name among ``overrides`` (the names a params file or ``-p`` gave this
    node) that is not in ``known`` (the declared names), with the closest known name."""
    import difflib
    known = sorted(set(known) | set(RCLPY_PARAMS))
    lines = []
    for name in sorted(overrides):
        if name in known or name.startswith("qos_overrides."):
            continue
        close = difflib.get_close_matches(name, known, n=1, cutoff=0.0)
        hint = f"; closest known: '{close[0]}'" if close else ""
        lines.append(f"unknown parameter '{name}' ignored{hint} (ros2 param list shows the known ones)")
    return lines


def core_config(values: dict[str, Any], where: str) -> cfgmod.OdometryConfig:
    """The OdometryConfig the core settings among ``values`` make (the core's validation runs)."""
    return cfgmod.params_to_config({n: values[n] for n in CORE_NAMES}, where)


def updated(values: dict[str, Any], params) -> tuple[dict[str, Any], cfgmod.OdometryConfig]:
    """``values`` after the rclpy Parameters ``params``, and the core config they make; InputError
    (its text is the refusal reason) for an unknown name or a refused value."""
    new = dict(values)
    for prm in params:
        if prm.name == "use_sim_time":
            continue
        if prm.name not in new:
            raise InputError(f"unknown parameter '{prm.name}'")
        if prm.name.startswith("node."):
            check_node_value(prm.name, prm.value)
        new[prm.name] = prm.value
    return new, core_config(new, "parameter update")


def check_base_T_camera(values) -> None:
    """node.base_T_camera must be 7 finite numbers with a non-zero quaternion."""
    v = list(values)
    if len(v) != 7 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v):
        raise InputError(f"parameter 'node.base_T_camera': expected 7 finite numbers x y z qx qy qz qw, got {v}")
    if math.sqrt(sum(x * x for x in v[3:])) < 1e-9:
        raise InputError(f"parameter 'node.base_T_camera': quaternion {v[3:]} has zero norm")


def check_node_value(name: str, value: Any) -> None:
    """Checks beyond the descriptor range (choices, base_T_camera, non-empty frames); InputError with the reason."""
    spec = NODE_PARAMS.get(name)
    if spec is not None and spec.choices and value not in spec.choices:
        raise InputError(f"parameter '{name}': '{value}' is not " + " or ".join(f"'{c}'" for c in spec.choices))
    if name == "node.base_T_camera":
        check_base_T_camera(value)
    if name in ("node.odom_frame_id", "node.base_frame_id") and not str(value).strip():
        raise InputError(f"parameter '{name}': must not be empty")
    if name == "node.input_namespace":
        check_input_namespace(value)


def check_input_namespace(value: str) -> None:
    """node.input_namespace must make valid topic names: alphanumerics and '_' between single '/'."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.validate_topic_name import validate_topic_name
    ns = str(value).strip("/")
    try:
        if "//" in ns:
            raise InvalidTopicNameException(ns, "it must not contain '//'", 0)
        validate_topic_name(f"{ns}/left/image_raw" if ns else "left/image_raw")
    except InvalidTopicNameException as e:
        why = str(e).splitlines()[0].split(": ", 1)[-1].rstrip(":")
        raise InputError(f"parameter 'node.input_namespace': '{value}' makes no valid topic name ({why}; "
                         f"e.g. 'stereo' or 'cam/front')") from None
