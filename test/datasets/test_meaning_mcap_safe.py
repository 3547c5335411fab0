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


def test_the_time_span_is_the_earliest_to_the_latest_message_in_any_order(tmp_path):
    from rosbags.rosbag2 import StoragePlugin

    from fpc_ros.datasets.bag import TYPESTORE
    from fpc_ros.datasets.mcap_safe import SafeWriter

    msg = TYPESTORE.types["std_msgs/msg/String"](data="x")
    raw = TYPESTORE.serialize_cdr(msg, "std_msgs/msg/String")
    with SafeWriter(tmp_path / "b", version=8, storage_plugin=StoragePlugin.MCAP) as w:
        a = w.add_connection("/a", "std_msgs/msg/String", typestore=TYPESTORE)
        c = w.add_connection("/c", "std_msgs/msg/String", typestore=TYPESTORE)
        w.add_connection("/empty", "std_msgs/msg/String", typestore=TYPESTORE)
        for conn, t in ((a, 5_000), (c, 1_000), (a, 9_000), (c, 3_000)):  # log times out of order
            w.write(conn, t, raw)
    res = scan_mcap(next((tmp_path / "b").glob("*.mcap")))
    assert (res.start_ns, res.end_ns) == (1_000, 9_000)
    assert sorted(res.counts.values()) == [2, 2] and not res.problem and not res.summary_problem
    # metadata.yaml as a repair writes it: the span and each topic's count, 0 for a topic without messages
    import yaml

    from fpc_ros.datasets.mcap_safe import _metadata_yaml
    info = yaml.safe_load(_metadata_yaml(next((tmp_path / "b").glob("*.mcap")), res))["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts == {"/a": 2, "/c": 2, "/empty": 0} and info["message_count"] == 4
    assert info["starting_time"]["nanoseconds_since_epoch"] == 1_000 and info["duration"]["nanoseconds"] == 8_000


def test_a_bag_folder_with_two_mcap_files_is_not_repaired(tmp_path):
    import shutil

    import pytest

    from fpc_ros.datasets.mcap_safe import repair_bag
    from fpc_ros.errors import DatasetError

    bag = _bag(tmp_path)
    mcap = next(bag.glob("*.mcap"))
    shutil.copy(mcap, bag / "second.mcap")
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    with pytest.raises(DatasetError, match=r"expected one \.mcap file, found 2"):
        repair_bag(bag)
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before


def test_a_closed_bag_with_a_damaged_footer_gets_the_copy_hint(tmp_path):
    from fpc_ros.datasets.mcap_safe import FOOTER_LEN, check_bag

    bag = _bag(tmp_path)
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    data[-FOOTER_LEN] = 0x7F  # not the footer opcode; the file still ends in the magic: a closed file
    mcap.write_bytes(bytes(data))
    text = check_bag(bag)
    assert text.startswith(f"{mcap.name}: the footer is damaged")
    assert text.endswith(f"fpc_record --recover {bag} writes a copy without it beside the bag")


def test_a_message_index_whose_length_is_not_whole_entries_makes_its_chunk_corrupt(tmp_path):
    from fpc_ros.datasets.mcap_safe import OP_MSG_INDEX

    bag = _bag(tmp_path)
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    first = scan_mcap(mcap).good[0]
    q = first.end  # the chunk's first message index record
    assert data[q] == OP_MSG_INDEX
    n = int.from_bytes(data[q + 11:q + 15], "little")
    assert n >= 16 and n % 16 == 0
    data[q + 11:q + 15] = (n - 8).to_bytes(4, "little")  # half an entry short; the record's length unchanged
    mcap.write_bytes(bytes(data))
    res = scan_mcap(mcap)
    assert [b.at for b in res.bad] == [first.at] and "bad length" in res.bad[0].why


def test_a_header_record_with_bytes_after_its_two_strings_is_damaged(tmp_path):
    bag = _bag(tmp_path)
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    plen = int.from_bytes(data[17:21], "little")  # the profile string's length
    at = 21 + plen  # the library string's length
    llen = int.from_bytes(data[at:at + 4], "little")
    assert llen >= 2
    data[at:at + 4] = (llen - 2).to_bytes(4, "little")  # 2 bytes left over in the record; nothing moves
    mcap.write_bytes(bytes(data))
    res = scan_mcap(mcap)
    assert res.closed and res.summary_problem == "the header record is damaged"


def test_the_repaired_copy_is_named_after_the_whole_bag_name(tmp_path):
    from fpc_ros.core.calibration import StereoCalibration as SC
    from fpc_ros.datasets.mcap_safe import repair_bag

    stamps = 1_000_000_000 + 50_000_000 * np.arange(4)
    imgs = [np.full((512, 512), k, np.uint8) for k in range(4)]  # 2 MB: more than one chunk
    bag = write_bag(in_memory_sequence("s", SC.rectified(512, 512, 400.0, 410.0, 256.0, 255.0, 0.1), stamps, imgs,
                                       imgs), tmp_path / "run.2")
    mcap = next(bag.glob("*.mcap"))
    good = scan_mcap(mcap).good
    assert len(good) >= 2
    g = good[0]
    data = bytearray(mcap.read_bytes())
    data[g.end - 5] ^= 0xFF  # inside the chunk's records: its CRC no longer matches
    mcap.write_bytes(bytes(data))
    out = repair_bag(bag)
    assert out.copy == tmp_path / "run.2.repaired" and out.copy.is_dir()
