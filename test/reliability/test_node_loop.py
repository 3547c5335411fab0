"""Acceptance: KITTI 06 (36 frames) looped 4 times through the fpc_vo node: every frame processed,
one stream reset (one WARN line) per restart of the stream."""
import pytest

pytest.importorskip("rclpy")
from node_helpers import domain_id  # noqa: E402

from fpc_ros.datasets import convert  # noqa: E402
from fpc_ros.tools import evaluate  # noqa: E402

REPO = __import__("pathlib").Path(__file__).resolve().parents[2]


def test_kitti06_looped_four_times_through_the_node(shared_data, tmp_path, monkeypatch):
    root = shared_data / "kitti"
    if not (root / "sequences" / "06" / "calib.txt").is_file():
        pytest.skip("KITTI 06 is absent")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id(70)))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    bag = tmp_path / "kitti06"
    assert convert.main(["kitti", str(root), str(bag), "--no-progress"]) == 0
    out = tmp_path / "live"
    run = evaluate.run_live(bag, "fpc_net", out, REPO / "config" / "fpc_vo.yaml", loops=4, progress=False)
    log = (out / "live_fpc_net_node.log").read_text()
    warns = [ln for ln in log.splitlines() if "pairing and odometry reset" in ln]
    print(f"node counters {run.counters}; {len(warns)} reset lines:\n" + "\n".join(warns))
    assert run.counters["processed"] == 4 * 36
    assert run.counters["stream_resets"] == 3 and len(warns) == 3
    assert all("[WARN]" in w and "stamp went back" in w for w in warns)
    assert run.counters["dropped"] == 0 and run.counters["duplicates"] == 0
