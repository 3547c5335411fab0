"""Sequences built to tempt a wrong relocalisation: a repeated facade, a rotation in place during a gap.

Box scene of vo_scene. Whatever the odometry does after the gap (relocalise, refuse, give up and
re-initialise), a frame it reports as relocalised must be where the camera is."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.geometry import make_T, rotation_angle, se3_inverse
from fpc_ros.core.odometry import StereoOdometry

import vo_scene as scene  # test/core is on sys.path (pytest prepend import mode)

W, H, FX, B = 480, 300, 340.0, 0.12
DT = 50_000_000
GAP = range(12, 18)


def _periodic_textures(period_px: int = 32, size: int = 1024) -> list[np.ndarray]:
    """Every plane the same small random tile repeated (a facade of identical windows)."""
    tile = scene.textures(1, size=period_px * 8)[0][:period_px, :period_px]
    return [np.tile(tile, (size // period_px, size // period_px)) for _ in scene.PLANES]


def _run(poses, tex, frontend):
    cal = StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B)
    vo = StereoOdometry(cal, OdometryConfig(frontend=frontend))
    black = np.zeros((H, W), np.uint8)
    res = []
    for k, T in enumerate(poses):
        left, right = (black, black) if k in GAP else scene.stereo_pair(T, cal.K_rect, (W, H), B, tex)
        res.append(vo.step(k * DT, left, right))
    return res


def _wrong_relocalisations(res, poses):
    g = se3_inverse(poses[0]) @ poses
    out = []
    for k, r in enumerate(res):
        if r.relocalised:
            d = se3_inverse(g[k]) @ r.T_world_cam
            dt, dr = np.linalg.norm(d[:3, 3]), np.degrees(rotation_angle(d[:3, :3]))
            if dt > 0.1 or dr > 1.0:
                out.append((k, round(float(dt), 3), round(float(dr), 2), r.reason))
    return out


@pytest.mark.parametrize("frontend", ["classical", "fpc_net"])
def test_repeated_facade_stop_during_gap_is_not_relocalised_wrongly(frontend):
    """Forward at 0.25 m per frame, then stopped from the gap on: the motion model predicts 1.5 m on,
    where the repeated texture (0.64 m period) looks the same. The motion gate refuses the stopped pose;
    when the agreement check left out the poses that gate refuses, the motion model's candidate locked onto
    a wrong period and was accepted 1.85 m off."""
    z = [0.25 * min(k, GAP.start) for k in range(26)]
    poses = np.array([make_T(np.eye(3), [0.0, 0.0, zk]) for zk in z])
    res = _run(poses, _periodic_textures(), frontend)
    assert not _wrong_relocalisations(res, poses)


@pytest.mark.parametrize("frontend", ["classical", "fpc_net"])
def test_rotation_in_place_during_gap_is_not_relocalised_wrongly(frontend):
    """Forward, then a 25 deg turn in place during the gap, held after it. With the inlier fraction, patch
    and agreement gates loosened, classical relocalises 1.6 m and 25 deg off (23 inliers of 168)."""
    poses = []
    for k in range(26):
        yaw = np.radians(25.0) * min(max(k - GAP.start + 1, 0), len(GAP)) / len(GAP)
        poses.append(make_T(cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0], [0.0, 0.0, 0.25 * min(k, GAP.start)]))
    poses = np.array(poses)
    res = _run(poses, scene.textures(0), frontend)
    assert not _wrong_relocalisations(res, poses)
