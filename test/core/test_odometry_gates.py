"""StereoOdometry's speed plausibility gate and its reset on a stamp that does not advance (box scene)."""
import dataclasses

import numpy as np
import pytest

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.odometry import StereoOdometry, TrackingStatus

import vo_scene as scene  # test/core is on sys.path (pytest prepend import mode)

W, H, FX, B = 480, 300, 340.0, 0.12
DT = 50_000_000          # 20 Hz; the scene moves 0.25 m per frame: 5 m/s


@pytest.fixture(scope="module")
def box():
    cal = StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B)
    tex = scene.textures(0)
    return cal, [scene.stereo_pair(T, cal.K_rect, (W, H), B, tex) for T in scene.trajectory(8, speed_m=0.25)]


def _cfg(max_speed):
    base = OdometryConfig(frontend="classical")
    return dataclasses.replace(base, pose=dataclasses.replace(base.pose, max_speed_mps=max_speed))


def test_a_stamp_that_does_not_advance_resets_at_the_current_pose(box):
    cal, frames = box
    vo = StereoOdometry(cal, _cfg(40.0))
    res = [vo.step(k * DT, *frames[k]) for k in range(4)]
    assert all(r.status == TrackingStatus.TRACKING for r in res[1:])
    T = vo.T_world_cam
    r = vo.step(3 * DT, *frames[4])                       # the last frame's stamp again
    assert r.status == TrackingStatus.INITIALIZING, r.reason
    assert r.reason.startswith(f"stamp did not advance: {3 * DT} ns after {3 * DT} ns; odometry reset"), r.reason
    assert np.allclose(r.T_world_cam, T)
    assert vo.step(5 * DT, *frames[5]).status == TrackingStatus.TRACKING


@pytest.mark.parametrize("max_speed, stamp_step, rejected", [
    (4.0, DT, True),          # 5 m/s through a 4 m/s gate
    (6.0, DT, False),         # ... through a 6 m/s one
    (4.0, 10 * DT, False),    # the same images 10x further apart in time: 0.5 m/s
])
def test_speed_gate_judges_the_motion_over_the_stamps(box, max_speed, stamp_step, rejected):
    cal, frames = box
    vo = StereoOdometry(cal, _cfg(max_speed))
    res = [vo.step(k * stamp_step, *frames[k]) for k in range(5)]
    jumps = [r.reason for r in res if "pose jump rejected" in r.reason]
    if rejected:
        assert jumps and all(r.status != TrackingStatus.TRACKING for r in res[1:]), [r.reason for r in res]
        assert jumps[0].startswith(f"pose jump rejected: 5.0 m/s > pose.max_speed_mps {max_speed}"), jumps
    else:
        assert not jumps and all(r.status == TrackingStatus.TRACKING for r in res[1:]), [r.reason for r in res]
