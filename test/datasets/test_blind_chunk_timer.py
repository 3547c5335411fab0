"""The MCAP writer's chunk timer restarts at every chunk it closes: after a chunk closed on the timer, the
messages that follow at once wait in the next chunk (one chunk a period, not one a message)."""
import pytest

pytest.importorskip("rosbags")
from rosbags.rosbag2 import StoragePlugin  # noqa: E402

from fpc_ros.datasets import mcap_safe  # noqa: E402
from fpc_ros.datasets.bag import TYPESTORE  # noqa: E402


def test_one_chunk_per_period_after_a_timed_close(tmp_path, monkeypatch):
    clock = [1000.0]
    monkeypatch.setattr(mcap_safe.time, "monotonic", lambda: clock[0])
    w = mcap_safe.SafeWriter(tmp_path / "b", version=8, storage_plugin=StoragePlugin.MCAP)
    w.open()
    c = w.add_connection("/chat", "std_msgs/msg/String", typestore=TYPESTORE)
    raw = TYPESTORE.serialize_cdr(TYPESTORE.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String")
    mcap = tmp_path / "b" / "b.mcap"
    t = 0
    for _ in range(3):
        t += 1
        w.write(c, t, raw)
    clock[0] += mcap_safe.CHUNK_PERIOD_S + 0.01
    t += 1
    w.write(c, t, raw)                        # older than the period: this write closes the chunk (4 messages)
    assert mcap_safe.scan_mcap(mcap).chunks == 1
    for _ in range(5):                        # at once after it: all wait in the next chunk
        t += 1
        w.write(c, t, raw)
    s = mcap_safe.scan_mcap(mcap)
    assert s.chunks == 1 and sum(s.counts.values()) == 4, s
    clock[0] += mcap_safe.CHUNK_PERIOD_S + 0.01
    w.storage.tick()
    s = mcap_safe.scan_mcap(mcap)
    assert s.chunks == 2 and sum(s.counts.values()) == 9, s
    w.close()
