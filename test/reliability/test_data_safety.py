"""Data on disk: ``fpc_record --recover`` never changes a closed bag (it lists corrupt chunks and writes a
repaired copy beside it), refuses what is not MCAP, and still closes a bag a kill left open in place.
Bags are written with the project's SafeWriter from generated messages (no ROS graph)."""
import hashlib
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader, StoragePlugin
from rosbags.typesys import Stores, get_typestore

from fpc_ros.datasets.mcap_safe import SafeWriter
from fpc_ros.tools import record

N_MSGS = 100
TS = get_typestore(Stores.ROS2_JAZZY)


def _bag(path: Path, n: int = N_MSGS, size: int = 50_000) -> Path:
    """A closed MCAP bag of ``n`` std_msgs/String of ``size`` bytes (5 chunks of about 1 MiB)."""
    string = TS.types["std_msgs/msg/String"]
    with SafeWriter(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/chat", "std_msgs/msg/String", typestore=TS)
        for k in range(n):
            w.write(c, 1_000_000 + k, TS.serialize_cdr(string(data=f"{k:04d}" + "x" * size), "std_msgs/msg/String"))
    return path


def _digest(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def _flip(mcap: Path, at: int, mask: int = 0x01) -> None:
    data = bytearray(mcap.read_bytes())
    data[at] ^= mask
    mcap.write_bytes(bytes(data))


def _read_all(bag: Path) -> list[str]:
    with Reader(bag) as rd:
        out = [TS.deserialize_cdr(raw, c.msgtype).data[:4] for c, _, raw in rd.messages()]
        assert rd.message_count == len(out)
    return out


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(start, end) of every chunk record, walking the records from the header (MCAP layout)."""
    pos, out = 8, []
    while pos + 9 <= len(data) and data[pos] != 0x0F:
        end = pos + 9 + int.from_bytes(data[pos + 1:pos + 9], "little")
        if data[pos] == 0x06:
            out.append((pos, end))
        pos = end
    return out


def _where(mcap: Path, what: str) -> int:
    """A byte offset to damage: inside the 2nd chunk's data, its length field, its opcode, its first
    message index, a chunk index entry of the summary."""
    data = mcap.read_bytes()
    at, end = _chunks(data)[1]
    if what == "payload":
        return (at + end) // 2
    if what == "length":
        return at + 1 + 5            # a high byte of the record length: the record now runs past the file
    if what == "opcode":
        return at
    if what == "message index":
        return end + 9 + 2 + 4 + 8   # the first entry's offset
    s = int.from_bytes(data[-28:-20], "little")
    k = data.index(b"\x08", s)       # the first chunk index record of the summary
    return k + 9 + 16                # its chunk start offset


@pytest.mark.parametrize("damage", ["payload", "length", "opcode", "message index", "summary"])
def test_recover_never_changes_a_closed_bag_and_writes_a_copy_beside_it(tmp_path, capsys, damage):
    bag = _bag(tmp_path / "run")
    mcap = bag / "run.mcap"
    size = mcap.stat().st_size
    _flip(mcap, _where(mcap, damage), 0x40 if damage in ("length", "opcode") else 0x01)
    before = _digest(bag)
    assert record.main(["--recover", str(bag)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert _digest(bag) == before and mcap.stat().st_size == size       # not a byte changed
    assert out[-1].startswith(f"{bag}: 1 corrupt chunk(s)") and "the bag is left as it is" in out[-1]
    assert len(out) == 2 and out[0].startswith("run: chunk ") and " is corrupt: " in out[0]
    copy = tmp_path / "run.repaired"
    assert f"{copy}: a copy with the" in out[-1]
    got = _read_all(copy)
    if damage == "summary":  # every chunk reads: the copy holds all messages, with a new summary
        assert got == [f"{k:04d}" for k in range(N_MSGS)]
    else:  # one chunk is lost, every other message is there, in order
        assert N_MSGS - 30 <= len(got) < N_MSGS and got == sorted(got)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "run.repaired"]  # no temporary left


def test_recover_of_a_whole_closed_bag_changes_nothing(tmp_path, capsys):
    bag = _bag(tmp_path / "run")
    before = _digest(bag)
    assert record.main(["--recover", str(bag)]) == 0
    assert "the MCAP file is complete (5 chunks, 100 messages); nothing to repair" in capsys.readouterr().out
    assert _digest(bag) == before


def test_recover_refuses_when_the_copy_exists(tmp_path, capsys):
    bag = _bag(tmp_path / "run")
    _flip(bag / "run.mcap", _where(bag / "run.mcap", "payload"))
    (tmp_path / "run.repaired").mkdir()
    (tmp_path / "run.repaired" / "keep.txt").write_text("mine")
    before = _digest(bag)
    assert record.main(["--recover", str(bag)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"error: {tmp_path / 'run.repaired'}: exists (move it away and run fpc_record --recover again); "
                   f"{bag} has 1 corrupt chunk(s) and is left as it is")
    assert _digest(bag) == before and (tmp_path / "run.repaired" / "keep.txt").read_text() == "mine"


@pytest.mark.parametrize("content, text", [
    (None, "not a usable MCAP file: its header is cut off (30 bytes)"),        # the first 30 bytes of a bag
    (b"x" * 30, "not an MCAP file (bad magic or header)"),
    (b"", "not an MCAP file (bad magic or header)"),
])
def test_recover_of_a_file_that_is_not_mcap_is_an_error(tmp_path, capsys, content, text):
    bag = tmp_path / "b"
    bag.mkdir()
    if content is None:
        content = (_bag(tmp_path / "whole") / "whole.mcap").read_bytes()[:30]
    (bag / "b.mcap").write_bytes(content)
    assert record.main(["--recover", str(bag)]) == 2
    assert capsys.readouterr().err.strip() == f"error: {bag / 'b.mcap'}: {text}"
    assert (bag / "b.mcap").read_bytes() == content and sorted(p.name for p in bag.iterdir()) == ["b.mcap"]


def _open_bag(tmp_path: Path, keep: float) -> Path:
    """A bag as a kill leaves it: the summary and footer gone, cut ``keep`` of the way into the data."""
    bag = _bag(tmp_path / "run")
    mcap = bag / "run.mcap"
    data = mcap.read_bytes()
    end = data.index(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00")  # the data end record
    mcap.write_bytes(data[:int(end * keep)])
    (bag / "metadata.yaml").unlink()
    return bag


def test_recover_closes_a_bag_a_kill_left_open_in_place(tmp_path, capsys):
    bag = _open_bag(tmp_path, 0.9)
    assert record.main(["--recover", str(bag)]) == 0
    assert "recovered" in capsys.readouterr().out
    got = _read_all(bag)
    assert 60 <= len(got) < N_MSGS and got == [f"{k:04d}" for k in range(len(got))]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_recover_of_an_open_bag_with_a_corrupt_middle_chunk_writes_a_copy(tmp_path, capsys):
    bag = _open_bag(tmp_path, 0.9)
    mcap = bag / "run.mcap"
    _flip(mcap, _where(mcap, "payload"))
    before = _digest(bag)
    assert record.main(["--recover", str(bag)]) == 1
    assert "1 corrupt chunk(s)" in capsys.readouterr().out
    assert _digest(bag) == before
    got = _read_all(tmp_path / "run.repaired")
    assert 40 <= len(got) < 90 and got == sorted(got)


def test_recover_of_an_open_bag_without_a_complete_chunk_leaves_it(tmp_path, capsys):
    bag = _bag(tmp_path / "run")
    mcap = bag / "run.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[:_chunks(data)[0][0] + 1000])  # killed inside the first chunk
    before = _digest(bag)
    assert record.main(["--recover", str(bag)]) == 2
    assert "no complete chunk to recover" in capsys.readouterr().err
    assert _digest(bag) == before
