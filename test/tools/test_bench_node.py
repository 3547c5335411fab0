"""fpc_bench_node: argument errors, and tiny end-to-end runs (domain slot 53) that print their tables."""
import json

import pytest

from node_helpers import domain_id

from fpc_ros.core.heatmap import default_model_path
from fpc_ros.tools import bench_node


def test_bad_arguments(capsys):
    assert bench_node.main(["--frames", "2"]) == 2
    assert "error: --seconds must be > 0, --frames >= 3" in capsys.readouterr().err
    if not default_model_path().is_file():
        assert bench_node.main(["--frontend", "fpc_net"]) == 2
        assert "model file not found (use --frontend classical)" in capsys.readouterr().err


def test_tiny_run_prints_rates_latency_and_threads(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out = tmp_path / "b.json"
    # a few seconds: on a loaded 2-core machine the node's first answers take seconds
    rc = bench_node.main(["--preset", "euroc", "--frontend", "classical", "--frames", "3", "--seconds", "4",
                          "--warmup", "2", "--domain-id", str(domain_id(53)), "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "2 CPU cores" in text or "CPU cores on this machine" in text
    assert "| euroc | 752x480 | 20 |" in text
    r = json.loads(out.read_text())["results"][0]
    assert r["pairs_sent"] >= 20 and r["output_hz"] > 0 and r["latency_ms_p50"] > 0
    assert r["node_threads"] > 1 and r["core_ms_mean"] > 0


def test_real_sequence_with_the_recorder_reports_delivery(shared_data, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out = tmp_path / "b.json"
    rc = bench_node.main(["--preset", "euroc_v101", "--frontend", "classical", "--frames", "4", "--seconds", "4",
                          "--warmup", "0.5", "--record", "--data", str(shared_data), "--domain-id", str(domain_id(53)), "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "fpc_record on /odom and /tf" in text and "| euroc_v101 | 20 |" in text
    r = json.loads(out.read_text())["results"][0]
    assert r["size"] == "752x480" and r["pairs_sent"] >= 20
    assert 0 < r["delivered_share"] <= 1 and 0 < r["processed_share"] <= 1
    assert r["recorded_poses"] > 0 and r["latency_ms_p99"] >= r["latency_ms_p50"] > 0
    assert r["node_processed"] >= r["recorded_poses"] - 1


def test_domain_follows_ros_domain_id():
    """The benchmark runs in the domain ROS_DOMAIN_ID names, like any ROS program."""
    assert bench_node.domain_from_env({"ROS_DOMAIN_ID": "17"}) == 17
    assert bench_node.domain_from_env({}) == 0 == bench_node.domain_from_env({"ROS_DOMAIN_ID": " "})
    for bad in ("x", "-1", "999"):
        with pytest.raises(bench_node.InputError, match=rf"ROS_DOMAIN_ID '{bad}': expected an integer in \[0, 232\]"):
            bench_node.domain_from_env({"ROS_DOMAIN_ID": bad})


def test_bad_ros_domain_id_is_a_clear_error(capsys, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "abc")
    assert bench_node.main(["--frontend", "classical", "--frames", "3"]) == 2
    assert "error: ROS_DOMAIN_ID 'abc': expected an integer" in capsys.readouterr().err
