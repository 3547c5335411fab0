"""Data on disk: ``fpc_record --recover`` never changes a closed bag (it lists corrupt chunks and writes a
repaired copy beside it), refuses what is not MCAP, and still closes a bag a kill left open in place;
``--overwrite`` (fpc_convert, fpc_record, fpc_render) deletes only a folder the tool wrote and never
an output that overlaps the source; sqlite3 is refused for recording; CLI names stay inside OUT.
Bags are written with the project's SafeWriter from generated messages (no ROS graph)."""
import hashlib
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin
from rosbags.typesys import Stores, get_typestore

from fpc_ros.datasets import convert, synthetic
from fpc_ros.datasets.mcap_safe import SafeWriter
from fpc_ros.errors import DatasetError, InputError
from fpc_ros.tools import record

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "datasets"))
from stereo_helpers import T0_NS, random_frames, rectified_calib, trajectory  # noqa: E402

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
    """relative path -> sha256 of every file under ``folder``."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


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
    if what == "length low byte":
        return at + 1                # the record now ends inside its own bytes or the next record's
    if what == "opcode":
        return at
    if what == "message index":
        return end + 9 + 2 + 4 + 8   # the first entry's offset
    s = int.from_bytes(data[-28:-20], "little")
    k = data.index(b"\x08", s)       # the first chunk index record of the summary
    return k + 9 + 16                # its chunk start offset


@pytest.mark.parametrize("damage", ["payload", "length", "length low byte", "opcode", "message index", "summary"])
def test_recover_never_changes_a_closed_bag_and_writes_a_copy_beside_it(tmp_path, capsys, damage):
    bag = _bag(tmp_path / "run")
    mcap = bag / "run.mcap"
    size = mcap.stat().st_size
    _flip(mcap, _where(mcap, damage), 0x40 if damage in ("length", "length low byte", "opcode") else 0x01)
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
    else:  # the damaged chunk is lost, every other one is there, in order
        missing = sorted(set(range(N_MSGS)) - {int(k) for k in got})  # the 2nd chunk's ~21 messages, one run
        assert got == sorted(got) and 15 <= len(missing) <= 25 and missing == list(range(missing[0], missing[-1] + 1))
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


# --- --overwrite and overlapping outputs ------------------------------------------------------
@pytest.fixture
def kitti_src(tmp_path):
    """A 3-frame KITTI folder (sequences/00) and a file beside it that must survive."""
    from fpc_ros.datasets.kitti import write_kitti
    stamps = T0_NS + 50_000_000 * np.arange(3)
    src = write_kitti(tmp_path / "kitti", "00", rectified_calib(), random_frames(stamps, seed=3), trajectory(stamps))
    (tmp_path / "beside.txt").write_text("keep me")
    return src


@pytest.mark.parametrize("out, rel", [
    ("kitti", "is"),                          # OUT = SRC
    ("kitti/sequences/00/bag", "lies inside"),  # OUT inside SRC
    (".", "contains"),                        # OUT holds SRC (and what lies beside it)
    ("link", "is"),                           # a symbolic link to SRC
])
def test_convert_refuses_an_output_that_overlaps_the_source(tmp_path, kitti_src, capsys, out, rel):
    os.symlink(kitti_src, tmp_path / "link")
    before = _digest(tmp_path)
    assert convert.main(["kitti", str(kitti_src), str(tmp_path / out), "--overwrite", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err == (f"error: {tmp_path / out}: the output {tmp_path / out} {rel} the source {kitti_src}; "
                   "give an output path outside it\n")
    assert _digest(tmp_path) == before


def test_convert_refuses_an_empty_output(tmp_path, kitti_src, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    before = _digest(tmp_path)
    with pytest.raises(SystemExit) as ei:
        convert.main(["kitti", str(kitti_src), "", "--overwrite", "--no-progress"])
    assert ei.value.code == 2
    assert "argument out: expected a path, got an empty value ''" in capsys.readouterr().err
    assert _digest(tmp_path) == before


def test_overwrite_replaces_only_a_bag(tmp_path, kitti_src, capsys):
    mine = tmp_path / "mine"
    (mine / "sub").mkdir(parents=True)
    (mine / "notes.txt").write_text("mine")
    (mine / "sub" / "x.mcap").write_text("mine")
    before = _digest(mine)
    assert convert.main(["kitti", str(kitti_src), str(mine), "--overwrite", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--overwrite replaces only a folder this tool wrote" in err
    assert f"{mine} is not one: it holds no metadata.yaml and no .fpc_output" in err
    assert _digest(mine) == before
    (mine / "metadata.yaml").write_text("not: a bag\n")  # a metadata.yaml beside other things is not enough
    assert convert.main(["kitti", str(kitti_src), str(mine), "--overwrite", "--no-progress"]) == 2
    assert "it holds 'notes.txt', which is not a file of the bag (and 1 more)" in capsys.readouterr().err
    bag = tmp_path / "bag"
    assert convert.main(["kitti", str(kitti_src), str(bag), "--no-progress"]) == 0
    assert convert.main(["kitti", str(kitti_src), str(bag), "--overwrite", "--no-progress"]) == 0  # its own bag
    assert sorted(p.name for p in bag.iterdir()) == ["bag.mcap", "metadata.yaml"]
    (tmp_path / "file").write_text("x")
    assert convert.main(["kitti", str(kitti_src), str(tmp_path / "file"), "--overwrite", "--no-progress"]) == 2
    assert "is not one: it is a file, not a folder" in capsys.readouterr().err


def test_record_overwrite_refuses_a_folder_that_is_not_a_bag(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    with pytest.raises(DatasetError, match=r"mine is not one: it holds no metadata.yaml"):
        record.Recorder(None, mine, record.RecordOptions(overwrite=True))
    assert (mine / "thesis.tex").read_text() == "years of work"
    bag = _bag(tmp_path / "bag", n=3)
    rec = record.Recorder(None, bag, record.RecordOptions(overwrite=True))  # a bag: replaced
    rec.close()
    assert _read_all(bag) == []


def test_record_refuses_sqlite3_with_the_reason(tmp_path, capsys):
    assert record.main([str(tmp_path / "b"), "--storage", "sqlite3"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --storage sqlite3: refused for recording: ") and err.count("\n") == 1
    assert "a kill keeps no message" in err and not (tmp_path / "b").exists()
    with pytest.raises(InputError, match="refused for recording"):
        record.RecordOptions(storage="sqlite3")


@pytest.mark.parametrize("args, text", [
    (["--sequence", "../../escaped"], "argument --sequence: expected a plain name"),
    (["--sequence", ".."], "argument --sequence: expected a plain name"),
    (["--sequence", "/abs/path"], "argument --sequence: expected a plain name"),
    (["--frames", "100000000000"], "argument --frames: must be <= 100000, got '100000000000'"),
    (["--frames", "1e11"], "argument --frames: expected an integer, got '1e11'"),
])
def test_render_refuses_names_and_sizes_that_leave_out(tmp_path, capsys, args, text):
    out = tmp_path / "a" / "b" / "out"
    with pytest.raises(SystemExit) as ei:
        synthetic.main(["car", str(out), "--width", "64", "--height", "32", "--frames", "2", "--no-progress"] + args)
    assert ei.value.code == 2 and text in capsys.readouterr().err
    assert list(tmp_path.rglob("*")) == []


def test_render_overwrite_replaces_only_what_it_wrote(tmp_path, capsys):
    out = tmp_path / "seq"
    small = ["car", str(out), "--width", "64", "--height", "32", "--frames", "2", "--no-progress"]
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    assert synthetic.main(small + ["--overwrite"]) == 2
    assert "seq is not one: it holds no metadata.yaml and no .fpc_output" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "mine"
    (out / "keep.txt").unlink()
    out.rmdir()
    assert synthetic.main(small) == 0 and (out / ".fpc_output").is_file()
    assert synthetic.main(small + ["--overwrite"]) == 0 and (out / "sequences" / "00").is_dir()


def test_dataset_writers_replace_only_a_folder_they_wrote(tmp_path):
    from fpc_ros.datasets.kitti import write_kitti
    stamps = T0_NS + 50_000_000 * np.arange(2)
    root = tmp_path / "k"
    root.mkdir()
    (root / "mine.txt").write_text("mine")
    with pytest.raises(DatasetError, match=r"k is not one: it holds no metadata.yaml and no .fpc_output"):
        write_kitti(root, "00", rectified_calib(), random_frames(stamps), overwrite=True)
    assert sorted(p.name for p in root.iterdir()) == ["mine.txt"]
    (root / "mine.txt").unlink()
    root.rmdir()
    write_kitti(root, "00", rectified_calib(), random_frames(stamps))
    assert (root / ".fpc_output").is_file()
    write_kitti(root, "01", rectified_calib(), random_frames(stamps), overwrite=True)  # its own output
    assert sorted(p.name for p in (root / "sequences").iterdir()) == ["01"]


def test_mutation_work_copy_replaces_only_its_own_copy(tmp_path):
    from fpc_ros.eval import mutation
    (tmp_path / "pose").mkdir()
    (tmp_path / "pose" / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=r"pose: exists and is not a mutation work copy"):
        mutation.prepare("pose", tmp_path, strings=False)
    assert [p.name for p in (tmp_path / "pose").iterdir()] == ["notes.txt"]


def test_recover_on_single_bit_flips_anywhere_never_changes_the_bag(tmp_path):
    """20 seeded single-bit flips over a closed bag (chunks, message indexes, summary, footer): the file
    keeps every byte; the result is 'complete' only when rosbags reads every message, else a copy that
    rosbags reads in full, or a one-line error."""
    import random

    from fpc_ros.datasets.mcap_safe import repair_bag
    whole = _bag(tmp_path / "whole", n=45, size=30_000)
    data = (whole / "whole.mcap").read_bytes()
    rng = random.Random(26)
    spots = rng.sample(range(len(data)), 12) + rng.sample(range(len(data) - 600, len(data)), 8)
    for i, at in enumerate(spots):
        bag = tmp_path / f"b{i}"
        bag.mkdir()
        flipped = bytearray(data)
        flipped[at] ^= 1 << rng.randrange(8)
        (bag / "whole.mcap").write_bytes(bytes(flipped))
        (bag / "metadata.yaml").write_bytes((whole / "metadata.yaml").read_bytes())
        try:
            s = repair_bag(bag)
        except DatasetError:
            s = None
        assert (bag / "whole.mcap").read_bytes() == bytes(flipped), at
        if s is not None and s.copy is None:
            assert len(_read_all(bag)) == 45, at
        elif s is not None:
            assert len(_read_all(s.copy)) == s.messages > 0, at


def test_overwrite_replaces_a_recording_a_kill_left_without_metadata(tmp_path):
    bag = _open_bag(tmp_path, 0.5)  # run.mcap only
    rec = record.Recorder(None, bag, record.RecordOptions(overwrite=True))
    rec.close()
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run.mcap"] and _read_all(bag) == []


def test_write_bag_overwrite_replaces_only_a_bag(tmp_path):
    """write_bag(overwrite=True) called from Python refuses a folder that is not a bag, and keeps it whole."""
    from fpc_ros.datasets.bag import write_bag
    from fpc_ros.datasets.synthetic import SyntheticConfig, render_sequence
    from fpc_ros.errors import DatasetError

    seq = render_sequence(SyntheticConfig(kind="car", n_frames=2, width=310, height=94, seed=1))
    precious = tmp_path / "notes"
    precious.mkdir()
    (precious / "data.txt").write_text("keep me")
    with pytest.raises(DatasetError, match="--overwrite replaces only a folder this tool wrote"):
        write_bag(seq, precious, overwrite=True)
    assert (precious / "data.txt").read_text() == "keep me"
    bag = tmp_path / "bag"
    write_bag(seq, bag)
    write_bag(seq, bag, overwrite=True)   # a bag is replaced
    assert (bag / "metadata.yaml").is_file()
