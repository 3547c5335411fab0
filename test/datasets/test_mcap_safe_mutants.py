"""datasets/mcap_safe.py on small bags written here (two topics, chunks closed by hand, the clock frozen), checked
against a record walker written in this file and rosbags' reader: the chunk CRCs, short and zero-byte writes, the
fsync on close, the chunk timer's boundary, a failed chunk write (cut back, counted out of the summary, the error
raised again), what a scan reports for a torn tail and for damage in a closed file (the exact byte offsets), the
repair in place and the copy, check_bag's hints, metadata.yaml's counts and times, the opcodes that are records."""
import errno
import zlib

import pytest
import yaml
from rosbags.rosbag2 import Reader, StoragePlugin
from rosbags.typesys import Stores, get_typestore

from fpc_ros.datasets import mcap_safe
from fpc_ros.datasets.mcap_safe import (CHUNK_PERIOD_S, MAGIC, RepairSummary, SafeWriter, _FullWrite, _valid_op,
                                        check_bag, repair_bag, scan_mcap)
from fpc_ros.errors import DatasetError

TS = get_typestore(Stores.ROS2_JAZZY)
STRING = TS.types["std_msgs/msg/String"]
T0 = 5_000


def _u64(b, o):
    return int.from_bytes(b[o:o + 8], "little")


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, start, end) of every record from the header to the data end record (MCAP layout)."""
    pos, out = 8, []
    while pos + 9 <= len(data):
        end = pos + 9 + _u64(data, pos + 1)
        if end > len(data):
            break
        out.append((data[pos], pos, end))
        if data[pos] == 0x0F:
            break
        pos = end
    return out


def _chunk_fields(data: bytes, at: int) -> tuple[int, int, int, int, bytes]:
    """(t0, t1, uncompressed size, stored CRC, uncompressed records) of the (uncompressed) chunk record at ``at``."""
    b = at + 9
    clen = int.from_bytes(data[b + 28:b + 32], "little")
    csize = _u64(data, b + 32 + clen)
    raw = data[b + 40 + clen:b + 40 + clen + csize]
    return _u64(data, b), _u64(data, b + 8), _u64(data, b + 16), int.from_bytes(data[b + 24:b + 28], "little"), raw


@pytest.fixture
def frozen(monkeypatch):
    """mcap_safe's clock, frozen (chunks close only by hand or when the test moves it)."""
    clock = [100.0]
    monkeypatch.setattr(mcap_safe.time, "monotonic", lambda: clock[0])
    return clock


def _write(path, chunks=((3, 1), (2, 0), (1, 3)), close=True):
    """A bag of String messages on /a (channel 1) and /b (channel 2); chunk k holds chunks[k] = (n on /a, n on /b)
    messages, stamps T0 + 10 i in write order, data 'i:topic'. Returns (writer, the messages in order)."""
    w = SafeWriter(path, version=8, storage_plugin=StoragePlugin.MCAP)
    w.open()
    ca = w.add_connection("/a", "std_msgs/msg/String", typestore=TS)
    cb = w.add_connection("/b", "std_msgs/msg/String", typestore=TS)
    sent, i = [], 0
    for na, nb in chunks:
        for c, n in ((ca, na), (cb, nb)):
            for _ in range(n):
                text = f"{i}:{c.topic}"
                w.write(c, T0 + 10 * i, TS.serialize_cdr(STRING(data=text), "std_msgs/msg/String"))
                sent.append((c.topic, T0 + 10 * i, text))
                i += 1
        w.storage.close_chunk()
    if close:
        w.close()
    return w, sent


def _read(bag):
    with Reader(bag) as rd:
        got = [(c.topic, t, TS.deserialize_cdr(raw, c.msgtype).data) for c, t, raw in rd.messages()]
        assert rd.message_count == len(got)
    return got


def _chunk_records(data):
    return [(a, e) for op, a, e in _records(data) if op == 0x06]


def test_chunks_carry_their_crc_and_a_scan_finds_every_record(tmp_path, frozen):
    _, sent = _write(tmp_path / "b")
    mcap = tmp_path / "b" / "b.mcap"
    data = mcap.read_bytes()
    recs = _records(data)
    chunks = _chunk_records(data)
    assert len(chunks) == 3
    for (at, _), (n, first) in zip(chunks, ((4, 0), (2, 4), (4, 6))):
        t0, t1, usize, crc, raw = _chunk_fields(data, at)
        assert crc == zlib.crc32(raw) != 0 and usize == len(raw)
        assert (t0, t1) == (T0 + 10 * first, T0 + 10 * (first + n - 1))
    assert _read(tmp_path / "b") == sent
    s = scan_mcap(mcap)
    assert s.closed and s.problem == s.summary_problem == "" and s.bad == [] and s.bad_chunk is None
    assert (s.chunks, s.prefix_chunks) == (3, 3)
    assert dict(s.counts) == {1: 6, 2: 4}
    assert (s.start_ns, s.end_ns) == (T0, T0 + 90) and s.size == len(data)
    assert s.header_end == recs[0][2] and recs[0][0] == 0x01
    assert [(g.at, g.end) for g in s.good] == chunks
    data_end = next(a for op, a, _ in recs if op == 0x0F)
    assert s.good_end == max(e for op, _, e in recs if op in (0x06, 0x07, 0x0C))  # the last record before data end
    assert s.good_end <= data_end
    assert [g.t0 for g in s.good] == [T0, T0 + 40, T0 + 60]
    assert [sorted((c, len(v)) for c, v in g.msgs.items()) for g in s.good] == [[(1, 3), (2, 1)], [(1, 2)],
                                                                                  [(1, 1), (2, 3)]]
    # each chunk's message indexes follow it, one per channel, and end where the next record starts
    for g in s.good:
        assert [data[off] for _, off in g.index_offsets] == [0x07] * len(g.msgs)
        assert sorted(c for c, _ in g.index_offsets) == sorted(g.msgs)
        assert g.index_end in [a for _, a, _ in recs]
    assert sorted(s.channels) == [1, 2] and s.channels[2].topic == "/b" and sorted(s.schemas) == [1]
    assert check_bag(tmp_path / "b") == ""


class _Short:
    """A file whose write() takes at most 3 bytes, or none at all after ``stop`` bytes."""

    def __init__(self, stop=None):
        self.got, self.stop = bytearray(), stop

    def write(self, view):
        if self.stop is not None and len(self.got) >= self.stop:
            return 0
        part = bytes(view[:3])
        self.got += part
        return len(part)


def test_full_write_writes_everything_through_short_writes_and_a_zero_write_is_enospc():
    fw = object.__new__(_FullWrite)
    fw.f = _Short()
    assert fw.write(b"0123456789") == 10 and bytes(fw.f.got) == b"0123456789"
    assert fw.write(memoryview(b"ab")) == 2 and bytes(fw.f.got) == b"0123456789ab"
    fw.f = _Short(stop=4)
    with pytest.raises(OSError) as ei:
        fw.write(b"0123456789")
    assert ei.value.errno == errno.ENOSPC and bytes(fw.f.got) == b"012345"


def test_full_write_close_syncs_once_then_closes(tmp_path, monkeypatch):
    synced = []
    real = mcap_safe.os.fsync
    monkeypatch.setattr(mcap_safe.os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    fw = _FullWrite(tmp_path / "f", "wb")
    fd = fw.fileno()
    fw.write(b"abc")
    fw.close()
    assert synced == [fd] and fw.f.closed and fw.closed
    fw.close()  # a second close does nothing
    assert synced == [fd]
    assert (tmp_path / "f").read_bytes() == b"abc"


def test_the_chunk_timer_runs_from_the_last_close_and_closes_at_the_period(tmp_path, frozen):
    w, _ = _write(tmp_path / "b", chunks=(), close=False)
    st, ca = w.storage, w.connections[0]
    n = lambda: len(_chunk_records((tmp_path / "b" / "b.mcap").read_bytes()))
    msg = lambda text: TS.serialize_cdr(STRING(data=text), "std_msgs/msg/String")
    frozen[0] += CHUNK_PERIOD_S * 0.5
    w.write(ca, T0, msg("x"))
    assert n() == 0  # half a period after the writer opened
    frozen[0] += CHUNK_PERIOD_S * 0.5
    st.tick()
    assert n() == 1  # exactly the period: closed
    closed_at = frozen[0]
    w.write(ca, T0 + 1, msg("y"))
    frozen[0] = closed_at + CHUNK_PERIOD_S * 0.999
    st.tick()
    assert n() == 1  # the timer restarted at the close: younger than the period
    frozen[0] = closed_at + CHUNK_PERIOD_S
    st.tick()
    assert n() == 2
    frozen[0] += 5 * CHUNK_PERIOD_S
    st.tick()
    assert n() == 2  # nothing pending: no empty chunk
    w.close()
    assert [m[2] for m in _read(tmp_path / "b")] == ["x", "y"]


def test_a_failed_chunk_write_is_cut_back_counted_out_and_raised_again(tmp_path, frozen, monkeypatch):
    w, sent = _write(tmp_path / "b", chunks=((2, 1),), close=False)
    st = w.storage
    mcap = tmp_path / "b" / "b.mcap"
    size = mcap.stat().st_size
    ca, cb = w.connections
    real = _FullWrite.write
    boom = OSError(errno.ENOSPC, "No space left on device")

    def write(self, data):
        real(self, bytes(memoryview(data).cast("B")[:50]))  # a torn write: 50 bytes reach the file
        raise boom
    for c, t in ((ca, 1), (cb, 2), (cb, 3)):
        w.write(c, T0 + 100 + t, TS.serialize_cdr(STRING(data=f"lost{t}"), "std_msgs/msg/String"))
    monkeypatch.setattr(_FullWrite, "write", write)
    with pytest.raises(OSError) as ei:
        st.close_chunk()
    assert ei.value is boom and st.failed is boom
    assert mcap.stat().st_size == size  # the torn bytes are cut
    assert st.chunk.bio.tell() == 0 and st.channel_stats == {1: 2, 2: 1}
    with pytest.raises(OSError) as again:
        w.write(ca, T0 + 200, b"\x00" * 8)
    assert again.value is boom
    with pytest.raises(OSError):
        st.close_chunk()
    st.tick()  # a failed writer's timer does nothing
    monkeypatch.setattr(_FullWrite, "write", real)
    w.close()  # the summary of what is on disk
    s = scan_mcap(mcap)
    assert s.closed and s.problem == s.summary_problem == "" and s.chunks == 1
    assert dict(s.counts) == {1: 2, 2: 1}
    # rosbags' metadata.yaml counts the lost messages too; the recorder rewrites it from the file
    assert repair_bag(tmp_path / "b", own_metadata=True).metadata_written
    assert _read(tmp_path / "b") == sent


def _cut(tmp_path, at_fn):
    bag = tmp_path / "b"
    _, sent = _write(bag)
    mcap = bag / "b.mcap"
    data = mcap.read_bytes()
    cut = at_fn(data)
    mcap.write_bytes(data[:cut])
    (bag / "metadata.yaml").unlink()
    return bag, mcap, data, cut, sent


def test_a_tail_torn_inside_a_chunk_is_named_and_repaired_in_place(tmp_path):
    bag, mcap, data, cut, sent = _cut(tmp_path, lambda d: (lambda c: c[1][0] + 30)(_chunk_records(d)))
    chunks = _chunk_records(data)
    at = chunks[1][0]
    ln = _u64(data, at + 1)
    s = scan_mcap(mcap)
    assert not s.closed and s.problem == f"torn record at byte {at} (needs {ln} bytes, {cut - at - 9} left)"
    assert (s.chunks, s.prefix_chunks) == (1, 1) and s.good_end == at and s.bad == []
    assert dict(s.counts) == {1: 3, 2: 1}
    assert check_bag(bag) == (f"b.mcap: {s.problem}; fpc_record --recover {bag} closes it at its last complete "
                              "chunk")
    r = repair_bag(bag)
    assert (r.chunks, r.messages, r.cut_bytes, r.problem, r.was_closed, r.copy) == (1, 4, cut - at, s.problem,
                                                                                     False, None)
    assert r.line() == (f"{bag}: recovered 4 messages in 1 complete chunks; cut {cut - at} bytes after the last "
                        f"complete chunk ({s.problem}); metadata.yaml written")
    assert mcap.read_bytes()[:at] == data[:at] and mcap.read_bytes()[-8:] == MAGIC
    assert _read(bag) == sent[:4]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 4 and info["starting_time"]["nanoseconds_since_epoch"] == T0
    assert info["duration"]["nanoseconds"] == 30
    assert [(t["topic_metadata"]["name"], t["message_count"]) for t in info["topics_with_message_count"]] == [
        ("/a", 3), ("/b", 1)]
    assert check_bag(bag) == "" and scan_mcap(mcap).summary_problem == ""


def test_a_tail_cut_inside_a_record_header_and_a_data_end_without_footer(tmp_path):
    bag, mcap, data, cut, _ = _cut(tmp_path, lambda d: _chunk_records(d)[2][0] + 5)
    s = scan_mcap(mcap)
    assert s.problem == f"torn record at byte {cut - 5} (file ends)" and s.prefix_chunks == 2
    de = next(a for op, a, _ in _records(data) if op == 0x0F)
    mcap.write_bytes(data[:de + 13])
    s = scan_mcap(mcap)
    assert s.problem == f"data end at byte {de} but no valid footer" and s.chunks == 3 and not s.closed
    r = repair_bag(bag)
    assert r.chunks == 3 and r.messages == 10 and r.cut_bytes == de + 13 - s.good_end


def test_no_complete_chunk_is_an_error_that_leaves_the_file(tmp_path):
    bag, mcap, data, cut, _ = _cut(tmp_path, lambda d: _chunk_records(d)[0][0] + 20)
    with pytest.raises(DatasetError, match=r"no complete chunk to recover \(torn record at byte \d+"):
        repair_bag(bag)
    assert mcap.read_bytes() == data[:cut]


def test_a_closed_bag_with_a_bad_crc_is_listed_and_copied(tmp_path):
    bag = tmp_path / "b"
    _, sent = _write(bag)
    mcap = bag / "b.mcap"
    data = bytearray(mcap.read_bytes())
    at, end = _chunk_records(bytes(data))[1]
    _, _, _, _, raw = _chunk_fields(bytes(data), at)
    data[end - 3] ^= 0x20  # a byte of the second chunk's last message text: only the CRC sees it
    mcap.write_bytes(bytes(data))
    s = scan_mcap(mcap)
    bad_crc = zlib.crc32(bytes(data[end - len(raw):end]))
    assert [(b.number, b.at) for b in s.bad] == [(2, at)] and s.bad_chunk == 2
    assert s.bad[0].why == f"CRC32 {bad_crc:08x} != stored {zlib.crc32(raw):08x}"
    assert s.problem == f"chunk 2 at byte {at} is corrupt: {s.bad[0].why}"
    assert (s.chunks, s.prefix_chunks) == (2, 1) and dict(s.counts) == {1: 4, 2: 4}
    assert check_bag(bag) == (f"b.mcap: {s.problem}; fpc_record --recover {bag} writes a copy without it beside "
                              "the bag")
    before = mcap.read_bytes()
    r = repair_bag(bag)
    assert mcap.read_bytes() == before and r.copy == tmp_path / "b.repaired" and r.was_closed
    assert (r.chunks, r.messages, r.cut_bytes) == (2, 8, 0)  # nothing cut: the bag is left as it is
    assert r.lines() == [f"b: chunk 2 at byte {at} is corrupt: {s.bad[0].why}",
                         f"{bag}: 1 corrupt chunk(s); the bag is left as it is; {r.copy}: a copy with the 2 readable "
                         "chunks (8 messages)"]
    assert _read(r.copy) == sent[:4] + sent[6:]
    assert check_bag(r.copy) == ""
    info = yaml.safe_load((r.copy / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 8 and info["duration"]["nanoseconds"] == 90


def test_a_whole_closed_bag_gets_metadata_only_when_missing_or_asked(tmp_path):
    bag = tmp_path / "b"
    _write(bag)
    meta = bag / "metadata.yaml"
    meta.write_text("mine")
    r = repair_bag(bag)
    assert (r.was_closed, r.metadata_written, r.chunks, r.messages, r.cut_bytes) == (True, False, 3, 10, 0)
    assert meta.read_text() == "mine"
    assert r.line() == f"{bag}: the MCAP file is complete (3 chunks, 10 messages); nothing to repair"
    r = repair_bag(bag, own_metadata=True)
    assert r.metadata_written and r.line().endswith("metadata.yaml written")
    assert yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]["message_count"] == 10
    meta.unlink()
    assert repair_bag(bag).metadata_written and meta.is_file()


def test_a_summary_whose_statistics_disagree_is_named(tmp_path):
    bag = tmp_path / "b"
    _write(bag)
    mcap = bag / "b.mcap"
    data = bytearray(mcap.read_bytes())
    start = _u64(data, len(data) - 28)
    pos = start
    while data[pos] != 0x0B:
        pos += 9 + _u64(data, pos + 1)
    data[pos + 9] += 1  # the message count
    mcap.write_bytes(bytes(data))
    s = scan_mcap(mcap)
    assert s.problem == "" and s.summary_problem == f"the summary's statistics at byte {pos} do not match the chunks"
    assert s.chunks == 3
    assert check_bag(bag).startswith(f"b.mcap: {s.summary_problem}; fpc_record --recover")


def test_a_damaged_footer_is_named(tmp_path):
    bag = tmp_path / "b"
    _write(bag)
    mcap = bag / "b.mcap"
    data = bytearray(mcap.read_bytes())
    data[-37] = 0x01  # the footer's opcode
    mcap.write_bytes(bytes(data))
    s = scan_mcap(mcap)
    assert s.closed and s.summary_problem == "the footer is damaged" and s.chunks == 3


def test_the_header_byte_after_the_magic_must_be_the_header_opcode(tmp_path):
    bag = tmp_path / "b"
    _write(bag)
    mcap = bag / "b.mcap"
    data = bytearray(mcap.read_bytes())
    data[8] = 0x02
    mcap.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=r"not an MCAP file \(bad magic or header\)"):
        scan_mcap(mcap)


def test_only_mcap_opcodes_and_private_records_are_records():
    assert [op for op in range(256) if _valid_op(op)] == list(range(0x01, 0x10)) + list(range(0x80, 0x100))


def test_repair_summary_lines_of_an_open_bag_without_a_problem_text(tmp_path):
    r = RepairSummary(tmp_path / "x", 2, 7, 11, "", False)
    assert r.lines() == [f"{tmp_path / 'x'}: recovered 7 messages in 2 complete chunks; cut 11 bytes after the last "
                         "complete chunk (no footer); metadata.yaml written"]


def _flip_chunk_text(mcap, k):
    """Flip a bit of chunk k's last message text (only its CRC sees it)."""
    data = bytearray(mcap.read_bytes())
    data[_chunk_records(bytes(data))[k][1] - 3] ^= 0x20
    mcap.write_bytes(bytes(data))


def test_a_closed_bag_with_one_readable_chunk_is_copied_and_with_none_is_an_error(tmp_path, frozen):
    bag = tmp_path / "b"
    _, sent = _write(bag, chunks=((3, 1), (2, 0)))
    _flip_chunk_text(bag / "b.mcap", 1)
    r = repair_bag(bag)
    assert (r.chunks, r.messages) == (1, 4) and _read(r.copy) == sent[:4]
    one = tmp_path / "one"
    _write(one, chunks=((2, 1),))
    _flip_chunk_text(one / "one.mcap", 0)
    before = (one / "one.mcap").read_bytes()
    with pytest.raises(DatasetError, match=r"one.mcap: no readable chunk \(chunk 1 at byte \d+ is corrupt: CRC32 .*\); "
                                           r"left as it is$"):
        repair_bag(one)
    assert (one / "one.mcap").read_bytes() == before and not (tmp_path / "one.repaired").exists()


def test_a_closed_bag_whose_summary_disagrees_is_copied_with_the_reason(tmp_path, frozen):
    bag = tmp_path / "b"
    _, sent = _write(bag)
    mcap = bag / "b.mcap"
    data = bytearray(mcap.read_bytes())
    pos = _u64(data, len(data) - 28)
    while data[pos] != 0x0B:
        pos += 9 + _u64(data, pos + 1)
    data[pos + 9] += 1  # the statistics' message count
    mcap.write_bytes(bytes(data))
    why = f"the summary's statistics at byte {pos} do not match the chunks"
    r = repair_bag(bag)
    assert r.problem == why and r.bad == [] and r.was_closed and (r.chunks, r.messages, r.cut_bytes) == (3, 10, 0)
    assert r.line() == (f"{bag}: 0 corrupt chunk(s); {why}; the bag is left as it is; {r.copy}: a copy with the 3 "
                        "readable chunks (10 messages)")
    assert _read(r.copy) == sent and check_bag(r.copy) == ""
