"""fpc_record's Recorder on a stand-in node (no DDS; a real bag in tmp_path): the --qos choices, sequence
number 0 (unknown) never counted as a gap, the publisher count looked up again on every discover(),
no chunk timer after a failed write, and a failed write that is not a full disk called what it is."""
import errno

import pytest

pytest.importorskip("rclpy")
from rclpy.serialization import serialize_message  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from test_record_mutants import FakeNode  # noqa: E402

from fpc_ros.errors import DatasetError, InputError  # noqa: E402
from fpc_ros.tools import record  # noqa: E402

RAW = serialize_message(String(data="x"))


def test_only_the_two_qos_choices_are_taken():
    for q in ("sensor_data", "RELIABLE", "best-effort", ""):
        with pytest.raises(InputError, match="--qos must be"):
            record.RecordOptions(qos=q)
    record.RecordOptions(qos="best_effort")


def test_sequence_number_zero_is_unknown_not_a_stream_start(tmp_path):
    node = FakeNode({"/a": ["std_msgs/msg/String"]})
    rec = record.Recorder(node, tmp_path / "bag", record.RecordOptions())
    rec.discover()
    a = node.subs[0]
    for seq in (0, 5, 6):             # 0: the middleware does not know it; 5 is the first number seen
        a.cb(RAW, {"publication_sequence_number": seq})
    assert rec.summary.lost.get("/a", 0) == 0
    rec.close()


def test_a_second_publisher_appearing_later_stops_the_gap_count(tmp_path):
    node = FakeNode({"/a": ["std_msgs/msg/String"]}, publishers={"/a": 1})
    rec = record.Recorder(node, tmp_path / "bag", record.RecordOptions())
    rec.discover()
    a = node.subs[0]
    a.cb(RAW, {"publication_sequence_number": 1})
    a.cb(RAW, {"publication_sequence_number": 3})
    assert rec.summary.lost == {"/a": 1}
    node.publishers["/a"] = 2         # a second publisher: its numbers interleave with the first's
    rec.discover()
    a.cb(RAW, {"publication_sequence_number": 9})
    assert rec.summary.lost == {"/a": 1}
    node.publishers["/a"] = 1         # one again: counted again
    rec.discover()
    a.cb(RAW, {"publication_sequence_number": 12})
    assert rec.summary.lost == {"/a": 3}
    rec.close()


def test_no_chunk_timer_after_a_failed_write(tmp_path):
    node = FakeNode({"/a": ["std_msgs/msg/String"]})
    rec = record.Recorder(node, tmp_path / "bag", record.RecordOptions())
    rec.discover()
    calls = []
    st = rec.writer.storage
    real = st.tick
    st.tick = lambda: calls.append(1) or real()
    rec.tick()
    assert calls == [1]
    first = OSError(errno.ENOSPC, "No space left on device")
    rec.failure = first
    rec.tick()
    assert calls == [1] and rec.failure is first
    rec.abort()


def test_a_write_error_that_is_not_a_full_disk_is_called_a_failed_write(tmp_path):
    node = FakeNode({"/a": ["std_msgs/msg/String"]})
    rec = record.Recorder(node, tmp_path / "bag", record.RecordOptions())
    rec.discover()
    node.subs[0].cb(RAW, None)
    rec.failure = OSError(errno.EIO, "Input/output error")
    with pytest.raises(DatasetError, match=r"write failed \(Input/output error\) after 1 messages"):
        rec.close()
