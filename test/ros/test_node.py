"""fpc_vo in-process: own rclpy Context per test (domains 40-49), bounded spin loops, a generated
EuRoC-like raw stereo sequence (320x240, 30 frames) in, every output checked."""
import math
import threading

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.geometry import rotation_angle, se3_inverse
from fpc_ros.core.odometry import StereoOdometry
from fpc_ros.core.stamps import stamp_to_ns
from fpc_ros.errors import InputError, ModelError
from fpc_ros.ros import convert as cv
from fpc_ros.ros import params as pm
from fpc_ros.ros.node import FpcVoNode

from node_helpers import DRONE, Harness, as_sequence, diag_values, ros_context

T_BC = cv.pose_to_T([0, 0, 0], pm.NODE_PARAMS["node.base_T_camera"].default[3:])


def odom_T(m) -> np.ndarray:
    p, q = m.pose.pose.position, m.pose.pose.orientation
    return cv.pose_to_T([p.x, p.y, p.z], [q.x, q.y, q.z, q.w])


def camera_poses(odoms) -> np.ndarray:
    """odom messages -> T_world_cam of the left camera (N, 4, 4), undoing base_T_camera."""
    return np.array([se3_inverse(T_BC) @ odom_T(m) @ T_BC for m in odoms])


@pytest.fixture(scope="module")
def seq(render_cached):
    return as_sequence(render_cached("drone", **DRONE))


@pytest.fixture(scope="module")
def run(seq):
    """The whole sequence through the node, frame by frame; everything recorded."""
    with ros_context(41) as ctx:
        h = Harness(ctx, {"node.path_max_length": 10, "node.path_period_s": 0.0})
        try:
            h.run(seq)
            h.spin_until(lambda: any(diag_values(a.status[0]).get("processed") == str(len(seq.frames))
                                     for a in h.got["/diagnostics"]), 5)
            yield h
        finally:
            h.close()


def test_poses_carry_input_stamps_and_follow_ground_truth(run, seq):
    odoms = run.got["odom"]
    assert [stamp_to_ns(m.header.stamp) for m in odoms] == [int(s) for s in seq.stamps_ns]
    assert {(m.header.frame_id, m.child_frame_id) for m in odoms} == {("odom", "base_link")}
    poses = [stamp_to_ns(m.header.stamp) for m in run.got["pose"]]
    assert poses == [int(s) for s in seq.stamps_ns]
    est = camera_poses(odoms)
    gt = se3_inverse(seq.T_world_cam[0]) @ seq.T_world_cam
    length = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1).sum()
    err_t = np.linalg.norm(est[:, :3, 3] - gt[:, :3, 3], axis=1)
    err_r = [np.degrees(rotation_angle(g[:3, :3].T @ e[:3, :3])) for g, e in zip(gt, est)]
    # the core's own bound on generated sequences: ~1% of the distance travelled
    assert err_t.max() < 0.03 * length and max(err_r) < 1.0, (err_t.max(), length, max(err_r))
    # body frame: the camera looks along body +x, so REP-103 axes hold (no optical axes leak through)
    T0 = odom_T(odoms[0])
    assert np.allclose(T0, np.eye(4), atol=1e-9)


def test_node_is_a_thin_shell_over_the_core(run, seq):
    vo = StereoOdometry(seq.calib, OdometryConfig(frontend="classical"))
    core = np.array([vo.step(int(s), lf, rf).T_world_cam for s, (lf, rf) in zip(seq.stamps_ns, seq.frames)])
    assert np.abs(camera_poses(run.got["odom"]) - core).max() < 1e-6


def test_covariance_and_twist(run, seq):
    m = run.got["odom"][-1]
    cov = np.array(m.pose.covariance).reshape(6, 6)
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0) and cov.max() < 1.0
    # the drone moves ~1 m/s at 20 Hz: the twist says so, in the body frame
    speed = np.linalg.norm([m.twist.twist.linear.x, m.twist.twist.linear.y, m.twist.twist.linear.z])
    gt = seq.T_world_cam
    true_speed = np.linalg.norm(gt[-1][:3, 3] - gt[-2][:3, 3]) / ((seq.stamps_ns[-1] - seq.stamps_ns[-2]) * 1e-9)
    assert speed == pytest.approx(true_speed, rel=0.3)
    # accumulated along the run (core/covariance.py): the position uncertainty grows with the distance
    var = [np.trace(np.array(o.pose.covariance).reshape(6, 6)[:3, :3]) for o in run.got["odom"][1:]]
    print("position variance along the run:", [f"{v:.2e}" for v in var[::5]])
    assert var[-1] > 2 * var[0] and np.all(np.isfinite(np.array(m.twist.covariance)))
    # the first frame has no estimator covariance: reported as very large
    assert np.array(run.got["odom"][0].pose.covariance).reshape(6, 6)[0, 0] == pytest.approx(9999.0)


def test_published_covariance_carries_the_offset_term(run, seq):
    """The node's pose covariance is the core's DriftCovariance fed with each frame's right-camera offset
    inputs (core.covariance.frame_inputs): the same position variance as that offline, unlike the chain alone."""
    from fpc_ros.core.covariance import CovarianceConfig, DriftCovariance, frame_inputs
    from fpc_ros.core.odometry import TrackingStatus

    vo = StereoOdometry(seq.calib, OdometryConfig(frontend="classical"))
    with_term = DriftCovariance(CovarianceConfig.for_bundle(vo.cfg.bundle.enabled))
    chain_only = DriftCovariance(CovarianceConfig.for_bundle(vo.cfg.bundle.enabled))
    c = seq.calib
    for s, (lf, rf) in zip(seq.stamps_ns, seq.frames):
        r = vo.step(int(s), lf, rf)
        ok = r.status != TrackingStatus.LOST
        S, _ = with_term.update(r.T_world_cam, r.covariance, bool(r.is_keyframe), ok,
                                **frame_inputs(r, c.K_rect, c.baseline_m, c.left.R))
        S0, _ = chain_only.update(r.T_world_cam, r.covariance, bool(r.is_keyframe), ok)
    published = np.trace(np.array(run.got["odom"][-1].pose.covariance).reshape(6, 6)[:3, :3])
    # the mount turns axes only, so the position block's trace is the same in the body frame
    assert published == pytest.approx(np.trace(S[:3, :3]), rel=1e-6)
    assert abs(np.trace(S0[:3, :3]) - published) > 0.05 * published


def test_images_path_and_landmarks(run, seq):
    w, h = seq.calib.image_size
    for topic in ("keypoints/image", "matches/image", "heatmap/image"):
        imgs = run.got[topic]
        assert len(imgs) >= len(seq.frames) - 2, topic  # late discovery may miss the first
        stamps = {int(s) for s in seq.stamps_ns}
        for im in imgs:
            assert (im.encoding, im.width, im.height, im.step) == ("bgr8", w, h, 3 * w)
            assert stamp_to_ns(im.header.stamp) in stamps
            assert im.header.frame_id == "camera_left_optical"
    kp = np.frombuffer(run.got["keypoints/image"][-1].data, np.uint8).reshape(h, w, 3)
    assert ((kp == cv.STATE_COLOURS[2]).all(axis=2)).sum() > 100  # inlier circles are drawn
    paths = run.got["path"]
    assert len(paths[-1].poses) == 10 and paths[-1].header.frame_id == "odom"
    assert stamp_to_ns(paths[-1].poses[-1].header.stamp) == int(seq.stamps_ns[-1])
    cloud = run.got["landmarks"][-1]
    pts = cv.cloud_to_xyz(cloud)
    assert cloud.header.frame_id == "camera_left_optical" and len(pts) > 50 and np.all(pts[:, 2] > 0)


def test_diagnostics_report_rates_latency_and_counts(run, seq):
    arrs = [a for a in run.got["/diagnostics"] if diag_values(a.status[0]).get("processed") == str(len(seq.frames))]
    assert arrs, "no diagnostics after the run"
    st = arrs[-1].status[0]
    v = diag_values(st)
    assert st.level == DiagnosticStatus.OK and st.message.startswith("TRACKING")
    assert v["paired"] == str(len(seq.frames)) and v["dropped"] == "0" and v["lost"] == "0"
    for k in ("rate_left_hz", "rate_processed_hz", "processing_ms_mean", "latency_stamp_to_publish_ms_mean",
              "latency_receive_to_publish_ms_max", "core_total_ms", "n_inliers"):
        assert k in v, k
    assert float(v["processing_ms_mean"]) > 0 and int(v["n_inliers"]) > 50
    # the sequence's stamps are not this machine's clock: no stamp latency (it used to read ~1.8e12 ms)
    lat = float(v["latency_stamp_to_publish_ms_mean"])
    assert np.isnan(lat) or 0 <= lat < 60_000, lat


def test_reset_restarts_tracking_at_the_current_pose(seq):
    with ros_context(42) as ctx:
        h = Harness(ctx, subscribe=("odom",))
        try:
            cli = h.tester.create_client(Trigger, "/fpc_vo/reset")
            assert h.spin_until(cli.service_is_ready, 5)
            fut = cli.call_async(Trigger.Request())
            assert h.spin_until(fut.done, 5)
            assert not fut.result().success and "waiting for camera_info" in fut.result().message
            h.run(seq, range(0, 12))
            fut = cli.call_async(Trigger.Request())
            assert h.spin_until(fut.done, 5) and fut.result().success, fut.result()
            before = odom_T(h.got["odom"][-1])
            h.run(seq, range(12, 20))
            statuses = h.node.counters
            assert statuses["resets"] == 1
            after = odom_T(h.got["odom"][12])
            # re-initialised where it was: the first pose after reset is the last one before
            assert np.linalg.norm(after[:3, 3] - before[:3, 3]) < 1e-9
            assert h.node.last_result.status.name == "TRACKING"
            # and tracks the motion from there on
            est = camera_poses(h.got["odom"])
            moved = (se3_inverse(est[12]) @ est[19])[:3, 3]
            true = (se3_inverse(seq.T_world_cam[12]) @ seq.T_world_cam[19])[:3, 3]
            assert np.linalg.norm(moved - true) < 0.1 * np.linalg.norm(true), (moved, true)
        finally:
            h.close()


def test_bad_input_is_counted_and_reported_without_a_crash(seq):
    lf, rf = seq.frames[0]
    st = [int(s) for s in seq.stamps_ns]
    with ros_context(43) as ctx:
        h = Harness(ctx, subscribe=("odom",))
        try:
            n = h.node.counters
            h.publish_pair(st[0], lf, rf)  # no camera_info yet
            assert h.wait_counter("no_camera_info", 1)
            d = h.node.diagnostics()
            assert d.level == DiagnosticStatus.WARN and "no camera_info yet on stereo/left/camera_info" in d.message
            h.publish_infos(seq.calib, st[1])
            h.spin_until(lambda: h.node.inputs.infos["right"] is not None, 5)
            msg = cv.array_to_image(lf, "mono8", st[1], "l")
            msg.encoding = "yuv422"
            h.publish_pair(st[1], msg, rf)
            assert h.wait_counter("bad_encoding", 1)
            assert "encoding 'yuv422' is not supported" in h.node.last_problem
            h.publish_pair(st[2], lf, rf[:120, :160].copy())
            assert h.wait_counter("size_mismatch", 1)
            assert "differ" in h.node.last_problem
            h.publish_pair(st[3], lf[:120, :160].copy(), rf[:120, :160].copy())
            assert h.wait_counter("size_mismatch", 2)
            assert "image is 160x120 but stereo/left/camera_info says 320x240" in h.node.last_problem
            short = cv.array_to_image(lf, "mono8", st[4], "l")
            short.data = bytes(short.data)[:1000]
            h.publish_pair(st[4], short, rf)
            assert h.wait_counter("bad_image", 1)
            for s in st[5:8]:  # left only: never paired
                h.pub["left"].publish(cv.array_to_image(lf, "mono8", s, "l"))
            bad = cv.calibration_to_camera_info(seq.calib.left, st[8])
            bad.k = np.zeros(9)
            h.publish_infos(seq.calib, st[8], left=bad)
            h.spin_until(lambda: h.node.inputs.infos["left"].k[0] == 0, 5)
            h.publish_pair(st[8], lf, rf)
            assert h.wait_counter("bad_calibration", 1)
            d = h.node.diagnostics()
            assert d.level == DiagnosticStatus.ERROR and "bad camera_info" in d.message and "K" in d.message
            assert diag_values(d)["unpaired_left"] == "3"
            # good input again: the node recovers and tracks
            h.run(seq, range(9, 12))
            assert h.node.last_result.status.name in ("INITIALIZING", "TRACKING")
            v = diag_values(h.node.diagnostics())
            for k, want in (("no_camera_info", 1), ("bad_encoding", 1), ("size_mismatch", 2), ("bad_image", 1),
                            ("unpaired_left", 3), ("bad_calibration", 1), ("processed", 3)):
                assert v[k] == str(want), (k, v[k])
            assert n["step_errors"] == 0
        finally:
            h.close()


def test_colour_and_16_bit_input_track_like_mono8(seq):
    with ros_context(44) as ctx:
        h = Harness(ctx, subscribe=("odom",))
        try:
            for k in range(6):
                lf, rf = seq.frames[k]
                enc, conv = [("bgr8", lambda a: np.repeat(a[..., None], 3, 2)),
                             ("rgba8", lambda a: np.repeat(a[..., None], 4, 2)),
                             ("mono16", lambda a: a.astype(np.uint16) << 8)][k % 3]
                n = len(h.got["odom"])
                h.publish_pair(int(seq.stamps_ns[k]), conv(lf), conv(rf), enc=enc, calib=seq.calib)
                assert h.spin_until(lambda: len(h.got["odom"]) > n)
            assert h.node.counters["processed"] == 6 and h.node.last_result.status.name == "TRACKING"
        finally:
            h.close()


def test_calibration_change_reinitialises_and_is_logged(seq):
    with ros_context(45) as ctx:
        h = Harness(ctx, subscribe=("odom",))
        try:
            h.run(seq, range(0, 4))
            li, ri = cv.calibration_to_camera_info(seq.calib.left), cv.calibration_to_camera_info(seq.calib.right)
            for m in (li, ri):
                m.p[0] *= 1.01
                m.p[5] *= 1.01
            ri.p[3] *= 1.01
            for k in range(4, 7):
                n = len(h.got["odom"])
                h.publish_infos(seq.calib, int(seq.stamps_ns[k]), li, ri)
                h.publish_pair(int(seq.stamps_ns[k]), *seq.frames[k])
                assert h.spin_until(lambda: len(h.got["odom"]) > n)
            assert h.node.counters["calibration_changes"] == 1 and h.node.counters["reinitialisations"] == 2
            assert h.node._calib.fx_px == pytest.approx(seq.calib.fx_px * 1.01)
            # a tuning parameter changed at run time: the next frame runs a pipeline built with it
            before = odom_T(h.got["odom"][-1])
            assert h.node.set_parameters([Parameter("keypoints.top_k", value=300)])[0].successful
            n = len(h.got["odom"])
            h.publish_infos(seq.calib, int(seq.stamps_ns[7]), li, ri)
            h.publish_pair(int(seq.stamps_ns[7]), *seq.frames[7])
            assert h.spin_until(lambda: len(h.got["odom"]) > n)
            assert h.node.counters["reinitialisations"] == 3 and h.node._pipeline.cfg.keypoints.top_k == 300
            assert h.node.last_result.n_keypoints <= 300
            assert np.allclose(odom_T(h.got["odom"][-1]), before)  # re-initialised at the current pose
        finally:
            h.close()


class GatedPipeline:
    """Blocks in step() until released: the node's input keeps arriving meanwhile."""

    def __init__(self, inner, gate):
        self.inner, self.gate = inner, gate
        self.stamps = []

    def __getattr__(self, name):  # reconfigure, set_calibration, left_rect...: the inner pipeline's
        return getattr(self.inner, name)

    def step(self, stamp_ns, left, right, want_heatmap=False):
        self.gate.wait(20)
        self.stamps.append(stamp_ns)
        return self.inner.step(stamp_ns, left, right, want_heatmap)

    def reset(self):
        self.inner.reset()


def test_flood_keeps_the_newest_pair_and_drops_the_rest(seq):
    gate = threading.Event()
    made = []

    def factory(calib, config, frontend):
        made.append(GatedPipeline(StereoOdometry(calib, config, frontend), gate))
        return made[-1]

    n = 60
    stamps = [int(seq.stamps_ns[0]) + k * 5_000_000 for k in range(n)]  # 200 Hz: 10x the camera rate
    with ros_context(46) as ctx:
        h = Harness(ctx, subscribe=("odom",), pipeline_factory=factory)
        try:
            h.publish_infos(seq.calib, stamps[0])
            h.spin_until(lambda: h.node.inputs.infos["right"] is not None, 5)
            for k, s in enumerate(stamps):
                h.publish_pair(s, *seq.frames[k % 5])
                h.ex.spin_once(timeout_sec=0)
            h.spin_until(lambda: h.node.inputs.pairer.counters.paired >= n, 10)
            paired = h.node.inputs.pairer.counters.paired
            assert paired == n, h.node.inputs.pairer.counters
            assert h.node.inputs.slot.full and h.node.inputs.pairer.pending("left") == 0
            gate.set()
            h.spin_until(lambda: not h.node.inputs.slot.full and h.node.counters["processed"] == len(made[0].stamps)
                         and len(h.got["odom"]) >= len(made[0].stamps), 10)
            processed = h.node.counters["processed"]
            assert processed <= 2 and made[0].stamps[-1] == stamps[-1]  # only the newest survives
            assert h.node.counters["dropped"] == paired - processed
            d = diag_values(h.node.diagnostics())
            assert d["dropped"] == str(paired - processed)
        finally:
            gate.set()
            h.close()


def test_queue_all_processes_every_pair_in_order(seq):
    """node.queue: all (a bag user): a flood into a blocked pipeline is processed whole, oldest first;
    past node.queue_size the oldest waiting pairs are dropped and counted."""
    gate = threading.Event()
    made = []

    def factory(calib, config, frontend):
        made.append(GatedPipeline(StereoOdometry(calib, config, frontend), gate))
        return made[-1]

    n, size = 30, 25
    stamps = [int(seq.stamps_ns[0]) + k * 50_000_000 for k in range(n)]
    with ros_context(56) as ctx:
        h = Harness(ctx, overrides={"node.queue": "all", "node.queue_size": size}, subscribe=("odom",),
                    pipeline_factory=factory)
        try:
            h.publish_infos(seq.calib, stamps[0])
            h.spin_until(lambda: h.node.inputs.infos["right"] is not None, 5)
            for k, s in enumerate(stamps):
                h.publish_pair(s, *seq.frames[k])
                h.ex.spin_once(timeout_sec=0)
            assert h.spin_until(lambda: h.node.inputs.pairer.counters.paired >= n, 10), h.node.inputs.pairer.counters
            gate.set()
            assert h.spin_until(lambda: len(h.got["odom"]) >= n - h.node.counters["dropped"], 20)
            got = [stamp_to_ns(m.header.stamp) for m in h.got["odom"]]
            dropped = h.node.counters["dropped"]
            # `size` wait behind the blocked step and the oldest of the rest were dropped; whether the
            # first pair had reached the step before the flood depends on thread timing (one more drop if not)
            in_step = n - size - dropped
            assert in_step in (0, 1), dropped
            assert got == sorted(got) and got[-size:] == stamps[-size:]
            assert made[0].stamps == got and h.node.counters["processed"] == len(got) == size + in_step
        finally:
            gate.set()
            h.close()


def test_parameters_are_declared_with_descriptions_and_ranges():
    with ros_context(47) as ctx:
        node = FpcVoNode(context=ctx, parameter_overrides=[Parameter("frontend", value="classical")])
        try:
            names = set(pm.NODE_PARAMS) | set(cv_params())
            assert all(node.has_parameter(n) for n in names)
            for name in names:
                d = node.describe_parameter(name)
                assert d.description and d.description != name, name
                v = node.get_parameter(name).value
                if isinstance(v, (int, float)) and not isinstance(v, bool) and name != "node.base_T_camera":
                    assert d.floating_point_range or d.integer_range, f"{name} has no range"
            assert node.describe_parameter("frontend").read_only
            # its own description (not refine_measurements'), and a real range (not a probe of 1e-9..1e9)
            lk = node.describe_parameter("tracking.lk_measure_window_px")
            assert "window" in lk.description and lk.description != node.describe_parameter(
                "tracking.refine_measurements").description
            assert node.describe_parameter("stereo.mode").additional_constraints == "one of: epipolar, keypoints"
            assert node.describe_parameter("node.queue").additional_constraints == "one of: newest, all"
            fr = node.describe_parameter("pose.refine_inlier_px").floating_point_range[0]
            assert (fr.from_value, fr.to_value) == (0.0, math.inf)   # declared gt=0, no upper bound
            ir = node.describe_parameter("stereo.patch_radius_px").integer_range[0]
            assert (ir.from_value, ir.to_value) == (1, 15)
            r = node.set_parameters([Parameter("stereo.patch_radius_px", value=16)])[0]
            assert not r.successful
            # run time: refused with a reason, or accepted (then the pipeline re-initialises)
            r = node.set_parameters([Parameter("tracking.radius_px", value=0.0)])[0]
            assert not r.successful and "tracking.radius_px" in r.reason
            r = node.set_parameters([Parameter("tracking.fallback_radius_px", value=5.0)])[0]
            assert not r.successful and "fallback_radius_px: must be >= radius_px" in r.reason
            r = node.set_parameters([Parameter("frontend", value="orb")])[0]
            assert not r.successful and "read-only" in r.reason
            r = node.set_parameters([Parameter("keypoints.top_k", value=2.5)])[0]
            assert not r.successful
            r = node.set_parameters([Parameter("keypoints.top_k", value=400), Parameter("node.pair_tolerance_ms", value=2.0)])
            assert all(x.successful for x in r)
            assert node.config.keypoints.top_k == 400 and node._config_dirty
            assert node.inputs.pairer.tolerance_ns == 2_000_000
        finally:
            node.close()
            node.destroy_node()


def test_every_core_parameter_is_described_by_its_declaration():
    """Description, range and choices of each core parameter are the ones declared in core/config.py."""
    import dataclasses

    def leaves(cls, prefix=""):
        for f in dataclasses.fields(cls):
            if dataclasses.is_dataclass(f.default):
                yield from leaves(type(f.default), prefix + f.name + ".")
            else:
                yield prefix + f.name, f.default, f.metadata["setting"]

    declared = list(leaves(OdometryConfig))
    assert len(declared) == len(cv_params()) > 50
    with ros_context(47) as ctx:
        node = FpcVoNode(context=ctx, parameter_overrides=[Parameter("frontend", value="classical")])
        try:
            for name, default, st in declared:
                d = node.describe_parameter(name)
                assert d.description == st.doc and st.doc, name
                assert d.additional_constraints == ("one of: " + ", ".join(st.choices) if st.choices else ""), name
                if isinstance(default, bool) or not isinstance(default, (int, float)):
                    assert not d.floating_point_range and not d.integer_range, name
                elif isinstance(default, float):
                    r = d.floating_point_range[0]
                    assert r.from_value == (-math.inf if st.lo is None else st.lo), name
                    assert r.to_value == (math.inf if st.hi is None else st.hi), name
                else:
                    r = d.integer_range[0]
                    assert r.from_value == (-2 ** 63 if st.lo is None else st.lo), name
                    assert r.to_value == (2 ** 63 - 1 if st.hi is None else st.hi), name
        finally:
            node.close()
            node.destroy_node()


def cv_params():
    from fpc_ros.core.config import config_to_params
    return config_to_params(OdometryConfig())


@pytest.mark.parametrize("name,value,match", [
    ("keypoints.top_k", 0, r"parameter 'keypoints.top_k': value refused \(must be >= 1\)"),
    ("keypoints.top_k", 2.5, r"parameter 'keypoints.top_k': wrong type .* expected int"),
    ("stereo.max_disparity_px", 101.0, r"stereo.max_disparity_px: must be > min_disparity_px \+ 2"),
    ("node.image_qos", "fast", r"node.image_qos': 'fast' is not 'auto' or 'sensor_data' or 'reliable'"),
    ("node.queue", "oldest", r"node.queue': 'oldest' is not 'newest' or 'all'"),
    ("node.base_T_camera", [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], r"quaternion .* has zero norm"),
    ("frontend", "surf", r"frontend: must be one of"),
    ("node.input_namespace", "a b//c", r"'node.input_namespace': 'a b//c' makes no valid topic name"),
])
def test_bad_parameter_fails_at_start_up_with_a_clear_message(name, value, match):
    with ros_context(48) as ctx:
        over = [Parameter("frontend", value="classical"), Parameter("stereo.min_disparity_px", value=100.0),
                Parameter(name, value=value)]
        with pytest.raises(InputError, match=match):
            FpcVoNode(context=ctx, parameter_overrides=over)


def test_missing_model_fails_at_start_up(tmp_path):
    with ros_context(48) as ctx:
        with pytest.raises(ModelError, match="model file not found"):
            FpcVoNode(context=ctx, parameter_overrides=[Parameter("model_path", value=str(tmp_path / "no.onnx"))])


def test_params_file_and_rectified_input_topics(seq, tmp_path):
    from fpc_ros.core.calibration import Rectifier
    yaml = tmp_path / "p.yaml"
    yaml.write_text("fpc_vo:\n  ros__parameters:\n    frontend: classical\n    keypoints:\n      top_k: 600\n"
                    "    node:\n      rectified_input: true\n      input_namespace: cam\n")
    rect = Rectifier(seq.calib)
    with ros_context(49) as ctx:
        h = Harness(ctx, subscribe=("odom",), input_ns="cam", image="image_rect",
                    cli_args=["--ros-args", "--params-file", str(yaml)])
        try:
            assert h.node.config.keypoints.top_k == 600
            assert h.node.topics["left_image"] == "cam/left/image_rect"
            for k in range(5):
                n = len(h.got["odom"])
                h.publish_pair(int(seq.stamps_ns[k]), *rect(*seq.frames[k]), calib=seq.calib)
                assert h.spin_until(lambda: len(h.got["odom"]) > n)
            assert h.node._calib.is_rectified and h.node.last_result.status.name == "TRACKING"
        finally:
            h.close()


def test_params_file_node_block_matches_the_declared_defaults():
    import yaml
    from pathlib import Path
    doc = yaml.safe_load((Path(__file__).resolve().parents[2] / "config" / "fpc_vo.yaml").read_text())
    block = doc["/**"]["ros__parameters"]["node"]
    assert {f"node.{k}" for k in block} == set(pm.NODE_PARAMS)
    for k, v in block.items():
        assert v == pm.NODE_PARAMS[f"node.{k}"].default, k


@pytest.mark.skipif(not __import__("fpc_ros.core.heatmap", fromlist=["x"]).default_model_path().is_file(),
                    reason="no shipped FPC-Net model")
def test_shipped_fpc_net_model_runs_in_the_node(seq):
    with ros_context(40) as ctx:
        h = Harness(ctx, {"frontend": "fpc_net"}, subscribe=("odom", "heatmap/image"))
        try:
            h.run(seq, range(0, 4))
            assert h.node.config.frontend == "fpc_net" and h.node.counters["processed"] == 4
            assert h.node.last_result.n_keypoints > 0
            assert h.spin_until(lambda: len(h.got["heatmap/image"]) >= 2, 5)
            im = h.got["heatmap/image"][-1]
            assert (im.encoding, im.width, im.height) == ("bgr8", 320, 240)
        finally:
            h.close()


def test_a_failing_step_is_reported_and_the_node_goes_on(seq):
    class Flaky(GatedPipeline):
        def step(self, stamp_ns, left, right, want_heatmap=False):
            if stamp_ns == int(seq.stamps_ns[1]):
                raise RuntimeError("simulated bug")
            return self.inner.step(stamp_ns, left, right, want_heatmap)

    gate = threading.Event()
    factory = lambda calib, config, frontend: Flaky(StereoOdometry(calib, config, frontend), gate)  # noqa: E731
    with ros_context(40) as ctx:
        h = Harness(ctx, subscribe=("odom",), pipeline_factory=factory)
        try:
            h.run(seq, [0])
            h.publish_pair(int(seq.stamps_ns[1]), *seq.frames[1], calib=seq.calib)
            assert h.wait_counter("step_errors", 1)
            d = h.node.diagnostics()
            assert d.level == DiagnosticStatus.ERROR and "RuntimeError: simulated bug" in d.message
            h.run(seq, [2, 3])
            assert h.node.last_result.status.name == "TRACKING" and h.node.counters["processed"] == 3
            assert h.node.diagnostics().level == DiagnosticStatus.OK  # tracking again: the error is history
            assert diag_values(h.node.diagnostics())["step_errors"] == "1"
        finally:
            h.close()


def test_compressed_input_tracks_like_raw(seq):
    """node.image_transport: compressed subscribes to <ns>/{left,right}/image_raw/compressed and decodes
    jpeg / png with OpenCV: png (lossless) gives the raw run's poses exactly, jpeg within its noise."""
    import cv2
    from sensor_msgs.msg import CompressedImage

    from node_helpers import camera_infos

    def run(transport, fmt=None, n=12):
        with ros_context(57) as ctx:
            node = FpcVoNode(context=ctx, parameter_overrides=[Parameter("frontend", value="classical"),
                                                               Parameter("node.image_transport", value=transport)])
            try:
                poses = []
                for k in range(n):
                    s = int(seq.stamps_ns[k])
                    node.inputs.infos["left"], node.inputs.infos["right"] = camera_infos(seq.calib, s)
                    msgs = []
                    for img, frame in zip(seq.frames[k], ("camera_left_optical", "camera_right_optical")):
                        if fmt is None:
                            msgs.append(cv.array_to_image(img, "mono8", s, frame))
                        else:
                            ok, buf = cv2.imencode(fmt, img, [cv2.IMWRITE_JPEG_QUALITY, 95] if fmt == ".jpg" else [])
                            msgs.append(CompressedImage(header=cv.make_header(s, frame), format=fmt[1:],
                                                        data=buf.tobytes()))
                    node.process_pair(s, msgs[0], msgs[1], 0.0)
                    poses.append(node._T_world_cam.copy())
                return node.topics, np.array(poses), dict(node.counters)
            finally:
                node.close()
                node.destroy_node()

    _t, raw, _c = run("raw")
    topics, png, counters = run("compressed", ".png")
    assert topics["left_image"] == "stereo/left/image_raw/compressed"
    assert counters["processed"] == 12 and counters["bad_image"] == 0
    np.testing.assert_allclose(png, raw, atol=1e-9)
    _t, jpg, _c = run("compressed", ".jpg")
    err = np.linalg.norm(jpg[:, :3, 3] - raw[:, :3, 3], axis=1)
    path = np.linalg.norm(np.diff(raw[:, :3, 3], axis=0), axis=1).sum()
    assert err.max() < 0.05 * path, (err.max(), path)
