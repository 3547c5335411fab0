"""DriftCovariance's motion covariance carries the previous frame's uncertainty to the current frame:
a rotation uncertainty at b becomes a sideways position uncertainty at c over the lever arm b -> c."""
import numpy as np
import pytest

from fpc_ros.core.covariance import CovarianceConfig, DriftCovariance
from fpc_ros.core.geometry import make_T


def test_a_rotation_uncertainty_at_b_spreads_over_the_lever_arm_to_c():
    cfg = CovarianceConfig(offset_scale=False)
    s = cfg.frame_scale
    dc = DriftCovariance(cfg)
    dc.update(np.eye(4), np.zeros((6, 6)), True)                      # the origin
    var_rz = 1e-6                                                      # (1 mrad)^2 about the camera's z
    C_b = np.diag([1e-8, 1e-8, 1e-8, 1e-8, 1e-8, var_rz])
    T_b = make_T(np.eye(3), [0.0, 0.0, 1.0])
    dc.update(T_b, C_b, False)
    T_c = T_b @ make_T(np.eye(3), [10.0, 0.0, 0.0])                   # 10 m along b's x
    C_c = np.eye(6) * 1e-8
    _, motion = dc.update(T_c, C_c, False)
    # y at c moves by 10 m * rz: variance s * 100 * var_rz (+ both frames' own 1e-8 terms)
    assert motion[1, 1] == pytest.approx(s * (100 * var_rz + 2e-8), rel=1e-9)
    assert motion[0, 0] == pytest.approx(s * 2e-8, rel=1e-9)           # along the arm: nothing added
    assert motion[5, 5] == pytest.approx(s * (var_rz + 1e-8), rel=1e-9)
    assert motion[1, 5] == pytest.approx(s * 10 * var_rz, rel=1e-9)    # y and rz correlated at c


def test_a_rotation_between_frames_turns_the_previous_covariance():
    cfg = CovarianceConfig(offset_scale=False)
    s = cfg.frame_scale
    dc = DriftCovariance(cfg)
    dc.update(np.eye(4), np.zeros((6, 6)), True)
    C_b = np.diag([4e-4, 0, 0, 0, 0, 0]) + np.eye(6) * 1e-12           # 2 cm along b's x only
    dc.update(np.eye(4), C_b, False)
    Rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])                 # c turned 90 deg about z
    _, motion = dc.update(make_T(Rz, [0, 0, 0]), np.eye(6) * 1e-12, False)
    assert motion[1, 1] == pytest.approx(s * 4e-4, rel=1e-6)            # b's x is c's -y
    assert motion[0, 0] < 1e-9
