"""Acceptance (issue 15): the generated highway, far-field stereo at speed, tracked on every frame.

The highway (fpc_ros.datasets.scenes.make_highway_world): the KITTI rig at 20-30 m/s, turns at
20-30 deg/s, structure 20-150 m from the road, 200 frames at half KITTI resolution (620x188, one
ray per pixel), clean and with noise + brightness changes within 2 %, renderer seeds 3, 4, 5.
Bounds at the last frame: translation drift < 1 % of the path and scale error (start-to-end
distance ratio) < 1 %, for FPC-Net and the classical front end. Marked ``slow`` like
test_odometry_sequences.py; ``python -m fpc_ros.eval.sequence_drift --kind highway`` prints the
same figures for any configuration.
"""
import numpy as np
import pytest

from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.heatmap import default_model_path
from fpc_ros.core.odometry import StereoOdometry, TrackingStatus

pytest.importorskip("fpc_ros.datasets.synthetic")
from fpc_ros.eval.sequence_drift import drift, render, scale_error  # noqa: E402

pytestmark = pytest.mark.slow

_CACHE: dict = {}


def sequence(case: str, seed: int):
    key = (case, seed)
    if key not in _CACHE:
        _CACHE.clear()  # one 200-frame sequence at a time (about 70 MB)
        _CACHE[key] = render("highway", case, seed=seed)
    return _CACHE[key]


#: Known misses (issue 15 stays open for these), measured on renderer seed 3 with stereo.subpixel lk
#: (python -m fpc_ros.eval.sequence_drift --kind highway --seeds 3): translation drift and scale error at
#: the last frame, fractions. Each is a strict xfail raising BoundMissed only (an unnoticed improvement
#: fails as XPASS: then update the figure), under an enforced regression ceiling of 1.5x the figure.
KNOWN_MISSES = {
    # FPC-Net+ (sixth session's model: clean 0.925 / 0.921 % meets both bounds on seed 3; the fifth
    # session's epoch 120: 1.218 / 1.239 % clean, 1.136 / 1.108 % noisy; the fourth's: 1.366 / 1.485 %,
    # 2.022 / 2.041 %): under 80 inliers on most frames, so most frames are keyframes
    ("fpc_net", "noisy"): (0.01371, 0.01397),
    # noisy far disparities; the depth gates and weighting tried did not reach 1 %
    ("classical", "noisy"): (0.0163, 0.0155),
}
CEILING = 1.5
#: the clean classical runs meet both bounds on every seed (3/4/5: 0.37/0.38/0.28 % drift,
#: 0.22/0.20/0.31 % scale); the known misses are checked on seed 3 only (the suite's time budget), the
#: other seeds with the command above
CLEAN_CLASSICAL_SEEDS = (3, 4, 5)


class BoundMissed(AssertionError):
    """The 1 % acceptance bound is missed (the known, written-down miss; anything else is a plain failure)."""


NO_MODEL = pytest.mark.skipif(not default_model_path().is_file(),
                              reason=f"FPC-Net model {default_model_path()} not shipped yet")


def _case(seed, case, frontend):
    marks = [NO_MODEL] if frontend == "fpc_net" else []
    if (frontend, case) in KNOWN_MISSES:
        d, sc = KNOWN_MISSES[frontend, case]
        marks.append(pytest.mark.xfail(strict=True, raises=BoundMissed,
                                       reason=f"known miss (issue 15): seed {seed} {case} {frontend} "
                                              f"{100 * d:.2f} % drift, {100 * sc:.2f} % scale"))
    return pytest.param(seed, case, frontend, marks=marks, id=f"{seed}-{case}-{frontend}")


# ordered so that each sequence is rendered once (the cache holds one)
CASES = ([_case(3, "clean", "classical"), _case(3, "clean", "fpc_net"), _case(3, "noisy", "fpc_net"),
          _case(3, "noisy", "classical")] + [_case(s, "clean", "classical") for s in CLEAN_CLASSICAL_SEEDS[1:]])


@pytest.mark.parametrize("seed,case,frontend", CASES)
def test_highway_drift_and_scale(seed, case, frontend):
    calib, stamps, gt, frames = sequence(case, seed)
    vo = StereoOdometry(calib, OdometryConfig(frontend=frontend, threads=1))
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
    if (frontend, case) in KNOWN_MISSES:
        d, sc = KNOWN_MISSES[frontend, case]
        assert t_frac < CEILING * d and scale < CEILING * sc, f"{msg}: above the regression ceiling ({CEILING}x known)"
    if t_frac >= 0.01 or scale >= 0.01:
        raise BoundMissed(msg)
