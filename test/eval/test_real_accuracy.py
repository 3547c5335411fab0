"""Accuracy on real data with bounds an incorrect estimate fails.

KITTI 06 (36 frames, 41.8 m): ATE (SE3-aligned and origin-aligned) and RPE per frame for FPC-Net,
the classical heatmap, ORB and SIFT, each with its preset (config/kitti.yaml). The same bounds are
checked against a stationary, a time-reversed and a backwards-driving estimate (made from the
ground truth itself, so the best any VO could do, played wrong): every one of them must fail.

EuRoC V1_01_easy snippet (22 frames): the MAV moves 3.2 mm in all, so an absolute bound says
nothing (a stationary estimate scores 0.9 mm). The check is against the zero-motion estimate:
the per-frame rotation error must be well under zero motion's, and the translation error no worse
than zero motion's by more than a little. Measured (this machine, preset config/euroc.yaml):
RPE rotation FPC-Net 0.0101 deg, classical 0.0096 deg, zero motion 0.0404 deg; RPE translation
0.20 mm for all, zero motion 0.20 mm (the VO cannot beat standing still on translation here: the
motion is under the noise).

Bounds are constants below; the figures they were set against are in KNOWN_KITTI (measured with
the shipped FPC-Net model; re-measure with a new one: docs/testing.md).
"""
import numpy as np
import pytest

from fpc_ros.core.geometry import Trajectory, se3_inverse
from fpc_ros.core.heatmap import default_model_path
from fpc_ros.errors import InputError
from fpc_ros.eval import metrics as M
from fpc_ros.eval.vo_eval import MAX_DT_NS, load_odometry_config, run_offline

REPO_CONFIG = {"kitti": "config/kitti.yaml", "euroc": "config/euroc.yaml"}

#: KITTI 06, 36 frames: ATE SE3 RMSE m, ATE origin-aligned RMSE m, RPE 1 frame trans m / rot deg, as measured
#: (shipped model, stereo.subpixel 'lk' default of 01ecf64)
KNOWN_KITTI = {
    # seventh session: the right camera's principal-point offset self-calibrated (bundle.estimate_right_cx,
    # its default since then; final offsets in use: fpc_net 0.125, classical 0.158, sift 0.139 px, orb 0: its
    # estimate never cleared the dead band). With it off (the sixth session's defaults): fpc_net 0.0962 /
    # 0.2773 / 0.0169 / 0.0694, classical 0.0880 / 0.2526 / 0.0140 / 0.0699, orb as now, sift 0.1186 / 0.3192 /
    # 0.0189 / 0.0714; with bundle.enabled false too: fpc_net 0.1161 / 0.2878 / 0.0210 / 0.0694, classical
    # 0.1059 / 0.2816 / 0.0165 / 0.0705, orb 0.1133 / 0.3776 / 0.0684 / 0.0806, sift 0.1193 / 0.3158 / 0.0183 / 0.0710
    "fpc_net": dict(ate_se3_m=0.0378, ate_origin_m=0.2250, rpe_trans_m=0.0141, rpe_rot_deg=0.0689),
    "classical": dict(ate_se3_m=0.0450, ate_origin_m=0.2077, rpe_trans_m=0.0139, rpe_rot_deg=0.0697),
    "orb": dict(ate_se3_m=0.2046, ate_origin_m=0.5349, rpe_trans_m=0.0374, rpe_rot_deg=0.0683),
    "sift": dict(ate_se3_m=0.0381, ate_origin_m=0.2280, rpe_trans_m=0.0152, rpe_rot_deg=0.0709),
}
#: issue 15's acceptance: ATE SE3 below this for FPC-Net and the classical front end
ISSUE15_ATE_SE3_M = 0.07
#: the right camera's offset KITTI 06's rectification leaves (px): shifting the right images by it minimises
#: the ATE with the estimate off (0.12-0.15 px for classical and FPC-Net, docs/vo.md); the self-calibrated
#: offset must land in this range for those two
KITTI_RIGHT_CX_RANGE = (0.07, 0.25)
#: the bounds every KITTI run must meet (zero motion scores: SE3 undefined, 24.3 m, 1.19 m, 0.065 deg)
KITTI_BOUNDS = dict(ate_se3_m=0.25, ate_origin_m=0.75, rpe_trans_m=0.10, rpe_rot_deg=0.15)
#: EuRoC: VO RPE rotation / zero-motion RPE rotation must stay under this; translation ratio under the other
EUROC_ROT_RATIO = 0.5
EUROC_TRANS_RATIO = 1.25

NO_MODEL = pytest.mark.skipif(not default_model_path().is_file(), reason="FPC-Net model not shipped")
KITTI_FRONTENDS = [pytest.param("fpc_net", marks=NO_MODEL), "classical", "orb", "sift"]
EUROC_FRONTENDS = [pytest.param("fpc_net", marks=NO_MODEL), "classical"]


def _from_origin(t: Trajectory) -> Trajectory:
    return Trajectory(t.stamps_ns, se3_inverse(t.T_world_cam[0]) @ t.T_world_cam)


def accuracy(est: Trajectory, gt: Trajectory) -> dict:
    """ATE SE3 (None when the alignment is undefined, e.g. a stationary estimate), ATE from the first
    pose (no alignment), RPE over one frame; all on the stamps both have."""
    e, g = M.associate(est, gt, MAX_DT_NS)
    try:
        ate_se3 = M.ate(e, g, "se3")["rmse_m"]
    except InputError:
        ate_se3 = None
    p = M.rpe(e, g, 1, "frames")
    return dict(ate_se3_m=ate_se3, ate_origin_m=M.ate(_from_origin(e), _from_origin(g), "none")["rmse_m"],
                rpe_trans_m=p["trans_rmse_m"], rpe_rot_deg=p["rot_rmse_deg"], n=len(e))


def kitti_violations(acc: dict) -> list[str]:
    """The KITTI_BOUNDS an accuracy dict misses (an undefined figure misses its bound)."""
    return [f"{k} {acc[k]} >= {b}" for k, b in KITTI_BOUNDS.items() if acc[k] is None or not acc[k] < b]


def zero_motion(gt: Trajectory) -> Trajectory:
    return Trajectory(gt.stamps_ns, np.repeat(gt.T_world_cam[:1], len(gt), axis=0))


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


@pytest.mark.parametrize("frontend", KITTI_FRONTENDS)
def test_kitti06_accuracy(kitti, frontend):
    run = _run(kitti, "kitti", frontend, full=True)
    acc = accuracy(run.est, kitti.ground_truth)
    print(f"KITTI 06 {frontend}: " + ", ".join(f"{k} {v:.4f}" for k, v in acc.items() if k != "n")
          + f", right cx offset {run.right_cx_offset_px:.3f} px")
    assert acc["n"] == 36
    assert not kitti_violations(acc), (kitti_violations(acc), "known", KNOWN_KITTI[frontend])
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


@pytest.mark.parametrize("wrong", [zero_motion, time_reversed, backwards])
def test_kitti06_bounds_reject_a_stationary_or_reversed_estimate(kitti, wrong):
    gt = kitti.ground_truth
    assert not kitti_violations(accuracy(gt, gt))          # the truth itself passes ...
    bad = kitti_violations(accuracy(wrong(gt), gt))         # ... played wrong, it must not
    assert bad, wrong.__name__
    # and on translation: each wrong estimate misses the per-frame translation or the origin ATE bound
    assert any(b.startswith(("rpe_trans_m", "ate_origin_m")) for b in bad), bad


def test_known_kitti_figures_are_within_the_bounds():
    """The written-down figures and the bounds agree (a bound updated without its figure fails here)."""
    for fe, known in KNOWN_KITTI.items():
        assert not kitti_violations(known), fe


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


@pytest.mark.parametrize("wrong", [zero_motion, time_reversed, backwards])
def test_euroc_check_rejects_a_stationary_or_reversed_estimate(euroc, wrong):
    gt = euroc.ground_truth
    assert euroc_verdict(gt, gt)[0]
    assert not euroc_verdict(wrong(gt), gt)[0], wrong.__name__
