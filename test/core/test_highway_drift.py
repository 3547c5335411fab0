"""Acceptance (issue 15): the generated highway, far-field stereo at speed, tracked on every frame.

The highway (fpc_ros.datasets.scenes.make_highway_world): the KITTI rig at 20-30 m/s, turns at
20-30 deg/s, structure 20-150 m from the road, 200 frames at half KITTI resolution (620x188, one
ray per pixel), clean and with noise + brightness changes within 2 %, renderer seeds 3, 4, 5.
Bounds at the last frame: translation drift < 1 % of the path and scale error (start-to-end
distance ratio) < 1 %, for FPC-Net and the classical front end; over the whole trajectory
(WHOLE_BOUNDS): the translation error under 2.5 % of the path so far at every frame past a tenth of
the path, the mean scale error under 1.5 %. Each trivial estimate of fpc_ros.eval.trivial misses one
of these on every seed's ground truth (test_bounds_reject_the_trivial_estimates; one frame late
ends 0.5 % off, inside the endpoint bound). Marked ``slow`` like
test_odometry_sequences.py; ``python -m fpc_ros.eval.sequence_drift --kind highway`` prints the
same figures for any configuration.
"""
import numpy as np
import pytest

from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.heatmap import default_model_path
from fpc_ros.core.odometry import StereoOdometry, TrackingStatus

pytest.importorskip("fpc_ros.datasets.synthetic")
from fpc_ros.eval import trivial  # noqa: E402
from fpc_ros.eval.sequence_drift import drift, ground_truth, render, scale_error, violations  # noqa: E402
from fpc_ros.eval.sequence_drift import trajectory_errors  # noqa: E402

pytestmark = pytest.mark.slow

_CACHE: dict = {}


def sequence(case: str, seed: int):
    key = (case, seed)
    if key not in _CACHE:
        _CACHE.clear()  # one 200-frame sequence at a time (about 70 MB)
        _CACHE[key] = render("highway", case, seed=seed)
    return _CACHE[key]


#: Known misses: translation drift and scale error at the last frame, fractions, by (front end, case, seed).
#: Each is a strict xfail raising BoundMissed only (an unnoticed improvement fails as XPASS: then update the
#: figure), under an enforced regression ceiling of 1.5x the figure. None since the windowed bundle
#: adjustment is on by default: every seed, case and front end meets both bounds (worst
#: 0.848 % drift, 0.742 % scale; docs/results/2026-12-17-bundle-adjustment.md). With
#: bundle.enabled false, 6 of the 24 figures were over 1 % (up to 1.634 %).
KNOWN_MISSES: dict = {}
CEILING = 1.5
SEEDS = (3, 4, 5)
#: whole-trajectory bounds. Measured (python -m fpc_ros.eval.sequence_drift --kind highway --seeds 3,4,5,
#: classical and FPC-Net, clean and noisy): max translation error over the run 0.28-1.26 %, mean scale error
#: 0.05-0.82 %; a one-frame-late estimate scores 4.8-5.0 %, a 2 % scale error 2.0 % mean scale
WHOLE_BOUNDS = {"trans_max_pct": 2.5, "scale_mean_pct": 1.5}
#: the endpoint bounds, as trajectory_errors names them (percent)
END_BOUNDS = {"trans_pct": 1.0, "scale_pct": 1.0}


class BoundMissed(AssertionError):
    """The 1 % acceptance bound is missed (the known, written-down miss; anything else is a plain failure)."""


NO_MODEL = pytest.mark.skipif(not default_model_path().is_file(),
                              reason=f"FPC-Net model {default_model_path()} not shipped yet")


def _case(seed, case, frontend):
    marks = [NO_MODEL] if frontend == "fpc_net" else []
    if (frontend, case, seed) in KNOWN_MISSES:
        d, sc = KNOWN_MISSES[frontend, case, seed]
        marks.append(pytest.mark.xfail(strict=True, raises=BoundMissed,
                                       reason=f"known miss (issue 15): seed {seed} {case} {frontend} "
                                              f"{100 * d:.2f} % drift, {100 * sc:.2f} % scale"))
    return pytest.param(seed, case, frontend, marks=marks, id=f"{seed}-{case}-{frontend}")


# ordered so that each sequence is rendered once (the cache holds one)
CASES = [_case(seed, case, fe) for seed in SEEDS for case in ("clean", "noisy") for fe in ("classical", "fpc_net")]


@pytest.mark.parametrize("seed,case,frontend", CASES)
def test_highway_drift_and_scale(seed, case, frontend):
    calib, stamps, gt, frames = sequence(case, seed)
    vo = StereoOdometry(calib, OdometryConfig(frontend=frontend, threads=2))  # threads: speed only, results identical
    res = [vo.step(int(s), l, r) for s, (l, r) in zip(stamps, frames)]
    bad = [(i, r.status.name, r.reason) for i, r in enumerate(res[1:], 1) if r.status != TrackingStatus.TRACKING]
    assert not bad, bad[:5]
    est = np.array([r.T_world_cam for r in res])
    t_frac, r_deg_m, path = drift(est, gt)
    scale = scale_error(est, gt)
    msg = (f"highway seed {seed} {case} {frontend}: path {path:.1f} m, translation drift {100 * t_frac:.3f} %, "
           f"scale error {100 * scale:.3f} %, rotation {r_deg_m:.4f} deg/m, "
           f"keyframes {sum(r.is_keyframe for r in res)}")
    print(msg)
    if (frontend, case, seed) in KNOWN_MISSES:
        d, sc = KNOWN_MISSES[frontend, case, seed]
        assert t_frac < CEILING * d and scale < CEILING * sc, f"{msg}: above the regression ceiling ({CEILING}x known)"
    whole = trajectory_errors(est, gt)
    assert not violations(whole, WHOLE_BOUNDS), (violations(whole, WHOLE_BOUNDS), msg)
    if t_frac >= 0.01 or scale >= 0.01:
        raise BoundMissed(msg)


@pytest.mark.parametrize("seed", SEEDS)
def test_bounds_reject_the_trivial_estimates(seed):
    """Stationary, constant velocity, one frame late and a 2 % scale error each miss the highway's bounds."""
    gt = ground_truth("highway", seed)
    bounds = {**WHOLE_BOUNDS, **END_BOUNDS}
    assert not violations(trajectory_errors(gt, gt), bounds)
    for name, est in trivial.trivial_estimates(gt).items():
        fig = trajectory_errors(est, gt)
        assert violations(fig, bounds), (seed, name, fig)
        if name == "one_frame_late":
            assert not violations(fig, END_BOUNDS) and violations(fig, WHOLE_BOUNDS), fig  # the endpoint cannot
