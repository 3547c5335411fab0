"""FrameResult.covariance is a perturbation of T_world_cam, the RAW left camera: for a raw (non-parallel) pair
the rectified-frame covariance is turned by R_left^T (x_rect = R_left x_raw), as the pose is."""
import cv2
import numpy as np

from fpc_ros.core import odometry as od
from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.geometry import make_T, rotation_angle, se3_inverse

import vo_scene as scene  # test/core is on sys.path (pytest prepend import mode)

W, H, FX, B = 480, 300, 340.0, 0.12
DT = 50_000_000


def test_covariance_is_turned_into_the_raw_left_camera(monkeypatch):
    K = np.array([[FX, 0, W / 2], [0, FX, H / 2], [0, 0, 1.0]])
    R_rl = cv2.Rodrigues(np.array([0.03, -0.05, 0.02]))[0]
    T_right_left = make_T(R_rl, R_rl @ np.array([-B, 0.0, 0.0]))
    cal = StereoCalibration.from_raw(W, H, K, np.zeros(4), K, np.zeros(4), T_right_left, "plumb_bob")
    R = cal.left.R
    assert np.degrees(rotation_angle(R)) > 0.5
    # an anisotropic covariance of the rectified camera (what the pose solver would give), so that the frame
    # it is reported in shows
    C = np.diag([1.0, 2.0, 9.0, 4.0, 5.0, 6.0]) * 1e-4
    C[0, 2] = C[2, 0] = 2e-4
    C[3, 5] = C[5, 3] = -1e-4
    monkeypatch.setattr(od, "pose_covariance", lambda *a, **k: C.copy())
    vo = od.StereoOdometry(cal, OdometryConfig(frontend="classical"))
    tex = scene.textures(0)
    for k, T in enumerate(scene.trajectory(3, speed_m=0.25)):
        r = vo.step(k * DT, scene.render(T, K, (W, H), tex), scene.render(T @ se3_inverse(T_right_left), K, (W, H), tex))
    assert r.status == od.TrackingStatus.TRACKING, r.reason
    Bm = np.zeros((6, 6))
    Bm[:3, :3] = Bm[3:, 3:] = R.T          # the rotation of T_raw_rect: delta_raw = Ad(T_raw_rect) delta_rect
    np.testing.assert_allclose(r.covariance, Bm @ C @ Bm.T, rtol=0, atol=1e-15)
