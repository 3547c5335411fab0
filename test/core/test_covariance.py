"""core.covariance: the accumulated pose covariance grows with the distance travelled, the motion
covariance does not carry the anchor's, lost frames add their own; and (slow) the position NEES
against the exact ground truth of the generated car and drone sequences lies in the 95 % chi-square
band on most frames."""
import numpy as np
import pytest

from fpc_ros.core.covariance import (CovarianceConfig, DriftCovariance, adjoint, frame_inputs, offset_scale_sensitivity,
                                     position_nees, transport)
from fpc_ros.core.geometry import make_T, se3_inverse
from fpc_ros.errors import InputError

#: chi-square with 3 degrees of freedom: the 2.5 % and 97.5 % quantiles (95 % two-sided band)
CHI2_3_LO, CHI2_3_HI = 0.2158, 9.3484


def _rz(deg):
    a = np.deg2rad(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def test_adjoint_composes_like_the_poses():
    A, B = make_T(_rz(20), [1.0, 2.0, 0.5]), make_T(_rz(-50), [0.3, -1.0, 2.0])
    np.testing.assert_allclose(adjoint(A @ B), adjoint(A) @ adjoint(B), atol=1e-12)
    S = np.diag([1, 2, 3, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(transport(S, np.eye(4)), S)


def test_position_uncertainty_grows_with_distance_and_rotation_lever_arm():
    C = np.diag([1e-6] * 3 + [1e-8] * 3)  # 1 mm, 0.1 mrad per frame
    dc = DriftCovariance(CovarianceConfig(frame_scale=1.0))
    S0, m0 = dc.update(np.eye(4), np.full((6, 6), np.nan), True)
    assert not S0.any() and m0 is None  # the origin is exact
    traces = []
    for k in range(1, 101):  # 1 m per frame along z (the optical axis), every frame a keyframe
        S, motion = dc.update(make_T(np.eye(3), [0, 0, float(k)]), C, True)
        traces.append(np.trace(S[:3, :3]))
        # the motion between two frames: their own two covariances, not the accumulated one
        np.testing.assert_allclose(np.trace(motion[:3, :3]), 2 * np.trace(C[:3, :3]), rtol=0.1 if k > 1 else 1.0)
    traces = np.array(traces)
    assert np.all(np.diff(traces) > 0)
    # rotation uncertainty over the lever arm: lateral variance grows faster than linearly in distance
    assert traces[99] / traces[49] > 2.5
    assert np.sqrt(traces[-1]) > 30 * np.sqrt(np.trace(C[:3, :3]))  # far beyond one frame's millimetres


def test_frames_within_a_keyframe_share_its_uncertainty():
    C = np.diag([1e-6] * 3 + [1e-8] * 3)
    dc = DriftCovariance(CovarianceConfig(frame_scale=1.0))
    dc.update(np.eye(4), np.full((6, 6), np.nan), True)
    for k in range(1, 5):
        S_kf, _ = dc.update(make_T(np.eye(3), [0, 0, float(k)]), C, True)
    S_a, _ = dc.update(make_T(np.eye(3), [0, 0, 5.0]), C, False)
    S_b, _ = dc.update(make_T(np.eye(3), [0, 0, 5.1]), C, False)
    # no keyframe: both are the anchor's uncertainty plus their own, not a sum over frames
    assert np.trace(S_b) < np.trace(S_kf) + 1.5 * np.trace(C) and abs(np.trace(S_b) - np.trace(S_a)) < np.trace(C)


def test_lost_frames_add_their_own_uncertainty():
    cfg = CovarianceConfig(frame_scale=1.0, lost_sigma_m=0.2, lost_sigma_rad=0.05)
    dc = DriftCovariance(cfg)
    dc.update(np.eye(4), np.full((6, 6), np.nan), True)
    S, m = dc.update(make_T(np.eye(3), [0, 0, 1.0]), np.full((6, 6), np.nan), False, has_estimate=False)
    assert m is None
    np.testing.assert_allclose(np.diag(S)[:3], [0.04] * 3)
    np.testing.assert_allclose(np.diag(S)[3:], [0.0025] * 3)
    dc.reset()
    S, _ = dc.update(np.eye(4), np.eye(6), True)
    assert not S.any()


@pytest.mark.parametrize("field", ["frame_scale", "lost_sigma_m", "lost_sigma_rad"])
def test_config_refuses_non_positive_values(field):
    with pytest.raises(InputError, match=f"covariance.{field}: must be a finite number > 0, got 0"):
        CovarianceConfig(**{field: 0})


@pytest.mark.parametrize("value", [-0.5, float("nan"), True])
def test_config_refuses_a_bad_principal_point_sigma(value):
    with pytest.raises(InputError, match="covariance.principal_point_sigma_px: must be a finite number >= 0"):
        CovarianceConfig(principal_point_sigma_px=value)


def test_config_refuses_a_non_bool_offset_scale_and_a_boresight_without_focal_length():
    with pytest.raises(InputError, match="covariance.offset_scale: must be true or false, got 'yes'"):
        CovarianceConfig(offset_scale="yes")
    with pytest.raises(InputError, match="principal_point_sigma_px > 0 needs focal_px"):
        DriftCovariance(CovarianceConfig(principal_point_sigma_px=1.0))
    with pytest.raises(InputError, match="DriftCovariance.focal_px: expected two finite numbers > 0"):
        DriftCovariance(focal_px=(500.0, 0.0))


def test_offset_scale_sensitivity_is_depth_over_f_b():
    """Landmarks all at depth Z: a 1 px offset scales their depths, and the motion, by Z / (f b)."""
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-5, 5, (50, 2)), np.full(50, 20.0)]
    assert offset_scale_sensitivity(X, 700.0, 700.0 * 0.5) == pytest.approx(20.0 / 350.0)
    # near landmarks say more about a translation than far ones: the sensitivity lies between, nearer the near
    X2 = np.r_[np.c_[X[:, :2], np.full(50, 5.0)], X]
    k = offset_scale_sensitivity(X2, 700.0, 350.0)
    assert 5.0 / 350 < k < 0.5 * (5.0 + 20.0) / 350
    assert np.isnan(offset_scale_sensitivity(np.zeros((0, 3)), 700.0, 350.0))
    assert np.isnan(offset_scale_sensitivity(-X, 700.0, 350.0))  # behind the camera: none


def _straight_run(dc, n=50, step_m=1.0, right_cx=(0.0, 0.0, 0.0), k=0.01):
    C = np.diag([1e-8] * 3 + [1e-12] * 3)
    dc.update(np.eye(4), np.full((6, 6), np.nan), True)
    for i in range(1, n + 1):
        S, m = dc.update(make_T(np.eye(3), [0, 0, step_m * i]), C, i % 5 == 0, right_cx=right_cx, scale_per_px=k)
    return S, m


def test_the_offset_uncertainty_is_a_scale_error_along_the_path():
    """50 m along the optical axis at 0.01 / px: an offset known to +-0.1 px is a 0.1 % scale error, 0.05 m
    along z at the end; one estimated at 0.2 px but not applied adds its 0.2 px (0.1 m); the path's
    sideways directions stay as they were; and without the offset's inputs, or with offset_scale off,
    nothing is added."""
    S0, _ = _straight_run(DriftCovariance(CovarianceConfig(offset_scale=False)), right_cx=(0.1, 0.1, 0.1))
    S1, m1 = _straight_run(DriftCovariance(), right_cx=(0.1, 0.1, 0.1))
    assert np.sqrt(S1[2, 2] - S0[2, 2]) == pytest.approx(0.05, rel=1e-6)
    np.testing.assert_allclose(S1[:2, :2], S0[:2, :2], atol=1e-15)
    S2, _ = _straight_run(DriftCovariance(), right_cx=(0.0, 0.2, 0.1))
    assert np.sqrt(S2[2, 2] - S0[2, 2]) == pytest.approx(np.hypot(0.1, 0.05), rel=1e-6)
    S3, m3 = _straight_run(DriftCovariance(), right_cx=None)
    np.testing.assert_array_equal(S3, S0)
    np.testing.assert_array_equal(m1, m3)  # the motion between two frames: unchanged (its scale error is second order)
    S4, _ = _straight_run(DriftCovariance(), right_cx=(0.1, 0.1, 0.1), k=float("nan"))
    np.testing.assert_allclose(S4, S0, atol=1e-15)


def test_the_principal_point_sigma_turns_the_path_about_the_start():
    """sigma 1 px at f 500 px is a 2 mrad boresight error: 0.1 m sideways and vertically after 50 m along
    the view, nothing along it; and it does not enter the chain (a lost frame carries the chain only)."""
    S0, _ = _straight_run(DriftCovariance(CovarianceConfig(offset_scale=False)))
    dc = DriftCovariance(CovarianceConfig(offset_scale=False, principal_point_sigma_px=1.0), focal_px=(500.0, 500.0))
    S1, _ = _straight_run(dc)
    d = np.sqrt(np.diag(S1 - S0)[:3])
    np.testing.assert_allclose(d, [0.1, 0.1, 0.0], atol=1e-9)
    # expressed in the current camera: after a 90 deg turn about y the sideways error is along the camera's z
    T = make_T(np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]]), [0, 0, 50.0])
    S2, _ = dc.update(T, np.diag([1e-8] * 3 + [1e-12] * 3), False)
    assert S2[2, 2] == pytest.approx(0.01, rel=1e-3) and S2[0, 0] < 1e-3


def test_frame_inputs_read_a_frame_result():
    from types import SimpleNamespace
    r = SimpleNamespace(landmarks_cam=np.array([[1.0, 0.5, 10.0], [-2.0, 1.0, 10.0]], np.float32),
                        right_cx_offset_px=0.125, right_cx_estimate_px=0.13, right_cx_sigma_px=0.02)
    K = np.array([[700.0, 0, 600], [0, 700, 180], [0, 0, 1]])
    out = frame_inputs(r, K, 0.5)
    assert out["right_cx"] == (0.125, pytest.approx(0.13), pytest.approx(0.02))
    assert out["scale_per_px"] == pytest.approx(10.0 / 350.0, rel=1e-6)


def test_position_nees_of_a_known_error():
    S = np.diag([0.01, 0.04, 0.09, 1, 1, 1])
    T = make_T(_rz(90), [1.0, 0, 0])  # camera x -> world y
    # error 0.2 m along world y = camera x (sigma 0.1): NEES 4
    assert position_nees(T, S, [1.0, -0.2, 0]) == pytest.approx(4.0)


def test_the_odometry_reports_the_landmark_covariance_and_its_sigmas_scale_it(car_seq_small):
    """pose.covariance 'landmarks' (default) against 'residuals' on the same frames: the tracking is the
    same, the landmark model is larger (it carries the stereo depth uncertainty), and doubling both of
    its sigmas (pixel and disparity) quadruples it exactly."""
    import dataclasses

    from fpc_ros.core.config import OdometryConfig, PoseConfig
    from fpc_ros.core.odometry import StereoOdometry, TrackingStatus

    assert PoseConfig().covariance == "landmarks"
    base = OdometryConfig(frontend="classical", threads=1)
    cfgs = {"landmarks": base,
            "residuals": dataclasses.replace(base, pose=dataclasses.replace(base.pose, covariance="residuals")),
            "double": dataclasses.replace(base, pose=dataclasses.replace(
                base.pose, disparity_sigma_px=2 * base.pose.disparity_sigma_px,
                measurement_sigma_px=2 * base.pose.measurement_sigma_px))}
    out = {}
    for name, cfg in cfgs.items():
        vo = StereoOdometry(car_seq_small.calib, cfg)
        out[name] = [vo.step(int(s), lf, rf) for s, lf, rf in list(car_seq_small.frames())[:8]]
    tracked = 0
    for a, b, c in zip(out["landmarks"], out["residuals"], out["double"]):
        np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
        np.testing.assert_array_equal(a.T_world_cam, c.T_world_cam)
        if a.status != TrackingStatus.TRACKING:
            continue
        tracked += 1
        assert np.all(np.linalg.eigvalsh(a.covariance) > 0) and np.all(np.linalg.eigvalsh(b.covariance) > 0)
        assert np.trace(a.covariance[:3, :3]) > np.trace(b.covariance[:3, :3])
        np.testing.assert_allclose(c.covariance, 4 * a.covariance, rtol=1e-9)
    assert tracked >= 6


# --- the generated sequences (slow) ---------------------------------------------------------------
def nees_run(kind: str, frontend: str = "fpc_net", seed: int = 3, cov: CovarianceConfig | None = None):
    """Per-frame position NEES (frames 1..N-1) of one 200-frame clean run with the defaults (the run shared
    with test_odometry_sequences, which tracks the same sequence with the same configuration)."""
    from fpc_ros.core.config import OdometryConfig
    from fpc_ros.core.odometry import StereoOdometry, TrackingStatus
    from test_odometry_sequences import run, sequence

    calib, _stamps, gt, _frames = sequence(kind, "clean", seed)
    vo = StereoOdometry(calib, OdometryConfig(frontend=frontend, threads=2))  # its K, baseline and rectification
    dc = DriftCovariance(cov, (vo.K[0, 0], vo.K[1, 1]))
    g = se3_inverse(gt[0]) @ gt
    out = []
    for k, r in enumerate(run(kind, "clean", frontend, seed)):
        # with the right camera offset's uncertainty, as fpc_ros.eval.nees feeds it
        S, _m = dc.update(r.T_world_cam, r.covariance, r.is_keyframe, r.status != TrackingStatus.LOST,
                          **frame_inputs(r, vo.K, vo.baseline_m, vo.calib.left.R))
        if k > 0:
            out.append(position_nees(r.T_world_cam, S, g[k][:3, 3]))
    return np.array(out)


class BoundMissed(AssertionError):
    """The NEES acceptance is missed (a known, written-down miss; anything else is a plain failure)."""


def _model_sha() -> str | None:
    """First 8 hex digits of the shipped FPC-Net model's sha256 (None without one)."""
    import hashlib

    from fpc_ros.core.heatmap import default_model_path
    p = default_model_path()
    return hashlib.sha256(p.read_bytes()).hexdigest()[:8] if p.is_file() else None


#: Known misses: (kind, front end, model sha256 prefix or None) -> (fraction of frames inside the band, median
#: NEES), each a strict xfail under an enforced ceiling. None with the bundle adjustment on, frame_scale 0.7 and
#: the offset's scale term: the shipped e153 and classical pass on car and drone (seeds 3 and 4; docs/vo.md,
#: "Pose covariance"), and so does the earlier FPC-Net+ a721ab19, whose car seed 3 miss with the adjustment off
#: (64 %, median 0.38 at frame_scale 2.5) was 97 %, 2.61 with it on (without the offset term).
KNOWN_NEES_MISSES: dict = {}

_NO_MODEL = pytest.mark.skipif(_model_sha() is None, reason="FPC-Net model not shipped")


def _nees_param(kind: str, frontend: str):
    known = KNOWN_NEES_MISSES.get((kind, frontend, _model_sha() if frontend == "fpc_net" else None))
    marks = [_NO_MODEL] if frontend == "fpc_net" else []
    if known is not None:
        marks.append(pytest.mark.xfail(
            strict=True, raises=BoundMissed, reason=f"known miss: {kind}/{frontend} NEES inside the band on "
            f"{100 * known[0]:.0f} % of frames, median {known[1]} (underconfident)"))
    return pytest.param(kind, frontend, marks=marks, id=f"{kind}-{frontend}")


@pytest.mark.slow
@pytest.mark.parametrize("kind, frontend", [_nees_param(k, f) for k in ("car", "drone")
                                            for f in ("fpc_net", "classical")])
def test_position_nees_in_the_chi_square_band_on_most_frames(kind, frontend):
    ne = nees_run(kind, frontend)
    inside = float(np.mean((ne > CHI2_3_LO) & (ne < CHI2_3_HI)))
    med = float(np.median(ne))
    print(f"{kind}/{frontend}: position NEES inside the 95 % band on {100 * inside:.0f} % of {len(ne)} frames, "
          f"median {med:.2f}, mean {ne.mean():.2f} (3 for a consistent estimate)")
    known = KNOWN_NEES_MISSES.get((kind, frontend, _model_sha() if frontend == "fpc_net" else None))
    if known is not None:  # regression ceiling of the known miss, enforced
        assert inside >= known[0] - 0.1 and med > 0.5 * known[1], (inside, med, "known", known)
    # mostly inside the band, and neither over- nor under-confident overall: the median near chi-square(3)'s 2.37
    if not (inside >= 0.8 and 0.5 < med < 6.0):
        raise BoundMissed(f"{kind}/{frontend}: inside {inside:.3f} (>= 0.8), median {med:.2f} (0.5..6)")


def test_frame_scale_follows_the_bundle_adjustment_setting():
    """The accumulated covariance's scale was fitted separately with the bundle adjustment on and off
    (docs/vo.md): the default is the BA-on one, as is bundle.enabled's default."""
    from fpc_ros.core.config import OdometryConfig
    on, off = CovarianceConfig.for_bundle(True), CovarianceConfig.for_bundle(False)
    assert on.frame_scale == CovarianceConfig().frame_scale and off.frame_scale > 2 * on.frame_scale
    assert OdometryConfig().bundle.enabled and CovarianceConfig.for_bundle(OdometryConfig().bundle.enabled) == CovarianceConfig()
    # the scale multiplies the frame's own covariance: twice the scale, twice the accumulated covariance
    C = np.diag([1e-4, 2e-4, 3e-4, 1e-6, 2e-6, 3e-6])
    T1 = np.eye(4)
    T1[:3, 3] = [0.0, 0.0, 1.0]
    S = []
    for cfg in (on, off):
        dc = DriftCovariance(cfg)
        dc.update(np.eye(4), C, True)
        S.append(dc.update(T1, C, False)[0])
    np.testing.assert_allclose(S[1], S[0] * off.frame_scale / on.frame_scale, rtol=1e-12)
