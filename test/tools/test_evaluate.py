"""fpc_eval: offline and live (replay -> fpc_vo subprocess -> record) agree; a recorded bag evaluates too."""
import json
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from evo.tools import file_interface  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402

from fpc_ros.datasets.bag import TOPIC_GT, read_bag_sequence, write_bag  # noqa: E402
from fpc_ros.errors import DatasetError, InputError  # noqa: E402
from fpc_ros.eval.metrics import read_tum  # noqa: E402
from fpc_ros.tools import evaluate, record, replay  # noqa: E402
from node_helpers import domain_id  # noqa: E402

N_FRAMES = 15


@pytest.fixture(scope="module")
def car_bag(car_seq_small, tmp_path_factory):
    return write_bag(car_seq_small, tmp_path_factory.mktemp("eval") / "car_bag", count=N_FRAMES)


def test_live_and_offline_agree_to_a_millimetre(car_bag, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id(64)))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out = tmp_path / "eval"
    rc = evaluate.main(["both", str(car_bag), "--out", str(out), "--frontend", "classical", "--rate", "2",
                        "--no-progress"])
    assert rc == 0
    doc = json.loads((out / "results.json").read_text())
    off, live = doc["runs"]
    assert (off["mode"], live["mode"]) == ("offline", "live")
    assert off["frames"] == live["frames"] == N_FRAMES
    cmp = doc["comparisons"][0]
    print(f"live vs offline: {cmp['n_common']} common frames, max position diff {cmp['max_pos_diff_mm']:.6f} mm, "
          f"max rotation diff {cmp['max_rot_diff_deg']:.6f} deg; node counters {live['counters']}")
    assert cmp["n_common"] == N_FRAMES and cmp["only_a"] == cmp["only_b"] == 0
    assert cmp["max_pos_diff_mm"] < 1.0
    assert live["counters"].get("dropped", 0) == 0
    for run in (off, live):
        m = run["metrics"]
        assert m["n_matched"] == N_FRAMES and m["ate_se3"]["rmse_m"] >= 0 and m["rpe_frame"]["n"] == N_FRAMES - 1
    # both trajectory files, readable by evo; plots and the table exist
    for stem in ("offline_classical", "live_classical"):
        ev = file_interface.read_tum_trajectory_file(str(out / f"{stem}.tum"))
        assert ev.num_poses == N_FRAMES
        assert len((out / f"{stem}.kitti").read_text().splitlines()) == N_FRAMES
    assert (out / "trajectory_top.png").stat().st_size > 1000
    assert (out / "frame_error_vs_matches.png").stat().st_size > 1000
    md = (out / "results.md").read_text()
    assert "| classical | offline | 15/15 |" in md and "| classical | live | 15/15 |" in md
    assert "classical offline vs classical live | 15 | 0 / 0 |" in capsys.readouterr().out


def test_a_bag_recorded_by_fpc_record_replays_and_evaluates(car_bag, tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id(65)))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        pub, sub = Node("src", context=ctx), Node("rec", context=ctx)
        topics = evaluate.IMAGE_TOPICS + evaluate.INFO_TOPICS + (TOPIC_GT,)
        rec = record.Recorder(sub, tmp_path / "recorded", record.RecordOptions(topics=topics))
        player = replay.Player(pub, car_bag, replay.ReplayOptions(rate=4.0, progress=False, wait_subscribers_s=5.0))
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(sub)
        end = time.monotonic() + 5
        while len(rec.subs) < len(topics) and time.monotonic() < end:
            rec.discover()
            ex.spin_once(timeout_sec=0.02)
        assert player.wait_for_subscribers() == []
        for _ in range(25):
            ex.spin_once(timeout_sec=0.02)
        t = threading.Thread(target=player.run)
        t.start()
        end = time.monotonic() + 20
        while (t.is_alive() or min(rec.summary.counts.values()) < N_FRAMES) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)
        t.join()
        player.close()
        s = rec.close()
        ex.shutdown()
        pub.destroy_node()
        sub.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert all(s.counts[k] == N_FRAMES for k in topics), s.counts
    a, b = read_bag_sequence(car_bag), read_bag_sequence(tmp_path / "recorded")
    np.testing.assert_array_equal(a.stamps_ns, b.stamps_ns)
    np.testing.assert_allclose(a.ground_truth.T_world_cam, b.ground_truth.T_world_cam)
    doc_a = evaluate.evaluate("offline", car_bag, tmp_path / "ea", ["classical"], progress=False, plots=False)
    doc_b = evaluate.evaluate("offline", tmp_path / "recorded", tmp_path / "eb", ["classical"], progress=False,
                              plots=False)
    ta, tb = read_tum(tmp_path / "ea" / "offline_classical.tum"), read_tum(tmp_path / "eb" / "offline_classical.tum")
    np.testing.assert_array_equal(ta.stamps_ns, tb.stamps_ns)
    np.testing.assert_allclose(ta.T_world_cam, tb.T_world_cam, atol=1e-9)
    assert doc_a["runs"][0]["metrics"]["ate_se3"] == pytest.approx(doc_b["runs"][0]["metrics"]["ate_se3"])


def test_bad_inputs(car_bag, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id(66)))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    assert evaluate.main(["offline", str(tmp_path / "nobag"), "--out", str(tmp_path / "o")]) == 2
    assert "error: " in capsys.readouterr().err
    with pytest.raises(InputError, match=r"nope.yaml: config file not found"):
        evaluate.evaluate("offline", car_bag, tmp_path / "o", ["classical"], config_path=tmp_path / "nope.yaml")
    with pytest.raises(InputError, match=r"mode must be offline, live or both"):
        evaluate.evaluate("sideways", car_bag, tmp_path / "o")
    bad = tmp_path / "bad.yaml"
    bad.write_text("fpc_vo:\n  ros__parameters:\n    keypoints:\n      top_k: -5\n")
    t0 = time.monotonic()
    with pytest.raises(InputError, match=r"fpc_vo exited with code"):
        evaluate.run_live(car_bag, "classical", tmp_path / "live", config_path=bad, progress=False)
    assert time.monotonic() - t0 < 60
    assert (tmp_path / "live" / "live_classical_node.log").is_file()
    with pytest.raises(DatasetError):
        evaluate.evaluate("offline", tmp_path, tmp_path / "o", ["classical"])


def test_demo_runs_end_to_end(tmp_path, monkeypatch, capsys):
    from fpc_ros import demo
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id(67)))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rc = demo.main(["--out", str(tmp_path / "demo"), "--frames", "8", "--width", "320", "--height", "96",
                    "--frontend", "classical", "--no-pairs", "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "| classical | offline | 8/8 |" in out and "| classical | live | 8/8 |" in out
    assert "classical offline vs classical live | 8 | 0 / 0 |" in out
    assert "demo done in" in out
    doc = json.loads((tmp_path / "demo" / "eval" / "results.json").read_text())
    assert doc["comparisons"][0]["max_pos_diff_mm"] < 1.0
    assert (tmp_path / "demo" / "eval" / "trajectory_top.png").is_file()
