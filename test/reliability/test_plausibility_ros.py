"""The live side of the plausibility rules: fpc_vo refuses an implausible camera_info (k1 = 50) with an
ERROR and does not track on it, and a run-time parameter set to inf is refused like one in a file."""
import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from node_helpers import DRONE, Harness, as_sequence, camera_infos, ros_context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from fpc_ros.errors import CalibrationError, InputError  # noqa: E402
from fpc_ros.ros import convert as cv  # noqa: E402
from fpc_ros.ros import params as pm  # noqa: E402


@pytest.fixture(scope="module")
def seq(render_cached):
    return as_sequence(render_cached("drone", **DRONE))


def _k1_50(calib, stamp_ns):
    li, ri = camera_infos(calib, stamp_ns)
    d = list(li.d)
    d[0] = 50.0
    li.d = d
    return li, ri


def test_camera_info_with_k1_50_is_refused_naming_topic_and_field(seq):
    li, ri = _k1_50(seq.calib, 0)
    with pytest.raises(CalibrationError, match=r"^left/camera_info: left.D: undistorted focal length fx' = \d+ px is "
                                               r"[\d.]+x the raw fx \d+ px \(sane 0.25x..4x"):
        cv.stereo_from_camera_infos(li, ri)


def test_node_refuses_implausible_camera_info_and_does_not_track(seq):
    with ros_context(60) as ctx:
        h = Harness(ctx)
        try:
            h.run(seq, range(0, 4))
            n_odom = len(h.got["odom"])
            for n, k in enumerate(range(4, 8), 1):  # the same images, camera_info now says k1 = 50
                li, ri = _k1_50(seq.calib, int(seq.stamps_ns[k]))
                h.publish_infos(seq.calib, int(seq.stamps_ns[k]), left=li, right=ri)
                h.publish_pair(int(seq.stamps_ns[k]), *seq.frames[k])
                assert h.wait_counter("bad_calibration", n), h.node.counters
            h.spin_until(lambda: False, 0.3)
            assert len(h.got["odom"]) == n_odom  # nothing published from a calibration it refused
            assert h.node.status_text == "ERROR"
            assert "bad camera_info: " in h.node.reason and "left.D: undistorted focal length" in h.node.reason
            # the good camera_info again: re-initialised on it, and tracking resumes
            h.run(seq, range(8, 12))
            assert h.node.counters["calibration_changes"] == 1 and h.node.counters["step_errors"] == 0
        finally:
            h.close()


@pytest.mark.parametrize("name", ["pose.ransac_reproj_px", "stereo.max_depth_m", "tracking.radius_px"])
@pytest.mark.parametrize("bad", [math.inf, math.nan])
def test_run_time_parameter_inf_is_refused_like_a_file_value(name, bad):
    values = {s.name: s.default for s in pm.core_param_specs() + pm.node_param_specs()}
    with pytest.raises(InputError, match=rf"^parameter update: {name}: must be a finite number > 0, got {bad}$"):
        pm.updated(values, [Parameter(name, value=bad)])
    pm.updated(values, [Parameter(name, value=float(np.float64(values[name]) * 1.5))])  # finite is accepted
