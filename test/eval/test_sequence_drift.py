"""fpc_ros.eval.sequence_drift: whole-trajectory drift figures, and the multi-seed command."""
import json

import numpy as np
import pytest

from fpc_ros.core.config import OdometryConfig
from fpc_ros.errors import InputError
from fpc_ros.eval import trivial
from fpc_ros.eval.sequence_drift import (SEQUENCE_BOUNDS, apply_overrides, drift, judge, main,
                                         trajectory_errors, violations)

pytest.importorskip("fpc_ros.datasets.synthetic")


def test_overrides_by_dotted_name():
    cfg = apply_overrides(OdometryConfig(), ["input_scale=1.5", "tracking.radius_px=10", "frontend=classical"])
    assert cfg.input_scale == 1.5 and cfg.tracking.radius_px == 10.0 and cfg.frontend == "classical"
    with pytest.raises(InputError, match="--set: 'radius=3' is not KEY=VALUE"):
        apply_overrides(OdometryConfig(), ["radius=3"])
    with pytest.raises(InputError, match="input_scale: must be in"):
        apply_overrides(OdometryConfig(), ["input_scale=9"])


def test_short_run_writes_rows(tmp_path, capsys):
    out = tmp_path / "rows.json"
    assert main(["--kind", "car", "--cases", "clean", "--seeds", "1,2", "--frames", "5", "--frontend", "classical",
                 "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["seed"], r["case"]) for r in rows] == [(1, "clean"), (2, "clean")]
    assert all(r["not_tracking"] == 0 and r["trans_pct"] < 5 and r["trans_max_pct"] < 5 for r in rows), rows
    assert "classical (defaults): rotation drift mean" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--kind", "boat"], "error: kind: 'boat' is not one of"),
    (["--cases", "foggy", "--seeds", "1", "--frames", "3"], "error: case: 'foggy' is not one of"),
    (["--seeds", "a,b"], "error: --seeds: expected a comma list of integers, got 'a,b'"),
    (["--frames", "1"], "error: --frames: must be >= 2, got 1"),
    (["--set", "nope"], "error: --set: 'nope' is not KEY=VALUE"),
])
def test_bad_arguments_exit_2(capsys, args, message):
    assert main(args) == 2
    assert capsys.readouterr().err.startswith(message)


def _curve(n=201):
    """A 1 m-per-frame path (200 m) turning ever faster (0 to 0.4 deg per frame), from a pose off the origin."""
    from fpc_ros.core.geometry import make_T
    from scipy.spatial.transform import Rotation
    out = [make_T(Rotation.from_rotvec([0, 0.3, 0]).as_matrix(), [5.0, 0, -2.0])]
    for k in range(n - 1):
        out.append(out[-1] @ make_T(Rotation.from_rotvec([0, np.radians(0.4 * k / n), 0]).as_matrix(), [0, 0, 1.0]))
    return np.array(out)


def test_whole_trajectory_figures_of_the_truth_are_zero():
    gt = _curve()
    fig, bad = judge(gt.copy(), gt)
    assert not bad and fig["path_m"] == pytest.approx(200.0)
    assert all(abs(fig[k]) < 1e-4 for k in fig if k != "path_m"), fig  # arccos near 1: ~1e-7 rad


@pytest.mark.parametrize("name", sorted(trivial.TRIVIAL))
def test_every_trivial_estimate_misses_the_sequence_bounds(name):
    gt = _curve()
    fig, bad = judge(trivial.TRIVIAL[name](gt), gt)
    assert bad, (name, fig)


def test_one_frame_late_passes_the_endpoint_but_not_the_whole_trajectory():
    gt = _curve()
    late = trivial.one_frame_late(gt)
    assert 100 * drift(late, gt)[0] < 1.0            # the endpoint cannot see it (0.5 %) ...
    fig, bad = judge(late, gt)
    # ... the first frame judged (20 m, a tenth of the path, from the start) is one 1 m step off
    assert 100 / 21 - 1e-6 < fig["trans_max_pct"] < 100 / 20 + 1e-6
    assert any(b.startswith("trans_max_pct") for b in bad), bad


def test_an_estimate_wrong_everywhere_but_at_the_last_pose_fails():
    gt = _curve()
    est = gt.copy()
    est[1:-1, 0, 3] += 0.5                          # every pose but the first and last 0.5 m off
    assert drift(est, gt)[0] == pytest.approx(0.0, abs=1e-12)
    fig, bad = judge(est, gt)
    # the first frame judged (a tenth of the path, 20 m, from the start): 0.5 m over 20 m
    assert 50 / 21 - 1e-6 < fig["trans_max_pct"] < 50 / 20 + 1e-6 and bad
    assert fig["ate_m"] > 0.49 and fig["rpe_trans_m"] > 0.03


def test_scale_and_rotation_figures_over_all_frames():
    gt = _curve()
    fig = trajectory_errors(trivial.scaled(gt, 0.005), gt)
    assert fig["scale_mean_pct"] == pytest.approx(0.5) and fig["scale_max_pct"] == pytest.approx(0.5)
    assert fig["rot_max_deg_per_m"] < 1e-4 and fig["rpe_rot_deg"] < 1e-4
    assert not violations(fig, SEQUENCE_BOUNDS)       # a 0.5 % scale error is inside the 1 % bounds


def test_the_estimate_is_taken_from_its_own_first_pose():
    """A VO starts at the identity; the ground truth anywhere: the figures do not depend on it."""
    from fpc_ros.core.geometry import se3_inverse
    gt = _curve()
    est = trivial.scaled(gt, 0.03)
    a = trajectory_errors(est, gt)
    b = trajectory_errors(se3_inverse(est[0]) @ est, gt)
    assert all(a[k] == pytest.approx(b[k], abs=1e-6) for k in a), (a, b)


@pytest.mark.parametrize("est, gt, message", [
    (np.repeat(np.eye(4)[None], 3, 0), np.repeat(np.eye(4)[None], 4, 0), "must be the same"),
    (np.repeat(np.eye(4)[None], 3, 0), np.repeat(np.eye(4)[None], 3, 0), "does not move"),
])
def test_trajectory_errors_rejects_bad_input(est, gt, message):
    with pytest.raises(InputError, match=f"trajectory_errors: .*{message}"):
        trajectory_errors(est, gt)


@pytest.mark.parametrize("kind", ["car", "drone", "highway"])
def test_ground_truth_without_rendering_is_the_rendered_one(kind):
    from fpc_ros.eval.sequence_drift import ground_truth, render
    gt = ground_truth(kind, seed=1, n_frames=4)
    assert gt.shape == (4, 4, 4) and np.array_equal(gt, render(kind, "clean", seed=1, n_frames=4)[2])
    with pytest.raises(InputError, match="kind: 'boat' is not one of"):
        ground_truth("boat")
