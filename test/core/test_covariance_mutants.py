"""core/covariance.py DriftCovariance: the principal point's turn at a general position and heading, against
cross products written here; the relocalised flag's default and its no-loss case."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.covariance import CovarianceConfig, DriftCovariance
from fpc_ros.core.geometry import make_T

ZERO = np.zeros((6, 6))
NAN = np.full((6, 6), np.nan)


def test_the_principal_point_turn_at_any_position_and_heading():
    """cx off by s turns the path about the start camera's y axis by s / fx, cy about its x by s / fy: the
    position error is (turn) x p, p the position in the start camera; expressed in the current camera."""
    fx, fy, s = 600.0, 450.0, 1.5
    R0 = cv2.Rodrigues(np.array([0.1, -0.3, 0.2]))[0]
    T0 = make_T(R0, [1.0, -2.0, 0.5])
    dc = DriftCovariance(CovarianceConfig(offset_scale=False, principal_point_sigma_px=s), focal_px=(fx, fy))
    dc.update(T0, ZERO, True)
    R = cv2.Rodrigues(np.array([-0.2, 0.5, 0.1]))[0]
    T = make_T(R, [4.0, 1.0, 7.0])
    S, _ = dc.update(T, ZERO, False)
    p = R0.T @ (T[:3, 3] - T0[:3, 3])
    assert np.all(np.abs(p) > 0.5)                        # every component of the position counts
    C = sum(sig ** 2 * np.outer(np.cross(axis, p), np.cross(axis, p))
            for axis, sig in ((np.array([1.0, 0, 0]), s / fy), (np.array([0, 1.0, 0]), s / fx)))
    Rc = R0.T @ R
    np.testing.assert_allclose(S[:3, :3], Rc.T @ C @ Rc, rtol=1e-9, atol=1e-15)
    assert np.all(S[3:] == 0) and np.all(S[:, 3:] == 0)


def _run(relocalised=None, lose=True, tracked_before=1):
    dc = DriftCovariance(CovarianceConfig(offset_scale=False))
    dc.update(make_T(np.eye(3), [0, 0, 0.0]), ZERO, True)
    for k in range(tracked_before):
        dc.update(make_T(np.eye(3), [0, 0, 1.0 + k]), np.diag([1e-4] * 6), True)
    if lose:
        dc.update(make_T(np.eye(3), [0, 0, 5.0]), NAN, False, has_estimate=False)
    kw = {} if relocalised is None else {"relocalised": relocalised}
    return dc.update(make_T(np.eye(3), [0, 0, 6.0]), np.diag([1e-4] * 6), False, **kw)[0]


@pytest.mark.parametrize("tracked_before", [0, 1])
def test_a_frame_is_not_relocalised_unless_said_and_without_a_loss_the_flag_changes_nothing(tracked_before):
    """Also right after the first pose (a loss at the second frame, or a relocalised flag on it)."""
    plain, reloc = _run(tracked_before=tracked_before), _run(relocalised=True, tracked_before=tracked_before)
    np.testing.assert_array_equal(plain, _run(relocalised=False, tracked_before=tracked_before))
    assert np.trace(reloc) < np.trace(plain)               # the uncertainty grown while lost is dropped
    np.testing.assert_array_equal(_run(relocalised=True, lose=False, tracked_before=tracked_before),
                                  _run(relocalised=False, lose=False, tracked_before=tracked_before))
