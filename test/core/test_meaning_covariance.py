"""core/covariance.py: the right camera offset's scale error lies along the path, expressed in the current
camera's (turned, non-symmetric) axes; frame_inputs judges the offset with fx' (fx' != fy'), landmarks at
several depths weighted by their pixel radius over depth."""
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from fpc_ros.core.covariance import CovarianceConfig, DriftCovariance, frame_inputs
from fpc_ros.core.geometry import make_T

R_TURNED = cv2.Rodrigues(np.array([0.3, -0.5, 0.7]))[0]     # R != R^T
U = np.array([1.0, 2.0, 2.0]) / 3.0                          # the path's direction in the world


def _run(dc, right_cx, n=50, k=0.01):
    C = np.diag([1e-8] * 3 + [1e-12] * 3)
    dc.update(make_T(R_TURNED, [0.0, 0.0, 0.0]), np.full((6, 6), np.nan), True)
    for i in range(1, n + 1):
        S, _ = dc.update(make_T(R_TURNED, U * i), C, i % 5 == 0, right_cx=right_cx, scale_per_px=k)
    return S


def test_the_offsets_scale_error_lies_along_the_path_in_camera_axes():
    S0 = _run(DriftCovariance(CovarianceConfig(offset_scale=False)), (0.1, 0.1, 0.1))
    S1 = _run(DriftCovariance(), (0.1, 0.1, 0.1))
    D = (S1 - S0)[:3, :3]
    along = R_TURNED.T @ U                                    # the path direction in the camera
    # 50 m at 0.01 / px, offset known to 0.1 px: a 0.05 m (one sigma) error along the path, nothing across it
    np.testing.assert_allclose(D, 0.05 ** 2 * np.outer(along, along), atol=1e-12)
    np.testing.assert_allclose((S1 - S0)[3:], 0.0, atol=1e-15)


def test_frame_inputs_judge_the_offset_with_fx_and_weight_landmarks_by_pixel_radius_over_depth():
    fx, fy, b = 600.0, 450.0, 0.4
    K = np.array([[fx, 0, 320.0], [0, fy, 200.0], [0, 0, 1]])
    lm = np.array([[1.0, 0.0, 5.0], [3.0, 0.0, 20.0], [0.5, 0.0, -4.0]])   # the last one behind: ignored
    r = SimpleNamespace(landmarks_cam=lm, right_cx_offset_px=0.11, right_cx_estimate_px=0.13, right_cx_sigma_px=0.02)
    out = frame_inputs(r, K, b)
    # pixel radii 120 px at 5 m and 90 px at 20 m: weights (r / Z)^2 = 576 and 20.25; a disparity off by c
    # makes a depth Z off by c Z / (fx b)
    w = np.array([(120.0 / 5.0) ** 2, (90.0 / 20.0) ** 2])
    assert out["scale_per_px"] == pytest.approx(float(w @ [5.0, 20.0] / w.sum()) / (fx * b), rel=1e-9)
    assert out["right_cx"] == (0.11, 0.13, 0.02)


def test_a_lost_frame_carries_the_rotation_uncertainty_over_the_distance_it_coasted():
    """A keyframe whose heading is known to 0.01 rad (about y), then a frame without estimate 10 m further
    along the view: the heading error has moved it 0.1 m sideways (x), on top of the lost frame's own noise."""
    cfg = CovarianceConfig(frame_scale=1.0, offset_scale=False, lost_sigma_m=0.05, lost_sigma_rad=0.01)
    dc = DriftCovariance(cfg)
    dc.update(np.eye(4), np.full((6, 6), np.nan), True)
    C = np.diag([1e-12, 1e-12, 1e-12, 1e-12, 1e-4, 1e-12])
    dc.update(make_T(np.eye(3), [0.0, 0.0, 1.0]), C, True)
    S, motion = dc.update(make_T(np.eye(3), [0.0, 0.0, 11.0]), np.full((6, 6), np.nan), False, has_estimate=False)
    assert motion is None
    assert S[0, 0] == pytest.approx(1e-4 * 10.0 ** 2 + 0.05 ** 2, rel=1e-6)
    assert S[1, 1] == pytest.approx(0.05 ** 2, rel=1e-6)
    assert S[4, 4] == pytest.approx(1e-4 + 0.01 ** 2, rel=1e-6)
    assert S[0, 4] == pytest.approx(1e-4 * 10.0, rel=1e-6)      # the sideways error and the heading error agree


def test_the_motion_after_a_lost_frame_carries_that_frames_own_noise():
    """The twist from a frame without estimate to the next good one: the lost frame's noise (0.05 m, 0.01 rad,
    its rotation over the 1 m lever arm) plus the good frame's own covariance."""
    cfg = CovarianceConfig(frame_scale=1.0, offset_scale=False, lost_sigma_m=0.05, lost_sigma_rad=0.01)
    dc = DriftCovariance(cfg)
    C = np.diag([1e-6] * 3 + [1e-8] * 3)
    dc.update(np.eye(4), np.full((6, 6), np.nan), True)
    dc.update(make_T(np.eye(3), [0.0, 0.0, 1.0]), C, True)
    dc.update(make_T(np.eye(3), [0.0, 0.0, 2.0]), np.full((6, 6), np.nan), False, has_estimate=False)
    _, motion = dc.update(make_T(np.eye(3), [0.0, 0.0, 3.0]), C, True)
    np.testing.assert_allclose(np.diag(motion), [1e-6 + 0.05 ** 2 + 0.01 ** 2, 1e-6 + 0.05 ** 2 + 0.01 ** 2,
                                                 1e-6 + 0.05 ** 2, 1e-8 + 0.01 ** 2, 1e-8 + 0.01 ** 2,
                                                 1e-8 + 0.01 ** 2], rtol=1e-9)


def test_a_frame_whose_covariance_holds_nan_counts_as_lost():
    cfg = CovarianceConfig(frame_scale=1.0, offset_scale=False)
    C = np.diag([1e-6] * 3 + [1e-8] * 3)
    a, b = DriftCovariance(cfg), DriftCovariance(cfg)
    for dc in (a, b):
        dc.update(np.eye(4), np.full((6, 6), np.nan), True)
        dc.update(make_T(np.eye(3), [0.0, 0.0, 1.0]), C, True)
    bad = C.copy()
    bad[2, 2] = np.nan
    Sa, ma = a.update(make_T(np.eye(3), [0.0, 0.0, 2.0]), bad, False, has_estimate=True)
    Sb, mb = b.update(make_T(np.eye(3), [0.0, 0.0, 2.0]), np.full((6, 6), np.nan), False, has_estimate=False)
    assert ma is None and mb is None and np.all(np.isfinite(Sa))
    np.testing.assert_array_equal(Sa, Sb)


def test_an_offset_without_an_estimate_adds_nothing_even_where_one_is_applied():
    S0 = _run(DriftCovariance(CovarianceConfig(offset_scale=False)), (0.1, 0.1, 0.1))
    S1 = _run(DriftCovariance(), (0.1, float("nan"), 0.1))
    np.testing.assert_allclose(S1, S0, atol=1e-15)


def test_reset_forgets_everything_of_the_run_before():
    """A run with an offset, a principal point sigma, ending lost, then reset(): the next run's covariances (a loss
    and a relocalised frame among them) are a fresh instance's, whatever the first run left (origin, anchor,
    offset sums, the anchor before the loss)."""
    cfg = CovarianceConfig(principal_point_sigma_px=1.0)
    C = np.diag([1e-6] * 3 + [1e-8] * 3)

    def run(dc, R, n, lose, reloc=()):
        out = []
        dc.update(make_T(R, [5.0, 1.0, -2.0]), np.full((6, 6), np.nan), True)
        for i in range(1, n + 1):
            lost = i in lose
            out.append(dc.update(make_T(R, [5.0, 1.0, -2.0 + i]), np.full((6, 6), np.nan) if lost else C, i % 3 == 0,
                                 has_estimate=not lost, right_cx=(0.1, 0.15, 0.05), scale_per_px=0.01,
                                 relocalised=i in reloc)[0])
        return out

    used = DriftCovariance(cfg, focal_px=(500.0, 450.0))
    run(used, np.eye(3), 12, lose={11, 12})
    used.reset()
    fresh = DriftCovariance(cfg, focal_px=(500.0, 450.0))
    for a, b in zip(run(used, R_TURNED, 8, lose={1, 2}, reloc={3}), run(fresh, R_TURNED, 8, lose={1, 2}, reloc={3})):
        np.testing.assert_array_equal(a, b)
