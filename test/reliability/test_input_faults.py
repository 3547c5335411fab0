"""Input faults: damaged text and image files, degenerate stereo geometry, absurd distortion, stamp
jumps and repeats in bags, non-finite and out-of-range CLI numbers, unwritable outputs. Each checks
the exit code, the one-line message (what, where, which value) and what is left on disk."""
import contextlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from fpc_ros.datasets import convert
from fpc_ros.errors import DatasetError

#: conftest.SMALL: the sequences other tests render too (cached per session)
CAR = dict(n_frames=40, width=620, height=188)
DRONE = dict(n_frames=40, width=376, height=240)
RNG_BYTES = bytes(np.random.default_rng(7).integers(0, 256, 600, dtype=np.uint8)) + b"\xff\xfe"


@pytest.fixture(scope="module")
def kitti_src(write_cached):
    return write_cached("car", "kitti", **CAR)


@pytest.fixture(scope="module")
def euroc_src(write_cached):
    return write_cached("drone", "euroc", **DRONE)


def _yaml_set(path, key, value):
    lines = path.read_text().splitlines()
    for i, t in enumerate(lines):
        if re.match(rf"^\s*{key}\s*:", t):
            j = i
            if "data" in t or t.rstrip().endswith(":"):  # an OpenCV matrix block: replace up to its data list
                while "data" not in lines[j]:
                    j += 1
                end = j
                while "]" not in lines[end]:
                    end += 1
                lines[i:end + 1] = [f"{key}: {value}"]
            else:
                lines[i] = f"{key}: {value}"
            path.write_text("\n".join(lines) + "\n")
            return
    raise AssertionError(f"{key} not in {path}")


def _yaml_get(path, key):
    import yaml
    text = "\n".join("#" + t if t.startswith("%YAML") else t for t in path.read_text().splitlines())
    doc = yaml.load(text, Loader=type("L", (yaml.SafeLoader,), {}))
    v = doc[key]
    return v["data"] if isinstance(v, dict) else v


def _damage_kitti(root, case):
    seq = root / "sequences" / "00"
    if case == "calib_bytes":
        (seq / "calib.txt").write_bytes(b"P0: 1 0 0\n" + RNG_BYTES)
    elif case == "times_bytes":
        (seq / "times.txt").write_bytes(b"0.0\n0.1\n" + RNG_BYTES)
    elif case == "times_back":
        t = (seq / "times.txt").read_text().splitlines()
        t[5], t[6] = t[6], t[5]
        (seq / "times.txt").write_text("\n".join(t) + "\n")
    elif case == "times_repeat":
        t = (seq / "times.txt").read_text().splitlines()
        t[4] = t[3]
        (seq / "times.txt").write_text("\n".join(t) + "\n")
    elif case == "png_truncated":
        p = sorted((seq / "image_0").glob("*.png"))[2]
        p.write_bytes(p.read_bytes()[:200])
    elif case == "png_garbage":
        p = sorted((seq / "image_1").glob("*.png"))[1]
        p.write_bytes(RNG_BYTES)


def _damage_euroc(root, case):
    mav = root / "mav0"
    if case == "yaml_bytes":
        (mav / "cam0" / "sensor.yaml").write_bytes(b"%YAML:1.0\nT_BS:\n" + RNG_BYTES)
    elif case == "csv_bytes":
        (mav / "cam1" / "data.csv").write_bytes(b"#timestamp [ns],filename\n" + RNG_BYTES)
    elif case == "same_T_BS":
        T0 = _yaml_get(mav / "cam0" / "sensor.yaml", "T_BS")
        _yaml_set(mav / "cam1" / "sensor.yaml", "T_BS", "{rows: 4, cols: 4, data: [" + ", ".join(map(str, T0)) + "]}")
    elif case == "k1_50":
        D = _yaml_get(mav / "cam0" / "sensor.yaml", "distortion_coefficients")
        _yaml_set(mav / "cam0" / "sensor.yaml", "distortion_coefficients", f"[50.0, {D[1]}, {D[2]}, {D[3]}]")
    elif case == "f_zero":
        K = _yaml_get(mav / "cam0" / "sensor.yaml", "intrinsics")
        _yaml_set(mav / "cam0" / "sensor.yaml", "intrinsics", f"[0.0, 0.0, {K[2]}, {K[3]}]")


KITTI_CASES = [
    ("calib_bytes", r"sequences/00/calib.txt line 2: byte 0x[0-9a-f]{2} at column \d+ is not UTF-8 text"),
    ("times_bytes", r"sequences/00/times.txt line 3: byte 0x[0-9a-f]{2} at column \d+ is not UTF-8 text"),
    ("times_back", r"times.txt line 7: timestamp \d+ is not greater than the previous \d+"),
    ("times_repeat", r"times.txt line 5: timestamp \d+ is not greater than the previous \d+"),
    ("png_truncated", r"image_0/000002.png: cannot decode image"),
    ("png_garbage", r"image_1/000001.png: cannot decode image"),
]
EUROC_CASES = [
    ("yaml_bytes", r"cam0/sensor.yaml line 3: byte 0x[0-9a-f]{2} at column \d+ is not UTF-8 text"),
    ("csv_bytes", r"cam1/data.csv line 2: byte 0x[0-9a-f]{2} at column \d+ is not UTF-8 text"),
    ("same_T_BS", r"cam1/sensor.yaml line \d+: T_BS puts cam1 at cam0's position \(baseline 0 m"),
    ("k1_50", r"cam0/sensor.yaml line \d+: distortion_coefficients: rectified focal length fx' = \d+ px is "
              r"[\d.]+x the raw fx \d+ px \(sane 0.25x..4x; horizontal field of view [\d.]+ deg\): the distortion "
              r"coefficients \[50.0, "),
    ("f_zero", r"cam0/sensor.yaml line \d+: intrinsics fu = 0, fv = 0: focal lengths must be > 0 px"),
]


def _convert_fails(kind, src, tmp_path, capsys, case, damage, pattern):
    root = tmp_path / "src"
    shutil.copytree(src, root)
    damage(root, case)
    out = tmp_path / "bag"
    rc = convert.main([kind, str(root), str(out), "--count", "8", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err, err
    assert re.search(pattern, err), err
    assert not out.exists() and not list(tmp_path.glob("bag*"))  # nothing half-written


@pytest.mark.parametrize("case, pattern", KITTI_CASES, ids=[c for c, _ in KITTI_CASES])
def test_kitti_damage_gives_one_line(kitti_src, tmp_path, capsys, case, pattern):
    _convert_fails("kitti", kitti_src, tmp_path, capsys, case, _damage_kitti, pattern)


@pytest.mark.parametrize("case, pattern", EUROC_CASES, ids=[c for c, _ in EUROC_CASES])
def test_euroc_damage_gives_one_line(euroc_src, tmp_path, capsys, case, pattern):
    _convert_fails("euroc", euroc_src, tmp_path, capsys, case, _damage_euroc, pattern)


def test_forward_time_jump_is_reported_by_fpc_convert(kitti_src, tmp_path, capsys):
    root = tmp_path / "src"
    shutil.copytree(kitti_src, root)
    times = root / "sequences" / "00" / "times.txt"
    t = [float(x) for x in times.read_text().split()]
    t = t[:4] + [x + 10.0 for x in t[4:]]
    times.write_text("".join(f"{x:.6e}\n" for x in t))
    assert convert.main(["kitti", str(root), str(tmp_path / "bag"), "--count", "8", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"1 time jump\(s\) over 5x the median frame interval [\d.]+ ms \(first \d+ -> \d+ ns, 10\.\d+ s\)",
                     out), out


# --- bags: stamps, corruption ----------------------------------------------------------------------
def _bag_from(seq, out, stamps):
    """A bag with the fpc_convert topics whose frames carry ``stamps`` (in this order, repeats allowed)."""
    from fpc_ros.datasets import bag as B
    from fpc_ros.datasets.mcap_safe import SafeWriter
    from rosbags.rosbag2 import StoragePlugin
    frames = list(seq.frames(0, len(stamps)))
    with SafeWriter(out, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        add = lambda topic, typ: w.add_connection(topic, typ, typestore=B.TYPESTORE)
        c = {t: add(t, typ) for t, typ in ((B.TOPIC_LEFT, "sensor_msgs/msg/Image"), (B.TOPIC_RIGHT, "sensor_msgs/msg/Image"),
                                            (B.TOPIC_LEFT_INFO, "sensor_msgs/msg/CameraInfo"),
                                            (B.TOPIC_RIGHT_INFO, "sensor_msgs/msg/CameraInfo"))}
        ser = B.TYPESTORE.serialize_cdr
        for k, s in enumerate(stamps):
            _, left, right = frames[k]
            t = 10**18 + k  # log time in arrival order
            w.write(c[B.TOPIC_LEFT_INFO], t, ser(B.camera_info_msg(s, B.FRAME_LEFT, seq.calib.left), "sensor_msgs/msg/CameraInfo"))
            w.write(c[B.TOPIC_RIGHT_INFO], t, ser(B.camera_info_msg(s, B.FRAME_RIGHT, seq.calib.right), "sensor_msgs/msg/CameraInfo"))
            w.write(c[B.TOPIC_LEFT], t, ser(B.image_msg(s, B.FRAME_LEFT, left), "sensor_msgs/msg/Image"))
            w.write(c[B.TOPIC_RIGHT], t, ser(B.image_msg(s, B.FRAME_RIGHT, right), "sensor_msgs/msg/Image"))
    return out


def test_bag_stamps_going_back_are_an_error_in_fpc_eval(car_seq_small, tmp_path, capsys):
    from fpc_ros.tools import evaluate
    s = [int(x) + 20 * 10**9 for x in car_seq_small.stamps_ns[:8]]
    bag = _bag_from(car_seq_small, tmp_path / "back", s[:4] + [x - 10**10 for x in s[4:]])  # second half 10 s earlier
    rc = evaluate.main(["offline", str(bag), "--out", str(tmp_path / "ev"), "--frontend", "classical",
                        "--no-plots", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err, err
    assert re.search(r"/stereo/left/image_raw: header stamps go back 1 time\(s\) \(first at message 4: \d+ ns after "
                     r"\d+ ns\); the frames cannot be put in one time order", err), err
    assert not (tmp_path / "ev" / "results.json").exists()


def test_bag_repeated_stamps_are_reported_with_count_and_first(car_seq_small, tmp_path):
    from fpc_ros.datasets.bag import read_bag_sequence
    s = [int(x) for x in car_seq_small.stamps_ns[:8]]
    rep = [s[k // 2 * 2] for k in range(8)]  # every second frame repeats the previous stamp
    seq = read_bag_sequence(_bag_from(car_seq_small, tmp_path / "rep", rep))
    assert len(seq) == 4
    notes = [n for n in seq.skipped if "repeat a stamp" in n]
    assert len(notes) == 2 and f"4 messages repeat a stamp (first {s[0]} ns)" in notes[0]


def test_flipped_bytes_in_a_converted_bag_are_named_by_fpc_eval(car_seq_small, tmp_path, capsys):
    from fpc_ros.datasets.bag import write_bag
    from fpc_ros.tools import evaluate
    bag = write_bag(car_seq_small, tmp_path / "flip", count=10)
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 4096] = bytes(b ^ 0xFF for b in data[mid:mid + 4096])
    mcap.write_bytes(bytes(data))
    rc = evaluate.main(["offline", str(bag), "--out", str(tmp_path / "ev"), "--frontend", "classical",
                        "--no-plots", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err, err
    assert re.search(r"flip: corrupt bag data after \d+ messages: flip.mcap: chunk \d+ at byte \d+ is corrupt: "
                     r"CRC32 [0-9a-f]{8} != stored [0-9a-f]{8}", err), err


# --- outputs -------------------------------------------------------------------------------------
def test_fpc_eval_out_existing_file_is_refused_before_any_work(car_seq_small, tmp_path, capsys):
    from fpc_ros.tools import evaluate
    f = tmp_path / "results.txt"
    f.write_text("keep me")
    rc = evaluate.main(["offline", str(tmp_path / "no_such_bag"), "--out", str(f), "--frontend", "classical"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err == f"error: --out {f}: is an existing file; give a folder (results.md, JSON, plots go there)"
    assert f.read_text() == "keep me"


@pytest.fixture
def read_only_dir(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    r = subprocess.run(["mount", "--bind", "-o", "ro", str(ro), str(ro)], capture_output=True)
    if r.returncode != 0:
        ro.chmod(0o555)
        import os
        if os.access(ro, os.W_OK):
            pytest.skip("cannot make a read-only folder here")
    yield ro
    if r.returncode == 0:
        subprocess.run(["umount", str(ro)], check=False)
    ro.chmod(0o755)


def test_read_only_outputs_are_refused_before_reading(kitti_src, read_only_dir, tmp_path, capsys):
    from fpc_ros.tools import evaluate
    rc = convert.main(["kitti", str(kitti_src), str(read_only_dir / "bag"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and re.fullmatch(r"error: .*ro/bag: folder .*ro is not writable \(.*\)", err), err
    rc = evaluate.main(["offline", str(tmp_path / "nobag"), "--out", str(read_only_dir / "ev")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--out" in err and ("cannot create folder" in err or "not writable" in err), err
    assert list(read_only_dir.iterdir()) == []


@contextlib.contextmanager
def small_disk(tmp_path, how: str, size: str, limit_bytes: int, in_process: bool):
    """A folder that fills up. how 'tmpfs': a tmpfs of ``size`` where mount works (ENOSPC; root only), else as
    'rlimit': a plain folder and RLIMIT_FSIZE at ``limit_bytes`` (EFBIG 'File too large'; Python ignores
    SIGXFSZ; no root needed), set on this process for the block when ``in_process``, else through the
    returned preexec_fn for a subprocess. Yields (folder, the failed write's strerror, preexec_fn or None)."""
    import resource
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if how == "tmpfs" and subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                                         capture_output=True).returncode == 0:
        try:
            yield mnt, "No space left on device", None
        finally:
            subprocess.run(["umount", "-l", str(mnt)], check=False)
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, hard))
    if not in_process:
        yield mnt, "File too large", limit
        return
    limit()
    try:
        yield mnt, "File too large", None
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


@pytest.mark.parametrize("how", ["tmpfs", "rlimit"])
def test_full_disk_in_fpc_convert_leaves_nothing_half_written(kitti_src, tmp_path, capsys, how):
    with small_disk(tmp_path, how, "1m", 2**20, in_process=True) as (mnt, why, _):
        rc = convert.main(["kitti", str(kitti_src), str(mnt / "bag"), "--no-progress"])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and re.fullmatch(rf"error: .*/bag: cannot write the bag: {why} "
                                        r"\(nothing was left at .*/bag\)", err), err
        assert list(mnt.iterdir()) == []


# --- CLI numbers -----------------------------------------------------------------------------------
CLI_CASES = [
    ("fpc_ros.tools.replay", ["bag", "--clock", "nan"], "argument --clock: must be a finite number, got 'nan'"),
    ("fpc_ros.tools.replay", ["bag", "--start", "nan"], "argument --start: must be a finite number, got 'nan'"),
    ("fpc_ros.tools.replay", ["bag", "--start", "inf"], "argument --start: must be a finite number, got 'inf'"),
    ("fpc_ros.tools.replay", ["bag", "--rate", "0"], "argument --rate: must be >= 0.001, got '0'"),
    ("fpc_ros.tools.replay", ["bag", "--loops", "0"], "argument --loops: must be >= 1, got '0'"),
    ("fpc_ros.tools.record", ["out", "--duration", "-5"], "argument --duration: must be > 0, got '-5'"),
    ("fpc_ros.tools.record", ["out", "--duration", "nan"], "argument --duration: must be a finite number, got 'nan'"),
    ("fpc_ros.eval.bench_model", ["--repeats", "0"], "argument --repeats: must be >= 1, got '0'"),
    ("fpc_ros.eval.bench_model", ["--width", "nan"], "argument --width: expected an integer, got 'nan'"),
    ("fpc_ros.tools.evaluate", ["offline", "b", "--out", "o", "--rate", "inf"], "argument --rate: must be a finite number"),
    ("fpc_ros.datasets.convert", ["kitti", "s", "o", "--count", "0"], "argument --count: must be >= 1, got '0'"),
    ("fpc_ros.datasets.synthetic", ["car", "o", "--frames", "-1"], "argument --frames: must be >= 1, got '-1'"),
    ("fpc_ros.datasets.synthetic", ["car", "o", "--noise", "nan"], "argument --noise: must be a finite number"),
]


@pytest.mark.parametrize("module, args, text", CLI_CASES, ids=[f"{m.split('.')[-1]}{a[-2]}{a[-1]}" for m, a, _ in CLI_CASES])
def test_cli_numbers_are_checked_at_parse_time(module, args, text, tmp_path):
    r = subprocess.run([sys.executable, "-m", module] + args, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.endswith(text) or text in last, r.stderr
    assert "Traceback" not in r.stderr and list(tmp_path.iterdir()) == []


def test_decode_errors_name_line_and_byte(tmp_path):
    from fpc_ros.datasets.base import read_text
    p = tmp_path / "f.txt"
    p.write_bytes(b"ok\nfine\nab\xffcd\n")
    with pytest.raises(DatasetError, match=r"f.txt line 3: byte 0xff at column 3 is not UTF-8 text"):
        read_text(p)
    p.write_bytes(b"ok\n\x00\n")
    with pytest.raises(DatasetError, match=r"f.txt line 2: holds a NUL byte"):
        read_text(p)


@pytest.mark.parametrize("how", ["tmpfs", "rlimit"])
def test_fpc_render_on_a_full_disk_leaves_nothing_half_written(tmp_path, how):
    with small_disk(tmp_path, how, "64k", 16384, in_process=False) as (mnt, why, preexec):
        r = subprocess.run([sys.executable, "-m", "fpc_ros.datasets.synthetic", "car", str(mnt / "seq"), "--frames", "4",
                            "--noise", "30", "--width", "320", "--height", "128", "--no-progress"],
                           capture_output=True, text=True, timeout=300, preexec_fn=preexec)
        err = r.stderr.strip()
        assert r.returncode == 2 and "Traceback" not in err, err
        assert re.fullmatch(rf"error: .*/seq: cannot write: {why} \(nothing was left at .*/seq\)",
                            err.splitlines()[-1]), err
        assert list(mnt.iterdir()) == []


def test_written_datasets_and_bags_honour_the_umask(car_seq_small, tmp_path):
    import os
    from fpc_ros.datasets.bag import write_bag
    from fpc_ros.datasets.kitti import write_kitti
    old = os.umask(0o027)
    try:
        frames = list(car_seq_small.frames(0, 2))
        root = write_kitti(tmp_path / "k", "00", car_seq_small.calib, frames)
        bag = write_bag(car_seq_small, tmp_path / "b", count=2)
    finally:
        os.umask(old)
    for d in (root, root / "sequences" / "00" / "image_0", bag):
        assert d.stat().st_mode & 0o777 == 0o750, d
    for f in (root / "sequences" / "00" / "times.txt", root / "sequences" / "00" / "image_0" / "000000.png",
              bag / "metadata.yaml", next(bag.glob("*.mcap"))):
        assert f.stat().st_mode & 0o777 == 0o640, f
