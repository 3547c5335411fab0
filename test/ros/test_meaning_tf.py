"""ros.tf's camera mount: a /tf_static chain (a URDF, seen before the first pair) that says what the
parameter says still becomes the mount's source: the log names /tf_static, and base -> left camera
is left to its publisher."""
from types import SimpleNamespace

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.geometry import make_T
from fpc_ros.ros import convert as cv
from fpc_ros.ros import tf as tfm

CAL = StereoCalibration.rectified(64, 48, 50.0, 52.0, 30.0, 20.0, 0.12)


def _msg(parent, child, T):
    return SimpleNamespace(transforms=[cv.transform_msg(0, parent, child, T)])


def test_a_urdf_mount_equal_to_the_parameter_is_taken_from_tf_static():
    logs = []
    T_bc = make_T(cv.R_BODY_OPTICAL, [0.25, -0.05, 0.4])
    m = tfm.CameraMount("base_link", T_bc, logs.append)
    m.on_tf_static(_msg("base_link", "cam_l", T_bc))   # a URDF, before the first pair
    want = m.static_transforms(("cam_l", "cam_r"), CAL)
    assert set(want) == {"cam_r"}
    assert m.source == "/tf_static"
    assert "taken from /tf_static" in logs[0] and "xyz [0.25, -0.05, 0.4]" in logs[0]
    assert logs[-1] == "/tf_static: cam_l -> cam_r (camera mount from /tf_static)"
