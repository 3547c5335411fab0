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


def test_a_lost_frame_carries_the_offsets_scale_term():
    """Three tracked frames 1 m apart along the view, k = 0.01 m / px each, offset applied 0.1 px, estimated
    0.15 +- 0.02: g = 0.03 m / px, h = 0.003 m, b = 0.15 g - h; a lost frame adds b^2 + sigma^2 g^2 along z."""
    def run(rc_lost):
        dc = DriftCovariance(CovarianceConfig(offset_scale=True))
        rc = (0.1, 0.15, 0.02)
        dc.update(make_T(np.eye(3), [0, 0, 0.0]), ZERO, True, right_cx=rc, scale_per_px=0.01)
        for z in (1.0, 2.0, 3.0):
            dc.update(make_T(np.eye(3), [0, 0, z]), np.diag([1e-6] * 6), True, right_cx=rc, scale_per_px=0.01)
        return dc.update(make_T(np.eye(3), [0, 0, 4.0]), NAN, False, has_estimate=False, right_cx=rc_lost)[0]
    with_rc, without = run((0.1, 0.15, 0.02)), run(None)
    g, h = 0.03, 0.1 * 0.03
    b = 0.15 * g - h
    expected = np.zeros((6, 6))
    expected[2, 2] = b * b + 0.02 ** 2 * g * g
    np.testing.assert_allclose(with_rc - without, expected, atol=1e-15)


def test_frame_inputs_rotate_raw_landmarks_into_the_rectified_camera():
    from types import SimpleNamespace

    from fpc_ros.core.covariance import frame_inputs, offset_scale_sensitivity
    X = np.array([[1.0, 0.5, 10.0], [-2.0, 1.0, 6.0], [3.0, -1.0, 14.0]])
    R = cv2.Rodrigues(np.array([0.0, np.radians(40.0), 0.0]))[0]
    r = SimpleNamespace(landmarks_cam=X, right_cx_offset_px=0.0, right_cx_estimate_px=0.0, right_cx_sigma_px=0.1)
    K = np.array([[700.0, 0, 600], [0, 700, 180], [0, 0, 1]])
    got = frame_inputs(r, K, 0.5, R_rect_raw=R)["scale_per_px"]
    assert got == offset_scale_sensitivity(X @ R.T, 700.0, 350.0)
    assert got != frame_inputs(r, K, 0.5)["scale_per_px"]


def test_small_focal_lengths_are_accepted_and_the_state_starts_at_zero():
    from fpc_ros.core.covariance import position_nees
    from fpc_ros.errors import InputError
    dc = DriftCovariance(focal_px=(0.5, 0.5))
    assert dc.focal_px == (0.5, 0.5)
    with pytest.raises(InputError) as e:
        DriftCovariance(focal_px=(0.0, 500.0))
    assert str(e.value) == "DriftCovariance.focal_px: expected two finite numbers > 0, got (0.0, 500.0)"
    np.testing.assert_array_equal(dc.S, ZERO)
    dc.update(np.eye(4), ZERO, True)
    dc.update(make_T(np.eye(3), [0, 0, 1.0]), np.diag([1e-4] * 6), True)
    dc.reset()
    np.testing.assert_array_equal(dc.S, ZERO)
    # a singular covariance: an error has no finite NEES
    assert position_nees(np.eye(4), ZERO, [0.1, 0, 0]) == float("inf")


def test_a_frame_without_an_estimate_is_lost_whatever_covariance_it_carries():
    """has_estimate False with a finite covariance (the last one kept): a lost frame all the same, the lost frame's
    noise added (0.05 m, 0.01 rad per axis) and no motion."""
    dc = DriftCovariance(CovarianceConfig(offset_scale=False))
    dc.update(np.eye(4), ZERO, True)
    S, motion = dc.update(np.eye(4), np.diag([1e-4] * 6), False, has_estimate=False)
    assert motion is None
    np.testing.assert_allclose(S, np.diag([0.05 ** 2] * 3 + [0.01 ** 2] * 3), rtol=1e-12, atol=0)


def test_the_offsets_scale_sensitivity_uses_every_finite_landmark_in_front():
    """A landmark with a NaN coordinate is left out and the others kept; one 0.5 m ahead counts (in front), one
    at z = 0 or behind does not: the weighted mean sum w Z / (f b) / sum w, w = f^2 (x^2 + y^2) / Z^4, by hand."""
    from fpc_ros.core.covariance import offset_scale_sensitivity
    fx, fb = 600.0, 300.0
    good = [(1.0, 0.5, 10.0), (-0.2, 0.1, 0.5), (2.0, -1.0, 6.0)]
    bad = [(np.nan, 1.0, 5.0), (0.3, np.inf, 4.0), (1.0, 1.0, 0.0), (1.0, -1.0, -3.0)]
    num = den = 0.0
    for x, y, z in good:
        w = fx * fx * (x * x + y * y) / z ** 4
        num, den = num + w * z / fb, den + w
    got = offset_scale_sensitivity(np.array(bad[:2] + good + bad[2:]), fx, fb)
    assert got == pytest.approx(num / den, rel=1e-12)
    assert np.isnan(offset_scale_sensitivity(np.array(bad), fx, fb))


def test_the_offsets_scale_sensitivity_is_computed_in_float64_for_float32_landmarks():
    """float32 landmarks (or nested lists) give the value of the same landmarks in float64, to its rounding."""
    from fpc_ros.core.covariance import offset_scale_sensitivity
    rng = np.random.default_rng(5)
    X = np.c_[rng.uniform(-5, 5, 50), rng.uniform(-2, 2, 50), rng.uniform(3, 60, 50)].astype(np.float32)
    want = offset_scale_sensitivity(X.astype(np.float64), 718.9, 386.1)
    assert offset_scale_sensitivity(X, 718.9, 386.1) == pytest.approx(want, rel=1e-14)
    assert offset_scale_sensitivity(X.astype(np.float64).tolist(), 718.9, 386.1) == want


def test_the_first_pose_is_exact_and_landmarks_on_the_view_axis_say_nothing_of_the_scale():
    """The first update returns a (6, 6) zero covariance and no motion; offset_scale_sensitivity of landmarks
    that all lie on the optical axis (image radius 0: no weight) is NaN, neither an error nor a warning."""
    from fpc_ros.core.covariance import offset_scale_sensitivity
    dc = DriftCovariance()
    S, motion = dc.update(make_T(np.eye(3), [1.0, 2.0, 3.0]), np.diag([1e-4] * 6), True)
    assert motion is None and S.shape == (6, 6) and not S.any()
    assert dc.S.shape == (6, 6) and not dc.S.any()
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")                      # no 0 / 0 on the way
        assert np.isnan(offset_scale_sensitivity(np.array([[0.0, 0.0, 5.0], [0.0, 0.0, 12.0]]), 700.0, 350.0))


def test_the_offsets_scale_sensitivity_refuses_a_focal_baseline_product_that_is_not_positive_and_finite():
    """fb_px_m 0, negative, inf or NaN: NaN; 0.5 (positive, under 1) and far landmarks whose weights sum under 1
    give the weighted mean as for any other."""
    from fpc_ros.core.covariance import offset_scale_sensitivity
    X = np.array([[0.5, 0.2, 80.0], [-0.4, 0.3, 120.0]])
    fx = 50.0
    w = fx * fx * (X[:, 0] ** 2 + X[:, 1] ** 2) / X[:, 2] ** 4
    assert w.sum() < 1e-3
    for fb in (0.0, -2.0, float("inf"), float("nan")):
        assert np.isnan(offset_scale_sensitivity(X, fx, fb)), fb
    for fb in (0.5, 25.0):
        assert offset_scale_sensitivity(X, fx, fb) == pytest.approx(np.sum(w * X[:, 2]) / (fb * w.sum()), rel=1e-12)


def test_the_offsets_term_and_the_principal_points_term_add_up():
    """With both shared errors on, the covariance is the chain plus each term as it is alone."""
    def run(offset, pp):
        dc = DriftCovariance(CovarianceConfig(offset_scale=offset, principal_point_sigma_px=pp), focal_px=(600.0, 500.0))
        rc = (0.1, 0.2, 0.03)
        dc.update(np.eye(4), ZERO, True, right_cx=rc, scale_per_px=0.02)
        S = None
        for k in range(1, 4):
            T = make_T(cv2.Rodrigues(np.array([0.0, 0.1 * k, 0.0]))[0], [0.4 * k, 0.1, 1.5 * k])
            S = dc.update(T, np.diag([1e-5] * 6), k == 2, right_cx=rc, scale_per_px=0.02)[0]
        return S
    chain = run(False, 0.0)
    both, off, pp = run(True, 2.0), run(True, 0.0), run(False, 2.0)
    assert np.abs(off - chain).max() > 1e-6 and np.abs(pp - chain).max() > 1e-6
    np.testing.assert_allclose(both, chain + (off - chain) + (pp - chain), rtol=1e-12, atol=1e-18)


def test_float32_inputs_give_the_covariances_of_the_same_values_in_float64():
    """Poses and frame covariances are read as float64 whatever their dtype: float32 ones, and the same values as
    float64, give the same accumulated and motion covariances bit for bit."""
    A = np.random.default_rng(9).normal(0, 0.01, (6, 6))
    C = (A @ A.T).astype(np.float32)
    def run(dtype):
        dc = DriftCovariance(CovarianceConfig(principal_point_sigma_px=1.0), focal_px=(700.0, 700.0))
        out = []
        for k in range(5):
            T = make_T(cv2.Rodrigues(np.array([0.1 * k, -0.05 * k, 0.2]))[0], [0.7 * k, 0.1 * k, 1.3 * k])
            S, M = dc.update(T.astype(np.float32).astype(dtype), C.astype(dtype), k % 2 == 0,
                             right_cx=(0.1, 0.15, 0.02), scale_per_px=0.01)
            out += [S] + ([] if M is None else [M])
        return out
    for a, b in zip(run(np.float32), run(np.float64)):
        np.testing.assert_array_equal(a, b)
