"""datasets/mcap_safe.py: a closed MCAP file whose footer says it has no summary (summary start 0, which the
format allows) is whole: its chunks are read and nothing is reported damaged."""
import struct

import numpy as np

from fpc_ros.core.calibration import StereoCalibration
from fpc_ros.datasets.bag import write_bag
from fpc_ros.datasets.base import in_memory_sequence
from fpc_ros.datasets.mcap_safe import MAGIC, OP_DATA_END, OP_FOOTER, scan_mcap


def _bag(tmp_path):
    stamps = 1_000_000_000 + 50_000_000 * np.arange(3)
    cal = StereoCalibration.rectified(16, 12, 20.0, 21.0, 8.0, 6.0, 0.1)
    imgs = [np.full((12, 16), k, np.uint8) for k in range(3)]
    return write_bag(in_memory_sequence("s", cal, stamps, imgs, imgs), tmp_path / "b")


def test_a_closed_file_without_a_summary_is_whole(tmp_path):
    bag = _bag(tmp_path)
    mcap = next(bag.glob("*.mcap"))
    full = scan_mcap(mcap)
    assert full.closed and not full.problem and not full.summary_problem and full.chunks >= 1
    data = mcap.read_bytes()
    end = full.good[-1].index_end  # after the last chunk and its message indexes
    tail = (bytes([OP_DATA_END]) + struct.pack("<QI", 4, 0)
            + bytes([OP_FOOTER]) + struct.pack("<QQQI", 20, 0, 0, 0) + MAGIC)
    bare = tmp_path / "bare.mcap"
    bare.write_bytes(data[:end] + tail)
    res = scan_mcap(bare)
    assert res.closed and res.problem == "" and res.summary_problem == ""
    assert res.chunks == full.chunks and dict(res.counts) == dict(full.counts)
    assert (res.start_ns, res.end_ns) == (full.start_ns, full.end_ns)
