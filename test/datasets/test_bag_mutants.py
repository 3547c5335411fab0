"""datasets/bag.py: stamp reports (a repeated stamp is not a step back), camera_info changes down to the ROI, the
errors that name a lone storage file, a folder without metadata, a failing scan, the messages read before corrupt
data, a bad ground-truth pose and a camera_info change before any pair, the earliest change ending the sequence,
the sequence's name, time jumps, progress only when asked, and where a bag is written (beside its destination; an
error mid-write reaches the caller)."""
import copy
import shutil
import tempfile

import cv2
import numpy as np
import pytest

import fpc_ros.datasets.bag as bagmod
from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.geometry import Trajectory
from fpc_ros.datasets.bag import (TOPIC_GT, TOPIC_LEFT, TOPIC_LEFT_INFO, TOPIC_RIGHT_INFO, camera_info_change, camera_info_msg, open_bag, read_bag_sequence, stamp_notes,
                                  write_bag)
from fpc_ros.datasets.base import StereoSequence, in_memory_sequence
from fpc_ros.errors import DatasetError
from stereo_helpers import rewrite_bag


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


EDIT_STAMPS = 2_000_000_000 + 100_000_000 * np.arange(6)


def _edited_bag(tmp_path, edit, gt=False):
    """A 6-frame rectified bag (ground truth at every frame when gt) rewritten message by message:
    edit(topic, k, msg) -> the k-th message of its topic (changed in place), or None to drop it."""
    cal = StereoCalibration.rectified(64, 48, 60.0, 60.0, 32.0, 24.0, 0.1)
    rng = np.random.default_rng(5)
    imgs = [rng.integers(0, 255, (48, 64), dtype=np.uint8) for _ in EDIT_STAMPS]
    T = Trajectory(EDIT_STAMPS, np.repeat(np.eye(4)[None], 6, axis=0)) if gt else None
    good = write_bag(in_memory_sequence("s", cal, EDIT_STAMPS, imgs, imgs, T), tmp_path / "good")
    return rewrite_bag(good, tmp_path / "edited", edit)


def _set(msg, field, i, v):
    a = getattr(msg, field).copy()
    a[i] = v
    setattr(msg, field, a)
    return msg


def test_the_earliest_camera_info_change_ends_the_sequence(tmp_path):
    def edit(topic, k, m):
        if topic == TOPIC_LEFT_INFO and k >= 2:
            return _set(m, "k", 0, 66.0)  # 'k[0]: 60 -> 66' at frame 2
        if topic == TOPIC_RIGHT_INFO and k >= 4:
            return _set(m, "d", 0, 0.1)  # 'd[0]: 0 -> 0.1' at frame 4
        return m
    seq = read_bag_sequence(_edited_bag(tmp_path, edit))
    assert seq.stamps_ns.tolist() == EDIT_STAMPS[:2].tolist()
    note = [s for s in seq.skipped if "changes at stamp" in s]
    assert len(note) == 1 and f"{TOPIC_LEFT_INFO} changes at stamp {EDIT_STAMPS[2]} ns (k[0]: 60 -> 66)" in note[0]
    assert "so the 4 frames from that stamp on are left out" in note[0]


def test_a_change_before_any_pair_is_named(tmp_path):
    def edit(topic, k, m):
        if topic == TOPIC_LEFT and k == 0:
            return None  # frame 0 has no left image
        if topic == TOPIC_LEFT_INFO and k >= 1:
            return _set(m, "k", 0, 66.0)
        return m
    with pytest.raises(DatasetError, match=r"edited: no stamp has both a /stereo/left/image_raw and a "
                                           r"/stereo/right/image_raw image before the camera_info change$"):
        read_bag_sequence(_edited_bag(tmp_path, edit))


@pytest.mark.parametrize("what, text", [("quaternion", r"at stamp 2200000000 ns: .*quaternion"),
                                        ("position", r"at stamp 2200000000 ns: position \[nan, 0.0, 0.0\] is not "
                                                     r"finite")])
def test_a_bad_ground_truth_pose_is_named(tmp_path, what, text):
    def edit(topic, k, m):
        if topic == TOPIC_GT and k == 2:
            if what == "quaternion":
                m.pose.orientation.w = 0.0
            else:
                m.pose.position.x = float("nan")
        return m
    with pytest.raises(DatasetError, match=rf"edited: /ground_truth/pose {text}"):
        read_bag_sequence(_edited_bag(tmp_path, edit, gt=True))


def test_the_sequence_is_named_after_the_bag_unless_named(tmp_path):
    bag = write_bag(_tiny_sequence(), tmp_path / "drive_3")
    assert read_bag_sequence(bag).name == "drive_3"
    assert read_bag_sequence(bag, name="mine").name == "mine"


def test_a_folder_without_metadata_gets_the_hint_that_fits(tmp_path):
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "cut_0.mcap").write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(DatasetError, match=r"cut: missing metadata.yaml; a recording cut off by a kill or power loss: "
                                           r"fpc_record --recover .*cut$"):
        open_bag(tmp_path / "cut")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(DatasetError, match=r"other: missing metadata.yaml \(not a rosbag2 bag folder\)$"):
        open_bag(tmp_path / "other")


def test_a_time_jump_is_named_with_its_two_stamps():
    notes, back = stamp_notes(np.array([0, 10, 20, 100, 110]), "left")
    assert back == ""
    assert notes == ["left: 1 time jump(s) over 5x the median frame interval 0.0 ms (first 20 -> 100 ns, 0.000 s)"]


def test_write_bag_shows_progress_only_when_asked(tmp_path, capsys):
    write_bag(_tiny_sequence(), tmp_path / "quiet")
    assert capsys.readouterr().err == ""
    write_bag(_tiny_sequence(), tmp_path / "loud", progress=True)
    err = capsys.readouterr().err
    assert "bag loud: 100%" in err and "3/3" in err


def test_a_bag_that_does_not_open_names_the_reader_error(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "metadata.yaml").write_text("not: a bag\n")
    with pytest.raises(DatasetError, match=r"junk: cannot open as a rosbag2 bag: ReaderError: A metadata key is "
                                           r"missing"):
        open_bag(tmp_path / "junk")


def test_an_unknown_compressed_format_lists_the_known_ones():
    with pytest.raises(DatasetError, match=r"^compressed format 'webp': expected one of \['jpeg', 'png'\]$"):
        bagmod.compressed_image_msg(0, "cam", np.zeros((4, 4), np.uint8), "webp")


def test_the_default_jpeg_quality_is_95():
    img = np.random.default_rng(1).integers(0, 256, (24, 32), dtype=np.uint8)
    msg = bagmod.compressed_image_msg(0, "cam", img)
    ok, want = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert ok and msg.format == "mono8; jpeg compressed mono8" and bytes(msg.data) == want.tobytes()


def test_the_skipped_notes_are_logged_as_warnings(tmp_path, caplog):
    def edit(topic, k, m):
        return None if topic == TOPIC_LEFT and k == 3 else m
    with caplog.at_level("WARNING", logger="fpc_ros"):
        seq = read_bag_sequence(_edited_bag(tmp_path, edit))
    assert seq.skipped and all(s in caplog.text for s in seq.skipped)
    assert "1 /stereo/right/image_raw images have no partner at the same stamp" in caplog.text


def test_stamp_notes_of_one_repeated_stamp_and_a_jump_in_seconds():
    assert stamp_notes(np.array([5, 5]), "left") == (
        ["left: 1 messages repeat a stamp (first 5 ns); one image per stamp is used"], "")
    notes, _ = stamp_notes(np.array([0, 10, 20, 30, 30 + 1_000_500_001]), "left")
    assert notes == ["left: 1 time jump(s) over 5x the median frame interval 0.0 ms (first 30 -> 1000500031 ns, "
                     "1.001 s)"]


def test_the_temporary_folder_is_named_after_the_bag(tmp_path):
    seq = _tiny_sequence()
    seen = []

    def load(i):
        seen.append(sorted(p.name for p in tmp_path.iterdir()))
        return next(seq.frames(i, 1))[1:]
    write_bag(StereoSequence("s", seq.calib, seq.stamps_ns, None, load_pair=load), tmp_path / "b")
    assert len(seen[0]) == 1 and seen[0][0].startswith("b.tmp-")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b"]
