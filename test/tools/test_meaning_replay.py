"""fpc_replay's Player on the simulated clock of test_replay_mutants (no DDS): --start and --duration
in seconds of bag time from the start, the schedule counted from --start, bag time and the second
pass at a rate, the largest lateness; the options' edges; QoS durability from any recorded publisher."""
from types import SimpleNamespace

import numpy as np
import pytest

from fpc_ros.errors import DatasetError, InputError

pytest.importorskip("rclpy")
from test_replay_mutants import _conn, _player  # noqa: E402

from fpc_ros.tools import replay  # noqa: E402

S = 10 ** 9


def test_start_and_duration_cut_in_seconds_from_the_start_and_the_schedule_counts_from_start(monkeypatch, tmp_path):
    stamps = 10 * S + np.array([0, 2, 6, 9, 13, 16]) * S // 10     # 10.0, 10.2, 10.6, 10.9, 11.3, 11.6 s
    p, node, clock = _player(monkeypatch, tmp_path, stamps, topics=("/a",), start_s=0.5, duration_s=0.6)
    t0 = clock.t
    s = p.run()
    p.close()
    sent = [m for _, _, m in node.log]
    assert s.bag_times_ns == [int(x) for x in stamps[2:4]] and len(sent) == 2   # 10.5 .. 11.1 s of bag
    # the first sent message (10.6 s) goes out 0.1 s after the play starts: the schedule starts at --start
    np.testing.assert_allclose(np.array(s.send_times_s) - t0, [0.1, 0.4], atol=1e-9)


def test_bag_time_adds_up_over_passes_and_the_second_pass_follows_the_rate(monkeypatch, tmp_path):
    stamps = S + np.arange(5) * 100_000_000                         # 0.4 s of play, 0.1 s mean gap
    p, node, clock = _player(monkeypatch, tmp_path, stamps, topics=("/a",), loop=True, max_loops=2, rate=2.0)
    s = p.run()
    p.close()
    t = np.array([x for x, _, _ in node.log])
    assert len(t) == 10 and s.loops == 2
    assert s.bag_s == pytest.approx(0.8)
    np.testing.assert_allclose(t[5:] - t[:5], 0.25, atol=1e-9)     # (0.4 + 0.1) s of bag at rate 2


def test_lateness_max_is_the_largest_not_the_last(monkeypatch, tmp_path):
    stamps = S + np.array([0, 10, 200]) * 1_000_000                 # a long pause before the last message
    p, node, clock = _player(monkeypatch, tmp_path, stamps, topics=("/a",), delay_s=0.05)
    s = p.run()
    p.close()
    # each send takes 50 ms (lateness is taken once it returned): the first 50 ms late, the second (due 10 ms
    # after the first, started at 50 ms) 90 ms, the third (due at 200 ms, started on time) 50 ms
    assert s.late_ms_max == pytest.approx(90.0, abs=1e-6)
    assert s.late_ms_median == pytest.approx(50.0, abs=1e-6)


def test_option_edges():
    for kw, text in ((dict(duration_s=0.0), "--duration must be > 0 s"), (dict(depth=0), "QoS depth must be >= 1"),
                     (dict(ack_after="/a"), "--lockstep needs both"), (dict(ack_topic="/odom"), "--lockstep needs both")):
        with pytest.raises(InputError, match=text):
            replay.ReplayOptions(**kw)
    replay.ReplayOptions(depth=1, duration_s=1e-3, ack_topic="/odom", ack_after="/a")


def test_message_class_needs_a_msg_type():
    with pytest.raises(DatasetError, match="expected 'package/msg/Name'"):
        replay.message_class("std_srvs/srv/Empty", "/t", "bag")
    assert replay.message_class("std_msgs/msg/String", "/t", "bag").__name__ == "String"


def test_any_transient_local_recorded_publisher_makes_the_publisher_latched():
    from rclpy.qos import DurabilityPolicy
    opts = replay.ReplayOptions()
    assert replay._qos(opts, _conn("TRANSIENT_LOCAL", "VOLATILE")).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert replay._qos(opts, _conn("VOLATILE", "VOLATILE")).durability == DurabilityPolicy.VOLATILE


def test_an_empty_namespace_keeps_the_bag_names(monkeypatch, tmp_path):
    p, node, clock = _player(monkeypatch, tmp_path, [S], topics=("/a",))
    assert p.publishers["/a"].topic_name == "/a"
    names = []
    fake = SimpleNamespace(get_namespace=lambda: "", create_publisher=lambda c, n, q: names.append(n) or
                           SimpleNamespace(topic_name=n))
    replay.Player(fake, tmp_path / "b", replay.ReplayOptions(progress=False, topics=("/a",)))
    assert names == ["/a"]
    names.clear()
    fake.get_namespace = lambda: "/robot1"
    replay.Player(fake, tmp_path / "b", replay.ReplayOptions(progress=False, topics=("/a",)))
    assert names == ["a"]


def test_a_start_just_past_the_last_stamp_is_refused(monkeypatch, tmp_path):
    (tmp_path / "ok").mkdir()
    with pytest.raises(InputError, match="is past the end of the bag"):
        # the reader's end time is one past the last stamp: the play holds stamps < end_time + 1
        _player(monkeypatch, tmp_path, [S, S + 10], topics=("/a",), start_s=12e-9)
    p, node, clock = _player(monkeypatch, tmp_path / "ok", [S, S + 10], topics=("/a",), start_s=10e-9)
    assert p.run().bag_times_ns == [S + 10]
