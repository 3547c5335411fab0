"""TF of fpc_vo: /tf odom -> base_link per odometry message and the camera mount on /tf_static, seen
from a second process (the node started by launch_scripts/fpc_vo.sh, defaults: domain slot 54); a
URDF-style static chain base_link -> camera_link -> camera_left_optical already on /tf_static replaces
node.base_T_camera (slot 55); the static tree and right-camera pose without DDS."""
import numpy as np
import pytest
from geometry_msgs.msg import TransformStamped

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.geometry import R_from_quat, make_T, se3_inverse
from fpc_ros.core.stamps import stamp_to_ns
from fpc_ros.ros import convert as cv
from fpc_ros.ros import tf as tfm

from node_helpers import DRONE, Harness, as_sequence, ros_context
from test_node_process import Feeder, start_node, stop_node



@pytest.fixture(scope="module")
def seq(render_cached):
    return as_sequence(render_cached("drone", **DRONE))


def _tf(parent, child, T, stamp=0):
    return cv.transform_msg(stamp, parent, child, T)


def _rot(axis, deg):
    a = np.deg2rad(deg) / 2
    return R_from_quat(np.r_[np.cos(a), np.sin(a) * np.asarray(axis, float)])


# --- without DDS --------------------------------------------------------------------------------
def test_tf2_msgs_is_importable():
    assert tfm.TFMessage is not None, "tf2_msgs is not importable: run launch_scripts/build_tf2_msgs.sh"


def test_static_tree_follows_chains_and_ignores_its_own_echo():
    tree = tfm.StaticTree()
    A = make_T(_rot([0, 0, 1], 30), [0.2, 0.0, 0.5])
    B = make_T(_rot([1, 0, 0], -90), [0.0, 0.06, 0.0])
    assert tree.add(tfm.TFMessage(transforms=[_tf("base_link", "camera_link", A),
                                              _tf("camera_link", "cam_l", B)])) == ["camera_link", "cam_l"]
    np.testing.assert_allclose(tree.lookup("base_link", "cam_l"), A @ B, atol=1e-12)
    assert tree.lookup("base_link", "nowhere") is None and tree.lookup("map", "cam_l") is None
    C = make_T(np.eye(3), [0.1, 0, 0])
    tree.ours["cam_r"] = ("cam_l", C)
    assert tree.add(tfm.TFMessage(transforms=[_tf("cam_l", "cam_r", C)])) == []  # our own, echoed
    assert "cam_r" not in tree.edges
    assert tree.add(tfm.TFMessage(transforms=[_tf("cam_l", "cam_r", make_T(np.eye(3), [0.12, 0, 0]))])) == ["cam_r"]
    bad = TransformStamped()
    bad.transform.rotation.w = 0.0
    assert tree.add(tfm.TFMessage(transforms=[bad])) == []  # a zero quaternion is skipped, not a crash


def test_right_camera_pose_from_camera_info():
    rect = StereoCalibration.rectified(320, 240, 300.0, 300.0, 160.0, 120.0, 0.11)
    np.testing.assert_allclose(tfm.T_left_right(rect), make_T(np.eye(3), [0.11, 0, 0]), atol=1e-12)
    K = np.array([[300.0, 0, 160], [0, 300.0, 120], [0, 0, 1]])
    T_left_right = make_T(_rot([0, 1, 0], 2.0) @ _rot([1, 0, 0], -1.0), [0.11, 0.004, -0.003])
    raw = StereoCalibration.from_raw(320, 240, K, np.zeros(5), K, np.zeros(5), se3_inverse(T_left_right))
    np.testing.assert_allclose(tfm.T_left_right(raw), T_left_right, atol=1e-9)


# --- a second process ---------------------------------------------------------------------------
def test_second_process_sees_tf_and_tf_static_by_default(seq, tmp_path):
    log = tmp_path / "fpc_vo.log"
    proc = start_node(54, log)  # defaults of config/fpc_vo.yaml: no TF parameter given
    try:
        with ros_context(54) as ctx:
            f = Feeder(ctx)
            tf, static = [], []
            f.n.create_subscription(tfm.TFMessage, "/tf", tf.append, tfm.TF_QOS)
            try:
                assert f.ready(), f"fpc_vo did not come up:\n{log.read_text()}"
                n_frames = 12
                for k in range(n_frames):
                    n = len(f.odom)
                    f.publish(seq, k)
                    f.spin_until(lambda: len(f.odom) > n, 5.0)
                assert len(f.odom) >= n_frames - 2, log.read_text()
                # a late subscriber still gets the latched mount (transient local)
                f.n.create_subscription(tfm.TFMessage, "/tf_static", static.append, tfm.TF_STATIC_QOS)
                assert f.spin_until(lambda: static and len(tf) >= len(f.odom), 5.0), (len(tf), len(f.odom), static)
            finally:
                f.close()
        assert stop_node(proc) == 0, log.read_text()
    finally:
        stop_node(proc)
    # /tf: one odom -> base_link per odometry message, same stamp and pose
    assert all(len(m.transforms) == 1 for m in tf)
    odom_by_stamp = {stamp_to_ns(m.header.stamp): m for m in f.odom}
    assert [stamp_to_ns(m.transforms[0].header.stamp) for m in tf] == list(odom_by_stamp)
    for m in tf:
        t = m.transforms[0]
        assert (t.header.frame_id, t.child_frame_id) == ("odom", "base_link")
        p = odom_by_stamp[stamp_to_ns(t.header.stamp)].pose.pose
        np.testing.assert_allclose(tfm.transform_to_T(t.transform),
                                   cv.pose_to_T([p.position.x, p.position.y, p.position.z],
                                                [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]),
                                   atol=1e-9)
    # /tf_static: the default REP-103 mount and the right camera from camera_info
    got = {t.child_frame_id: (t.header.frame_id, tfm.transform_to_T(t.transform)) for t in static[-1].transforms}
    assert set(got) == {"camera_left_optical", "camera_right_optical"}, got
    assert got["camera_left_optical"][0] == "base_link"
    np.testing.assert_allclose(got["camera_left_optical"][1][:3, :3], cv.R_BODY_OPTICAL, atol=1e-9)
    assert got["camera_right_optical"][0] == "camera_left_optical"
    np.testing.assert_allclose(got["camera_right_optical"][1], tfm.T_left_right(seq.calib), atol=1e-9)
    assert "/tf_static: base_link -> camera_left_optical, camera_left_optical -> camera_right_optical" \
        in log.read_text()


def test_urdf_mount_on_tf_static_replaces_the_parameter(seq):
    """robot_state_publisher-like chain published first: odom follows that mount, the node publishes
    only the right camera on /tf_static and logs where the mount came from."""
    A = make_T(_rot([0, 0, 1], 10.0), [0.3, -0.05, 0.8])            # base_link -> camera_link
    B = make_T(cv.R_BODY_OPTICAL @ _rot([1, 0, 0], -15.0), [0.0, 0.0, 0.0])  # camera_link -> optical (tilted)
    with ros_context(55) as ctx:
        h = Harness(ctx, subscribe=("odom",))
        static = []
        pub = h.tester.create_publisher(tfm.TFMessage, "/tf_static", tfm.TF_STATIC_QOS)
        pub.publish(tfm.TFMessage(transforms=[_tf("base_link", "camera_link", A),
                                              _tf("camera_link", "camera_left_optical", B)]))
        h.tester.create_subscription(tfm.TFMessage, "/tf_static", static.append, tfm.TF_STATIC_QOS)
        try:
            assert h.spin_until(lambda: "camera_link" in h.node._mount.tree.edges, 5.0)
            h.run(seq, frames=range(8))
            assert h.spin_until(lambda: any(t.child_frame_id == "camera_right_optical"
                                            for m in static for t in m.transforms), 5.0)
            assert h.node._mount.source == "/tf_static"
            np.testing.assert_allclose(h.node._mount.T_base_cam, A @ B, atol=1e-9)
        finally:
            h.close()
    ours = [m for m in static if all(t.child_frame_id != "camera_link" for t in m.transforms)]
    assert ours and all([t.child_frame_id for t in m.transforms] == ["camera_right_optical"] for m in ours)
    # odom = T_base_cam T_world_cam T_cam_base with the URDF mount
    T_bc = A @ B
    gt = se3_inverse(seq.T_world_cam[0]) @ seq.T_world_cam[:8]
    for m, T_wc in zip(h.got["odom"], gt):
        p = m.pose.pose
        T_ob = cv.pose_to_T([p.position.x, p.position.y, p.position.z],
                            [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w])
        np.testing.assert_allclose(T_ob[:3, 3], (T_bc @ T_wc @ se3_inverse(T_bc))[:3, 3], atol=0.02)


def test_frame_prefix_from_the_namespace_or_the_parameter():
    assert tfm.frame_prefix("auto", "/robot1") == "robot1/"
    assert tfm.frame_prefix("auto", "/fleet/robot1") == "fleet/robot1/"
    assert tfm.frame_prefix("auto", "/") == ""                      # single robot: frames unchanged
    assert tfm.frame_prefix("", "/robot1") == ""                   # explicitly none
    assert tfm.frame_prefix("r1", "/robot1") == "r1/" == tfm.frame_prefix("/r1/", "/")
    f = tfm.Frames("robot1/", "odom", "base_link", "", "")
    assert (f.odom_id, f.base_id) == ("robot1/odom", "robot1/base_link")
    assert f.cameras("camera_left_optical", "") == ("robot1/camera_left_optical", "robot1/camera_right_optical")
    assert f.cameras("robot1/cam_l", "/cam_r") == ("robot1/cam_l", "robot1/cam_r")   # prefixed once
    f = tfm.Frames("robot1/", "odom", "base_link", "left_cam", "right_cam")
    assert f.cameras("ignored_l", "ignored_r") == ("robot1/left_cam", "robot1/right_cam")
    assert tfm.Frames().cameras("", "") == ("camera_left_optical", "camera_right_optical")
