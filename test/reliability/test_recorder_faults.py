"""Recorder and bag faults: SIGKILL / SIGINT / SIGTERM mid-recording, a full disk (injected and a real
2 MB tmpfs), a read-only folder, torn and corrupt chunks, bad CLI numbers. Each checks the exit code
or error, the one-line message and what is left on disk."""
import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from node_helpers import domain_id  # noqa: E402
from rosbags.rosbag2 import Reader  # noqa: E402

from fpc_ros.datasets import mcap_safe  # noqa: E402
from fpc_ros.datasets.mcap_safe import check_bag, repair_bag, scan_mcap  # noqa: E402
from fpc_ros.errors import DatasetError  # noqa: E402
from fpc_ros.tools import record, replay  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


def _env(slot):
    return dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain_id(slot)),
                PYTHONPATH=str(REPO))


def _fill(rec, n, size=20_000, topic="/chat"):
    """Feed ``n`` raw String messages of ``size`` bytes straight into the recorder's write path."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    if topic not in rec.conns:
        rec.conns[topic] = rec.writer.add_connection(topic, "std_msgs/msg/String", typestore=rec.typestore)
        rec.summary.counts[topic] = 0
        rec.summary.types[topic] = "std_msgs/msg/String"
    raw = serialize_message(String(data="x" * size))
    for _ in range(n):
        rec._on_msg(topic, String, False, raw)
        if rec.failure is not None:
            break


def _publisher_proc(slot, seconds):
    """A child that publishes 20 kB std_msgs/String on /chat at 200 Hz for ``seconds``."""
    code = (
        "import time, rclpy\nfrom std_msgs.msg import String\nrclpy.init()\n"
        "n = rclpy.create_node('faultpub')\np = n.create_publisher(String, '/chat', 100)\n"
        f"end = time.monotonic() + {seconds}\nk = 0\n"
        "while time.monotonic() < end:\n    p.publish(String(data=str(k) + 'x' * 20000)); k += 1; time.sleep(0.005)\n"
        "print(k)\n")
    return subprocess.Popen([sys.executable, "-c", code], env=_env(slot), stdout=subprocess.PIPE, text=True)


def _chunks(mcap):
    try:
        return scan_mcap(mcap).chunks
    except (OSError, DatasetError):  # not there yet, or the header is being written
        return 0


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_recorder_killed_mid_run_keeps_every_complete_chunk(tmp_path, sig):
    out = tmp_path / "run"
    pub = _publisher_proc(71, 12)
    rec = subprocess.Popen([sys.executable, "-m", "fpc_ros.tools.record", str(out), "--topics", "/chat"],
                           env=_env(71), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        mcap = out / "run.mcap"
        end = time.monotonic() + 30
        while time.monotonic() < end and _chunks(mcap) < 3:
            time.sleep(0.2)
        before = scan_mcap(mcap)  # what was on disk (complete chunks) just before the signal
        rec.send_signal(sig)
        so, se = rec.communicate(timeout=30)
    finally:
        for p in (rec, pub):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert before.chunks >= 3
    if sig == signal.SIGKILL:
        assert rec.returncode == -signal.SIGKILL
        assert not (out / "metadata.yaml").exists()  # the machine lost the summary, not the chunks
        with pytest.raises(DatasetError, match=rf"missing metadata.yaml; .*fpc_record --recover {out}"):
            replay.open_bag(out)
        r = subprocess.run([sys.executable, "-m", "fpc_ros.tools.record", "--recover", str(out)], env=_env(71),
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert f"{out}: recovered" in r.stdout and "complete chunks" in r.stdout
    else:  # a clean stop: closed bag, summary table
        assert rec.returncode == 0, se
        assert "messages in" in so
    with Reader(out) as rd:
        n = sum(1 for _ in rd.messages())
        assert rd.message_count == n
    assert n >= sum(before.counts.values()) > 0   # every chunk that was complete is kept
    assert check_bag(out) == ""
    assert record.main(["--recover", str(out)]) == 0  # a closed bag: recover only rewrites metadata.yaml


def test_full_disk_injected_stops_with_one_line_and_keeps_the_chunks(tmp_path, monkeypatch):
    budget = [3_500_000]
    real = mcap_safe._FullWrite.write

    def write(self, data):
        n = len(memoryview(data).cast("B"))
        if n > budget[0]:
            raise OSError(errno.ENOSPC, "No space left on device")
        budget[0] -= n
        return real(self, data)
    monkeypatch.setattr(mcap_safe._FullWrite, "write", write)
    rec = record.Recorder(None, tmp_path / "full", record.RecordOptions(topics=("/chat",)))
    _fill(rec, 1000)
    assert isinstance(rec.failure, OSError)
    budget[0] = 10**9  # the summary still fits (the torn chunk was cut)
    with pytest.raises(DatasetError) as ei:
        rec.close()
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(f"{tmp_path / 'full'}: disk full (No space left on device) after ")
    assert "recording stopped, the bag keeps" in msg and "complete chunks and opens" in msg
    with Reader(tmp_path / "full") as rd:
        assert 100 <= rd.message_count < 1000 and sum(1 for _ in rd.messages()) == rd.message_count


@pytest.fixture(params=["tmpfs", "rlimit"])
def tiny_tmpfs(tmp_path, request):
    """A folder that fills at 2 MB: a 2 MB tmpfs where mount works (ENOSPC, root only), else (and for 'rlimit')
    this process's RLIMIT_FSIZE at 2 MB for the test (EFBIG; Python ignores SIGXFSZ; no root needed).
    Yields (folder, the errno a failed write gives)."""
    import resource
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True) \
        if request.param == "tmpfs" else None
    if r is not None and r.returncode == 0:
        try:
            yield mnt, errno.ENOSPC
        finally:
            subprocess.run(["umount", "-l", str(mnt)], check=False)
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (2 * 2**20, hard))
    try:
        yield mnt, errno.EFBIG
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def test_full_disk_for_real_on_a_2mb_tmpfs(tiny_tmpfs):
    tiny_tmpfs, code = tiny_tmpfs
    rec = record.Recorder(None, tiny_tmpfs / "bag", record.RecordOptions(topics=("/chat",)))
    _fill(rec, 1000)
    assert rec.failure is not None and rec.failure.errno == code
    with pytest.raises(DatasetError, match=r"(disk full|write failed) .* the bag keeps \d+ messages in \d+ "
                                           r"complete chunks"):
        rec.close()
    with Reader(tiny_tmpfs / "bag") as rd:
        assert rd.message_count > 0 and sum(1 for _ in rd.messages()) == rd.message_count


def test_read_only_folder_is_refused_before_recording(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    mnt = subprocess.run(["mount", "--bind", "-o", "ro", str(ro), str(ro)], capture_output=True)
    if mnt.returncode != 0:
        os.chmod(ro, 0o555)
    try:
        if mnt.returncode != 0 and os.access(ro, os.W_OK):
            pytest.skip("root without mount: cannot make a read-only folder")
        with pytest.raises(DatasetError, match=r"bag: folder .*ro is not writable"):
            record.Recorder(None, ro / "bag", record.RecordOptions())
        assert list(ro.iterdir()) == []
    finally:
        if mnt.returncode == 0:
            subprocess.run(["umount", str(ro)], check=False)
        os.chmod(ro, 0o755)


def test_recorded_files_honour_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        rec = record.Recorder(None, tmp_path / "u", record.RecordOptions(topics=("/chat",)))
        _fill(rec, 3)
        rec.close()
    finally:
        os.umask(old)
    assert (tmp_path / "u").stat().st_mode & 0o777 == 0o750
    for f in ("u.mcap", "metadata.yaml"):
        assert (tmp_path / "u" / f).stat().st_mode & 0o777 == 0o640, f


@pytest.mark.parametrize("damage", ["flip", "torn"])
def test_corrupt_or_torn_chunk_is_named(tmp_path, damage):
    rec = record.Recorder(None, tmp_path / "c", record.RecordOptions(topics=("/chat",)))
    _fill(rec, 200)
    rec.close()
    mcap = tmp_path / "c" / "c.mcap"
    scan = scan_mcap(mcap)
    assert scan.chunks >= 3 and scan.closed
    data = bytearray(mcap.read_bytes())
    if damage == "flip":  # 4 KiB of flipped bytes in the middle of the data: the chunk CRC catches it
        mid = len(data) // 2
        data[mid:mid + 4096] = bytes(b ^ 0xFF for b in data[mid:mid + 4096])
    else:
        data = data[:len(data) * 2 // 3]
    mcap.write_bytes(bytes(data))
    problem = check_bag(tmp_path / "c")
    if damage == "flip":
        assert "is corrupt: CRC32" in problem and problem.startswith("c.mcap: chunk ")
        from rclpy.node import Node
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain_id(71))
        node = Node("faultplay", context=ctx)
        try:
            p = replay.Player(node, tmp_path / "c", replay.ReplayOptions(rate=1e6, progress=False))
            with pytest.raises(DatasetError, match=r"corrupt bag data after \d+ messages: c.mcap: "
                                                   r"chunk \d+ at byte \d+ is corrupt: CRC32"):
                p.run()
            p.close()
        finally:
            node.destroy_node()
            rclpy.shutdown(context=ctx)
    else:
        assert "torn record" in problem and "fpc_record --recover" in problem
        with pytest.raises(DatasetError, match=r"cannot open as a rosbag2 bag: c.mcap: torn record"):
            replay.open_bag(tmp_path / "c")
        s = repair_bag(tmp_path / "c")
        assert 0 < s.chunks < scan.chunks
        with Reader(tmp_path / "c") as rd:
            assert rd.message_count == s.messages == sum(1 for _ in rd.messages())


@pytest.mark.parametrize("args, text", [
    (["--duration", "-5"], "argument --duration: must be > 0"),
    (["--duration", "nan"], "argument --duration: must be a finite number, got 'nan'"),
    (["--duration", "inf"], "argument --duration: must be a finite number"),
    (["--idle-stop", "0"], "argument --idle-stop: must be > 0"),
    (["--base-T-camera", "0", "0", "0", "0", "0", "0", "nan"], "argument --base-T-camera: must be a finite"),
])
def test_record_cli_numbers_are_checked_at_parse_time(tmp_path, capsys, args, text):
    with pytest.raises(SystemExit) as ei:
        record.main([str(tmp_path / "never")] + args)
    assert ei.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith(text) or text in err[-1]
    assert not (tmp_path / "never").exists()


def test_a_flood_that_overflows_the_reader_is_counted_as_lost():
    """3000 messages of 20 kB as fast as one publisher can, into a reader of depth 5: the middleware
    drops most of them without a message_lost event; the publication sequence numbers show the gaps."""
    import tempfile
    import threading
    from node_helpers import ros_context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    with ros_context(71) as ctx:
        pn, rn = Node("flood_pub", context=ctx), Node("flood_rec", context=ctx)
        pub = pn.create_publisher(String, "/flood", QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        rec = record.Recorder(rn, Path(tempfile.mkdtemp()) / "b", record.RecordOptions(topics=("/flood",), depth=5))
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(rn)
        end = time.monotonic() + 10
        while "/flood" not in rec.subs and time.monotonic() < end:
            rec.discover()
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        rec.discover()
        n = 3000
        t = threading.Thread(target=lambda: [pub.publish(String(data=str(k) + "x" * 20000)) for k in range(n)])
        t.start()
        end = time.monotonic() + 8
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
            time.sleep(0.002)  # a slow consumer
        t.join()
        s = rec.close()
        ex.shutdown()
        pn.destroy_node()
        rn.destroy_node()
    got, lost = s.counts["/flood"], s.lost.get("/flood", 0)
    print(f"flood: {n} sent, {got} recorded, {lost} counted lost")
    assert got < n and lost > 0 and got + lost <= n
    assert f"{lost} lost in the middleware" in s.table()
