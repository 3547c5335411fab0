"""fpc_bench_node (fpc_ros/tools/bench_node.py) without DDS: the feed and its figures in a simulated world
(a clock that the executor's spin_once advances, a stand-in fpc_vo that answers some pairs after a known
latency and sends diagnostics), the baseline and replay timings on a stand-in StereoOdometry, the
renderer and readers it calls, the thread count from /proc, and the parser."""
import heapq
import os
import subprocess
import sys
import tempfile
import types
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402

from fpc_ros.core.calibration import StereoCalibration  # noqa: E402
from fpc_ros.core.stamps import stamp_to_ns  # noqa: E402
from fpc_ros.errors import InputError  # noqa: E402
from fpc_ros.ros import convert as cv  # noqa: E402
from fpc_ros.ros import transport  # noqa: E402
from fpc_ros.tools import bench_node as bn  # noqa: E402

W, H = 16, 12
CAL = StereoCalibration.rectified(W, H, 20.0, 20.0, 8.0, 6.0, 0.5)
#: frame i: left image all 10 i + 1, right image all 10 i + 2 (the published data names the frame)
FRAMES = [(np.full((H, W), 10 * i + 1, np.uint8), np.full((H, W), 10 * i + 2, np.uint8)) for i in range(4)]
T_START = 100.0
UP = T_START + 0.5 + 1 / 64           # fpc_vo's subscriptions and /odom publisher appear (a graph event)
REC_UP = T_START + 1.0 + 1 / 64       # ... and the recorder's /odom subscription
PID = 4242


class World:
    """The clock, the executor and the stand-in fpc_vo. Every time is a multiple of 1/64 s (exact floats)."""

    def __init__(self, up=UP, rec_up=REC_UP, answers=True, diags=True):
        self.t = T_START
        self.up, self.rec_up, self.answers = up, rec_up, answers
        self.queue: list = []
        self.seq = 0
        self.subs: dict = {}
        self.sub_calls: list = []
        self.pub_calls: list = []
        self.published: list = []   # (topic, stamp ns, frame id, what)
        self.pairs = 0
        self.calls: list = []
        self.procs: list = []
        self._push(up, None, None)
        self._push(rec_up, None, None)
        if diags:
            for j in range(400):
                self._push(up + 1 / 16 + j / 4, "/diagnostics", j)

    # clock
    def monotonic(self):
        return self.t

    def time_ns(self):
        return round(self.t * 1e9)

    def _push(self, due, topic, payload):
        heapq.heappush(self.queue, (due, self.seq, topic, payload))
        self.seq += 1

    def spin_once(self, timeout_sec):
        end = self.t + timeout_sec
        if self.queue and self.queue[0][0] <= end:
            due, _, topic, payload = heapq.heappop(self.queue)
            self.t = max(self.t, due)
            if topic == "/diagnostics" and topic in self.subs:
                a = DiagnosticArray()
                a.status = [DiagnosticStatus(values=[KeyValue(key=k, value=v) for k, v in diag_values(payload).items()])]
                self.subs[topic](a)
            elif topic == "odom" and topic in self.subs:
                m = Odometry()
                m.header.stamp = cv.ns_to_stamp(payload)
                self.subs[topic](m)
        else:
            self.t = end

    # rclpy stand-ins
    def rclpy(self):
        w = self

        class Pub:
            def __init__(self, msg_type, topic, depth):
                self.topic = topic
                w.pub_calls.append((msg_type, topic, depth))

            def get_subscription_count(self):
                return int(w.t >= w.up)

            def publish(self, msg):
                s = stamp_to_ns(msg.header.stamp)
                what = (msg.encoding, int(msg.data[0])) if isinstance(msg, Image) else (msg.width, msg.p[3])
                w.published.append((self.topic, s, msg.header.frame_id, what))
                if self.topic == "stereo/right/image_raw":
                    k = w.pairs
                    w.pairs += 1
                    if w.answers and k % 3 != 2:             # every third pair is dropped
                        w._push(w.t + (2 * k + 1) / 64, "odom", s)

        class Node:
            def create_publisher(self, msg_type, topic, depth):
                return Pub(msg_type, topic, depth)

            def create_subscription(self, msg_type, topic, cb, depth):
                w.sub_calls.append((msg_type, topic, depth))
                w.subs[topic] = cb

            def count_publishers(self, topic):
                return int(topic == "/odom" and w.t >= w.up)

            def count_subscribers(self, topic):
                return int(topic == "/odom") * (1 + int(w.t >= w.rec_up))

            def destroy_node(self):
                w.calls.append("destroy_node")

        class Context:
            def try_shutdown(self):
                w.calls.append("try_shutdown")

        class Executor:
            def __init__(self, context):
                w.calls.append(("executor", type(context).__name__))

            def add_node(self, node):
                w.calls.append(("add_node", type(node).__name__))

            def spin_once(self, timeout_sec):
                w.spin_once(timeout_sec)

        def init(context, domain_id):
            w.calls.append(("init", type(context).__name__, domain_id))

        def create_node(name, context):
            w.calls.append(("create_node", name, type(context).__name__))
            return Node()

        mod = types.ModuleType("rclpy")
        mod.Context, mod.init, mod.create_node = Context, init, create_node
        ex = types.ModuleType("rclpy.executors")
        ex.SingleThreadedExecutor = Executor
        mod.executors = ex
        return mod, ex

    def popen(self, exit_code=None, log_text="", tum=None, hang=False, remove_dir=False):
        w = self

        class Proc:
            def __init__(self, args, env, stdout, stderr):
                self.args, self.env, self.stdout, self.stderr = args, env, stdout, stderr
                self.pid = PID + len(w.procs)
                self.signals, self.waits, self.killed = [], [], False
                w.procs.append(self)
                if log_text and hasattr(stdout, "write"):
                    stdout.write(log_text)
                    stdout.flush()

            def poll(self):
                return exit_code

            @property
            def returncode(self):
                return exit_code

            def send_signal(self, sig):
                self.signals.append(sig)
                if tum is not None and "--tum" in self.args:
                    Path(self.args[self.args.index("--tum") + 1]).write_text(tum)
                if remove_dir and "--tum" in self.args:
                    Path(self.args[self.args.index("--tum") + 1]).parent.rmdir()

            def wait(self, timeout):
                self.waits.append(timeout)
                if hang:
                    raise subprocess.TimeoutExpired(self.args, timeout)

            def kill(self):
                self.killed = True
        return Proc


def diag_values(j):
    return {"received_left": str(j), "processing_ms_mean": f"{j}.5", "step_ms_mean": f"{j}.25",
            "dropped": str(j + 100), "paired": str(j + 200), "status": f"tick{j}", "dds_lost_left": str(j + 300),
            "processed": str(j + 400)}


@pytest.fixture
def world(monkeypatch, tmp_path):
    def make(popen_kw=None, **kw):
        w = World(**kw)
        mod, ex = w.rclpy()
        monkeypatch.setitem(sys.modules, "rclpy", mod)
        monkeypatch.setitem(sys.modules, "rclpy.executors", ex)
        monkeypatch.setattr(bn, "time", types.SimpleNamespace(monotonic=w.monotonic, time_ns=w.time_ns))
        monkeypatch.setattr(bn.subprocess, "Popen", w.popen(**(popen_kw or {})))
        monkeypatch.setattr(bn, "_proc_threads", lambda pid: pid + 7)
        monkeypatch.setattr(transport, "default_env", lambda: os.environ.update(FASTRTPS_DEFAULT_PROFILES_FILE="p.xml"))
        monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "")
        monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
        monkeypatch.delenv("PYTHONUNBUFFERED", raising=False)
        monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
        return w
    return make


def _run(**kw):
    args = dict(calib=CAL, frames=FRAMES, rate_hz=8.0, seconds=1.0, frontend="classical", threads=2, domain=57,
                warmup_s=0.5, node_params=("a:=1", "b:=2"), record=False)
    args.update(kw)
    return bn._run_node(**args)


def test_the_feed_measures_rates_latency_and_the_last_diagnostics(world, tmp_path):
    w = world()
    r = _run()
    vo, = w.procs
    assert vo.args == [sys.executable, "-m", "fpc_ros.ros.node", "--ros-args", "-p", "frontend:=classical",
                       "-p", "threads:=2", "-p", "a:=1", "-p", "b:=2"]
    assert (vo.env["ROS_DOMAIN_ID"], vo.env["PYTHONUNBUFFERED"], vo.env["ROS_AUTOMATIC_DISCOVERY_RANGE"],
            vo.env["FASTRTPS_DEFAULT_PROFILES_FILE"]) == ("57", "1", "LOCALHOST", "p.xml")
    assert vo.stderr == subprocess.STDOUT and Path(vo.stdout.name).parent == tmp_path
    assert Path(vo.stdout.name).name.startswith("fpc_bench_node_") and vo.stdout.name.endswith(".log")
    assert vo.stdout.closed and list(tmp_path.iterdir()) == []          # the log is removed
    assert vo.signals == [2] and vo.waits == [15] and not vo.killed
    assert w.calls[:4] == [("init", "Context", 57), ("create_node", "fpc_bench_feeder", "Context"),
                           ("executor", "Context"), ("add_node", "Node")]
    assert w.calls[-2:] == ["destroy_node", "try_shutdown"]
    assert w.pub_calls == [(Image, "stereo/left/image_raw", 10), (Image, "stereo/right/image_raw", 10),
                           (CameraInfo, "stereo/left/camera_info", 10), (CameraInfo, "stereo/right/camera_info", 10)]
    assert w.sub_calls == [(Odometry, "odom", 100), (DiagnosticArray, "/diagnostics", 10)]
    # 8 Hz from the moment fpc_vo is up, for warmup + seconds = 1.5 s: 12 pairs, frames fed ping-pong
    stamps = [round((UP + k / 8) * 1e9) for k in range(12)]
    order = [0, 1, 2, 3, 2, 1] * 2
    expect = []
    for s, i in zip(stamps, order):
        expect += [("stereo/left/camera_info", s, "camera_left_optical", (W, 0.0)),
                   ("stereo/right/camera_info", s, "camera_right_optical", (W, -10.0)),
                   ("stereo/left/image_raw", s, "camera_left_optical", ("mono8", 10 * i + 1)),
                   ("stereo/right/image_raw", s, "camera_right_optical", ("mono8", 10 * i + 2))]
    assert w.published == expect
    # measured: pairs 4..11 (after 0.5 s of warm-up); answered: every pair but k % 3 == 2, after (2k + 1) / 64 s
    lat = np.array([(2 * k + 1) / 64 * 1e3 for k in (4, 6, 7, 9, 10)])
    want = {
        "input_hz": 8.0, "output_hz": 5 / 0.875, "processed_share": 5 / 8,
        "latency_ms_mean": lat.mean(), "latency_ms_p50": 234.375, "latency_ms_p95": np.percentile(lat, 95),
        "latency_ms_p99": np.percentile(lat, 99), "latency_ms_max": 328.125,
        "delivered_share": 11 / 12, "recorded_poses": -1,
        "node_processing_ms_mean": 11.5, "node_step_ms_mean": 11.25, "node_dropped": 111, "node_paired": 211,
        "node_status": "tick11", "node_threads": PID + 7, "pairs_sent": 12, "node_received_left": 11,
        "node_dds_lost_left": 311, "node_processed": 411,
        "processed_frames": [(stamps[k], order[k]) for k in (0, 1, 3, 4, 6, 7, 9, 10)]}
    assert r.keys() == want.keys()
    for k, v in want.items():
        assert r[k] == (pytest.approx(v, rel=1e-12) if isinstance(v, float) else v), k
    assert lat.mean() < np.percentile(lat, 95) < np.percentile(lat, 99) < 328.125


def test_a_discovery_range_already_set_is_kept(world, monkeypatch):
    w = world()
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    _run()
    assert w.procs[0].env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"


def test_with_the_recorder_the_feed_waits_for_its_subscription_and_counts_its_poses(world, tmp_path):
    w = world(popen_kw={"tum": "# t x y z qx qy qz qw\n1 0 0 0 0 0 0 1\n\n2 0 0 0 0 0 0 1\n"})
    r = _run(record=True)
    vo, rec = w.procs
    bag = rec.args[3]
    assert Path(bag).name == "bag" and Path(bag).parent.parent == tmp_path
    assert Path(bag).parent.name.startswith("fpc_bench_record_")
    assert rec.args == [sys.executable, "-m", "fpc_ros.tools.record", bag, "--topics", "/odom", "/tf", "--tum",
                        str(Path(bag).parent / "odom.tum")]
    assert rec.env == vo.env and rec.stdout == subprocess.DEVNULL and rec.stderr == subprocess.STDOUT
    assert rec.signals == [2] and rec.waits == [15]
    assert r["recorded_poses"] == 2 and list(tmp_path.iterdir()) == []    # the recorder's folder is removed
    assert w.published[0][1] == round(REC_UP * 1e9)      # the first pair goes out once the recorder listens


def test_a_recorder_that_wrote_nothing_recorded_no_pose(world):
    world()
    assert _run(record=True)["recorded_poses"] == 0


def test_a_recorder_folder_already_gone_is_no_error(world, tmp_path):
    world(popen_kw={"remove_dir": True})
    assert _run(record=True)["recorded_poses"] == 0 and list(tmp_path.iterdir()) == []


def test_a_silent_node_gives_the_defaults_and_no_latency(world):
    world(answers=False, diags=False)
    r = _run()
    assert (r["output_hz"], r["processed_share"], r["processed_frames"]) == (0.0, 0.0, [])
    assert all(np.isnan(r[k]) for k in ("latency_ms_mean", "latency_ms_p50", "latency_ms_p95", "latency_ms_p99",
                                        "latency_ms_max", "node_processing_ms_mean", "node_step_ms_mean"))
    assert r["delivered_share"] == -1 / 12 and r["node_status"] == "?"
    assert [r[k] for k in ("node_dropped", "node_paired", "node_received_left", "node_dds_lost_left",
                           "node_processed")] == [-1] * 5


def test_one_measured_pair_has_no_rate(world):
    world()
    r = _run(warmup_s=0.0, seconds=0.1)
    assert r["pairs_sent"] == 1 and np.isnan(r["input_hz"]) and np.isnan(r["output_hz"])


def test_the_feed_starts_after_60_s_when_the_node_never_shows_up(world):
    w = world(up=T_START + 1000, rec_up=T_START + 1000)
    _run(seconds=0.25, warmup_s=0.0)
    assert w.published[0][1] * 1e-9 - T_START == pytest.approx(60.0, abs=0.06)


def test_a_node_that_exits_is_an_error_with_the_end_of_its_log(world, tmp_path):
    w = world(popen_kw={"exit_code": 3, "log_text": "x" * 100 + "y" * 2000})
    with pytest.raises(InputError) as e:
        _run()
    assert str(e.value) == "fpc_vo exited with 3:\n" + "y" * 2000
    assert w.procs[0].signals == [2] and w.calls[-2:] == ["destroy_node", "try_shutdown"]
    assert list(tmp_path.iterdir()) == [] and w.published == []


def test_a_process_that_does_not_stop_is_killed(world):
    w = world(popen_kw={"hang": True})
    _run(record=True)
    assert [(p.signals, p.waits, p.killed) for p in w.procs] == [([2], [15], True)] * 2


class FakeVO:
    """StereoOdometry stand-in: records its calls; step j (0-based) takes j + 1 ms of the fake clock."""
    calls: list = []
    clock = [0.0, 0]

    def __init__(self, calib, config):
        FakeVO.calls.append(("init", calib, config.frontend, config.threads))

    def step(self, stamp, left, right):
        FakeVO.calls.append((stamp, int(left[0, 0]), int(right[0, 0])))
        FakeVO.clock[1] += 1
        FakeVO.clock[0] += FakeVO.clock[1] * 1e-3


@pytest.fixture
def fake_vo(monkeypatch):
    from fpc_ros.core import odometry
    FakeVO.calls, FakeVO.clock = [], [0.0, 0]
    monkeypatch.setattr(odometry, "StereoOdometry", FakeVO)
    monkeypatch.setattr(bn, "time", types.SimpleNamespace(perf_counter=lambda: FakeVO.clock[0]))
    return FakeVO.calls


def test_baseline_steps_the_frames_ping_pong_twice_and_skips_two(fake_vo):
    mean, p95 = bn._baseline_ms(CAL, FRAMES, "sift", 3, 100)
    order = [0, 1, 2, 3, 2, 1] * 2
    assert fake_vo[0] == ("init", CAL, "sift", 3)
    assert fake_vo[1:] == [(100 * k, 10 * i + 1, 10 * i + 2) for k, i in enumerate(order)]
    ms = np.arange(3, 13, dtype=float)          # steps 3..12 ms; the first two are left out
    assert mean == pytest.approx(ms.mean()) and p95 == pytest.approx(np.percentile(ms, 95))
    assert isinstance(mean, float) and isinstance(p95, float)


def test_replay_steps_exactly_the_processed_pairs(fake_vo):
    processed = [(5, 3), (9, 0), (20, 2), (31, 2), (40, 1)]
    ms = bn._replay_ms(CAL, FRAMES, processed, "orb", 2)
    assert fake_vo == [("init", CAL, "orb", 2)] + [(s, 10 * i + 1, 10 * i + 2) for s, i in processed]
    assert ms == pytest.approx(4.0) and isinstance(ms, float)        # steps 3, 4, 5 ms
    assert np.isnan(bn._replay_ms(CAL, FRAMES, processed[:2], "orb", 2))


def test_render_asks_for_the_preset_and_keeps_every_frame(monkeypatch):
    from fpc_ros.datasets import synthetic
    import tqdm
    seen = {}

    class Seq:
        calib = CAL

        def frames(self):
            return iter([(k, *FRAMES[k]) for k in range(3)])
    monkeypatch.setattr(synthetic, "render_sequence", lambda cfg: seen.setdefault("cfg", cfg) and Seq())
    monkeypatch.setattr(tqdm, "tqdm", lambda it, **kw: seen.setdefault("tqdm", kw) and it)
    calib, frames = bn._render("car", 64, 48, 3, 9)
    c = seen["cfg"]
    assert (c.kind, c.n_frames, c.width, c.height, c.seed, c.supersample) == ("car", 3, 64, 48, 9, 1)
    assert seen["tqdm"] == {"total": 3, "desc": "render car 64x48", "leave": False}
    assert calib is CAL and len(frames) == 3
    assert all(a is FRAMES[k][0] and b is FRAMES[k][1] for k, (a, b) in enumerate(frames))


@pytest.mark.parametrize("name,reader,args", [("kitti06", "kitti", ("kitti", "06")),
                                              ("euroc_v101", "euroc", ("euroc/V1_01_easy",))])
def test_load_real_reads_every_pair(name, reader, args, monkeypatch, tmp_path):
    import importlib
    mod = importlib.import_module(f"fpc_ros.datasets.{reader}")
    got = []

    class Seq:
        calib = CAL

        def frames(self):
            return iter([(k, *FRAMES[k]) for k in range(4)])
    monkeypatch.setattr(mod, f"read_{reader}", lambda *a: got.append(a) or Seq())
    (tmp_path / args[0]).mkdir(parents=True)
    calib, frames, w, h = bn._load_real(name, tmp_path)
    assert got == [(tmp_path / args[0], *args[1:])]
    assert calib is CAL and (w, h) == (W, H) and [(a[0, 0], b[0, 0]) for a, b in frames] == \
        [(10 * i + 1, 10 * i + 2) for i in range(4)]


def test_load_real_without_the_folder_names_it(tmp_path):
    with pytest.raises(InputError) as e:
        bn._load_real("euroc_v101", tmp_path)
    assert str(e.value) == (f"--preset euroc_v101: {tmp_path / 'euroc/V1_01_easy'} not found "
                            "(give the data folder with --data)")


def test_proc_threads_reads_proc_status():
    n = next(int(ln.split()[1]) for ln in Path("/proc/self/status").read_text().splitlines()
             if ln.startswith("Threads:"))
    assert bn._proc_threads(os.getpid()) == n >= 1
    assert bn._proc_threads(2 ** 22 + 12345) == -1         # no such process


def test_parser_defaults_and_values():
    a = bn._parser().parse_args([])
    assert vars(a) == {"preset": ["euroc", "kitti"], "data": bn.DEFAULT_DATA, "record": False, "frontend": "fpc_net",
                       "threads": 1, "seconds": 15.0, "warmup": 3.0, "frames": None, "seed": 3, "domain_id": None,
                       "node_param": [], "json": None}
    a = bn._parser().parse_args(["--preset", "kitti06", "euroc_v101", "--data", "d", "--record", "--frontend", "orb",
                                 "--threads", "2", "--seconds", "2.5", "--warmup", "0.5", "--frames", "5",
                                 "--seed", "4", "--domain-id", "232", "--node-param", "a:=1", "--node-param", "b:=2",
                                 "--json", "o.json"])
    assert vars(a) == {"preset": ["kitti06", "euroc_v101"], "data": Path("d"), "record": True, "frontend": "orb",
                       "threads": 2, "seconds": 2.5, "warmup": 0.5, "frames": 5, "seed": 4, "domain_id": 232,
                       "node_param": ["a:=1", "b:=2"], "json": Path("o.json")}
    for bad in (["--domain-id", "233"], ["--domain-id", "-1"], ["--preset", "tum"], ["--frontend", "x"],
                ["--threads", "1.5"]):
        with pytest.raises(SystemExit):
            bn._parser().parse_args(bad)


def test_help_text():
    text = bn._parser().format_help()
    assert text.startswith("usage: fpc_bench_node ")
    assert "\nexample:\n  fpc_bench_node --preset euroc kitti --seconds 20 --frontend fpc_net --json " \
           "out/bench_node.json" in text
    flat = " ".join(text.split())
    assert "fpc_bench_node: the fpc_vo node's sustained rate and stamp-to-publish latency at camera rates." in flat
    assert "{euroc,kitti,euroc_v101,kitti06}" in flat and "{fpc_net,classical,sift,orb}" in flat
    for phrase in ("generated sequences (euroc, kitti) or real ones from --data (kitti06: KITTI 06 at 10 Hz, "
                   "euroc_v101: the EuRoC V1_01 snippet at 20 Hz)", f"real data folder (default {bn.DEFAULT_DATA})",
                   "run fpc_record on /odom and /tf during the feed",
                   "onnxruntime / OpenCV threads of the node (default 1, the node's)",
                   "measured feed duration per preset (default 15)", "seconds fed before measuring (default 3)",
                   "frames per preset, fed ping-pong (default: 20 rendered; every pair of a real sequence)",
                   "ROS domain of the benchmark (default: ROS_DOMAIN_ID, or 0 when it is unset, as for any ROS "
                   "program)", "extra parameter for the node, e.g. node.image_qos:=reliable (repeatable)",
                   "also write the results here (atomically)", "--node-param NAME:=VALUE", "--seed SEED"):
        assert phrase in flat, phrase


def test_domain_from_env_reads_os_environ_by_default(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", " 232 ")
    assert bn.domain_from_env() == 232
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert bn.domain_from_env() == 0
    assert bn.domain_from_env({"ROS_DOMAIN_ID": "0"}) == 0
    with pytest.raises(InputError, match=r"^ROS_DOMAIN_ID '233': expected an integer in \[0, 232\] \(or --domain-id\)$"):
        bn.domain_from_env({"ROS_DOMAIN_ID": "233"})
