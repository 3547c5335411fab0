"""Gaps made in generated sequences (fpc_ros.eval.gaps) and the odometry's return after them.

The box scene of vo_scene (fast); the full grid over the rendered car / drone / highway sequences is
``python -m fpc_ros.eval.gaps`` (docs/vo.md, "Relocalisation after a gap")."""
import numpy as np
import pytest

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.eval import gaps
from fpc_ros.errors import InputError

import vo_scene as scene  # test/core is on sys.path (pytest prepend import mode)

W, H, FX, B = 480, 300, 340.0, 0.12
DT = 50_000_000


@pytest.fixture(scope="module")
def box_seq():
    cal = StereoCalibration.rectified(W, H, FX, FX, W / 2, H / 2, B)
    tex = scene.textures(0)
    Ts = scene.trajectory(50, speed_m=0.25)
    frames = [scene.stereo_pair(T, cal.K_rect, (W, H), B, tex) for T in Ts]
    return cal, np.arange(50, dtype=np.int64) * DT, Ts, frames


def test_make_gap_shapes_and_return_index(box_seq):
    _cal, stamps, gt, frames = box_seq
    s, g, f, ret, idx = gaps.make_gap("black_0.5s", stamps, gt, frames)
    assert idx == list(range(20, 30)) and ret == 30 and len(f) == 50
    assert all(not f[i][0].any() and not f[i][1].any() for i in idx) and f[ret][0] is frames[ret][0]
    s, g, f, ret, idx = gaps.make_gap("drop10", stamps, gt, frames)
    assert len(s) == len(g) == len(f) == 40 and idx == [] and s[ret] - s[ret - 1] == 11 * DT
    s, g, f, ret, idx = gaps.make_gap("covered", stamps, gt, frames, seed=1)
    assert len(idx) == 20 and all(f[i][1] is frames[i][1] for i in idx)  # the right camera sees on
    assert all(f[i][0].mean() < 30 for i in idx)
    s, g, f, ret, idx = gaps.make_gap("blur", stamps, gt, frames)
    assert len(idx) == gaps.BLUR_FRAMES and np.abs(np.diff(f[idx[0]][0].astype(float), axis=1)).mean() < \
        0.3 * np.abs(np.diff(frames[idx[0]][0].astype(float), axis=1)).mean()


def test_make_gap_errors_name_the_value(box_seq):
    _cal, stamps, gt, frames = box_seq
    with pytest.raises(InputError, match=r"gap: 'fog' is not one of \['black_0.5s'"):
        gaps.make_gap("fog", stamps, gt, frames)
    with pytest.raises(InputError, match="gap 'black_2s': 50 frames are too few for a gap at frame 20 of 40 frames"):
        gaps.make_gap("black_2s", stamps, gt, frames)


@pytest.mark.parametrize("frontend", ["classical", "fpc_net"])
def test_black_half_second_is_relocalised_in_the_same_frame(box_seq, frontend):
    """0.5 s of black frames: TRACKING again on the first frame back, relocalised (not re-initialised), every
    position after it within 3 sigma of the ground truth, the tracked frames' ATE under 4 cm over 12 m
    (the relocalised pose is less sure than a tracked one: 0.009 / 0.021 m against 0.006 / 0.014 m without
    the gap, classical / FPC-Net; docs/vo.md)."""
    cal, stamps, gt, frames = box_seq
    r = gaps.run_case((cal, stamps, gt, frames), "black_0.5s", frontend)
    assert r["frames_to_tracking"] == 0 and r["same_frame"] and r["relocalised"] == 1 and r["given_up"] == 0, r
    assert r["back_in_time"] and r["max_sigma_after"] <= gaps.MAX_SIGMA, r
    assert r["ate_tracked_m"] < 0.04, r


def test_score_counts_frames_to_tracking():
    class R:
        def __init__(self, status, reason="", n_rel=0, n_up=0):
            self.status, self.reason, self.n_relocalised, self.n_relocalise_given_up = status, reason, n_rel, n_up
    T, L, I = "TRACKING", "LOST", "INITIALIZING"
    res = [R(I), R(T), R(L), R(L), R(L), R(T, "relocalised", 1)]
    s = gaps.score(res, 3)
    assert s["frames_to_tracking"] == 2 and s["same_frame"] and s["relocalised"] == 1 and s["lost_frames"] == 3
    res = [R(I), R(T), R(L), R(L, "relocalisation gave up", 0, 1), R(I, "", 0, 1), R(T, "", 0, 1)]
    s = gaps.score(res, 3)
    assert s["frames_to_tracking"] == 2 and not s["same_frame"] and s["given_up"] == 1


def test_cli_checks_its_options_before_the_work(tmp_path, capsys):
    assert gaps.main(["--gaps", "fog"]) == 2
    assert "--gaps: ['fog'] not in ['black_0.5s'" in capsys.readouterr().err
    assert gaps.main(["--seeds", "a"]) == 2
    assert "--seeds: 'a' is not a comma-separated list of int" in capsys.readouterr().err
    assert gaps.main(["--frames", "5"]) == 2
    assert "--frames: must be in [40, 2000], got 5" in capsys.readouterr().err
    assert gaps.main(["--json", str(tmp_path / "no" / "x.json")]) == 2
    assert "must be a file in an existing folder" in capsys.readouterr().err
    assert gaps.main(["--set", "relocalise.no_such=1"]) == 2
    assert "--set: 'relocalise.no_such=1' is not KEY=VALUE" in capsys.readouterr().err


def test_config_takes_the_front_end_and_the_overrides():
    cfg = gaps.config("classical", ["relocalise.patch_max_lost_s=1.5", "tracking.radius_px=10"])
    assert (cfg.frontend, cfg.relocalise.patch_max_lost_s, cfg.tracking.radius_px) == ("classical", 1.5, 10.0)
    assert gaps.config("fpc_net") == gaps.OdometryConfig(frontend="fpc_net")


def test_summary_counts_the_acceptance_and_the_far_relocalisations():
    row = {"back_in_time": True, "ate_ratio": 1.2, "max_sigma_after": 2.0, "max_sigma_nogap": 3.0, "ok": True,
           "reloc_jump_m": 0.1}
    far = dict(row, back_in_time=False, ate_ratio=3.0, max_sigma_nogap=3.5, ok=False, reloc_jump_m=2.2)
    s = gaps.summary([row, far])
    assert s.startswith("1/2 TRACKING again within 3 frames in the same frame (50 %); ATE ratio <= 1.5: 1/2; "
                        "max sigma after <= 3.0: 2/2 (without the gap, over the same frames: 1/2); all three: 1/2"), s
    assert s.endswith("relocalised > 1.0 m from the run without the gap: 1/2"), s
