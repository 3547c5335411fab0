"""fpc_convert: real KITTI / EuRoC snippets and generated folders become bags that AnyReader opens."""
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from stereo_helpers import T0_NS, euroc_cameras, random_frames, rectified_calib, trajectory

from fpc_ros.datasets.bag import TOPIC_GT, TOPIC_LEFT, TOPIC_LEFT_INFO, TOPIC_RIGHT, TOPIC_RIGHT_INFO, TYPESTORE
from fpc_ros.datasets.bag import read_bag_sequence
from fpc_ros.datasets.convert import main
from fpc_ros.datasets.euroc import read_euroc, write_euroc
from fpc_ros.datasets.kitti import read_kitti, write_kitti


def _counts(bag):
    with AnyReader([bag], default_typestore=TYPESTORE) as r:
        return {c.topic: c.msgcount for c in r.connections}


def _same_frames(a, b):
    for (s, l, r), (s2, l2, r2) in zip(a.frames(), b.frames(), strict=True):
        assert s == s2 and np.array_equal(l, l2) and np.array_equal(r, r2)


def test_real_kitti_converts(shared_data, tmp_path, capsys):
    out = tmp_path / "kitti06"
    assert main(["kitti", str(shared_data / "kitti"), str(out), "--sequence", "06", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "36 stereo frames" in text and "36 ground-truth poses" in text and "1065 of 1101" in text
    assert _counts(out) == {TOPIC_LEFT: 36, TOPIC_RIGHT: 36, TOPIC_LEFT_INFO: 36, TOPIC_RIGHT_INFO: 36, TOPIC_GT: 36}
    src, back = read_kitti(shared_data / "kitti", "06"), read_bag_sequence(out)
    assert np.array_equal(back.calib.left.P, src.calib.left.P) and np.array_equal(back.calib.right.P, src.calib.right.P)
    assert not np.any(back.calib.left.D)
    np.testing.assert_allclose(back.ground_truth.positions, src.ground_truth.positions, rtol=0, atol=1e-12)
    _same_frames(src, back)


def test_real_euroc_converts_and_reports_missing_rows(shared_data, tmp_path, capsys):
    out = tmp_path / "v101"
    src_dir = shared_data / "euroc/V1_01_easy"
    assert main(["euroc", str(src_dir), str(out), "--storage", "sqlite3", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "22 stereo frames" in text and "22 ground-truth poses" in text and "150 report(s)" in text
    assert _counts(out) == {TOPIC_LEFT: 22, TOPIC_RIGHT: 22, TOPIC_LEFT_INFO: 22, TOPIC_RIGHT_INFO: 22, TOPIC_GT: 22}
    src = read_euroc(src_dir)
    # the cam1 rows with no image are reported (and skipped), not fatal
    assert any("cam1/data.csv line 24: image 1403715274362142976.png is missing" in s for s in src.skipped)
    assert any("cam1/data.csv line 100" in s and "has no cam0 row" in s for s in src.skipped)
    back = read_bag_sequence(out)
    for side in ("left", "right"):
        for f in ("K", "D", "R", "P"):
            assert np.array_equal(getattr(getattr(back.calib, side), f), getattr(getattr(src.calib, side), f))
    assert back.calib.left.distortion_model == "plumb_bob" and not back.calib.is_rectified
    _same_frames(src, back)


def test_start_count(shared_data, tmp_path, capsys):
    out = tmp_path / "part"
    assert main(["kitti", str(shared_data / "kitti"), str(out), "--start", "30", "--count", "10", "--no-progress"]) == 0
    assert "6 stereo frames (30..35 of 36)" in capsys.readouterr().out
    assert read_bag_sequence(out).stamps_ns.tolist() == read_kitti(shared_data / "kitti").stamps_ns[30:].tolist()


@pytest.mark.parametrize("layout", ["kitti", "euroc"])
def test_synthetic_folder_layout_is_detected(tmp_path, layout, capsys):
    stamps = T0_NS + 50_000_000 * np.arange(4)
    frames = random_frames(stamps, seed=9)
    src = tmp_path / "rendered"
    if layout == "kitti":
        write_kitti(src, "00", rectified_calib(), frames, trajectory(stamps))
    else:
        write_euroc(src, *euroc_cameras(), frames, trajectory(stamps))
    out = tmp_path / "bag"
    assert main(["synthetic", str(src), str(out), "--no-progress"]) == 0
    assert "4 stereo frames" in capsys.readouterr().out
    back = read_bag_sequence(out)
    assert back.stamps_ns.tolist() == stamps.tolist() and len(back.ground_truth) == 4
    for (s, l, r), (s2, l2, r2) in zip(back.frames(), frames):
        assert s == s2 and np.array_equal(l, l2) and np.array_equal(r, r2)


def test_errors_exit_2_with_one_line(tmp_path, capsys):
    outer, tmp_path = tmp_path, tmp_path / "src"  # the outputs lie beside the source, not inside it
    tmp_path.mkdir()
    (outer / "exists").mkdir()
    assert main(["kitti", str(tmp_path), str(outer / "exists")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "exists: output path exists" in err
    (tmp_path / "sequences" / "01").mkdir(parents=True)
    (tmp_path / "sequences" / "02").mkdir()
    assert main(["kitti", str(tmp_path), str(outer / "o")]) == 2
    assert "sequences: holds 2 sequences (01, 02); pick one with --sequence" in capsys.readouterr().err
    assert main(["kitti", str(tmp_path / "nope"), str(outer / "o")]) == 2
    assert "nope: source folder not found" in capsys.readouterr().err
    assert main(["kitti", str(tmp_path), str(outer / "o"), "--sequence", "03"]) == 2
    assert "sequences/03: KITTI sequence folder not found" in capsys.readouterr().err
    assert main(["synthetic", str(tmp_path / "sequences" / "01"), str(outer / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert "cannot tell the layout (expected mav0/ for EuRoC or sequences/ for KITTI)" in err
    assert not (outer / "o").exists()


def test_existing_output_named(tmp_path, capsys):
    (tmp_path / "exists").mkdir()
    assert main(["euroc", str(tmp_path), str(tmp_path / "exists")]) == 2
    assert "exists: output path exists" in capsys.readouterr().err


def test_help_has_example(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    assert "fpc_convert kitti ../shared/data/kitti kitti06 --sequence 06" in capsys.readouterr().out
