"""Acceptance: 200-frame generated sequences (fpc_ros.datasets.synthetic) tracked on every frame.

Car: KITTI-like, rectified; drone: EuRoC-like with radial-tangential distortion (raw input,
rectified by the pipeline). Clean, and with noise + brightness changes within 2 %. Judged on the
whole trajectory (fpc_ros.eval.sequence_drift.SEQUENCE_BOUNDS): translation error under 1 % of the
path travelled so far at every frame past a tenth of the path, mean scale error under 1 %, and
endpoint rotation drift < 0.01 deg/m (issue 5). The same bounds reject each trivial estimate of
fpc_ros.eval.trivial on every sequence's ground truth (test_bounds_reject_the_trivial_estimates).

Runtime: the car at half resolution (620x188 of 1241x376), the drone at full resolution (752x480:
at 376x240 the rotation drift was 0.014..0.026 deg/m, above the bound), one ray per pixel
(supersample 1), rendered once per session; each case is one 200-frame run on renderer seed 3, and
the drone's rotation bound is checked again as a mean over seeds 3-5 (one seed is one draw). Marked
``slow``: ``pytest -m "not slow"`` leaves them out. FPC-Net runs skip (with the reason) while the
shipped model file is absent; the classical heatmap runs the same back end meanwhile.

FPC-Net's drone rotation drift misses the bound (issue 5). That miss is written down, not hidden:
the figures measured with the shipped model are the constants below, the mean over seeds is a
strict xfail while the known mean is above the bound (an unnoticed improvement fails as XPASS), and
both FPC-Net drone checks enforce a regression ceiling derived from the known figure. With a new
model: measure (``python -m fpc_ros.eval.sequence_drift --kind drone --seeds 3,4,5``) and update
FPC_NET_DRONE_ROT_MEAN_DEG_M and FPC_NET_DRONE_ROT_SEED3_DEG_M; nothing else.
"""
import numpy as np
import pytest

from fpc_ros.core.config import OdometryConfig
from fpc_ros.core.heatmap import default_model_path
from fpc_ros.core.odometry import StereoOdometry, TrackingStatus

pytest.importorskip("fpc_ros.datasets.synthetic")
from fpc_ros.eval import trivial  # noqa: E402
from fpc_ros.eval.sequence_drift import SEQUENCE_BOUNDS, drift, ground_truth, judge, render  # noqa: E402

pytestmark = pytest.mark.slow

#: the target (issue 5): rotation drift of the generated sequences, deg/m
ROT_BOUND_DEG_M = 0.01
#: measured with FPC-Net+ (epoch 153, sha256 81329024...;
#: crop-Harris targets, weight average; stereo.subpixel lk; the windowed bundle adjustment on, its
#: default): drone rotation drift, mean over renderer seeds 3-5, clean and noisy (seed 3
#: clean, noisy, seed 4 ...: 0.0061 / 0.0075 / 0.0086 / 0.0050 / 0.0060 / 0.0150; with bundle.enabled false
#: 0.0074; epoch 120 (a721ab19) 0.0069, the first FPC-Net+ (37dc9cab) 0.0094, the paper model 0.0204)
FPC_NET_DRONE_ROT_MEAN_DEG_M = 0.0080
#: ... and seed 3 alone, the worse of clean / noisy (0.0075 noisy)
FPC_NET_DRONE_ROT_SEED3_DEG_M = 0.0075
#: regression ceilings: a model this much worse than the known figure fails outright
FPC_NET_DRONE_ROT_MEAN_CEILING_DEG_M = 1.5 * FPC_NET_DRONE_ROT_MEAN_DEG_M
FPC_NET_DRONE_ROT_SEED3_CEILING_DEG_M = 2.0 * FPC_NET_DRONE_ROT_SEED3_DEG_M
#: the classical heatmap front end on the same seeds, bundle adjustment on: 0.0054 / 0.0029 / 0.0061 / 0.0062 /
#: 0.0075 / 0.0079, mean 0.0060 (with bundle.enabled false 0.0116, over the bound; 0.0070
#: with stereo.subpixel parabola and no bundle adjustment)
CLASSICAL_DRONE_ROT_MEAN_DEG_M = 0.0060
#: known seed means by front end; while one does not meet the bound, its seed-mean check is a strict xfail
KNOWN_DRONE_ROT_MEAN_DEG_M = {"fpc_net": FPC_NET_DRONE_ROT_MEAN_DEG_M, "classical": CLASSICAL_DRONE_ROT_MEAN_DEG_M}


class BoundMissed(AssertionError):
    """The acceptance bound is missed (the known, written-down miss; anything else is a plain failure)."""

_CACHE: dict = {}


def sequence(kind: str, case: str, seed: int = 3):
    """(calib, stamps, gt T_world_cam (N, 4, 4), frames [(left, right)]) rendered once per session."""
    key = (kind, case, seed)
    if key not in _CACHE:
        _CACHE[key] = render(kind, case, seed=seed)
    return _CACHE[key]


_RUNS: dict = {}


def run(kind: str, case: str, frontend: str, seed: int = 3) -> list:
    """The odometry's results over a sequence, once per session (a run is deterministic; the seed-3 runs
    are shared by the per-case test and the seed mean)."""
    key = (kind, case, seed, frontend)
    if key not in _RUNS:
        calib, stamps, _gt, frames = sequence(kind, case, seed)
        vo = StereoOdometry(calib, OdometryConfig(frontend=frontend, threads=2))  # threads: speed only
        _RUNS[key] = [vo.step(int(s), l, r) for s, (l, r) in zip(stamps, frames)]
    return _RUNS[key]


NO_MODEL = pytest.mark.skipif(not default_model_path().is_file(),
                              reason=f"FPC-Net model {default_model_path()} not shipped yet")
FRONTENDS = [pytest.param("fpc_net", marks=NO_MODEL), "classical"]
def _seed_mean_param(frontend: str):
    """A front end of the seed-mean check: a known miss is a strict xfail raising BoundMissed only."""
    known = KNOWN_DRONE_ROT_MEAN_DEG_M[frontend]
    marks = [NO_MODEL] if frontend == "fpc_net" else []
    if known >= ROT_BOUND_DEG_M:
        marks.append(pytest.mark.xfail(strict=True, raises=BoundMissed,
                                       reason=f"known miss: {frontend} drone rotation drift {known} deg/m "
                                              f"mean over seeds 3-5 >= {ROT_BOUND_DEG_M}"))
    return pytest.param(frontend, marks=marks)


SEED_MEAN_FRONTENDS = [_seed_mean_param("fpc_net"), _seed_mean_param("classical")]


@pytest.mark.parametrize("frontend", FRONTENDS)
@pytest.mark.parametrize("case", ["clean", "noisy"])
@pytest.mark.parametrize("kind", ["car", "drone"])
def test_generated_sequence_drift(kind, case, frontend):
    calib, _stamps, gt, _frames = sequence(kind, case)
    assert (kind == "drone") == (not calib.is_rectified)
    res = run(kind, case, frontend)
    assert res[0].status == TrackingStatus.INITIALIZING
    bad = [(i, r.status.name, r.reason) for i, r in enumerate(res[1:], 1) if r.status != TrackingStatus.TRACKING]
    assert not bad, bad[:5]
    fig, bad = judge(np.array([r.T_world_cam for r in res]), gt,
                     {k: b for k, b in SEQUENCE_BOUNDS.items() if k != "rot_deg_per_m"})
    r_deg_m, path = fig["rot_deg_per_m"], fig["path_m"]
    print(f"{kind}/{case}/{frontend}: path {path:.1f} m, translation drift {fig['trans_pct']:.3f} % (max over the "
          f"run {fig['trans_max_pct']:.3f} %), scale error mean {fig['scale_mean_pct']:.3f} %, "
          f"rotation drift {r_deg_m:.4f} deg/m, keyframes {sum(r.is_keyframe for r in res)}")
    assert not bad, (bad, f"over {path:.1f} m")
    if kind == "drone" and frontend == "fpc_net":
        # Known miss (issue 5): this seed's FPC-Net drone runs land on either side of the bound from
        # one export (or machine) to the next, so the bound itself is judged on the seed mean below
        # (a strict xfail); here the regression ceiling is enforced.
        assert r_deg_m < FPC_NET_DRONE_ROT_SEED3_CEILING_DEG_M, \
            (f"rotation drift {r_deg_m:.4f} deg/m over {path:.1f} m: above the regression ceiling "
             f"{FPC_NET_DRONE_ROT_SEED3_CEILING_DEG_M:.4f} (known {FPC_NET_DRONE_ROT_SEED3_DEG_M})")
    else:
        assert r_deg_m < ROT_BOUND_DEG_M, f"rotation drift {r_deg_m:.4f} deg/m over {path:.1f} m"


SEEDS = (3, 4, 5)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("kind", ["car", "drone"])
def test_bounds_reject_the_trivial_estimates(kind, seed):
    """Stationary, constant velocity, one frame late and a 2 % scale error each miss SEQUENCE_BOUNDS on the
    sequences' ground truth (the endpoint alone passes some of them: the drone's scaled estimate ends 0.95 %
    off, one frame late 0.5 %)."""
    gt = ground_truth(kind, seed)
    assert not judge(gt, gt)[1]
    for name, est in trivial.trivial_estimates(gt).items():
        fig, bad = judge(est, gt)
        assert bad, (kind, seed, name, fig)


@pytest.mark.parametrize("frontend", SEED_MEAN_FRONTENDS)
def test_drone_rotation_drift_over_seeds(frontend):
    """The drone's rotation bound as a mean over three renderer seeds, clean and noisy (six runs).

    One seed's endpoint drift is one draw (docs/results/2026-12-15-generated-sequences-and-input-scale.md):
    for FPC-Net it scatters
    between 0.006 and 0.045 deg/m. A front end whose known mean meets the bound must meet it; a known
    miss (classical with stereo.subpixel lk and the bundle adjustment off) is a
    strict xfail (BoundMissed only); every front end is held under a regression ceiling of 1.5x its known
    mean."""
    rot = []
    for seed in SEEDS:
        for case in ("clean", "noisy"):
            gt = sequence("drone", case, seed)[2]
            res = run("drone", case, frontend, seed)
            assert all(r.status == TrackingStatus.TRACKING for r in res[1:]), (seed, case)
            rot.append(drift(np.array([r.T_world_cam for r in res]), gt)[1])
    mean = float(np.mean(rot))
    print(f"drone/{frontend}: rotation drift over seeds {SEEDS} clean+noisy: "
          + " ".join(f"{v:.4f}" for v in rot) + f"; mean {mean:.4f} deg/m")
    known = KNOWN_DRONE_ROT_MEAN_DEG_M[frontend]
    assert mean < 1.5 * known, \
        f"mean rotation drift {mean:.4f} deg/m: above the regression ceiling {1.5 * known:.4f} (known {known})"
    if mean >= ROT_BOUND_DEG_M:
        raise BoundMissed(f"mean rotation drift {mean:.4f} deg/m over {len(rot)} runs (bound {ROT_BOUND_DEG_M})")
