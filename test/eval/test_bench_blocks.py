"""python -m fpc_ros.eval.bench_blocks: per-block time of an ONNX model from onnxruntime's profile."""
import json

import pytest

from fpc_ros.core.heatmap import default_model_path
from fpc_ros.eval import bench_blocks


def test_block_names_follow_the_exported_modules():
    assert bench_blocks.block_of("/backbone/features.5/block/block.0/Conv_kernel_time", "Conv") == "features.5"
    assert bench_blocks.block_of("/lateral.0/Conv_output_0_nchwc_kernel_time", "Conv") == "lateral.0"
    assert bench_blocks.block_of("/head/head.1/head.1.2/Relu_kernel_time", "Relu") == "head.1"
    assert bench_blocks.block_of("/Resize_2_kernel_time", "Upsample") == "fpn Upsample"
    assert bench_blocks.block_of("ReorderOutput_token_240_kernel_time", "ReorderOutput") == "layout"


def test_profile_of_the_shipped_models(tmp_path, capsys):
    """FPC-Net+ has all 13 backbone blocks and four laterals; the shipped lite network ends at features.4."""
    out = tmp_path / "b.json"
    plus = default_model_path().parent / "fpc_net_plus.onnx"
    assert bench_blocks.main(["--model", str(plus), "--model", str(default_model_path()), "--size", "96x64",
                              "--repeats", "2", "--json", str(out)]) == 0
    both = json.loads(out.read_text())["models"]["96x64"]
    assert {"stem", "features.0", "features.12", "lateral.3", "head.4", "total"} <= set(both[plus.name])
    lite = both[default_model_path().name]
    assert {"stem", "features.4", "lateral.2", "head.4"} <= set(lite) and "features.5" not in lite
    figs = both[plus.name]
    parts = sum(v for k, v in figs.items() if k != "total")
    assert figs["total"] == pytest.approx(parts, rel=0.5)  # medians of parts need not add up exactly
    assert "| **total** |" in capsys.readouterr().out


@pytest.mark.parametrize("args, msg", [(["--size", "12x5"], "--size"), (["--size", "axb"], "WIDTHxHEIGHT"),
                                       (["--model", "nope.onnx"], "not found"), (["--threads", "0"], "--threads"),
                                       (["--json", ""], "--json")])
def test_bad_arguments_name_the_option(args, msg, capsys):
    assert bench_blocks.main(args + ["--repeats", "1"]) == 2
    assert msg in capsys.readouterr().err
