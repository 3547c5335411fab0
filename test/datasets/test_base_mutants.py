"""datasets/base.py: the sequence's frame ranges and image checks, stamps, text and image reading, writer
input, each against values written out here."""
import cv2
import numpy as np
import pytest

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.core.geometry import Trajectory
from fpc_ros.datasets.base import (StereoSequence, as_frame_triples, check_increasing, image_size,
                                   in_memory_sequence, read_gray, read_text)
from fpc_ros.errors import DatasetError

W, H = 16, 12
CAL = StereoCalibration.rectified(W, H, 10.0, 10.0, 8.0, 6.0, 0.1)


def _img(v):
    return np.full((H, W), v, np.uint8)


def _seq(n=4, gt_at=None):
    stamps = [100 * (k + 1) for k in range(n)]
    gt = None
    if gt_at is not None:
        gt = Trajectory(np.array([stamps[k] for k in gt_at], np.int64), np.stack([np.eye(4)] * len(gt_at)))
    return in_memory_sequence("seq", CAL, stamps, [_img(k) for k in range(n)], [_img(50 + k) for k in range(n)], gt)


def test_in_memory_sequence_frames_and_ranges():
    s = _seq()
    assert s.stamps_ns.dtype == np.int64 and s.stamps_ns.tolist() == [100, 200, 300, 400]
    got = [(t, int(a[0, 0]), int(b[0, 0])) for t, a, b in s.frames(1, 2)]
    assert got == [(200, 1, 51), (300, 2, 52)]
    assert s.index_range(2) == (2, 4) and s.index_range(4, 3) == (4, 4) and s.index_range(0, 0) == (0, 0)
    with pytest.raises(DatasetError, match=r"^seq: start=5 is outside the sequence's 0\.\.4 frames$"):
        s.index_range(5)
    with pytest.raises(DatasetError, match=r"^seq: start=-1 is outside"):
        s.index_range(-1)
    with pytest.raises(DatasetError, match=r"^seq: count=-1 must be >= 0$"):
        s.index_range(0, -1)


def test_ground_truth_range_keeps_the_stamps_of_the_frames_asked_for():
    s = _seq(gt_at=[0, 1, 2, 3])
    assert s.ground_truth_range(1, 2).stamps_ns.tolist() == [200, 300]     # the last frame's stamp included
    assert s.ground_truth_range(2).stamps_ns.tolist() == [300, 400]
    assert s.ground_truth_range(0, 3).stamps_ns.tolist() == [100, 200, 300]
    assert len(s.ground_truth_range(4)) == 0
    assert _seq().ground_truth_range(0, 2) is None
    with pytest.raises(DatasetError, match="start=9"):
        s.ground_truth_range(9)


@pytest.mark.parametrize("bad, got", [
    (np.zeros((H, W + 1), np.uint8), rf"uint8 \({H}, {W + 1}\)"),     # right dtype, wrong shape
    (np.zeros((H, W), np.uint16), rf"uint16 \({H}, {W}\)"),           # right shape, wrong dtype
    ([[0] * W] * H, "list"),
])
def test_an_image_of_the_wrong_kind_is_named(bad, got):
    s = in_memory_sequence("seq", CAL, [1, 2], [_img(0), bad], [_img(0), _img(0)])
    with pytest.raises(DatasetError, match=rf"^seq frame 1 \(stamp 2 ns\): left image is {got}, expected uint8 "
                                           rf"\({H}, {W}\) from the calibration$"):
        list(s.frames())


def test_an_image_source_that_ends_early_is_an_error():
    s = StereoSequence("bag", CAL, np.array([1, 2, 3]), iter_pairs=lambda a, b: iter([(_img(0), _img(0))]))
    with pytest.raises(DatasetError, match=r"^bag: image source ended at frame 1, expected 3 frames$"):
        list(s.frames())


def test_check_increasing_names_the_entry_or_the_line():
    with pytest.raises(DatasetError, match=r"^stamps entry 2: timestamp 5 is not greater than the previous 5; "):
        check_increasing(np.array([1, 5, 5]), "stamps")
    with pytest.raises(DatasetError, match=r"^f\.txt line 12: timestamp 3 is not greater than the previous 7"):
        check_increasing(np.array([1, 7, 3]), "f.txt", lines=[10, 11, 12])
    check_increasing(np.array([1, 2, 3]), "ok")


def test_read_text_names_the_bad_byte_and_the_nul_line(tmp_path):
    p = tmp_path / "a.txt"
    p.write_bytes(b"one\ntwo\nth\xffree\n")
    with pytest.raises(DatasetError, match=rf"^{p} line 3: byte 0xff at column 3 is not UTF-8 text \(expected poses\); "
                                           "the file is damaged or not a text file$"):
        read_text(p, "poses")
    p.write_bytes(b"one\ntw\x00o\nthree\nfour\n")
    with pytest.raises(DatasetError, match=rf"^{p} line 2: holds a NUL byte \(expected text\)"):
        read_text(p)
    p.write_bytes("é\n".encode())
    assert read_text(p) == "é\n"


def test_read_gray_converts_colour_and_refuses_16_bit(tmp_path):
    bgr = np.zeros((3, 5, 3), np.uint8)
    bgr[..., 0], bgr[..., 1], bgr[..., 2] = 200, 100, 50          # B, G, R
    cv2.imwrite(str(tmp_path / "c.png"), bgr)
    g = read_gray(tmp_path / "c.png")
    assert g.shape == (3, 5) and g.dtype == np.uint8
    assert int(g[0, 0]) == round(0.114 * 200 + 0.587 * 100 + 0.299 * 50)
    bgra = np.dstack([bgr, np.full((3, 5), 7, np.uint8)])
    cv2.imwrite(str(tmp_path / "a.png"), bgra)
    assert np.array_equal(read_gray(tmp_path / "a.png"), g)
    cv2.imwrite(str(tmp_path / "w.png"), np.full((3, 5), 1000, np.uint16))
    with pytest.raises(DatasetError, match=r"w\.png: image is uint16, expected 8-bit grey"):
        read_gray(tmp_path / "w.png")
    assert image_size(tmp_path / "c.png") == (5, 3)


def test_pairs_need_one_stamp_per_frame():
    pairs = [(_img(0), _img(1))] * 3
    assert [t for t, _, _ in as_frame_triples(pairs, [5, 6, 7])] == [5, 6, 7]
    with pytest.raises(DatasetError, match=r"^frame 2: \(left, right\) pairs need stamps_ns with one stamp per frame$"):
        list(as_frame_triples(pairs, [5, 6]))
    with pytest.raises(DatasetError, match=r"^frame 0: \(left, right\) pairs need stamps_ns"):
        list(as_frame_triples(pairs))


def test_writer_input_stamp_mismatches_and_counts_are_named():
    with pytest.raises(DatasetError, match=r"^frame 1: stamp 9 differs from stamps_ns\[1\] = 6$"):
        list(as_frame_triples([(5, _img(0), _img(0)), (9, _img(0), _img(0))], [5, 6]))
    with pytest.raises(DatasetError, match=r"^3 stamps_ns given but 2 frames$"):
        list(as_frame_triples([(_img(0), _img(0))] * 2, [5, 6, 7]))
    with pytest.raises(DatasetError, match=r"^2 stamps_ns given but 0 frames$"):
        list(as_frame_triples([], [5, 6]))


def test_stamp_texts():
    from fpc_ros.datasets.base import ns_to_seconds, parse_float, seconds_to_ns
    assert ns_to_seconds(-1_500_000_000) == "-1.500000000" and ns_to_seconds(0) == "0.000000000"
    assert ns_to_seconds(1_000_000_001) == "1.000000001"
    with pytest.raises(DatasetError, match=r"^f line 3: 'nan' is not finite \(expected x\)$"):
        parse_float("nan", "f", 3, "x")
    with pytest.raises(DatasetError, match=r"^f line 2: 'inf' is not finite \(expected a time in seconds\)$"):
        seconds_to_ns("inf", "f", 2)
    with pytest.raises(DatasetError, match=r"\(\+-9223372036 s, the year 2262\)$"):
        seconds_to_ns("1e10", "f", 2)


def test_missing_files_are_named(tmp_path):
    with pytest.raises(DatasetError, match=rf"^{tmp_path / 'no.png'}: image file not found$"):
        read_gray(tmp_path / "no.png")
    with pytest.raises(DatasetError, match=rf"^{tmp_path / 'no.txt'}: cannot read: No such file or directory$"):
        read_text(tmp_path / "no.txt")


def test_ground_truth_range_defaults_to_every_frame():
    assert _seq(gt_at=[0, 1, 2, 3]).ground_truth_range().stamps_ns.tolist() == [100, 200, 300, 400]


def test_ground_truth_off_the_frame_stamps_is_named_with_the_first_one():
    gt = Trajectory(np.array([200, 250, 260], np.int64), np.stack([np.eye(4)] * 3))
    with pytest.raises(DatasetError) as e:
        in_memory_sequence("seq", CAL, [100, 200, 300], [_img(0)] * 3, [_img(1)] * 3, gt)
    assert str(e.value) == ("seq: 2 ground-truth stamps are not frame stamps (first 250 ns); ground truth must be "
                            "given at frame stamps")


def test_parse_int_takes_the_whole_int64_range_and_nothing_below():
    from pathlib import Path

    from fpc_ros.datasets.base import parse_int
    assert parse_int(" -9223372036854775808 ", Path("t.txt"), 3, "a count") == -2 ** 63
    assert parse_int("9223372036854775807", Path("t.txt"), 3, "a count") == 2 ** 63 - 1
    for bad in ("-9223372036854775809", "9223372036854775808"):
        with pytest.raises(DatasetError, match=rf"^t.txt line 3: {bad} is outside the int64 range \(expected a count; "
                                               r"at most 9223372036854775807\)$"):
            parse_int(bad, Path("t.txt"), 3, "a count")


def test_in_memory_sequence_keeps_its_skipped_reasons_as_a_list():
    s = in_memory_sequence("seq", CAL, [1, 2], [_img(0)] * 2, [_img(1)] * 2, skipped=("frame 3: no pose",))
    assert s.skipped == ["frame 3: no pose"]
    assert _seq().skipped == []


def test_frames_stops_at_the_count_when_the_source_yields_more():
    """An iter_pairs source that ignores stop (a bag read to its end): frames() still gives exactly count frames."""
    pairs = [(_img(k), _img(50 + k)) for k in range(4)]
    s = StereoSequence("seq", CAL, np.array([100, 200, 300, 400]), iter_pairs=lambda a, b: iter(pairs[a:]))
    assert [(t, int(left[0, 0])) for t, left, _ in s.frames(1, 2)] == [(200, 1), (300, 2)]
    assert [t for t, _, _ in s.frames(2)] == [300, 400]


def test_the_sequences_own_errors_name_the_rule(tmp_path):
    with pytest.raises(DatasetError) as e:
        StereoSequence("seq", CAL, np.array([[1, 2]]), load_pair=lambda i: (_img(0), _img(0)))
    assert str(e.value) == "seq: stamps_ns must be a 1-D integer array (ns), got int64 (1, 2)"
    with pytest.raises(DatasetError) as e:
        StereoSequence("seq", CAL, np.array([1.0, 2.0]), load_pair=lambda i: (_img(0), _img(0)))
    assert str(e.value) == "seq: stamps_ns must be a 1-D integer array (ns), got float64 (2,)"
    with pytest.raises(DatasetError) as e:
        StereoSequence("seq", CAL, np.array([1, 2]))
    assert str(e.value) == "seq: a StereoSequence needs load_pair or iter_pairs to load images"
    bad = tmp_path / "x.png"
    bad.write_bytes(b"not a png at all")
    with pytest.raises(DatasetError) as e:
        read_gray(bad)
    assert str(e.value) == f"{bad}: cannot decode image (expected an 8-bit grey PNG)"


def test_writer_stamps_given_as_a_row_are_flattened():
    pairs = [(_img(k), _img(50 + k)) for k in range(2)]
    assert [s for s, _, _ in as_frame_triples(pairs, np.array([[10, 20]]))] == [10, 20]
