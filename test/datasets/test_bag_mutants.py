"""datasets/bag.py: stamp reports (a repeated stamp is not a step back), camera_info changes down to the ROI, the
errors that name a lone storage file, a failing scan and the messages read before corrupt data, and where a bag is
written (beside its destination; an error mid-write reaches the caller)."""
import copy
import shutil
import tempfile

import numpy as np
import pytest

import fpc_ros.datasets.bag as bagmod
from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.datasets.bag import (camera_info_change, camera_info_msg, open_bag, read_bag_sequence, stamp_notes,
                                  write_bag)
from fpc_ros.datasets.base import StereoSequence, in_memory_sequence
from fpc_ros.errors import DatasetError


def test_a_repeated_stamp_is_a_repeat_not_a_step_back():
    notes, back = stamp_notes(np.array([10, 20, 20, 30]), "left")
    assert back == ""
    assert notes == ["left: 1 messages repeat a stamp (first 20 ns); one image per stamp is used"]
    _, back = stamp_notes(np.array([10, 20, 15, 30]), "left")
    assert back == "left: header stamps go back 1 time(s) (first at message 2: 15 ns after 20 ns)"


def test_a_camera_info_change_in_the_roi_is_named_with_both_values():
    cam = StereoCalibration.rectified(640, 480, 500, 500, 320, 240, 0.1).left
    a = camera_info_msg(0, "cam", cam)
    b = copy.deepcopy(a)
    assert camera_info_change(a, b) == ""
    b.roi.width = 320
    assert camera_info_change(a, b) == "roi: (0, 0, 0, 0, False) -> (0, 0, 320, 0, False)"


def _tiny_sequence(n=3):
    calib = StereoCalibration.rectified(64, 48, 50, 50, 32, 24, 0.1)
    rng = np.random.default_rng(0)
    imgs = [rng.integers(0, 256, (48, 64), dtype=np.uint8) for _ in range(2 * n)]
    return in_memory_sequence("tiny", calib, 1000 + 1000 * np.arange(n), imgs[:n], imgs[n:])


def test_a_lone_storage_file_or_other_file_is_not_a_bag(tmp_path):
    for name in ("lone.mcap", "lone.db3", "notes.txt"):
        (tmp_path / name).write_bytes(b"\x89MCAP0\r\n")
        with pytest.raises(DatasetError, match=rf"{name}: a rosbag2 bag is a folder with metadata.yaml; give that "
                                               r"folder \(a lone .mcap/.db3 without metadata.yaml cannot be played\)"):
            open_bag(tmp_path / name)


def test_a_failing_scan_is_named_by_its_exception(monkeypatch, tmp_path):
    def broken(path):
        raise ValueError("chunk header past the end")
    monkeypatch.setattr(bagmod, "check_bag", broken)
    assert bagmod.bag_problem(tmp_path) == "ValueError: chunk header past the end"


def test_corrupt_data_names_how_many_messages_were_read(monkeypatch, tmp_path):
    class Reader:
        def messages(self, connections, start, stop):
            assert (connections, start, stop) == (["c"], 5, 9)
            yield from (("c", 1, b"a"), ("c", 2, b"b"), ("c", 3, b"c"))
            raise OSError("CRC mismatch")
    monkeypatch.setattr(bagmod, "check_bag", lambda path: "")
    it = bagmod.read_messages(Reader(), tmp_path / "b", ["c"], 5, 9)
    assert [next(it) for _ in range(3)] == [("c", 1, b"a"), ("c", 2, b"b"), ("c", 3, b"c")]
    with pytest.raises(DatasetError, match=r"/b: corrupt bag data after 3 messages: OSError: CRC mismatch$"):
        next(it)


def test_the_bag_is_written_beside_its_destination(monkeypatch, tmp_path):
    """Written in a temporary folder next to the output (one filesystem: the final rename is atomic), never in
    the system's temporary folder."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "no_such_system_tmp"))
    out = write_bag(_tiny_sequence(), tmp_path / "out" / "b")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["b"]
    assert len(read_bag_sequence(out)) == 3


def test_an_error_mid_write_reaches_the_caller_even_if_the_temporary_folder_is_gone(tmp_path):
    seq = _tiny_sequence()

    def load(i):
        if i == 1:  # the temporary folder disappears (another process cleaned it up), then the frame fails
            for p in tmp_path.iterdir():
                if p.name.startswith("b.tmp-"):
                    shutil.rmtree(p)
            raise RuntimeError("frame 1 could not be read")
        return next(seq.frames(i, 1))[1:]
    broken = StereoSequence("broken", seq.calib, seq.stamps_ns, None, load_pair=load)
    with pytest.raises(RuntimeError, match="frame 1 could not be read"):
        write_bag(broken, tmp_path / "b")
    assert list(tmp_path.iterdir()) == []
