"""fpc_convert with --start / --count: the summary counts the frames, ground-truth poses and seconds of the range
converted (not of the whole source), and the stamp notes are about that range only."""
import numpy as np
from stereo_helpers import random_frames, random_poses, rectified_calib

from fpc_ros.core.geometry import Trajectory
from fpc_ros.datasets.bag import read_bag_sequence
from fpc_ros.datasets.convert import main
from fpc_ros.datasets.kitti import write_kitti

# 0.1 s apart, then a 2.5 s jump before the last frame
STAMPS = np.array([0, 100, 200, 300, 400, 500, 3000], dtype=np.int64) * 1_000_000


def _kitti(tmp_path):
    gt = Trajectory(STAMPS, random_poses(len(STAMPS), seed=2))
    return write_kitti(tmp_path / "k", "05", rectified_calib(), random_frames(STAMPS), gt)


def test_the_summary_is_of_the_range_converted(tmp_path, capsys):
    src = _kitti(tmp_path)
    assert main(["kitti", str(src), str(tmp_path / "bag"), "--start", "2", "--count", "3", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "3 stereo frames (2..4 of 7) from kitti_05, 3 ground-truth poses, 0.200 s of data, mcap" in text
    assert "time jump" not in text  # the jump lies after the range
    back = read_bag_sequence(tmp_path / "bag")
    assert back.stamps_ns.tolist() == STAMPS[2:5].tolist() and len(back.ground_truth) == 3


def test_a_time_jump_inside_the_range_is_reported(tmp_path, capsys, monkeypatch):
    import fpc_ros.datasets.convert as convert

    src = _kitti(tmp_path)
    monkeypatch.setattr(convert, "SHOW_SKIPPED", 1)  # as many reports shown as there are: no '... and 0 more'
    assert main(["kitti", str(src), str(tmp_path / "bag"), "--start", "3", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "4 stereo frames (3..6 of 7)" in text and "4 ground-truth poses, 2.700 s of data" in text
    assert "skipped while reading: 1 report(s)" in text and "1 time jump(s)" in text
    assert "more" not in text
    monkeypatch.setattr(convert, "SHOW_SKIPPED", 0)
    assert main(["kitti", str(src), str(tmp_path / "bag2"), "--start", "3", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "  ... and 1 more" in text and "time jump" not in text


def test_an_output_inside_the_source_is_refused_before_anything_is_written(tmp_path, capsys):
    src = _kitti(tmp_path)
    before = sorted(p.relative_to(src) for p in src.rglob("*"))
    assert main(["kitti", str(src), str(src / "bag"), "--no-progress"]) == 2
    assert "the source" in capsys.readouterr().err
    assert sorted(p.relative_to(src) for p in src.rglob("*")) == before
