"""datasets/base.py, what callers rely on beyond the ordinary path: a negative time beyond the int64 range is
refused like a positive one, and an atomic output folder gets the mode the umask gives a new folder."""
import os
import stat
from pathlib import Path

import pytest

from fpc_ros.datasets.base import atomic_dir, ns_to_seconds, seconds_to_ns
from fpc_ros.errors import DatasetError


@pytest.mark.parametrize("text", ["9300000000", "-9300000000"])
def test_a_time_beyond_the_int64_range_is_refused_either_side_of_zero(text):
    with pytest.raises(DatasetError, match="beyond the int64 nanosecond range"):
        seconds_to_ns(text, Path("times.txt"), 3)


def test_a_negative_time_inside_the_range_round_trips():
    for ns in (-9_000_000_000_000_000_000, -1_500_000_001, -1):
        assert seconds_to_ns(ns_to_seconds(ns), Path("t"), 1) == ns


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_the_atomic_folder_gets_the_umasks_mode(tmp_path, umask):
    old = os.umask(umask)
    try:
        with atomic_dir(tmp_path / "out") as tmp:
            (tmp / "f").write_text("x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o777 & ~umask


def test_parse_floats_wants_exactly_n_numbers():
    from fpc_ros.datasets.base import parse_floats

    p = Path("calib.txt")
    np_vals = parse_floats(["1", "2.5", "-3"], 3, p, 4, "a vector")
    assert np_vals.tolist() == [1.0, 2.5, -3.0]
    for tokens in (["1"] * 2, ["1"] * 4):
        with pytest.raises(DatasetError, match=rf"calib.txt line 4: expected 3 numbers for a vector, got {len(tokens)}"):
            parse_floats(tokens, 3, p, 4, "a vector")


@pytest.mark.parametrize("text", ["inf", "-inf", "nan"])
def test_parse_float_refuses_what_is_not_finite(text):
    from fpc_ros.datasets.base import parse_float

    with pytest.raises(DatasetError, match=rf"'{text}' is not finite \(expected a pose\)"):
        parse_float(text, Path("poses.txt"), 2, "a pose")


def test_writer_triples_are_checked_against_their_own_stamp():
    import numpy as np

    from fpc_ros.datasets.base import as_frame_triples

    img = np.zeros((2, 3), np.uint8)
    triples = [(10, img, img), (20, img, img), (30, img, img)]
    assert [s for s, _, _ in as_frame_triples(triples, stamps_ns=[10, 20, 30])] == [10, 20, 30]
    with pytest.raises(DatasetError, match=r"frame 2: stamp 30 differs from stamps_ns\[2\] = 31"):
        list(as_frame_triples(triples, stamps_ns=[10, 20, 31]))


def test_write_png_refuses_colour_images(tmp_path):
    import numpy as np

    from fpc_ros.datasets.base import write_png

    with pytest.raises(DatasetError, match=r"can only write \(H, W\) uint8 grey images, got uint8 \(4, 5, 3\)"):
        write_png(tmp_path / "c.png", np.zeros((4, 5, 3), np.uint8))
    assert not (tmp_path / "c.png").exists()
