"""core/fileio.py, check_replaceable: only a regular OUTPUT_MARKER file or a regular metadata.yaml makes a folder
replaceable; a dangling symbolic link is refused like any other link."""
import os

import pytest

from fpc_ros.core.fileio import OUTPUT_MARKER, check_replaceable
from fpc_ros.errors import DatasetError


def test_a_dangling_symbolic_link_is_refused(tmp_path):
    link = tmp_path / "out"
    os.symlink(tmp_path / "gone", link)
    with pytest.raises(DatasetError, match="symbolic link"):
        check_replaceable(link, "render")


def test_a_folder_named_like_the_marker_does_not_mark_the_output(tmp_path):
    out = tmp_path / "out"
    (out / OUTPUT_MARKER).mkdir(parents=True)
    (out / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="holds no metadata.yaml and no"):
        check_replaceable(out, "render")
    (out / OUTPUT_MARKER).rmdir()
    (out / OUTPUT_MARKER).write_text("written by a tool")
    check_replaceable(out, "render")


def test_a_folder_named_metadata_yaml_does_not_make_a_bag(tmp_path):
    out = tmp_path / "out"
    (out / "metadata.yaml").mkdir(parents=True)
    with pytest.raises(DatasetError, match="holds no metadata.yaml"):
        check_replaceable(out, "record")


def test_an_existing_path_that_is_not_a_regular_file_needs_overwrite_too(tmp_path):
    from fpc_ros.core.fileio import check_output_file
    fifo = tmp_path / "out.pipe"
    os.mkfifo(fifo)
    with pytest.raises(DatasetError, match="exists"):
        check_output_file(fifo, "record", overwrite=False)
    assert check_output_file(fifo, "record", overwrite=True) == fifo
