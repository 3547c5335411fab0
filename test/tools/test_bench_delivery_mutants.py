"""fpc_bench_delivery's two processes' code (run_driver, run_receiver) run in this process on two threads
(domain slot 60, as test_bench_delivery), and the table, the environments and the ways, without
subprocesses: what the driver sends is what the receiving input side counts; the parser's edges; run_driver,
run_receiver and measure() on stand-in nodes, executor, input side and processes."""
import json
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("rclpy")
from node_helpers import domain_id  # noqa: E402
from standins import stand_in_executor  # noqa: E402

from fpc_ros.tools import bench_delivery as bd  # noqa: E402


def test_driver_and_receiver_in_one_process_count_every_pair(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    dom = domain_id(60)
    done = tmp_path / "done"
    rx_args = SimpleNamespace(domain_id=dom, param=["node.image_qos=reliable"], done=str(done), timeout=30.0)
    tx_args = SimpleNamespace(domain_id=dom, driver_qos="default", encoding="rgb8", width=16, height=8, pairs=4,
                              rate=50.0, settle=0.2, linger=0.3, timeout=30.0)
    rc = {}
    rx = threading.Thread(target=lambda: rc.setdefault("rx", bd.run_receiver(rx_args)))
    rx.start()
    deadline = time.monotonic() + 20
    while "READY" not in capsys.readouterr().out and time.monotonic() < deadline:
        time.sleep(0.05)                                  # the receiver's subscriptions exist
    rc["tx"] = bd.run_driver(tx_args)                     # returns once it sent, after matching both topics
    done.touch()
    rx.join(30)
    assert not rx.is_alive() and rc == {"rx": 0, "tx": 0}
    lines = [json.loads(ln) for ln in capsys.readouterr().out.splitlines() if ln.startswith("{")]
    sent = next(d for d in lines if "sent" in d)
    got = next(d for d in lines if "paired" in d)
    assert sent == {"sent": 4}
    assert got == {"left": 4, "right": 4, "paired": 4, "dds_lost_left": 0, "dds_lost_right": 0}


def test_driver_without_a_subscriber_gives_up_with_an_error(capsys, monkeypatch):
    from rclpy.publisher import Publisher
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # nobody matches, whatever else runs on this machine's domain
    monkeypatch.setattr(Publisher, "get_subscription_count", lambda self: 0)
    a = SimpleNamespace(domain_id=domain_id(60), driver_qos="sensor_data", encoding="mono8", width=8, height=8,
                        pairs=1, rate=10.0, settle=0.0, linger=0.0, timeout=0.3)
    assert bd.run_driver(a) == 1
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == {"error": "no subscriber matched"}


def test_table_rows_and_the_lost_share():
    r = dict(text="node defaults", driver_qos="default", size="64x48", encoding="mono8", left=9, right=10, sent=10,
             paired=9, paired_pct=90.0)
    assert bd.table([r]).splitlines() == [
        "| way | driver QoS | images | left received | right received | pairs | lost |",
        "|---|---|---|---|---|---|---|",
        "| node defaults | default | 64x48 mono8 | 9/10 | 10/10 | 9/10 (90 %) | 10 % |"]


def test_plain_env_drops_the_profile_and_sets_the_domain(monkeypatch):
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/x.xml")
    monkeypatch.setenv("FASTDDS_DEFAULT_PROFILES_FILE", "/y.xml")
    env = bd._plain_env(17)
    assert not set(bd.PROFILE_VARS) & set(env)
    assert (env["ROS_DOMAIN_ID"], env["ROS_AUTOMATIC_DISCOVERY_RANGE"], env["PYTHONUNBUFFERED"]) == \
        ("17", "LOCALHOST", "1")


def test_ways_say_which_side_gets_the_profile():
    assert list(bd.WAYS) == ["default", "sensor_data", "reliable", "sensor_data_no_profile", "default_no_profile",
                             "sensor_data_driver_profile"]
    w = bd.WAYS
    assert w["default"].node_params == {} and w["default"].node_profile and not w["default"].driver_profile
    assert w["reliable"].node_params == {"node.image_qos": "reliable"}
    assert not w["sensor_data_no_profile"].node_profile and not w["default_no_profile"].node_profile
    assert w["sensor_data_driver_profile"].driver_profile and w["sensor_data_driver_profile"].node_profile
    assert bd.ENCODINGS == {"mono8": 1, "rgb8": 3} and bd.MAX_DOMAIN_ID == 232


def test_parser_defaults():
    a = bd._parser().parse_args([])
    assert (a.ways, a.pairs, a.rate, a.width, a.height, a.encoding, a.driver_qos, a.settle, a.domain_id,
            a.timeout, a.json, a.role, a.param, a.done, a.linger) == \
        (list(bd.WAYS), 100, 10.0, 1242, 375, "mono8", "default", 2.0, None, 120.0, None, None, [], None, 2.0)
    with pytest.raises(SystemExit):
        bd._parser().parse_args(["--domain-id", "233"])


def test_parser_bounds_at_their_edges_and_the_hidden_options():
    p = bd._parser()
    ok = p.parse_args(["--pairs", "100000", "--rate", "0.1", "--height", "8192", "--settle", "60", "--timeout", "1",
                       "--json", "o.json", "--domain-id", "232"])
    assert (ok.pairs, ok.rate, ok.height, ok.settle, ok.timeout, ok.json, ok.domain_id) == \
        (100000, 0.1, 8192, 60.0, 1.0, Path("o.json"), 232)
    assert p.parse_args(["--settle", "0", "--timeout", "3600"]).timeout == 3600.0
    assert (p.parse_args(["--height", "8", "--width", "8"]).height, p.parse_args(["--width", "8192"]).width) == (8, 8192)
    for bad in (["--pairs", "100001"], ["--rate", "0.09"], ["--height", "8193"], ["--settle", "60.5"],
                ["--height", "7"], ["--width", "7"], ["--width", "8193"], ["--domain-id", "-1"],
                ["--settle", "-0.1"], ["--timeout", "3601"], ["--timeout", "0.5"], ["--role", "both"]):
        with pytest.raises(SystemExit):
            p.parse_args(bad)
    text = " ".join(p.format_help().split())
    assert text.startswith("usage: fpc_bench_delivery ")
    assert ("how many stereo pairs from a camera driver in a plain environment reach fpc_vo's input callbacks, per "
            "QoS and transport setting of the node's subscription.") in text
    assert "ROS domain (default: ROS_DOMAIN_ID, or 0)" in text and "pairs per second (default 10)" in text
    assert "seconds the driver waits after matching before it streams (default 2)" in text
    for hidden in ("--role", "--param", "--done", "--linger", "--timeout"):
        assert hidden not in text, hidden


class _Pub:
    def __init__(self, topic, qos, log):
        self.topic, self.qos, self.log = topic, qos, log

    def get_subscription_count(self):
        return 1

    def publish(self, m):
        self.log.append((self.topic, m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec, m.header.frame_id,
                         m.encoding, m.height, m.width, m.step, bytes(m.data)))


def test_driver_sends_each_pair_at_its_stamp_with_random_full_range_images(monkeypatch, capsys):
    """run_driver on a stand-in node: 'pairs' left-right pairs, stamps 1 s + k / rate, the optical frames,
    one random image per side over every grey level."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    log, made = [], {}

    class Node:
        def create_publisher(self, _type, topic, qos):
            made[topic] = qos
            return _Pub(topic, qos, log)

        def destroy_node(self):
            pass
    monkeypatch.setattr(rclpy, "create_node", lambda name, context: made.setdefault("name", name) and Node())
    a = SimpleNamespace(domain_id=domain_id(60), driver_qos="sensor_data", encoding="mono8", width=64, height=64,
                        pairs=3, rate=400.0, settle=0.0, linger=0.0, timeout=5.0)
    assert bd.run_driver(a) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == {"sent": 3}
    assert made == {"name": "camera_driver", "stereo/left/image_raw": qos_profile_sensor_data,
                    "stereo/right/image_raw": qos_profile_sensor_data}
    assert [(t, s, f) for t, s, f, *_ in log] == [
        (f"stereo/{side}/image_raw", 1_000_000_000 + k * 2_500_000, f"camera_{side}_optical")
        for k in range(3) for side in ("left", "right")]
    assert all(r[3:7] == ("mono8", 64, 64, 64) for r in log)
    left, right = np.frombuffer(log[0][7], np.uint8), np.frombuffer(log[1][7], np.uint8)
    assert left.size == 64 * 64 and (left.min(), left.max(), right.min(), right.max()) == (0, 255, 0, 255)
    assert not np.array_equal(left, right) and log[2][7] == log[0][7]
    a.driver_qos, a.encoding = "default", "rgb8"
    log.clear()
    assert bd.run_driver(a) == 0
    assert made["stereo/left/image_raw"] == 10 and log[0][3:7] == ("rgb8", 64, 64, 192)


def test_receiver_takes_the_nodes_parameters_with_the_overrides(monkeypatch, tmp_path, capsys):
    """run_receiver on stand-ins: the node's defaults, each --param NAME=VALUE (a value may hold '='), READY,
    then the counts once the done file exists."""
    import rclpy
    import rclpy.executors

    from fpc_ros.ros import inputs, params
    seen = {}

    Exec = stand_in_executor()

    class Input:
        def __init__(self, node, s, counters):
            seen["s"] = s
            counters.update(dds_lost_left=2, dds_lost_right=1)
            self.pairer = SimpleNamespace(counters=SimpleNamespace(received={"left": 5, "right": 4}, paired=4))
    monkeypatch.setattr(rclpy, "create_node", lambda name, context: SimpleNamespace(destroy_node=lambda: None))
    monkeypatch.setattr(rclpy.executors, "SingleThreadedExecutor", Exec)
    monkeypatch.setattr(inputs, "StereoInput", Input)
    done = tmp_path / "done"
    done.touch()
    a = SimpleNamespace(domain_id=domain_id(60), param=["node.image_qos=reliable", "node.input_namespace=a=b"],
                        done=str(done), timeout=5.0)
    assert bd.run_receiver(a) == 0
    want = {n: spec.default for n, spec in params.NODE_PARAMS.items()}
    want.update({"node.image_qos": "reliable", "node.input_namespace": "a=b"})
    assert seen["s"] == want
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "READY"
    assert json.loads(out[-1]) == {"left": 5, "right": 4, "paired": 4, "dds_lost_left": 2, "dds_lost_right": 1}
    # no done file: it spins until the timeout (a simulated clock, 0.25 s a spin), not a spin past it, and
    # looks for the file every 50 ms of spinning
    spins = []
    clock = SimpleNamespace(t=0.0)
    monkeypatch.setattr(bd, "time", SimpleNamespace(monotonic=lambda: clock.t))
    Exec.on_spin = lambda timeout_sec: spins.append((clock.t, timeout_sec)) or setattr(clock, "t", clock.t + 0.25)
    a.done, a.timeout = str(tmp_path / "never"), 1.0
    assert bd.run_receiver(a) == 0
    assert spins == [(0.0, 0.05), (0.25, 0.05), (0.5, 0.05), (0.75, 0.05)]


def test_measure_starts_both_sides_in_their_environments_with_the_settings(monkeypatch):
    """measure() with stand-in processes: the receiver and the driver get the domain, the node's parameters,
    the profile where the way says so, and the counts come back as fractions of what was sent."""
    import subprocess

    from fpc_ros.ros import transport
    seen = {}

    class Rx:
        def __init__(self, cmd, env, stdout, text):
            seen.update(rx_cmd=cmd, rx_env=env, rx_text=text)
            self.stdout = SimpleNamespace(readline=lambda: "READY\n")

        def communicate(self, timeout):
            assert Path(seen["rx_cmd"][seen["rx_cmd"].index("--done") + 1]).exists()
            return '{"left": 5, "right": 4, "paired": 4, "dds_lost_left": 0, "dds_lost_right": 1}\n', None

        def poll(self):
            return 0

    def run(cmd, env, capture_output, text, timeout):
        seen.update(tx_cmd=cmd, tx_env=env, tx_capture=capture_output, tx_text=text, tx_timeout=timeout)
        return SimpleNamespace(stdout='note\n{"sent": 5}\n', stderr="")
    monkeypatch.setattr(bd, "subprocess", SimpleNamespace(Popen=Rx, run=run, PIPE=subprocess.PIPE))
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/user.xml")
    way = bd.WAYS["sensor_data_driver_profile"]
    got = bd.measure(way, pairs=5, rate=20.0, width=64, height=48, encoding="rgb8", driver_qos="sensor_data",
                     domain=17, settle_s=0.5, timeout_s=30.0)
    me = [sys.executable, "-m", "fpc_ros.tools.bench_delivery"]
    common = ["--domain-id", "17", "--timeout", "30.0"]
    assert seen["rx_cmd"][:4] == me + ["--role"] and seen["rx_cmd"][4] == "receiver"
    assert seen["rx_cmd"][7:] == common + ["--param", "node.image_qos=sensor_data"] and seen["rx_text"] is True
    assert seen["tx_cmd"] == me + ["--role", "driver", "--pairs", "5", "--rate", "20.0", "--width", "64", "--height",
                                   "48", "--encoding", "rgb8", "--driver-qos", "sensor_data", "--settle", "0.5", *common]
    assert (seen["tx_capture"], seen["tx_text"], seen["tx_timeout"]) == (True, True, 90.0)
    for env in (seen["rx_env"], seen["tx_env"]):
        assert (env["ROS_DOMAIN_ID"], env["ROS_AUTOMATIC_DISCOVERY_RANGE"]) == ("17", "LOCALHOST")
    assert seen["tx_env"]["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(transport.profile_path())
    assert seen["rx_env"].get("FASTRTPS_DEFAULT_PROFILES_FILE") != "/user.xml"
    assert (got["left_pct"], got["right_pct"], got["paired_pct"], got["sent"], got["size"], got["way"]) == \
        (100.0, 80.0, 80.0, 5, "64x48", "sensor_data_driver_profile")
    # no profile for the driver when the way gives it none, and the user's is not passed on; the defaults
    got = bd.measure(bd.WAYS["default"], domain=17)
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in seen["tx_env"]
    assert seen["tx_cmd"][5:-4] == ["--pairs", "100", "--rate", "10.0", "--width", "1242", "--height", "375",
                                    "--encoding", "mono8", "--driver-qos", "default", "--settle", "2.0"]
    assert seen["tx_cmd"][-4:] == ["--domain-id", "17", "--timeout", "120.0"] and seen["tx_timeout"] == 180.0
    assert (got["sent"], got["paired_pct"], got["rate_hz"], got["size"]) == (100, 4.0, 10.0, "1242x375")
