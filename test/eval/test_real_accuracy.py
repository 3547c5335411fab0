"""Accuracy on real data with bounds that trivial estimates fail.

KITTI 06 (36 frames, 41.8 m, nearly straight): ATE (SE3-aligned and from the first pose), RPE per
frame (translation, rotation), scale error over all frames (mean of |d_est / d_gt - 1|, d the
distance from the first position) and rotation per distance (KITTI-devkit segments of 20 m from
every frame, deg/100 m) for FPC-Net, the classical heatmap, SIFT and ORB, each with its preset
(config/kitti.yaml). Every bound is checked against the trivial estimates of fpc_ros.eval.trivial
(stationary, constant velocity from the first step, one frame late, 2 % scale error), made from the
ground truth: each must miss the bounds listed for it in KITTI_TRIVIAL_MISSES (and, where a metric
cannot tell it apart from a VO, pass the others: that is written down there, not hidden), as must a
time-reversed and a backwards-driving estimate.

On this snippet a constant-velocity estimate is as good as a VO on most figures (the car drives at
a nearly constant speed along a nearly straight road): it scores ATE SE3 0.054 m, RPE 0.0123 m /
0.061 deg per frame and a 0.52 % scale error, inside any bound the VOs meet with a margin. What
tells it apart is the rotation per distance: the first step's small yaw, repeated 35 times, turns
it 3.0 deg/100 m off, against 1.7 deg/100 m for the VOs.

EuRoC V1_01_easy snippet (22 frames): the MAV moves 3.2 mm in all, so an absolute bound says
nothing (a stationary estimate scores 0.9 mm), and a 2 % scale error (64 um over the snippet) is far
under the per-frame noise: the scaled estimate does not apply there. The check is against the
zero-motion estimate: the per-frame rotation error must be well under zero motion's, and the
translation error no worse than zero motion's by more than a little. Measured (preset
config/euroc.yaml): RPE rotation FPC-Net 0.0103 deg (FPC-Net+ 0.0101), classical 0.0096 deg, zero motion 0.0404 deg,
constant velocity 0.0401 deg, one frame late 0.0601 deg; RPE translation 0.20-0.21 mm for all (the VO cannot
beat standing still on translation here: the motion is under the noise).

Bounds are constants below; the figures they were set against are in KNOWN_KITTI (measured with
the shipped FPC-Net model; re-measure with a new one: docs/testing.md).
"""
import numpy as np
import pytest

from fpc_ros.core.geometry import Trajectory, se3_inverse
from fpc_ros.core.heatmap import default_model_path
from fpc_ros.errors import InputError
from fpc_ros.eval import metrics as M
from fpc_ros.eval import trivial
from fpc_ros.eval.sequence_drift import trajectory_errors
from fpc_ros.eval.vo_eval import MAX_DT_NS, load_odometry_config, run_offline

REPO_CONFIG = {"kitti": "config/kitti.yaml", "euroc": "config/euroc.yaml"}

#: KITTI 06, 36 frames, as measured (shipped model FPC-Net lite, config/kitti.yaml; the right camera's offset
#: self-calibrated: fpc_net 0.137, classical 0.158, sift 0.139 px, orb 0). ATE SE3 RMSE m, ATE from the first
#: pose RMSE m, RPE 1 frame trans m / rot deg, scale error %, rotation per distance deg/100 m. FPC-Net+
#: (fpc_net_plus.onnx) measured 0.0378, 0.2250, 0.0141, 0.0689, 0.48, 1.74.
KNOWN_KITTI = {
    "fpc_net": dict(ate_se3_m=0.0264, ate_origin_m=0.2065, rpe_trans_m=0.0122, rpe_rot_deg=0.0693,
                    scale_pct=0.36, rot_deg_per_100m=1.67),
    "classical": dict(ate_se3_m=0.0450, ate_origin_m=0.2077, rpe_trans_m=0.0139, rpe_rot_deg=0.0697,
                      scale_pct=0.21, rot_deg_per_100m=1.71),
    "orb": dict(ate_se3_m=0.2046, ate_origin_m=0.5349, rpe_trans_m=0.0374, rpe_rot_deg=0.0683,
                scale_pct=2.21, rot_deg_per_100m=1.37),
    "sift": dict(ate_se3_m=0.0381, ate_origin_m=0.2280, rpe_trans_m=0.0152, rpe_rot_deg=0.0709,
                 scale_pct=0.64, rot_deg_per_100m=1.73),
}
#: the trivial estimates on the same figures (fpc_ros.eval.trivial; None: the SE3 alignment is undefined)
KNOWN_TRIVIAL_KITTI = {
    "stationary": dict(ate_se3_m=None, ate_origin_m=24.30, rpe_trans_m=1.195, rpe_rot_deg=0.0646,
                       scale_pct=100.0, rot_deg_per_100m=3.65),
    "constant_velocity": dict(ate_se3_m=0.0543, ate_origin_m=0.2147, rpe_trans_m=0.0123, rpe_rot_deg=0.0614,
                              scale_pct=0.52, rot_deg_per_100m=3.00),
    "one_frame_late": dict(ate_se3_m=0.1964, ate_origin_m=1.178, rpe_trans_m=0.2028, rpe_rot_deg=0.0584,
                           scale_pct=7.24, rot_deg_per_100m=0.35),
    "scaled": dict(ate_se3_m=0.2482, ate_origin_m=0.4859, rpe_trans_m=0.0239, rpe_rot_deg=0.0,
                   scale_pct=2.0, rot_deg_per_100m=0.0),
}
#: issue 15's acceptance: ATE SE3 below this for FPC-Net and the classical front end
ISSUE15_ATE_SE3_M = 0.07
#: the right camera's offset KITTI 06's rectification leaves (px): shifting the right images by it minimises
#: the ATE with the estimate off (0.12-0.15 px for classical and FPC-Net, docs/vo.md); the self-calibrated
#: offset must land in this range for those two
KITTI_RIGHT_CX_RANGE = (0.07, 0.25)
#: the bounds FPC-Net, classical and SIFT must meet. Margins over the worst of the three: ATE SE3 1.5x
#: (issue 15's bound), ATE from the first pose 1.5x, RPE translation 2x, RPE rotation 1.4x, scale 1.9x,
#: rotation per distance 1.3x (and 1.3x under the constant-velocity estimate's 3.0).
KITTI_BOUNDS = dict(ate_se3_m=ISSUE15_ATE_SE3_M, ate_origin_m=0.35, rpe_trans_m=0.03, rpe_rot_deg=0.10,
                    scale_pct=1.2, rot_deg_per_100m=2.3)
#: ORB's own (its scale error, 2.2 %, is that of the scaled estimate: no bound ORB meets can reject a 2 %
#: scale error); margins 1.5x on ATE SE3 and from the first pose, 1.6x on RPE translation, 1.5x on scale
ORB_BOUNDS = dict(ate_se3_m=0.30, ate_origin_m=0.80, rpe_trans_m=0.06, rpe_rot_deg=0.10, scale_pct=3.3,
                  rot_deg_per_100m=2.3)
#: which bounds each trivial estimate misses, exactly (the others it meets). RPE rotation per frame rejects
#: none: KITTI 06's per-frame rotation (0.06 deg) is under the VOs' per-frame rotation noise (0.07 deg), so a
#: VO scores no better than any of them there; the constant-velocity estimate is rejected by the rotation
#: per distance alone (module docstring); the scaled one has exact rotations and per-frame steps 2 % long
#: (0.024 m RPE, under the 0.03 m bound).
KITTI_TRIVIAL_MISSES = {
    "stationary": {"ate_se3_m", "ate_origin_m", "rpe_trans_m", "scale_pct", "rot_deg_per_100m"},
    "constant_velocity": {"rot_deg_per_100m"},
    "one_frame_late": {"ate_se3_m", "ate_origin_m", "rpe_trans_m", "scale_pct"},
    "scaled": {"ate_se3_m", "ate_origin_m", "scale_pct"},
}
#: ... and ORB's bounds (the scaled estimate passes them: see ORB_BOUNDS)
ORB_TRIVIAL_MISSES = {
    "stationary": {"ate_se3_m", "ate_origin_m", "rpe_trans_m", "scale_pct", "rot_deg_per_100m"},
    "constant_velocity": {"rot_deg_per_100m"},
    "one_frame_late": {"ate_origin_m", "rpe_trans_m", "scale_pct"},
    "scaled": set(),
}
#: segment length of the rotation per distance (m): KITTI's shortest (100 m) is longer than the snippet
ROT_SEGMENT_M = 20.0
#: EuRoC: VO RPE rotation / zero-motion RPE rotation must stay under this; translation ratio under the other
EUROC_ROT_RATIO = 0.5
EUROC_TRANS_RATIO = 1.25
#: the trivial estimates the EuRoC comparison must reject (the scaled one does not apply: module docstring)
EUROC_TRIVIAL = ("stationary", "constant_velocity", "one_frame_late")

NO_MODEL = pytest.mark.skipif(not default_model_path().is_file(), reason="FPC-Net model not shipped")
KITTI_FRONTENDS = [pytest.param("fpc_net", marks=NO_MODEL), "classical", "orb", "sift"]
EUROC_FRONTENDS = [pytest.param("fpc_net", marks=NO_MODEL), "classical"]


def _from_origin(t: Trajectory) -> Trajectory:
    return Trajectory(t.stamps_ns, se3_inverse(t.T_world_cam[0]) @ t.T_world_cam)


def accuracy(est: Trajectory, gt: Trajectory) -> dict:
    """ATE SE3 (None when the alignment is undefined, e.g. a stationary estimate), ATE from the first
    pose (no alignment), RPE over one frame, scale error over all frames (%), rotation per distance over
    ROT_SEGMENT_M segments (deg/100 m; None when the path is shorter); all on the stamps both have."""
    e, g = M.associate(est, gt, MAX_DT_NS)
    try:
        ate_se3 = M.ate(e, g, "se3")["rmse_m"]
    except InputError:
        ate_se3 = None
    p = M.rpe(e, g, 1, "frames")
    k = M.kitti_devkit(e, g, lengths_m=(ROT_SEGMENT_M,), step_frames=1)
    whole = trajectory_errors(e.T_world_cam, g.T_world_cam)
    return dict(ate_se3_m=ate_se3, ate_origin_m=M.ate(_from_origin(e), _from_origin(g), "none")["rmse_m"],
                rpe_trans_m=p["trans_rmse_m"], rpe_rot_deg=p["rot_rmse_deg"], scale_pct=whole["scale_mean_pct"],
                rot_deg_per_100m=None if k is None else k["rot_deg_per_100m"], n=len(e))


def kitti_violations(acc: dict, bounds: dict = KITTI_BOUNDS) -> list[str]:
    """The bounds an accuracy dict misses (an undefined figure misses its bound)."""
    return [f"{k} {acc[k]} >= {b}" for k, b in bounds.items() if acc[k] is None or not acc[k] < b]


def missed(acc: dict, bounds: dict = KITTI_BOUNDS) -> set[str]:
    return {v.split()[0] for v in kitti_violations(acc, bounds)}


def zero_motion(gt: Trajectory) -> Trajectory:
    return trivial.stationary(gt)


def time_reversed(gt: Trajectory) -> Trajectory:
    return Trajectory(gt.stamps_ns, gt.T_world_cam[::-1].copy())


def backwards(gt: Trajectory) -> Trajectory:
    """The same path driven in reverse from the first pose: every relative motion inverted."""
    g = _from_origin(gt).T_world_cam
    steps = [se3_inverse(g[k]) @ g[k + 1] for k in range(len(g) - 1)]
    out = [np.eye(4)]
    for s in steps:
        out.append(out[-1] @ se3_inverse(s))
    return Trajectory(gt.stamps_ns, gt.T_world_cam[0] @ np.array(out))


@pytest.fixture(scope="module")
def kitti(shared_data):
    from fpc_ros.datasets.kitti import read_kitti
    return read_kitti(shared_data / "kitti", "06")


@pytest.fixture(scope="module")
def euroc(shared_data):
    from fpc_ros.datasets.euroc import read_euroc
    return read_euroc(shared_data / "euroc" / "V1_01_easy")


def _run(seq, dataset: str, frontend: str, full: bool = False):
    cfg, _ = load_odometry_config(REPO_CONFIG[dataset], frontend)
    run = run_offline(seq, cfg, progress=False)
    assert run.n_frames == len(seq) and run.counters["lost"] == 0, (run.counters, run.notes)
    return run if full else run.est


def bounds_of(frontend: str) -> dict:
    return ORB_BOUNDS if frontend == "orb" else KITTI_BOUNDS


@pytest.mark.parametrize("frontend", KITTI_FRONTENDS)
def test_kitti06_accuracy(kitti, frontend):
    run = _run(kitti, "kitti", frontend, full=True)
    acc = accuracy(run.est, kitti.ground_truth)
    print(f"KITTI 06 {frontend}: " + ", ".join(f"{k} {v:.4f}" for k, v in acc.items() if k != "n")
          + f", right cx offset {run.right_cx_offset_px:.3f} px")
    assert acc["n"] == 36
    bounds = bounds_of(frontend)
    assert not kitti_violations(acc, bounds), (kitti_violations(acc, bounds), "known", KNOWN_KITTI[frontend])
    if frontend in ("fpc_net", "classical"):
        assert acc["ate_se3_m"] < ISSUE15_ATE_SE3_M, (acc, "known", KNOWN_KITTI[frontend])
        lo, hi = KITTI_RIGHT_CX_RANGE
        assert lo < run.right_cx_offset_px < hi, run.right_cx_offset_px
        assert any(n.startswith("right camera offset self-calibrated: +0.1") for n in run.notes), run.notes


def test_right_cx_note_only_when_an_offset_is_in_use():
    from fpc_ros.eval.vo_eval import right_cx_note
    assert right_cx_note(None) is None and right_cx_note(0.0) is None and right_cx_note(float("nan")) is None
    assert right_cx_note(0.1234, "0.125 +- 0.025") == (
        "right camera offset self-calibrated: +0.123 px at the last frame (estimate 0.125 +- 0.025 px): the "
        "calibration leaves a disparity bias of that size (bundle.estimate_right_cx)")


@pytest.mark.parametrize("name", sorted(trivial.TRIVIAL))
def test_kitti06_bounds_reject_each_trivial_estimate(kitti, name):
    """Each trivial estimate misses exactly the bounds written down for it, of the main bounds and of ORB's."""
    gt = kitti.ground_truth
    assert not kitti_violations(accuracy(gt, gt))          # the truth itself passes ...
    acc = accuracy(trivial.TRIVIAL[name](gt), gt)           # ... a trivial estimate must not
    print(f"KITTI 06 {name}: " + ", ".join(f"{k} {v}" for k, v in acc.items()))
    assert missed(acc) == KITTI_TRIVIAL_MISSES[name], (acc, KNOWN_TRIVIAL_KITTI[name])
    assert missed(acc, ORB_BOUNDS) == ORB_TRIVIAL_MISSES[name], (acc, KNOWN_TRIVIAL_KITTI[name])


@pytest.mark.parametrize("wrong", [time_reversed, backwards])
def test_kitti06_bounds_reject_a_reversed_estimate(kitti, wrong):
    gt = kitti.ground_truth
    bad = kitti_violations(accuracy(wrong(gt), gt))
    # on translation: each misses the per-frame translation or the origin ATE bound
    assert any(b.startswith(("rpe_trans_m", "ate_origin_m")) for b in bad), bad
    assert missed(accuracy(wrong(gt), gt), ORB_BOUNDS) & {"rpe_trans_m", "ate_origin_m"}, wrong.__name__


def test_every_trivial_estimate_misses_some_bound_and_every_bound_rejects_one():
    """The written-down misses: a trivial estimate meeting every bound, or a bound rejecting none of them
    while another metric could, is a gap."""
    assert all(KITTI_TRIVIAL_MISSES.values())
    assert all(ORB_TRIVIAL_MISSES[n] for n in ORB_TRIVIAL_MISSES if n != "scaled")
    rejecting = set().union(*KITTI_TRIVIAL_MISSES.values())
    assert set(KITTI_BOUNDS) - rejecting == {"rpe_rot_deg"}  # the one that cannot (KITTI_TRIVIAL_MISSES)


def test_known_kitti_figures_are_within_the_bounds():
    """The written-down figures and the bounds agree (a bound updated without its figure fails here)."""
    for fe, known in KNOWN_KITTI.items():
        assert not kitti_violations(known, bounds_of(fe)), fe
    for name, known in KNOWN_TRIVIAL_KITTI.items():
        assert missed(known) == KITTI_TRIVIAL_MISSES[name], name
        assert missed(known, ORB_BOUNDS) == ORB_TRIVIAL_MISSES[name], name


def euroc_verdict(est: Trajectory, gt: Trajectory) -> tuple[bool, dict, dict]:
    """(passes, accuracy of est, accuracy of the zero-motion estimate) of the EuRoC comparison."""
    a, z = accuracy(est, gt), accuracy(zero_motion(gt), gt)
    ok = (a["rpe_rot_deg"] < EUROC_ROT_RATIO * z["rpe_rot_deg"]
          and a["rpe_trans_m"] < EUROC_TRANS_RATIO * z["rpe_trans_m"])
    return ok, a, z


@pytest.mark.parametrize("frontend", EUROC_FRONTENDS)
def test_euroc_beats_the_zero_motion_estimate(euroc, frontend):
    ok, a, z = euroc_verdict(_run(euroc, "euroc", frontend), euroc.ground_truth)
    print(f"EuRoC {frontend}: RPE rot {a['rpe_rot_deg']:.4f} deg (zero motion {z['rpe_rot_deg']:.4f}), "
          f"trans {1e3 * a['rpe_trans_m']:.3f} mm (zero motion {1e3 * z['rpe_trans_m']:.3f})")
    assert a["n"] == 22 and ok, (a, z)


@pytest.mark.parametrize("wrong", [trivial.TRIVIAL[n] for n in EUROC_TRIVIAL] + [time_reversed, backwards])
def test_euroc_check_rejects_trivial_and_reversed_estimates(euroc, wrong):
    gt = euroc.ground_truth
    assert euroc_verdict(gt, gt)[0]
    assert not euroc_verdict(wrong(gt), gt)[0], wrong.__name__
