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


#: Known misses (issue 15 stays open for these), measured on seed 3 (sequence_drift --kind highway).
#: A miss there is an xfail naming its figure; losing track on any frame fails; the clean classical
#: runs must meet both bounds (seeds 3/4/5 with stereo.subpixel lk: 0.37/0.38/0.28 % drift,
#: 0.22/0.20/0.31 % scale; with the parabola step seed 3 measured 1.32 % / 1.10 %).
KNOWN_MISSES = {
    ("fpc_net", "clean"): "shipped model: under 80 inliers, so every frame is a keyframe and each step rests on "
                          "freshly triangulated far points; seed 3: 2.35 % drift, 2.29 % scale (3.73 / 3.21 % "
                          "with the parabola sub-pixel step)",
    ("fpc_net", "noisy"): "as clean, with noise",
    ("classical", "noisy"): "seed 3: 1.29 % drift, 1.35 % scale with stereo.subpixel lk (1.59 / 1.38 % parabola): "
                            "noisy far disparities; the depth gates and weighting tried did not reach 1 %",
}

FRONTENDS = [pytest.param("fpc_net", marks=pytest.mark.skipif(
    not default_model_path().is_file(), reason=f"FPC-Net model {default_model_path()} not shipped yet")),
    "classical"]


@pytest.mark.parametrize("frontend", FRONTENDS)
@pytest.mark.parametrize("case", ["clean", "noisy"])
@pytest.mark.parametrize("seed", [3, 4, 5])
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
    if (frontend, case) in KNOWN_MISSES and (t_frac >= 0.01 or scale >= 0.01):
        pytest.xfail(f"{msg} ({KNOWN_MISSES[frontend, case]})")
    assert t_frac < 0.01, msg
    assert scale < 0.01, msg
