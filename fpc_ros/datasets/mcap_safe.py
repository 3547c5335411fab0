"""Crash-safe MCAP bags: chunks with CRCs written and synced one at a time, a repair that closes a
bag cut off mid-recording (SIGKILL, power loss, full disk) at its last complete chunk, and a check
that names the first corrupt chunk.

rosbags' MCAP writer keeps the whole summary in memory and writes it, and metadata.yaml, only on
close, with chunk CRC 0. ``SafeWriter`` is its Writer with a storage that (1) writes each chunk's
CRC32 (rosbags' reader then checks it), (2) writes a chunk and its message indexes in one piece,
flushed and fsynced, so the file always ends in complete chunks plus at most one torn write, (3)
closes a chunk at least every ``CHUNK_PERIOD_S`` so slow topics are on disk too, and (4) on a
failed write (ENOSPC) truncates the torn bytes and raises, leaving a bag ``repair_bag`` closes.

``repair_bag`` is ``ros2 bag reindex`` for these bags: it scans the records, cuts the file after
the last complete, CRC-valid chunk, appends the summary and footer and writes metadata.yaml.
"""
from __future__ import annotations

import os
import time
from binascii import crc32
from collections import defaultdict
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2 import storage_mcap as sm

from fpc_ros.errors import DatasetError

MAGIC = b"\x89MCAP0\r\n"
#: a chunk is closed after this long even when small (a slow topic reaches the disk too)
CHUNK_PERIOD_S = 1.0
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MSG_INDEX, OP_DATA_END, OP_FOOTER = 0x03, 0x04, 0x05, 0x06, 0x07, 0x0F, 0x02


class _FullWrite:
    """An unbuffered file whose write() writes everything (or raises): no bytes wait in a buffer."""

    def __init__(self, path: Path, mode: str):
        self.f = open(path, mode, buffering=0)

    def write(self, data) -> int:
        view = memoryview(data).cast("B")
        done = 0
        while done < len(view):
            n = self.f.write(view[done:])
            if not n:
                raise OSError(28, "No space left on device")
            done += n
        return done

    def close(self) -> None:
        if not self.f.closed:
            try:
                os.fsync(self.f.fileno())
            finally:
                self.f.close()

    def __getattr__(self, name):
        return getattr(self.f, name)


class SafeMcapWriter(sm.McapWriter):
    """rosbags' McapWriter with chunk CRCs, one synced write per chunk and timed chunk closing."""

    def __init__(self, path: Path, compression) -> None:
        super().__init__(path, compression)
        self.bio.close()  # the header went through a buffered file: reopen unbuffered at its end
        self.bio = _FullWrite(self.path, "r+b")
        self.bio.seek(0, 2)
        os.fsync(self.bio.fileno())
        self._t_chunk = time.monotonic()
        self.failed: OSError | None = None

    def write(self, connection, timestamp: int, data) -> None:
        if self.failed is not None:
            raise self.failed
        super().write(connection, timestamp, data)
        self.tick()

    def tick(self) -> None:
        """Close the pending chunk when it is older than CHUNK_PERIOD_S (call now and then)."""
        if self.failed is None and self.chunk.bio.tell() and time.monotonic() - self._t_chunk >= CHUNK_PERIOD_S:
            self.close_chunk()

    def close(self, version: int, metadata: str) -> None:
        if self.failed is not None:  # the torn chunk is gone: write the summary of what is on disk
            self.chunk = sm.PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        super().close(version, metadata)

    def close_chunk(self) -> None:
        if self.failed is not None:
            raise self.failed
        raw = self.chunk.bio.getvalue()
        compressed = self.compressor(raw)
        base = self.bio.tell()
        out = BytesIO()
        rec = BytesIO()
        sm.write_uint64(rec, self.chunk.message_start_time)
        sm.write_uint64(rec, self.chunk.message_end_time)
        sm.write_uint64(rec, len(raw))
        sm.write_uint32(rec, crc32(raw))
        sm.write_string(rec, self.compression)
        sm.write_uint64(rec, len(compressed))
        rec.write(compressed)
        sm.write_record(out, OP_CHUNK, rec)
        chunk_len = out.tell()
        offsets = []
        for cid, msgs in self.chunk.msgs.items():
            offsets.append((cid, base + out.tell()))
            rec = BytesIO()
            sm.write_uint16(rec, cid)
            sm.write_uint32(rec, len(msgs) * 16)
            for ts, off in msgs:
                sm.write_uint64(rec, ts)
                sm.write_uint64(rec, off)
            sm.write_record(out, OP_MSG_INDEX, rec)
        try:
            self.bio.write(out.getbuffer())
            os.fsync(self.bio.fileno())
        except OSError as e:  # full disk, I/O error: cut the torn bytes so the file ends in whole chunks
            self.failed = e
            self.chunk = sm.PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
            try:
                self.bio.truncate(base)
                self.bio.seek(base)
            except OSError:
                pass
            raise
        idx = BytesIO()
        sm.write_uint64(idx, self.chunk.message_start_time)
        sm.write_uint64(idx, self.chunk.message_end_time)
        sm.write_uint64(idx, base)
        sm.write_uint64(idx, chunk_len)
        sm.write_uint32(idx, len(offsets) * 10)
        for cid, off in offsets:
            sm.write_uint16(idx, cid)
            sm.write_uint64(idx, off)
        sm.write_uint64(idx, out.tell() - chunk_len)
        sm.write_string(idx, self.compression)
        sm.write_uint64(idx, len(compressed))
        sm.write_uint64(idx, len(raw))
        self.chunks.append(idx)
        self.chunk = sm.PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        self._t_chunk = time.monotonic()


class SafeWriter(Writer):
    """rosbags Writer whose MCAP storage is SafeMcapWriter (sqlite3 unchanged)."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: SafeMcapWriter}


# --- scanning and repair ----------------------------------------------------------------------
@dataclass
class ScanResult:
    """What a scan of one .mcap file found. ``good_end``: byte offset after the last complete chunk
    (and its message indexes); ``problem``: why the scan stopped early ('' when the file is whole)."""

    path: Path
    size: int = 0
    closed: bool = False                       # has a data-end record, a summary and the footer
    good_end: int = 0
    chunks: int = 0
    schemas: dict = field(default_factory=dict)      # id -> sm.Schema
    channels: dict = field(default_factory=dict)     # id -> sm.Channel
    counts: dict = field(default_factory=lambda: defaultdict(int))  # channel id -> messages
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    chunk_index: list = field(default_factory=list)  # BytesIO bodies of chunk index records
    problem: str = ""
    bad_chunk: int | None = None               # 1-based number of the corrupt chunk, if any


def _u64(b: bytes, o: int = 0) -> int:
    return int.from_bytes(b[o:o + 8], "little")


def _parse_inner(raw: bytes, res: ScanResult, counts: dict, times: list) -> None:
    """Schemas, channels and message counts from a chunk's uncompressed records."""
    bio = BytesIO(raw)
    while bio.tell() < len(raw):
        op = bio.read(1)[0]
        body = sm.read_sized(bio)
        r = BytesIO(body)
        if op == OP_SCHEMA:
            (sid,) = sm.deserialize_uint16(r.read(2))
            res.schemas[sid] = sm.Schema(sid, sm.read_string(r), sm.read_string(r), sm.read_string(r))
        elif op == OP_CHANNEL:
            (cid,) = sm.deserialize_uint16(r.read(2))
            (sid,) = sm.deserialize_uint16(r.read(2))
            topic, enc = sm.read_string(r), sm.read_string(r)
            meta = sm.read_bytes(r)
            schema = res.schemas.get(sid)
            res.channels[cid] = sm.Channel(cid, schema.name if schema else "", topic, enc, meta)
        elif op == OP_MESSAGE:
            cid = int.from_bytes(body[0:2], "little")
            t = _u64(body, 6)
            counts[cid] += 1
            times.append(t)


def scan_mcap(path: str | Path) -> ScanResult:
    """Read every record of ``path``; stop at the first torn, corrupt or unknown one."""
    path = Path(path)
    res = ScanResult(path)
    with open(path, "rb") as f:
        data = f.read()
    res.size = len(data)
    if data[:8] != MAGIC or len(data) < 9 or data[8] != 0x01:
        raise DatasetError(f"{path}: not an MCAP file (bad magic or header)")
    pos = 8
    hlen = _u64(data, 9)
    pos = 17 + hlen
    res.good_end = pos
    while pos < len(data):
        if len(data) - pos < 9:
            res.problem = f"torn record at byte {pos} (file ends)"
            break
        op, ln = data[pos], _u64(data, pos + 1)
        body_at, end = pos + 9, pos + 9 + ln
        if end > len(data):
            res.problem = f"torn record at byte {pos} (needs {ln} bytes, {len(data) - body_at} left)"
            break
        body = data[body_at:end]
        if op == OP_CHUNK:
            n = res.chunks + 1
            try:
                t0, t1, usize, crc = _u64(body, 0), _u64(body, 8), _u64(body, 16), int.from_bytes(body[24:28], "little")
                r = BytesIO(body[28:])
                comp = sm.read_string(r)
                (csize,) = sm.deserialize_uint64(r.read(8))
                raw = sm.decompress(r.read(csize), comp, usize, 0)
                if crc and crc32(raw) != crc:
                    raise sm.ReaderError(f"CRC32 {crc32(raw):08x} != stored {crc:08x}")
                counts, times = defaultdict(int), []
                _parse_inner(raw, res, counts, times)
            except Exception as e:  # noqa: BLE001 - any broken byte in a chunk
                res.problem = f"chunk {n} at byte {pos} is corrupt: {e}"
                res.bad_chunk = n
                break
            # the chunk counts once its message indexes follow (they are written with it)
            q = end
            offsets = []
            while q + 9 <= len(data) and data[q] == OP_MSG_INDEX:
                qe = q + 9 + _u64(data, q + 1)
                if qe > len(data):
                    break
                offsets.append((int.from_bytes(data[q + 9:q + 11], "little"), q))
                q = qe
            res.chunks = n
            for cid, k in counts.items():
                res.counts[cid] += k
            if times:
                res.start_ns, res.end_ns = min(res.start_ns, min(times)), max(res.end_ns, max(times))
            idx = BytesIO()
            for v in (t0, t1, pos, end - pos):
                sm.write_uint64(idx, v)
            sm.write_uint32(idx, len(offsets) * 10)
            for cid, off in offsets:
                sm.write_uint16(idx, cid)
                sm.write_uint64(idx, off)
            sm.write_uint64(idx, q - end)
            sm.write_string(idx, comp)
            sm.write_uint64(idx, csize)
            sm.write_uint64(idx, usize)
            res.chunk_index.append(idx)
            pos = res.good_end = q
            continue
        if op == OP_DATA_END:
            res.closed = data[-8:] == MAGIC and len(data) >= 37 and data[-37] == OP_FOOTER
            if not res.closed:
                res.problem = f"data end at byte {pos} but no valid footer"
            break
        if op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE):  # records outside chunks (other writers)
            counts, times = defaultdict(int), []
            _parse_inner(data[pos:end], res, counts, times)
            for cid, k in counts.items():
                res.counts[cid] += k
            if times:
                res.start_ns, res.end_ns = min(res.start_ns, min(times)), max(res.end_ns, max(times))
        pos = res.good_end = end
    return res


def _mcap_file(bag: Path) -> Path:
    if not bag.is_dir():
        raise DatasetError(f"{bag}: not a bag folder")
    files = sorted(bag.glob("*.mcap"))
    if len(files) != 1:
        raise DatasetError(f"{bag}: expected one .mcap file, found {len(files)} (only MCAP bags can be repaired)")
    return files[0]


def check_bag(bag: str | Path) -> str:
    """'' when every chunk of the bag's MCAP file is whole and CRC-valid, else the first problem."""
    bag = Path(bag)
    files = sorted(bag.glob("*.mcap")) if bag.is_dir() else []
    for f in files:
        r = scan_mcap(f)
        if r.problem:
            hint = "" if r.bad_chunk else f"; fpc_record --recover {bag} closes it at its last complete chunk"
            return f"{f.name}: {r.problem}{hint}"
    return ""


@dataclass
class RepairSummary:
    bag: Path
    chunks: int
    messages: int
    cut_bytes: int
    problem: str
    was_closed: bool

    def line(self) -> str:
        if self.was_closed:
            return f"{self.bag}: the MCAP file was complete ({self.chunks} chunks, {self.messages} messages); metadata.yaml rewritten"
        return (f"{self.bag}: recovered {self.messages} messages in {self.chunks} complete chunks; "
                f"cut {self.cut_bytes} bytes after the last complete chunk ({self.problem or 'no footer'}); "
                f"metadata.yaml written")


def _metadata_yaml(mcap: Path, res: ScanResult, version: int = 8) -> str:
    from rosbags.rosbag2.metadata import dump_qos_v8
    from rosbags.rosbag2.storage_mcap import get_qos
    from rosbags.typesys import Stores, get_typestore
    from ruamel.yaml import YAML
    from io import StringIO
    ts = get_typestore(Stores.ROS2_JAZZY)
    count = sum(res.counts.values())
    start = res.start_ns if count else 0
    duration = max(0, res.end_ns - res.start_ns) if count else 0
    topics = []
    for cid, ch in sorted(res.channels.items()):
        try:
            digest = ts.hash_rihs01(ch.schema)
        except Exception:  # noqa: BLE001 - a type the store does not know
            digest = ""
        topics.append({"topic_metadata": {"name": ch.topic, "type": ch.schema, "serialization_format": ch.message_encoding,
                                          "offered_qos_profiles": dump_qos_v8(get_qos(ch.metadata)),
                                          "type_description_hash": digest},
                       "message_count": int(res.counts.get(cid, 0))})
    info = {"version": version, "storage_identifier": "mcap", "relative_file_paths": [mcap.name],
            "duration": {"nanoseconds": duration}, "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count, "topics_with_message_count": topics, "compression_format": "",
            "compression_mode": "", "files": [{"path": mcap.name, "starting_time": {"nanoseconds_since_epoch": start},
                                               "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": None, "ros_distro": "rosbags"}
    y = YAML(typ="safe")
    y.default_flow_style = False
    s = StringIO()
    y.dump({"rosbag2_bagfile_information": info}, s)
    return s.getvalue()


def repair_bag(bag: str | Path) -> RepairSummary:
    """Close a cut-off MCAP bag at its last complete chunk (summary, footer, metadata.yaml)."""
    bag = Path(bag)
    mcap = _mcap_file(bag)
    res = scan_mcap(mcap)
    if not res.closed:
        w = object.__new__(sm.McapWriter)  # rosbags' own summary writer over the scanned state
        w.path = mcap
        w.schemas = [res.schemas[k] for k in sorted(res.schemas)]
        w.channels = [res.channels[k] for k in sorted(res.channels)]
        w.chunks = res.chunk_index
        w.chunk = sm.PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        w.message_start_time = res.start_ns
        w.message_end_time = res.end_ns
        w.channel_stats = {cid: int(res.counts.get(cid, 0)) for cid in sorted(res.channels)}
        w.bio = _FullWrite(mcap, "r+b")
        try:
            w.bio.truncate(res.good_end)
            w.bio.seek(res.good_end)
            w.close(8, "")
        except OSError as e:
            raise DatasetError(f"{mcap}: cannot write the repaired summary: {e.strerror or e} "
                               "(free some space and run fpc_record --recover again)") from None
        finally:
            try:
                w.bio.close()
            except OSError:
                pass
    from fpc_ros.core.fileio import write_text_atomic
    try:
        write_text_atomic(bag / "metadata.yaml", _metadata_yaml(mcap, res))
    except OSError as e:
        raise DatasetError(f"{bag}/metadata.yaml: cannot write: {e.strerror or e}") from None
    return RepairSummary(bag, res.chunks, sum(res.counts.values()), res.size - res.good_end, res.problem, res.closed)
