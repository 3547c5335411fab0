"""fpc_bench_startup's streaming camera (fpc_ros/tools/bench_startup.py _camera) on a stand-in node: the
four topics, a centred rectified calibration, the optical frame ids, and a right image 20 px to the left."""
import numpy as np
import pytest

pytest.importorskip("rclpy")
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402

from fpc_ros.ros import convert as cv  # noqa: E402
from fpc_ros.tools import bench_startup as bs  # noqa: E402


class Node:
    def __init__(self):
        self.pubs = {}

    def create_publisher(self, msg_type, topic, depth):
        got = []
        self.pubs[topic] = (msg_type, depth, got)
        return type("P", (), {"publish": lambda self, m: got.append(m)})()


def test_camera_publishes_a_centred_rectified_pair_with_optical_frames():
    node = Node()
    publish = bs._camera(node, 64, 48)
    assert {t: (mt, d) for t, (mt, d, _) in node.pubs.items()} == {
        "stereo/left/image_raw": (Image, 10), "stereo/right/image_raw": (Image, 10),
        "stereo/left/camera_info": (CameraInfo, 10), "stereo/right/camera_info": (CameraInfo, 10)}
    publish(3_000_000_005)
    got = {t: g[-1] for t, (_, _, g) in node.pubs.items()}
    li, ri = got["stereo/left/camera_info"], got["stereo/right/camera_info"]
    assert (li.header.frame_id, ri.header.frame_id) == ("camera_left_optical", "camera_right_optical")
    assert (li.width, li.height, li.k[0], li.k[2], li.k[5]) == (64, 48, 718.0, 32.0, 24.0)
    assert ri.p[3] == pytest.approx(-718.0 * 0.54)
    lm, rm = got["stereo/left/image_raw"], got["stereo/right/image_raw"]
    assert (lm.header.frame_id, rm.header.frame_id) == ("camera_left_optical", "camera_right_optical")
    assert (lm.header.stamp.sec, lm.header.stamp.nanosec, rm.header.stamp.nanosec) == (3, 5, 5)
    left, right = cv.image_to_gray(lm), cv.image_to_gray(rm)
    assert left.shape == (48, 64) and left.std() > 10
    np.testing.assert_array_equal(right, np.roll(left, -20, axis=1))


# one_run in a simulated world: a clock that only the executor's spin_once and time.sleep advance, a stand-in
# node process whose log lines come out at set times (each read before the next spin), an odom at a set time
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import types  # noqa: E402

from nav_msgs.msg import Odometry  # noqa: E402

from fpc_ros.errors import InputError  # noqa: E402

T0 = 50.0


class World:
    def __init__(self, lines=(), odom_at=None, exit_at=None, hang=False):
        self.t = T0
        self.cond = threading.Condition()
        self.lines, self.odom_at, self.exit_at, self.hang = list(lines), odom_at, exit_at, hang
        self.consumed = 0
        self.closed = False
        self.calls, self.sleeps, self.stamps, self.procs, self.threads, self.cam_waits = [], [], [], [], [], []
        self.start = None        # the clock when the process was started
        self.odom_cb = None

    def monotonic(self):
        th = threading.current_thread()
        return th.clock if getattr(th, "camera", False) else self.t   # the camera thread keeps its own clock

    def sleep(self, s):
        self.sleeps.append(s)
        self.t += s

    def _due(self):
        return sum(self.start is not None and self.t - self.start >= d for d, _ in self.lines)

    def spin_once(self, timeout_sec):
        with self.cond:
            self.t += timeout_sec
            self.cond.notify_all()
            self.cond.wait_for(lambda: self.consumed >= self._due(), timeout=5)
        if self.odom_at is not None and self.t - self.start >= self.odom_at and self.odom_cb:
            self.odom_cb(Odometry())

    def stdout(self):
        for i, (due, line) in enumerate(self.lines):
            with self.cond:
                self.cond.wait_for(lambda: self.closed or self.t - self.start >= due, timeout=5)
                if self.t - self.start < due:
                    return
            yield line
            with self.cond:
                self.consumed = i + 1
                self.cond.notify_all()

    def rclpy(self):
        w = self

        class Node:
            def create_publisher(self, msg_type, topic, depth):
                return types.SimpleNamespace(publish=lambda m: w.stamps.append((topic, m.header.stamp.sec,
                                                                                m.header.stamp.nanosec)))

            def create_subscription(self, msg_type, topic, cb, depth):
                w.calls.append(("sub", msg_type, topic, depth))
                w.odom_cb = cb

            def destroy_node(self):
                w.calls.append("destroy_node")

        class Executor:
            def __init__(self, context):
                w.calls.append(("executor", context))

            def add_node(self, node):
                w.calls.append("add_node")

            def spin_once(self, timeout_sec):
                w.spin_once(timeout_sec)

            def shutdown(self, timeout_sec):
                w.calls.append(("shutdown", timeout_sec))

        def create_node(name, context):
            w.calls.append(("create_node", name, context))
            return Node()
        mod = types.ModuleType("rclpy")
        mod.create_node = create_node
        ex = types.ModuleType("rclpy.executors")
        ex.SingleThreadedExecutor = Executor
        mod.executors = ex
        return mod, ex

    def threading(self):
        """Threads that record their joins (the camera's with its own clock, which its stop.wait advances)."""
        w = self

        class Thread(threading.Thread):
            def __init__(self, **kw):
                super().__init__(**kw)
                self.camera, self.clock, self.joins = kw["target"].__name__ == "stream", w.t, []
                w.threads.append(self)

            def join(self, timeout=None):
                self.joins.append(timeout)
                super().join(timeout)

        class Event:
            def __init__(self):
                self._e = threading.Event()

            def set(self):
                self._e.set()

            def is_set(self):
                return self._e.is_set()

            def wait(self, timeout):
                th = threading.current_thread()
                if getattr(th, "camera", False):
                    w.cam_waits.append(timeout)
                    th.clock += timeout
                self._e.wait(0.0005)
        return types.SimpleNamespace(Thread=Thread, Event=Event)

    def popen(self):
        w = self

        class Proc:
            def __init__(self, cmd, env, stdout, stderr, text):
                self.cmd, self.env, self.pipes = cmd, env, (stdout, stderr, text)
                w.start = w.t
                self.stdout = w.stdout()
                self.terminated, self.waits, self.killed = False, [], False
                w.procs.append(self)

            def poll(self):
                return 1 if w.exit_at is not None and w.t - w.start >= w.exit_at else None

            def terminate(self):
                self.terminated = True
                with w.cond:
                    w.closed = True
                    w.cond.notify_all()

            def wait(self, timeout):
                self.waits.append(timeout)
                if w.hang and len(self.waits) == 1:
                    raise subprocess.TimeoutExpired(self.cmd, timeout)

            def kill(self):
                self.killed = True
        return Proc


@pytest.fixture
def world(monkeypatch):
    def make(**kw):
        w = World(**kw)
        mod, ex = w.rclpy()
        monkeypatch.setitem(sys.modules, "rclpy", mod)
        monkeypatch.setitem(sys.modules, "rclpy.executors", ex)
        monkeypatch.setattr(bs, "time", types.SimpleNamespace(monotonic=w.monotonic, sleep=w.sleep))
        monkeypatch.setattr(bs.subprocess, "Popen", w.popen())
        monkeypatch.setattr(bs, "threading", w.threading())
        return w
    return make


LINES = [(0.5, "[INFO] fpc_vo: frontend classical, model -\n"), (0.75, "noise\n"),
         (1.25, "[INFO] calibration received (left 64x48)\n"), (1.5, "[INFO] more\n")]
CTX, ENV = object(), {"X": "1"}


def _one(**kw):
    args = dict(ctx=CTX, frontend="classical", rate=100.0, width=64, height=48, env=ENV, timeout_s=3.0,
                params=("a:=1", "b:=2"))
    args.update(kw)
    return bs.one_run(**args)


def test_one_run_times_the_phases_from_the_log_and_the_first_odom(world):
    w = world(lines=LINES, odom_at=2.0)
    out = _one()
    assert list(out) == ["constructed", "first_pair", "first_odom"]
    assert out == {"constructed": pytest.approx(0.5, abs=0.015), "first_pair": pytest.approx(1.25, abs=0.015),
                   "first_odom": pytest.approx(2.0, abs=0.015)}
    p, = w.procs
    assert p.cmd == [sys.executable, "-m", "fpc_ros.ros.node", "--ros-args", "--params-file",
                     str(bs.REPO / "config" / "fpc_vo.yaml"), "-p", "frontend:=classical", "-p", "a:=1", "-p", "b:=2"]
    assert p.env is ENV and p.pipes == (subprocess.PIPE, subprocess.STDOUT, True)
    assert w.sleeps == [1.0] and w.start == T0 + 1.0         # the camera streams 1 s before the node starts
    assert p.terminated and p.waits == [15] and not p.killed
    assert w.calls[:4] == [("create_node", "startup_camera", CTX), ("sub", Odometry, "odom", 10),
                           ("executor", CTX), "add_node"]
    assert w.calls[-2:] == [("shutdown", 1.0), "destroy_node"]
    # the camera streamed: stamps 1 s + k / rate on all four topics, and stopped with the run
    n = len(w.stamps)
    assert n >= 4 and w.stamps[:4] == [(f"stereo/{t}", 1, 0) for t in ("left/camera_info", "right/camera_info",
                                                                        "left/image_raw", "right/image_raw")]
    assert [s[1:] for s in w.stamps[::4]] == [divmod(1_000_000_000 + 10_000_000 * k, 10 ** 9) for k in range(n // 4)]
    assert w.cam_waits and w.cam_waits == [pytest.approx(0.01, abs=1e-9)] * len(w.cam_waits)   # paced at 100 Hz
    assert [th.joins for th in w.threads] == [[5], [5]]       # neither join waits for ever
    threading.Event().wait(0.1)
    assert len(w.stamps) == n


def test_one_run_without_odom_is_an_error_with_the_log_after_the_timeout(world):
    long = [(0.5 + k / 64, f"{k:04d}" + "x" * 95 + "\n") for k in range(30)]
    w = world(lines=long)
    with pytest.raises(InputError) as e:
        _one(timeout_s=2.0)
    log = "".join(line for _, line in long)
    assert str(e.value) == "no odom within 2.0 s of starting fpc_vo; its log:\n" + log[-2000:]
    assert w.t - w.start == pytest.approx(2.0, abs=0.015)


def test_one_run_stops_waiting_when_the_node_exits(world):
    w = world(lines=LINES[:1], exit_at=0.75, odom_at=2.0)
    with pytest.raises(InputError, match="no odom within 3.0 s"):
        _one()
    assert w.t - w.start == pytest.approx(0.75, abs=0.015)


def test_a_phase_line_missing_is_nan_and_only_the_first_odom_counts(world):
    w = world(lines=LINES[:2], odom_at=1.0)
    real_spin = w.spin_once

    def spin_twice(timeout_sec):         # a second odom on the same spin must not move the first
        real_spin(timeout_sec)
        if w.t - w.start >= 1.0:
            w.t += 1.0
            w.odom_cb(Odometry())
            w.t -= 1.0
    w.spin_once = spin_twice
    out = _one()
    assert out["constructed"] == pytest.approx(0.5, abs=0.015) and np.isnan(out["first_pair"])
    assert out["first_odom"] == pytest.approx(1.0, abs=0.015)


def test_a_node_that_does_not_stop_is_killed(world):
    w = world(lines=LINES, odom_at=2.0, hang=True)
    _one()
    assert w.procs[0].waits == [15, 5] and w.procs[0].killed


def test_bare_runs_a_plain_subscriber_and_waits_for_its_first_image_even_after_it_exits(world):
    w = world(lines=[(0.25, "bare: subscribed\n"), (1.0, "bare: first image\n")], exit_at=0.5)
    out = _one(bare=True)
    assert w.t - w.start == pytest.approx(1.0, abs=0.015)      # it stops at the first image, not at the timeout
    assert w.procs[0].cmd == [sys.executable, "-c", bs.BARE]
    assert out == {"constructed": pytest.approx(0.25, abs=0.015), "first_pair": pytest.approx(1.0, abs=0.015),
                   "first_odom": pytest.approx(1.0, abs=0.015)}
    assert out["first_odom"] == out["first_pair"]


def test_bare_without_an_image_is_an_error_with_its_log(world):
    lines = [(0.25, "bare: subscribed\n")] + [(0.5 + k / 64, f"{k:04d}" + "x" * 95 + "\n") for k in range(30)]
    world(lines=lines)
    with pytest.raises(InputError) as e:
        _one(bare=True, timeout_s=1.0)
    assert str(e.value) == "the bare subscriber got no image within 1.0 s: " + "".join(t for _, t in lines)[-2000:]


def test_the_camera_and_log_threads_never_keep_the_process_alive(world, monkeypatch):
    """Both helper threads are daemons: a camera or a log reader still running cannot stop the interpreter
    from exiting."""
    w = world(lines=LINES, odom_at=2.0)
    _one()
    assert len(w.threads) == 2 and all(t.daemon for t in w.threads)


def test_the_texture_is_random_4_px_blocks_and_the_same_every_run():
    def left_image():
        node = Node()
        bs._camera(node, 64, 48)(1)
        return cv.image_to_gray(node.pubs["stereo/left/image_raw"][2][-1])
    left = left_image()
    blocks = left.reshape(12, 4, 16, 4)
    assert (blocks == blocks[:, :1, :, :1]).all()                   # constant over each 4 x 4 block
    b = blocks[:, 0, :, 0]
    assert (b[1:] != b[:-1]).mean() > 0.9 and (b[:, 1:] != b[:, :-1]).mean() > 0.9
    np.testing.assert_array_equal(left_image(), left)
