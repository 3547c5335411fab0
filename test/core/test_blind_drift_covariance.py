"""DriftCovariance behaviours with fx != fy and with more than one gap (generated poses, closed forms)."""
import numpy as np

from fpc_ros.core.covariance import CovarianceConfig, DriftCovariance
from fpc_ros.core.geometry import make_T

I3 = np.eye(3)
ZERO = np.zeros((6, 6))
NAN = np.full((6, 6), np.nan)


def test_principal_point_error_turns_each_axis_by_sigma_over_its_own_focal_length():
    """cx off by s turns the bearings about the camera's y axis by s / fx: after 10 m forward the sideways
    (x) position error is 10 s / fx; cy off by s turns them about x by s / fy: the vertical (y) error is 10 s / fy."""
    fx, fy, s, z = 1000.0, 250.0, 2.0, 10.0
    dc = DriftCovariance(CovarianceConfig(offset_scale=False, principal_point_sigma_px=s), focal_px=(fx, fy))
    dc.update(np.eye(4), ZERO, True)
    S, _ = dc.update(make_T(I3, [0.0, 0.0, z]), ZERO, False)
    np.testing.assert_allclose(S[0, 0], (z * s / fx) ** 2, rtol=1e-9)
    np.testing.assert_allclose(S[1, 1], (z * s / fy) ** 2, rtol=1e-9)
    assert S[2, 2] == 0.0


def _cov(sigma):
    return np.diag(np.full(6, sigma ** 2))


def test_a_second_relocalisation_anchors_at_the_keyframe_before_the_second_gap():
    """Each gap's relocalised frame goes back to the keyframe before THAT gap: the uncertainty grown between
    the two gaps is kept (the second relocalisation may not fall back to the first gap's smaller anchor)."""
    cfg = CovarianceConfig(offset_scale=False)
    dc = DriftCovariance(cfg)
    x = 0.0
    dc.update(make_T(I3, [0, 0, x]), ZERO, True)
    for _ in range(2):                                     # keyframe 1, then a first gap and its relocalisation
        x += 1.0
        dc.update(make_T(I3, [0, 0, x]), _cov(0.01), True)
    dc.update(make_T(I3, [0, 0, x + 1]), NAN, False, has_estimate=False)
    x += 2.0
    S_first, _ = dc.update(make_T(I3, [0, 0, x]), _cov(0.01), False, relocalised=True)
    for _ in range(20):                                    # tracking between the gaps: keyframes, growing uncertainty
        x += 1.0
        S_kf, _ = dc.update(make_T(I3, [0, 0, x]), _cov(0.05), True)
    assert np.trace(S_kf) > 10 * np.trace(S_first)
    dc.update(make_T(I3, [0, 0, x + 1]), NAN, False, has_estimate=False)
    x += 2.0
    S_second, _ = dc.update(make_T(I3, [0, 0, x]), _cov(0.01), False, relocalised=True)
    # anchored at the last keyframe (transported 2 m on, plus the frame's own): never below it
    assert np.trace(S_second) >= np.trace(S_kf)
    assert np.trace(S_second) > 10 * np.trace(S_first)
