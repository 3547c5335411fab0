"""fpc_bench_vo: runs on the real EuRoC snippet, writes JSON + Markdown, refuses bad arguments."""
import json

from fpc_ros.eval.bench_vo import main


def test_bench_on_real_euroc_snippet(shared_data, tmp_path, capsys):
    rc = main(["--euroc", str(shared_data / "euroc" / "V1_01_easy"), "--kitti", "none",
               "--frontends", "classical,orb", "--out", str(tmp_path), "--no-progress", "--threads", "2"])
    assert rc == 0
    report = json.loads((tmp_path / "bench_vo.json").read_text())
    assert report["threads"] == 2
    res = report["datasets"]["euroc"]["results"]
    assert set(res) == {"classical", "orb"}
    # the MAV moves 3.2 mm in these frames: compare with standing still, not with an absolute bound
    from fpc_ros.datasets.euroc import read_euroc
    from test_real_accuracy import EUROC_ROT_RATIO, accuracy, zero_motion
    gt = read_euroc(shared_data / "euroc" / "V1_01_easy").ground_truth
    still = accuracy(zero_motion(gt), gt)
    for r in res.values():
        assert r["frames"] == 22 and r["tracked"] == 21 and r["n_gt"] == 22
        assert r["rpe_rot_deg"] < EUROC_ROT_RATIO * still["rpe_rot_deg"], (r["rpe_rot_deg"], still)
        assert r["ate_rmse_m"] < 0.01 and r["median_ms"]["total"] > 0
    out = capsys.readouterr().out
    assert "| classical | 21/21 |" in out and (tmp_path / "bench_vo.md").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp files left


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert main(["--frontends", "superpoint", "--out", str(tmp_path)]) == 2
    assert "error: --frontends: ['superpoint'] not in" in capsys.readouterr().err
    assert main(["--stereo-modes", "sgbm", "--euroc", "none", "--kitti", "none", "--out", str(tmp_path)]) == 2
    assert "error: stereo.mode: must be one of" in capsys.readouterr().err
    assert main(["--euroc", str(tmp_path / "missing"), "--kitti", "none", "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("error: ")
