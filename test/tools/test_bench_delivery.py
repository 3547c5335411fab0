"""fpc_bench_delivery and fpc_bench_startup (python -m fpc_ros.tools.bench_delivery / bench_startup):
tiny end-to-end runs (domain slot 60) that print their tables, and their argument errors."""
import json

import pytest

from fpc_ros.tools import bench_delivery, bench_startup

from node_helpers import domain_id


def test_delivery_tiny_run_counts_what_the_node_input_received(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out = tmp_path / "d.json"
    rc = bench_delivery.main(["--ways", "default", "reliable", "--pairs", "5", "--width", "64", "--height", "48",
                              "--settle", "0.5", "--domain-id", str(domain_id(60)), "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "| node defaults (image_qos auto)" in text and "64x48 mono8" in text
    rows = json.loads(out.read_text())["rows"]
    assert [r["way"] for r in rows] == ["default", "reliable"]
    # small images over the project's transports, reliable: nothing is lost
    assert all(r["paired"] == 5 and r["left"] == 5 and r["right"] == 5 for r in rows), rows


def test_startup_tiny_run_reports_the_phases(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id(60)))
    out = tmp_path / "s.json"
    rc = bench_startup.main(["--runs", "1", "--frontend", "classical", "--width", "320", "--height", "240",
                             "--json", str(out)])
    assert rc == 0 and "| classical | 1 |" in capsys.readouterr().out
    run = json.loads(out.read_text())["runs"][0]
    assert 0 < run["constructed"] <= run["first_pair"] <= run["first_odom"]


@pytest.mark.parametrize("main,args,match", [
    (bench_delivery.main, ["--pairs", "0"], "argument --pairs: must be >= 1"),
    (bench_delivery.main, ["--ways", "nope"], "argument --ways: invalid choice: 'nope'"),
    (bench_startup.main, ["--runs", "0"], "argument --runs: must be >= 1"),
])
def test_bad_arguments_stop_at_parse_time(main, args, match, capsys):
    with pytest.raises(SystemExit) as e:
        main(args)
    assert e.value.code == 2 and match in capsys.readouterr().err


def test_startup_bad_node_param(capsys):
    assert bench_startup.main(["--node-param", "threads=2"]) == 2
    assert "error: --node-param 'threads=2': expected NAME:=VALUE" in capsys.readouterr().err
