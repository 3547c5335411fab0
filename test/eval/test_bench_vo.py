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


def test_compare_model_runs_fpc_net_on_another_file_in_the_same_run(shared_data, tmp_path, capsys):
    """--compare-model adds a row with the same front end on another ONNX file; the same file gives the
    same trajectory figures as fpc_net."""
    from fpc_ros.core.heatmap import default_model_path
    rc = main(["--euroc", str(shared_data / "euroc" / "V1_01_easy"), "--kitti", "none", "--frontends", "fpc_net",
               "--compare-model", f"again={default_model_path()}", "--out", str(tmp_path), "--no-progress"])
    assert rc == 0
    res = json.loads((tmp_path / "bench_vo.json").read_text())["datasets"]["euroc"]["results"]
    assert list(res) == ["fpc_net", "fpc_net_again"]
    for k in ("tracked", "ate_rmse_m", "rpe_trans_m", "rpe_rot_deg"):
        assert res["fpc_net"][k] == res["fpc_net_again"][k]
    assert "| fpc_net_again |" in capsys.readouterr().out
    for args, msg in ((["--compare-model", "x"], "expected NAME=PATH"),
                      (["--compare-model", "x=/nonexistent.onnx"], "is not a file"),
                      (["--frontends", "classical", "--compare-model", f"x={default_model_path()}"], "needs fpc_net")):
        assert main(args + ["--euroc", "none", "--kitti", "none", "--out", str(tmp_path)]) == 2
        assert msg in capsys.readouterr().err
