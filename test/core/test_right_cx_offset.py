"""Self-calibration of the right camera's principal-point offset (bundle.estimate_right_cx; issue 15).

A rectification whose right camera's principal point sits c px off makes every disparity c px off,
so depth, and the trajectory's scale, are wrong by a factor that grows with depth. The generated car
sequence (renderer seed 3, exact rig) is replayed with its right images shifted by c (cubic
interpolation: what a residual rectification error looks like): the odometry must find c and keep
the scale, and without the estimate the scale must be visibly wrong (else the case tests nothing).
On the exact rig the estimate must stay inside its dead band, so that nothing is applied.
Measured (classical): c = +0.2 px -> estimate 0.184 px, scale error 0.14 % (2.07 % without);
c = -0.2 px -> -0.167 px, 0.33 % (2.02 % without); the exact rig: |estimate| <= 0.017 px on the car
(<= 0.047 px on all 36 generated runs, docs/vo.md).
"""
import dataclasses

import cv2
import numpy as np
import pytest

from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.odometry import StereoOdometry, TrackingStatus

pytest.importorskip("fpc_ros.datasets.synthetic")
from fpc_ros.eval.sequence_drift import scale_error  # noqa: E402
from test_odometry_sequences import sequence  # noqa: E402  (test/core is on sys.path; shares its renders)

pytestmark = pytest.mark.slow


def _shifted(frames, c_px: float):
    A = np.float32([[1, 0, c_px], [0, 1, 0]])
    return [(l, cv2.warpAffine(r, A, (r.shape[1], r.shape[0]), flags=cv2.INTER_CUBIC,
                               borderMode=cv2.BORDER_REFLECT)) for l, r in frames]


def _run(frames, estimate: bool):
    calib, stamps, gt, _ = sequence("car", "clean")
    base = OdometryConfig(frontend="classical", threads=2)
    vo = StereoOdometry(calib, dataclasses.replace(base, bundle=dataclasses.replace(base.bundle,
                                                                                   estimate_right_cx=estimate)))
    res = [vo.step(int(s), l, r) for s, (l, r) in zip(stamps, frames)]
    assert all(r.status != TrackingStatus.LOST for r in res)
    est = np.array([r.T_world_cam for r in res])
    return res, scale_error(est, gt)


@pytest.mark.parametrize("c_px", [0.2, -0.2])
def test_an_offset_rig_is_found_and_its_scale_kept(c_px):
    frames = _shifted(sequence("car", "clean")[3], c_px)
    res, err = _run(frames, True)
    _, err_off = _run(frames, False)
    assert abs(res[-1].right_cx_offset_px - c_px) < 0.06, res[-1].right_cx_offset_px
    assert err < 0.005, err
    assert err_off > 0.015, err_off   # the offset matters here: without the estimate the scale is off


def test_an_exact_rig_gets_no_offset():
    res, _ = _run(sequence("car", "clean")[3], True)
    assert all(r.right_cx_offset_px == 0.0 for r in res)
    assert abs(res[-1].right_cx_estimate_px) < 0.05 and 0 < res[-1].right_cx_sigma_px < 0.05
