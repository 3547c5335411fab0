"""Crash-safe MCAP bags: chunks with CRCs written and synced one at a time, a repair that closes a
bag cut off mid-recording (SIGKILL, power loss, full disk) at its last complete chunk, and a check
that names the first corrupt chunk.

rosbags' MCAP writer keeps the whole summary in memory and writes it, and metadata.yaml, only on
close, with chunk CRC 0. ``SafeWriter`` is its Writer with a storage that (1) writes each chunk's
CRC32 (rosbags' reader then checks it), (2) writes a chunk and its message indexes in one piece,
flushed and fsynced, so the file always ends in complete chunks plus at most one torn write, (3)
closes a chunk at least every ``CHUNK_PERIOD_S`` so slow topics are on disk too, and (4) on a
failed write (ENOSPC) truncates the torn bytes and raises, leaving a bag ``repair_bag`` closes.

``repair_bag`` is ``ros2 bag reindex`` for these bags: on a file a kill or full disk cut off it
cuts the torn tail after the last complete, CRC-valid chunk, appends the summary and footer and
writes metadata.yaml. A file that was closed (it ends in the MCAP magic) is never changed: its
corrupt chunks are listed and the readable ones copied into a new bag beside it.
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
OP_CHUNK_INDEX = 0x08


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
            for cid, msgs in self.chunk.msgs.items():  # the summary counts only what is on disk
                self.channel_stats[cid] = self.channel_stats.get(cid, 0) - len(msgs)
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
#: the footer record (opcode, length, 20-byte body) and the closing magic
FOOTER_LEN = 37


def _valid_op(op: int) -> bool:
    """MCAP opcodes 0x01..0x0F, and 0x80..0xFF (private records); anything else is damage."""
    return 0x01 <= op <= 0x0F or op >= 0x80


@dataclass
class BadChunk:
    """A chunk (or a damaged stretch of records where chunks were) that cannot be read."""

    number: int   # 1-based, in file order
    at: int       # byte offset of its record
    why: str

    def line(self, name: str) -> str:
        return f"{name}: chunk {self.number} at byte {self.at} is corrupt: {self.why}"


@dataclass
class GoodChunk:
    """A complete, CRC-valid chunk: its record is bytes [at, end) of the file."""

    at: int
    end: int
    t0: int
    t1: int
    comp: str
    csize: int
    usize: int
    msgs: dict    # channel id -> [(log_time_ns, offset of the message record in the uncompressed chunk)]
    index_offsets: list = field(default_factory=list)  # (channel id, file offset) of its message indexes
    index_end: int = 0                                  # file offset after its message indexes

    def index_entry(self) -> BytesIO:
        """The chunk index record body this chunk has in a summary (file offsets)."""
        return _chunk_index_entry(self.t0, self.t1, self.at, self.end - self.at, self.index_offsets,
                                  self.index_end - self.end, self.comp, self.csize, self.usize)


@dataclass
class ScanResult:
    """What a scan of one .mcap file found. ``closed``: the file ends in the MCAP magic (a writer
    closed it); ``good_end``: byte offset after the readable records before the first problem;
    ``problem``: the first problem ('' when the file is whole). The scan goes past a corrupt chunk
    (to the next record, or in a closed file to the next chunk its summary indexes), so ``chunks``,
    ``counts`` and ``good`` cover every readable chunk and ``bad`` lists every unreadable one."""

    path: Path
    size: int = 0
    closed: bool = False
    header_end: int = 0
    good_end: int = 0
    chunks: int = 0                            # readable chunks, all of them
    prefix_chunks: int = 0                     # readable chunks before the first problem
    schemas: dict = field(default_factory=dict)      # id -> sm.Schema
    channels: dict = field(default_factory=dict)     # id -> sm.Channel
    counts: dict = field(default_factory=lambda: defaultdict(int))  # channel id -> messages
    start_ns: int = 2**63 - 1
    end_ns: int = 0
    chunk_index: list = field(default_factory=list)  # BytesIO bodies of chunk index records (file offsets)
    good: list = field(default_factory=list)         # GoodChunk per readable chunk
    bad: list = field(default_factory=list)          # BadChunk per unreadable chunk or damaged stretch
    problem: str = ""
    bad_chunk: int | None = None               # 1-based number of the first corrupt chunk, if any
    summary_problem: str = ""                  # a closed file whose footer or summary cannot be read


def _u64(b: bytes, o: int = 0) -> int:
    return int.from_bytes(b[o:o + 8], "little")


def _parse_inner(raw: bytes, res: ScanResult, counts: dict, times: list, msgs: dict | None = None) -> None:
    """Schemas, channels and message counts from records in ``raw`` (a chunk's uncompressed data);
    ``msgs``: channel id -> [(log_time, offset)] of every message record."""
    bio = BytesIO(raw)
    while bio.tell() < len(raw):
        at = bio.tell()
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
            if len(body) < 22:
                raise sm.ReaderError(f"message record at {at} is {len(body)} bytes (at least 22)")
            cid = int.from_bytes(body[0:2], "little")
            t = _u64(body, 6)
            counts[cid] += 1
            times.append(t)
            if msgs is not None:
                msgs[cid].append((t, at))


def _footer_summary_start(data: bytes) -> int | None:
    """The summary's byte offset from the footer (0: no summary), or None when the footer is damaged."""
    n = len(data)
    if n < 17 + FOOTER_LEN or data[-FOOTER_LEN] != OP_FOOTER or _u64(data, n - 36) != 20:
        return None
    s = _u64(data, n - 28)
    return s if s == 0 or 17 <= s <= n - FOOTER_LEN else None


def _read_summary(data: bytes, start: int, res: ScanResult) -> tuple[list[int], str]:
    """Schemas and channels (into ``res``) and the chunk offsets of a closed file's summary section;
    the offsets read so far and a problem ('' when it reads)."""
    end, pos, starts = len(data) - FOOTER_LEN, start, []
    while pos < end:
        if end - pos < 9 or pos + 9 + _u64(data, pos + 1) > end or not _valid_op(data[pos]):
            return starts, f"the summary is damaged at byte {pos}"
        op, stop = data[pos], pos + 9 + _u64(data, pos + 1)
        try:
            if op in (OP_SCHEMA, OP_CHANNEL):
                _parse_inner(data[pos:stop], res, defaultdict(int), [])
            elif op == OP_CHUNK_INDEX:
                starts.append(_u64(data, pos + 9 + 16))
        except Exception:  # noqa: BLE001 - any broken byte in the summary
            return starts, f"the summary is damaged at byte {pos}"
        pos = stop
    return sorted(set(starts)), ""


def _read_chunk(data: bytes, pos: int, end: int, limit: int, res: ScanResult):
    """Check the chunk record at [pos, end) and the message indexes after it (up to ``limit``);
    (GoodChunk, end of its message indexes, counts, times). Raises on any broken byte."""
    body = data[pos + 9:end]
    t0, t1, usize, crc = _u64(body, 0), _u64(body, 8), _u64(body, 16), int.from_bytes(body[24:28], "little")
    r = BytesIO(body[28:])
    comp = sm.read_string(r)
    (csize,) = sm.deserialize_uint64(r.read(8))
    raw = sm.decompress(r.read(csize), comp, usize, 0)
    if crc and crc32(raw) != crc:
        raise sm.ReaderError(f"CRC32 {crc32(raw):08x} != stored {crc:08x}")
    counts, times, msgs = defaultdict(int), [], defaultdict(list)
    _parse_inner(raw, res, counts, times, msgs)
    at = {off: (cid, t) for cid, lst in msgs.items() for t, off in lst}
    q = end  # the message indexes written with the chunk must point at its messages
    while q + 9 <= limit and data[q] == OP_MSG_INDEX:
        qe = q + 9 + _u64(data, q + 1)
        if qe > limit:
            break  # torn after the chunk: the chunk itself is whole
        cid, n = int.from_bytes(data[q + 9:q + 11], "little"), int.from_bytes(data[q + 11:q + 15], "little")
        if 15 + n > qe - q or n % 16:
            raise sm.ReaderError(f"message index at byte {q} has a bad length")
        for k in range(q + 15, q + 15 + n, 16):
            if at.get(_u64(data, k + 8)) != (cid, _u64(data, k)):
                raise sm.ReaderError(f"message index at byte {q} does not match the chunk's messages")
        q = qe
    offsets, k = [], end
    while k < q:
        offsets.append((int.from_bytes(data[k + 9:k + 11], "little"), k))
        k += 9 + _u64(data, k + 1)
    return GoodChunk(pos, end, t0, t1, comp, csize, usize, dict(msgs), offsets, q), q, counts, times


def _skip_msg_indexes(data: bytes, q: int, limit: int) -> int:
    while q + 9 <= limit and data[q] == OP_MSG_INDEX and q + 9 + _u64(data, q + 1) <= limit:
        q += 9 + _u64(data, q + 1)
    return q


def _chunk_index_entry(t0, t1, at, length, offsets, index_len, comp, csize, usize) -> BytesIO:
    idx = BytesIO()
    for v in (t0, t1, at, length):
        sm.write_uint64(idx, v)
    sm.write_uint32(idx, len(offsets) * 10)
    for cid, off in offsets:
        sm.write_uint16(idx, cid)
        sm.write_uint64(idx, off)
    sm.write_uint64(idx, index_len)
    sm.write_string(idx, comp)
    sm.write_uint64(idx, csize)
    sm.write_uint64(idx, usize)
    return idx


def _add_times(res: ScanResult, counts: dict, times: list) -> None:
    for cid, k in counts.items():
        res.counts[cid] += k
    if times:
        res.start_ns, res.end_ns = min(res.start_ns, min(times)), max(res.end_ns, max(times))


def scan_mcap(path: str | Path) -> ScanResult:
    """Read every record of ``path``: each chunk is decompressed, CRC-checked and its message indexes
    matched; a corrupt chunk is listed and the scan goes on. DatasetError when it is not MCAP at all."""
    path = Path(path)
    res = ScanResult(path)
    with open(path, "rb") as f:
        data = f.read()
    res.size = len(data)
    if data[:8] != MAGIC or len(data) < 17 or data[8] != 0x01:
        raise DatasetError(f"{path}: not an MCAP file (bad magic or header)")
    res.header_end = res.good_end = 17 + _u64(data, 9)
    if res.header_end > len(data):
        raise DatasetError(f"{path}: not a usable MCAP file: its header is cut off ({len(data)} bytes)")
    res.closed = len(data) >= res.header_end + 8 and data[-8:] == MAGIC
    limit, index_starts = len(data), []
    if res.closed:
        s = _footer_summary_start(data)
        if s is None:
            res.summary_problem, limit = "the footer is damaged", len(data) - 8
        else:
            limit = s or len(data) - FOOTER_LEN
            if s:
                index_starts, res.summary_problem = _read_summary(data, s, res)
    summary_defs = (dict(res.schemas), dict(res.channels))  # the chunks' own records replace them below

    def problem(text: str) -> None:
        res.problem = res.problem or text

    pos, prefix, number, chunk_at = res.header_end, True, 0, set()
    after_bad = False  # the bytes after a corrupt chunk (a broken length misaligns what follows)
    while pos < limit:
        op = data[pos]
        ln = _u64(data, pos + 1) if limit - pos >= 9 else None
        end = pos + 9 + ln if ln is not None else limit + 1
        if end > limit or not _valid_op(op):
            if not res.closed:  # the tail a kill or a full disk leaves
                problem(f"torn record at byte {pos} (file ends)" if ln is None else
                        f"torn record at byte {pos} (needs {ln} bytes, {len(data) - pos - 9} left)")
                break
            nxt = next((s for s in index_starts if s > pos), None)
            if after_bad and nxt is not None:  # part of the damage already listed: go on at the next chunk
                pos = nxt
                continue
            number += 1
            why = f"damaged record (opcode 0x{op:02x}) up to byte {nxt if nxt is not None else limit}"
            res.bad.append(BadChunk(number, pos, why))
            problem(f"chunk {number} at byte {pos} is corrupt: {why}")
            res.bad_chunk = res.bad_chunk or number
            prefix = False
            if nxt is None:
                break
            pos = nxt
            continue
        if op == OP_CHUNK:
            number += 1
            chunk_at.add(pos)
            try:
                good, q, counts, times = _read_chunk(data, pos, end, limit, res)
            except Exception as e:  # noqa: BLE001 - any broken byte in a chunk
                if after_bad and index_starts and pos not in index_starts:  # misread bytes of listed damage
                    number -= 1
                    pos = _skip_msg_indexes(data, end, limit)
                    continue
                res.bad.append(BadChunk(number, pos, str(e)))
                problem(f"chunk {number} at byte {pos} is corrupt: {e}")
                res.bad_chunk = res.bad_chunk or number
                prefix, after_bad = False, True
                pos = _skip_msg_indexes(data, end, limit)
                continue
            after_bad = False
            res.chunks += 1
            res.good.append(good)
            _add_times(res, counts, times)
            res.chunk_index.append(good.index_entry())
            if prefix:
                res.prefix_chunks += 1
                res.good_end = q
            pos = q
            continue
        if op == OP_DATA_END:
            if not res.closed:
                problem(f"data end at byte {pos} but no valid footer")
            break
        if op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE) and (prefix or not res.closed):  # outside chunks (other
            # writers); in a closed file after damage they may be misread bytes, so only chunks count there
            counts, times = defaultdict(int), []
            try:
                _parse_inner(data[pos:end], res, counts, times)
            except Exception as e:  # noqa: BLE001
                problem(f"record at byte {pos} is corrupt: {e}")
                prefix = False
                if not res.closed:
                    break
            _add_times(res, counts, times)
        pos = end
        if prefix:
            res.good_end = end
    for s in index_starts:  # a chunk the summary indexes that the scan did not reach (misread bytes before it)
        if s in chunk_at or any(b.at == s for b in res.bad):
            continue
        e = s + 9 + _u64(data, s + 1) if s + 9 <= limit else limit + 1
        try:
            if data[s] != OP_CHUNK or e > limit:
                raise sm.ReaderError("no chunk record where the summary's chunk index puts one")
            good, q, counts, times = _read_chunk(data, s, e, limit, res)
        except Exception as exc:  # noqa: BLE001 - any broken byte in a chunk
            n = 1 + sum(1 for a in chunk_at if a < s)
            res.bad.append(BadChunk(n, s, str(exc)))
            problem(f"chunk {n} at byte {s} is corrupt: {exc}")
            continue
        chunk_at.add(s)
        res.chunks += 1
        res.good.append(good)
        _add_times(res, counts, times)
    res.good.sort(key=lambda g: g.at)
    res.bad.sort(key=lambda b: b.at)
    if res.closed and not res.summary_problem:
        differ = [k for defs, now in zip(summary_defs, (res.schemas, res.channels)) for k in defs
                  if now.get(k) != defs[k]]
        if differ:
            res.summary_problem = f"the summary's schema or channel {differ[0]} differs from the chunks' record of it"
    if res.closed and not res.summary_problem:
        res.summary_problem = _check_header(data, res.header_end) or (
            _check_summary(data, _footer_summary_start(data) or 0, limit, res))
    return res


def _check_header(data: bytes, end: int) -> str:
    """'' when the header record's two strings (profile, library) fill it exactly."""
    try:
        r = BytesIO(data[17:end])
        sm.read_string(r)
        sm.read_string(r)
        if r.tell() == end - 17:
            return ""
    except Exception:  # noqa: BLE001 - any broken byte in the header
        pass
    return "the header record is damaged"


def _index_fields(body: bytes) -> tuple:
    """A chunk index record's fields, the message index offsets as a set (writers order them freely)."""
    r = BytesIO(body)
    head = sm.deserialize_uint64(r.read(8)) + sm.deserialize_uint64(r.read(8)) + \
        sm.deserialize_uint64(r.read(8)) + sm.deserialize_uint64(r.read(8))
    (ln,) = sm.deserialize_uint32(r.read(4))
    m = r.read(ln)
    offsets = frozenset((int.from_bytes(m[k:k + 2], "little"), _u64(m, k + 2)) for k in range(0, ln, 10))
    (idx_len,) = sm.deserialize_uint64(r.read(8))
    comp = sm.read_string(r)
    sizes = sm.deserialize_uint64(r.read(8)) + sm.deserialize_uint64(r.read(8))
    if r.tell() != len(body) or len(m) != ln or ln % 10:
        raise sm.ReaderError("chunk index record of a wrong length")
    return head, offsets, idx_len, comp, sizes


def _check_summary(data: bytes, start: int, limit: int, res: ScanResult) -> str:
    """'' when a closed file's summary agrees with its chunks: every chunk index entry equals the one
    the chunk itself gives, the statistics count what the chunks hold, the offset records and the
    metadata index point at records of their kind. Else what disagrees."""
    if not start:
        return ""
    n, end = len(data), len(data) - FOOTER_LEN
    recs, pos = [], start
    while pos < end:
        recs.append((data[pos], pos, data[pos + 9:pos + 9 + _u64(data, pos + 1)]))
        pos += 9 + _u64(data, pos + 1)
    ops_at = {p: op for op, p, _ in recs}
    good = {g.at: g for g in res.good}
    bad_at = {b.at for b in res.bad}
    indexed = set()
    try:
        for op, at, body in recs:
            if op == OP_CHUNK_INDEX:
                c = _u64(body, 16)
                indexed.add(c)
                if c in good and _index_fields(body) != _index_fields(good[c].index_entry().getvalue()):
                    return f"the summary's chunk index entry at byte {at} does not match the chunk at byte {c}"
            elif op == 0x0E:  # summary offset: a group of records of one opcode
                grp, s0, ln = body[0], _u64(body, 1), _u64(body, 9)
                inside = [p for p in ops_at if s0 <= p < s0 + ln]
                if ln == 0 and start <= s0 <= end:  # an empty group (no attachments, say)
                    continue
                if not inside or s0 not in ops_at or any(ops_at[p] != grp for p in inside) or s0 + ln > end:
                    return f"the summary offset record at byte {at} points at no group of records"
            elif op == 0x0D:  # metadata index
                m0, ln = _u64(body, 0), _u64(body, 8)
                if m0 + ln > limit or data[m0] != 0x0C or 9 + _u64(data, m0 + 1) != ln:
                    return f"the metadata index at byte {at} points at no metadata record"
            elif op == 0x0B and not res.bad:  # statistics
                r = BytesIO(body)
                (count,) = sm.deserialize_uint64(r.read(8))
                r.read(2 + 4 + 4 + 4)
                (chunks,) = sm.deserialize_uint32(r.read(4))
                r.read(16)
                (ln,) = sm.deserialize_uint32(r.read(4))
                stats = {int.from_bytes(body[46 + k:48 + k], "little"): _u64(body, 48 + k) for k in range(0, ln, 10)}
                want = {c: k for c, k in res.counts.items() if k}
                if (count != sum(want.values()) or chunks != res.chunks or len(body) != 46 + ln
                        or {c: k for c, k in stats.items() if k} != want):
                    return f"the summary's statistics at byte {at} do not match the chunks"
    except Exception:  # noqa: BLE001 - any broken byte in the summary
        return "the summary is damaged"
    missing = sorted(a for a in set(good) | bad_at if a not in indexed and a in good)
    if missing:
        return f"the chunk at byte {missing[0]} is missing from the summary's chunk index"
    so = _u64(data, n - 20)
    if so and ops_at.get(so) != 0x0E:
        return "the footer's summary offset points at no summary offset record"
    return ""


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
        if r.problem or r.summary_problem:
            if r.bad or r.closed:
                hint = f"; fpc_record --recover {bag} writes a copy without it beside the bag"
            else:
                hint = f"; fpc_record --recover {bag} closes it at its last complete chunk"
            return f"{f.name}: {r.problem or r.summary_problem}{hint}"
    return ""


@dataclass
class RepairSummary:
    bag: Path
    chunks: int
    messages: int
    cut_bytes: int
    problem: str
    was_closed: bool
    bad: list = field(default_factory=list)   # BadChunk, one per unreadable chunk
    copy: Path | None = None                  # the repaired copy beside the bag (the bag is untouched)
    metadata_written: bool = False

    def lines(self) -> list[str]:
        """One line per corrupt chunk, then what was done."""
        name = self.bag.name
        out = [b.line(name) for b in self.bad]
        if self.copy is not None:
            out.append(f"{self.bag}: {len(self.bad)} corrupt chunk(s){'; ' + self.problem if not self.bad else ''}; "
                       f"the bag is left as it is; {self.copy}: a copy with the {self.chunks} readable chunks "
                       f"({self.messages} messages)")
        elif self.was_closed:
            out.append(f"{self.bag}: the MCAP file is complete ({self.chunks} chunks, {self.messages} messages); "
                       + ("metadata.yaml written" if self.metadata_written else "nothing to repair"))
        else:
            out.append(f"{self.bag}: recovered {self.messages} messages in {self.chunks} complete chunks; "
                       f"cut {self.cut_bytes} bytes after the last complete chunk ({self.problem or 'no footer'}); "
                       f"metadata.yaml written")
        return out

    def line(self) -> str:
        return self.lines()[-1]


def _metadata_yaml(mcap: Path, res: ScanResult, version: int = 8) -> str:
    from io import StringIO

    from rosbags.rosbag2.metadata import dump_qos_v8
    from rosbags.rosbag2.storage_mcap import get_qos
    from rosbags.typesys import Stores, get_typestore
    from ruamel.yaml import YAML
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


def _summary_writer(path: Path, res: ScanResult, chunks: list, bio) -> sm.McapWriter:
    """rosbags' own summary writer over scanned state (channels without a known schema left out)."""
    w = object.__new__(sm.McapWriter)
    w.path = path
    w.schemas = [res.schemas[k] for k in sorted(res.schemas)]
    names = {s.name for s in w.schemas}
    w.channels = [res.channels[k] for k in sorted(res.channels) if res.channels[k].schema in names]
    w.chunks = chunks
    w.chunk = sm.PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
    w.message_start_time = res.start_ns
    w.message_end_time = res.end_ns
    w.channel_stats = {c.id: int(res.counts.get(c.id, 0)) for c in w.channels}
    w.bio = bio
    return w


def _write_copy(bag: Path, mcap: Path, res: ScanResult) -> Path:
    """The readable chunks of ``mcap`` as a new closed bag ``BAG.repaired`` beside ``bag`` (written in a
    temporary folder, renamed into place; message indexes rebuilt from the chunks' own records)."""
    import shutil
    import tempfile

    from fpc_ros.core.fileio import current_umask, write_text_atomic
    dest = bag.parent / f"{bag.name}.repaired"
    if dest.exists() or dest.is_symlink():
        raise DatasetError(f"{dest}: exists (move it away and run fpc_record --recover again); "
                           f"{bag} has {len(res.bad)} corrupt chunk(s) and is left as it is")
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", dir=bag.parent))
    except OSError as e:
        raise DatasetError(f"{bag.parent}: cannot write the repaired copy: {e.strerror or e}; "
                           f"{bag} is left as it is") from None
    try:
        os.chmod(tmp, 0o777 & ~current_umask())
        out_path = tmp / f"{dest.name}.mcap"
        out = _FullWrite(out_path, "xb")
        entries = []
        try:
            with open(mcap, "rb") as src:
                header = BytesIO()  # a fresh header: the original's may be the damage
                sm.write_string(header, "ros2")
                sm.write_string(header, "fpc_ros recover")
                out.write(MAGIC)
                sm.write_record(out, 0x01, header)
                for g in res.good:
                    src.seek(g.at)
                    rec = src.read(g.end - g.at)
                    base = out.tell()
                    out.write(rec)
                    idx, offsets = BytesIO(), []
                    for cid, lst in g.msgs.items():
                        offsets.append((cid, base + len(rec) + idx.tell()))
                        body = BytesIO()
                        sm.write_uint16(body, cid)
                        sm.write_uint32(body, len(lst) * 16)
                        for t, off in lst:
                            sm.write_uint64(body, t)
                            sm.write_uint64(body, off)
                        sm.write_record(idx, OP_MSG_INDEX, body)
                    out.write(idx.getbuffer())
                    entries.append(_chunk_index_entry(g.t0, g.t1, base, len(rec), offsets, idx.tell(),
                                                      g.comp, g.csize, g.usize))
            _summary_writer(out_path, res, entries, out).close(8, "")
        finally:
            out.close()
        write_text_atomic(tmp / "metadata.yaml", _metadata_yaml(out_path, res))
        os.rename(tmp, dest)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise DatasetError(f"{dest}: cannot write the repaired copy: {e.strerror or e} (nothing was left there); "
                           f"{bag} is left as it is") from None
    return dest


def repair_bag(bag: str | Path, *, own_metadata: bool = False) -> RepairSummary:
    """``fpc_record --recover``. A bag a kill or a full disk cut off (its file does not end in the MCAP
    magic, nothing readable after the first problem) is closed in place at its last complete chunk
    (summary, footer, metadata.yaml). Any other damage (a closed file with a corrupt chunk or summary,
    readable chunks after a corrupt one) leaves the bag as it is: the corrupt chunks are listed and
    the readable ones written to a new bag ``BAG.repaired`` beside it. A complete file is not touched
    (metadata.yaml is written only when it is missing, or with ``own_metadata``: the recorder that just
    wrote the bag and stopped on a failed write, whose metadata.yaml counts the torn chunk too)."""
    bag = Path(bag)
    mcap = _mcap_file(bag)
    res = scan_mcap(mcap)
    messages = sum(res.counts.values())
    if res.closed and not res.problem and not res.summary_problem:
        meta = bag / "metadata.yaml"
        wrote = own_metadata or not meta.exists()
        if wrote:
            _write_metadata(bag, mcap, res)
        return RepairSummary(bag, res.chunks, messages, 0, "", True, metadata_written=wrote)
    if res.closed or res.chunks > res.prefix_chunks:
        if res.chunks == 0:
            raise DatasetError(f"{mcap}: no readable chunk ({res.problem or res.summary_problem}); left as it is")
        copy = _write_copy(bag, mcap, res)
        return RepairSummary(bag, res.chunks, messages, 0, res.problem or res.summary_problem, res.closed,
                             bad=list(res.bad), copy=copy)
    if res.chunks == 0:
        raise DatasetError(f"{mcap}: no complete chunk to recover ({res.problem or 'nothing after the header'}); "
                           "the file is left as it is")
    w = _summary_writer(mcap, res, res.chunk_index, _FullWrite(mcap, "r+b"))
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
    _write_metadata(bag, mcap, res)
    return RepairSummary(bag, res.chunks, messages, res.size - res.good_end, res.problem, False, bad=list(res.bad))


def _write_metadata(bag: Path, mcap: Path, res: ScanResult) -> None:
    from fpc_ros.core.fileio import write_text_atomic
    try:
        write_text_atomic(bag / "metadata.yaml", _metadata_yaml(mcap, res))
    except OSError as e:
        raise DatasetError(f"{bag}/metadata.yaml: cannot write: {e.strerror or e}") from None
