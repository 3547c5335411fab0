"""CameraMount never gives a frame a second parent: when another node already publishes a parent of the
right camera's frame (base -> right, say), the node does not add left -> right; it does when none does."""
import numpy as np
import pytest

pytest.importorskip("rclpy")
from fpc_ros.core.calibration import StereoCalibration  # noqa: E402
from fpc_ros.core.geometry import make_T  # noqa: E402
from fpc_ros.ros import convert as cv  # noqa: E402
from fpc_ros.ros import tf as tfm  # noqa: E402

CAL = StereoCalibration.rectified(320, 240, 300.0, 300.0, 160.0, 120.0, 0.11)


def _mount(*edges):
    m = tfm.CameraMount("base_link", make_T(np.eye(3), [0.1, 0, 0.5]), lambda _msg: None)
    if edges:
        m.on_tf_static(tfm.TFMessage(transforms=[cv.transform_msg(0, p, c, make_T(np.eye(3), t)) for p, c, t in edges]))
    return m


def test_right_camera_gets_its_pose_from_the_left_when_nobody_parents_it():
    want = _mount().static_transforms(("cam_l", "cam_r"), CAL)
    assert set(want) == {"cam_l", "cam_r"} and want["cam_r"][0] == "cam_l"
    np.testing.assert_allclose(want["cam_r"][1][:3, 3], [0.11, 0, 0], atol=1e-12)


def test_a_right_camera_parented_elsewhere_gets_no_second_parent():
    m = _mount(("base_link", "cam_r", [0.1, -0.11, 0.5]))          # a URDF parents cam_r on base_link
    want = m.static_transforms(("cam_l", "cam_r"), CAL)
    assert "cam_r" not in want and want["cam_l"][0] == "base_link"
    parents = {c: p for c, (p, _T) in {**m.tree.edges, **want}.items()}
    assert parents == {"cam_r": "base_link", "cam_l": "base_link"}
