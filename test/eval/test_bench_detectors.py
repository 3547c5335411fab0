"""fpc_bench_detectors end to end on generated photos (CI) and on the shared HPatches copy."""
import json
import re
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from fpc_ros.eval.bench_detectors import main, model_info
from fpc_ros.eval.detector_report import BEGIN, END


def _photos(folder, n=3, w=200, h=150):
    folder.mkdir()
    for k in range(n):
        rng = np.random.default_rng(k)
        img = np.full((h, w, 3), 100, np.uint8)
        for _ in range(40):
            x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
            col = tuple(int(c) for c in rng.integers(0, 255, 3))
            if rng.uniform() < 0.5:
                cv2.rectangle(img, (x, y), (x + int(rng.integers(4, 30)), y + int(rng.integers(4, 30))), col, -1)
            else:
                cv2.circle(img, (x, y), int(rng.integers(3, 15)), col, -1)
        cv2.imwrite(str(folder / f"p{k}.jpg"), cv2.GaussianBlur(img, (0, 0), 0.8))
    return folder


def test_cli_on_generated_pairs_writes_tables_json_figure_and_docs(tmp_path, capsys):
    photos = _photos(tmp_path / "photos")
    docs = tmp_path / "docs" / "benchmarks.md"
    docs.parent.mkdir()
    docs.write_text("# Benchmarks\n\nSomeone else's section.\n")
    argv = ["--photos", str(photos), "--photo-split", "all", "--synthetic-pairs", "2", "--size", "160x120",
            "--methods", "classical,harris,orb", "--top-k", "60", "--out", str(tmp_path / "out"),
            "--write-docs", str(docs), "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "Table 1" in printed and "Table 2" in printed
    res = json.loads((tmp_path / "out" / "benchmark_detectors.json").read_text())
    block = res["blocks"][0]
    assert block["name"] == "synthetic" and block["n_pairs"] == {"i": 2, "v": 2, "all": 4}
    assert set(block["repeatability"]) == {"classical", "harris", "orb"}
    rows = {(r["method"], r["matcher"]) for r in block["homography"]}
    assert rows == {("classical", "proximity"), ("classical", "proximity+align"), ("orb", "descriptors")}
    orb = [r for r in block["homography"] if r["method"] == "orb"][0]
    assert orb["desc_bytes_per_pair"] > 0
    assert all(r["desc_bytes_per_pair"] == 0 for r in block["homography"] if r["method"] == "classical")
    # Photometric-only pairs: the proximity matcher finds H = I, detections are repeated well above chance.
    rep = block["repeatability"]["classical"]["mean"]
    assert rep["i"]["3.0"] > 0.4
    prox = [r for r in block["homography"] if r["matcher"] == "proximity"][0]
    assert prox["accuracy"]["i"]["3.0"] == 1.0
    assert len(block["pairs"]) == 4 * 3
    assert (tmp_path / "out" / "benchmark_detectors.png").stat().st_size > 1000
    md = (tmp_path / "out" / "benchmark_detectors.md").read_text()
    assert "| classical |" in md and "fpc_bench_detectors --photos" in md
    text = docs.read_text()
    assert text.startswith("# Benchmarks\n\nSomeone else's section.")
    assert "fpc_bench_detectors --photos" in text and (docs.parent / "benchmarks_detectors.png").is_file()
    # A second run replaces its own section and leaves the rest alone.
    assert main(argv) == 0
    text2 = docs.read_text()
    assert text2.count(BEGIN) == 1 and text2.count(END) == 1 and "Someone else's section." in text2


def test_synthetic_runs_are_deterministic(tmp_path):
    photos = _photos(tmp_path / "photos", n=2)
    argv = ["--photos", str(photos), "--photo-split", "all", "--synthetic-pairs", "1", "--size", "128x96",
            "--methods", "shi_tomasi,fast", "--top-k", "40", "--no-progress"]
    assert main(argv + ["--out", str(tmp_path / "a")]) == 0
    assert main(argv + ["--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "benchmark_detectors.json").read_text())["blocks"][0]["repeatability"]
    b = json.loads((tmp_path / "b" / "benchmark_detectors.json").read_text())["blocks"][0]["repeatability"]
    assert [a[m]["mean"] for m in a] == [b[m]["mean"] for m in b]


SYN = ["--photos", "{photos}", "--photo-split", "all", "--synthetic-pairs", "1"]


@pytest.mark.parametrize("args, message", [
    (SYN + ["--methods", "superpoint"], "error: --methods: 'superpoint' is not one of"),
    ([], "error: nothing to run: give --hpatches, --oxford and/or --photos"),
    (SYN + ["--size", "big"], "error: --size: 'big' is not WIDTHxHEIGHT"),
    (SYN + ["--methods", "orb", "--homography", "sift"], "error: --homography: ['sift'] not in --methods"),
    (["--hpatches", "/nonexistent/hp"], "error: /nonexistent/hp: benchmark folder not found"),
    (SYN + ["--methods", "fpc_net", "--model", "/nonexistent/m.onnx"],
     "error: /nonexistent/m.onnx: model file not found"),
    (["--photos", "{photos}", "--photo-split", "test"], "error: photo split: 'test' is not 'val' or 'all'"),
    (SYN + ["--teacher-homographies", "0"], "error: teacher.n_homographies: must be >= 1, got 0"),
    (SYN + ["--teacher-kind", "fast"], "error: teacher.kind: 'fast' is not 'shi' or 'harris'"),
    (SYN + ["--methods", "fpc_net_xbig"], "error: --methods: 'fpc_net_xbig' is not one of"),
    (SYN + ["--methods", "harris", "--input-scale", "9"], "error: input_scale: must be a number in [0.25, 4.0], got 9.0"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, args, message):
    photos = _photos(tmp_path / "photos", n=1)
    argv = [a.replace("{photos}", str(photos)) for a in args] + ["--out", str(tmp_path / "out"), "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(message) and err.count("\n") == 1


def test_cli_on_shared_hpatches(shared_data, tmp_path):
    out = tmp_path / "out"
    assert main(["--hpatches", str(shared_data / "hpatches"), "--sequences", "v_wormhole",
                 "--methods", "classical,orb", "--out", str(out), "--no-progress"]) == 0
    res = json.loads((out / "benchmark_detectors.json").read_text())
    block = res["blocks"][0]
    assert block["name"] == "hpatches" and block["n_pairs"] == {"i": 0, "v": 5, "all": 5}
    assert block["repeatability"]["classical"]["mean"]["i"]["3.0"] is None
    assert 0.3 < block["repeatability"]["classical"]["mean"]["v"]["3.0"] <= 1.0
    orb = [r for r in block["homography"] if r["method"] == "orb"][0]
    assert orb["accuracy"]["v"]["8.0"] >= 0.6
    md = (out / "benchmark_detectors.md").read_text()
    assert "No illumination (i) pairs in this set" in md


def _tiny_onnx(path):
    """A stand-in FPC-Net with the shipped model's contract (image [1,1,H,W] -> heatmap logits [1,1,H/4,W/4])."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper
    k = np.array([[-1, -1, -1, -1], [-1, 3, 3, -1], [-1, 3, 3, -1], [-1, -1, -1, -1]], np.float32) * 4.0
    nodes = [helper.make_node("Conv", ["image", "w"], ["c"], strides=[4, 4]),
             helper.make_node("Abs", ["c"], ["heatmap"])]
    graph = helper.make_graph(
        nodes, "tiny", [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 1, "H", "W"])],
        [helper.make_tensor_value_info("heatmap", TensorProto.FLOAT, [1, 1, "h", "w"])],
        [helper.make_tensor("w", TensorProto.FLOAT, [1, 1, 4, 4], k.ravel())])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


def test_cli_fpc_net_path_with_a_stand_in_model(tmp_path):
    photos = _photos(tmp_path / "photos", n=2)
    model = _tiny_onnx(tmp_path / "tiny.onnx")
    out = tmp_path / "out"
    assert main(["--photos", str(photos), "--photo-split", "all", "--synthetic-pairs", "1", "--size", "160x128",
                 "--methods", "fpc_net", "--model", str(model), "--top-k", "50", "--out", str(out),
                 "--no-progress"]) == 0
    res = json.loads((out / "benchmark_detectors.json").read_text())
    assert res["model"]["path"] == str(model) and len(res["model"]["sha256"]) == 16
    block = res["blocks"][0]
    assert {(r["method"], r["matcher"]) for r in block["homography"]} == {("fpc_net", "proximity"),
                                                                          ("fpc_net", "proximity+align")}
    assert all(r["n_keypoints"] == [50, 50] for r in block["pairs"])
    assert "FPC-Net model: `tiny.onnx`" in (out / "benchmark_detectors.md").read_text()


def test_cli_input_scale_adds_a_scaled_fpc_net_method(tmp_path):
    photos = _photos(tmp_path / "photos", n=2)
    model = _tiny_onnx(tmp_path / "tiny.onnx")
    out = tmp_path / "out"
    assert main(["--photos", str(photos), "--photo-split", "all", "--synthetic-pairs", "1", "--size", "160x128",
                 "--methods", "fpc_net,harris", "--input-scale", "1.5", "--model", str(model), "--top-k", "50",
                 "--out", str(out), "--no-progress"]) == 0
    block = json.loads((out / "benchmark_detectors.json").read_text())["blocks"][0]
    assert {r["method"] for r in block["pairs"]} >= {"fpc_net", "fpc_net_x1.5", "harris"}
    assert ("fpc_net_x1.5", "proximity") in {(r["method"], r["matcher"]) for r in block["homography"]}


def test_cli_compare_model_adds_another_fpc_net_row(tmp_path, capsys):
    photos = _photos(tmp_path / "photos", n=2)
    model = _tiny_onnx(tmp_path / "tiny.onnx")
    out = tmp_path / "out"
    assert main(["--photos", str(photos), "--photo-split", "all", "--synthetic-pairs", "1", "--size", "160x128",
                 "--methods", "fpc_net", "--model", str(model), "--compare-model", f"plus={model}", "--top-k", "50",
                 "--out", str(out), "--no-progress"]) == 0
    block = json.loads((out / "benchmark_detectors.json").read_text())["blocks"][0]
    assert {r["method"] for r in block["pairs"]} == {"fpc_net", "fpc_net_plus"}
    assert ("fpc_net_plus", "proximity") in {(r["method"], r["matcher"]) for r in block["homography"]}
    md = (out / "benchmark_detectors.md").read_text().splitlines()
    # the same file gives the same repeatability figures (the last column, ms, may differ)
    row = lambda m: next(line for line in md if line.startswith(f"| {m} |")).split("|")[2:-2]  # noqa: E731
    assert row("fpc_net") == row("fpc_net_plus")
    for bad, msg in ((f"plus{model}", "expected NAME=PATH"), ("plus=/nonexistent.onnx", "is not a file"),
                     (f"x1.5={model}", "expected NAME=PATH")):
        assert main(["--photos", str(photos), "--photo-split", "all", "--synthetic-pairs", "1", "--methods", "harris",
                     "--compare-model", bad, "--out", str(out), "--no-progress"]) == 2
        assert msg in capsys.readouterr().err


def test_the_model_is_named_by_its_commit_hash_and_date_without_the_subject():
    """The report's model line quotes no commit subject (git messages hold the history)."""
    onnx = Path(__file__).resolve().parents[2] / "fpc_ros" / "models" / "fpc_net.onnx"
    info = model_info(SimpleNamespace(model=SimpleNamespace(path=onnx)))
    assert info["git_commit"] is None or re.fullmatch(r"[0-9a-f]{7,40} \d{4}-\d\d-\d\dT\S+", info["git_commit"]), \
        info["git_commit"]
