"""The motion model keeps the interval of the last TRACKED step: frames that were lost or re-initialised do
not change it. After relocalisation gave up and a new map was made, a frame lost again coasts at the speed
last tracked (its motion over its own interval), however soon after the re-initialised frame it came."""
import numpy as np

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.odometry import StereoOdometry, TrackingStatus
from fpc_ros.core.relocalise import RelocaliseOptions

import vo_scene as scene  # test/core is on sys.path (pytest prepend import mode)

W, H, FX, B = 480, 300, 340.0, 0.12
DT = 50_000_000


def test_a_frame_lost_after_reinitialisation_coasts_at_the_tracked_speed():
    cal = StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B)
    tex = scene.textures(0)
    Ts = scene.trajectory(8, speed_m=0.25)
    pair = lambda k: scene.stereo_pair(Ts[k], cal.K_rect, (W, H), B, tex)
    black = (np.zeros((H, W), np.uint8), np.zeros((H, W), np.uint8))
    vo = StereoOdometry(cal, OdometryConfig(frontend="classical"), relocalise=RelocaliseOptions(max_lost_s=0.06))
    # (stamp, images): tracked at DT, one black frame (lost), a textured one DT / 2 later (relocalisation gives up:
    # 0.075 s lost > 0.06 s; a new map from stereo), then black again one DT on (lost: coasting)
    plan = [(k * DT, pair(k)) for k in range(5)] + [(5 * DT, black), (5 * DT + DT // 2, pair(6)), (6 * DT + DT // 2, black)]
    res = [vo.step(s, *lr) for s, lr in plan]
    assert [r.status for r in res[1:5]] == [TrackingStatus.TRACKING] * 4, [r.reason for r in res]
    assert res[5].status == TrackingStatus.LOST and "gave up" in res[6].reason, res[6].reason
    assert res[6].status == TrackingStatus.INITIALIZING and res[7].status == TrackingStatus.LOST, res[7].reason
    step = np.linalg.norm(res[4].T_world_cam[:3, 3] - res[3].T_world_cam[:3, 3])   # the last tracked step, m
    coast = np.linalg.norm(res[7].T_world_cam[:3, 3] - res[6].T_world_cam[:3, 3])  # one DT coasting
    assert 0.2 < step < 0.3
    # measured: equal to 1e-15; taking the re-initialised frame's DT / 2 as the interval coasts twice as far (0.51 m)
    assert abs(coast - step) < 0.02, (coast, step)
