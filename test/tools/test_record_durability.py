"""The recorder's durability: every chunk is fsynced right after it is written (a power cut keeps it), and a
chunk is closed on the timer when the topics go quiet (a slow topic reaches the disk without more messages)."""
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.serialization import serialize_message  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from fpc_ros.datasets import mcap_safe  # noqa: E402
from fpc_ros.datasets.mcap_safe import scan_mcap  # noqa: E402
from fpc_ros.tools import record  # noqa: E402


def _recorder(path):
    rec = record.Recorder(None, path, record.RecordOptions(topics=("/chat",)))
    rec.conns["/chat"] = rec.writer.add_connection("/chat", "std_msgs/msg/String", typestore=rec.typestore)
    rec.summary.counts["/chat"] = 0
    rec.summary.types["/chat"] = "std_msgs/msg/String"
    return rec


def _send(rec, n, size):
    raw = serialize_message(String(data="x" * size))
    for _ in range(n):
        rec._on_msg("/chat", String, False, raw)


def test_every_chunk_is_fsynced_right_after_it_is_written(tmp_path, monkeypatch):
    events = []
    real_write, real_fsync = mcap_safe._FullWrite.write, mcap_safe.os.fsync

    def write(self, data):
        events.append(("write", self.f.fileno(), len(memoryview(data).cast("B"))))
        return real_write(self, data)

    def fsync(fd):
        events.append(("fsync", fd, 0))
        return real_fsync(fd)
    monkeypatch.setattr(mcap_safe._FullWrite, "write", write)
    monkeypatch.setattr(mcap_safe.os, "fsync", fsync)
    rec = _recorder(tmp_path / "b")
    _send(rec, 300, 20_000)                        # 6 MB: several chunks close on size
    chunk_writes = [i for i, e in enumerate(events) if e[0] == "write" and e[2] > 100_000]
    assert len(chunk_writes) >= 3, events[:10]
    for i in chunk_writes:                         # the next file operation after a chunk is its fsync
        assert events[i + 1][:2] == ("fsync", events[i][1]), events[i:i + 2]
    rec.close()


def test_a_quiet_topics_chunk_is_closed_on_the_timer(tmp_path, monkeypatch):
    clock = [1000.0]
    monkeypatch.setattr(mcap_safe.time, "monotonic", lambda: clock[0])
    rec = _recorder(tmp_path / "q")
    mcap = tmp_path / "q" / "q.mcap"
    _send(rec, 3, 100)                             # a few small messages, then nothing
    rec.tick()
    assert scan_mcap(mcap).chunks == 0             # younger than CHUNK_PERIOD_S: still pending
    clock[0] += mcap_safe.CHUNK_PERIOD_S + 0.01
    rec.tick()                                     # the main loop's tick, no message since
    s = scan_mcap(mcap)
    assert s.chunks == 1 and sum(s.counts.values()) == 3, s
    rec.close()
