"""FpcVoNode's bookkeeping called directly (the stand-ins of test_node_mutants: this process, its domain
slot, no messages exchanged): a parameter update reaches the pairer in ns and the path length, only a
core change re-initialises, a new pairer epoch resets the odometry and the twist once, and both
latencies are in milliseconds."""
import time

import pytest

pytest.importorskip("rclpy")
from rclpy.parameter import Parameter  # noqa: E402
from test_node_mutants import give_infos, node, pair_msgs, seq  # noqa: E402,F401

from fpc_ros.core.odometry import StereoOdometry  # noqa: E402
from fpc_ros.ros import convert as cv  # noqa: E402


def test_node_parameter_updates_reach_the_pairer_in_ns_and_the_path_and_do_not_reinitialise(node):  # noqa: F811
    n = node()
    r = n._on_set_parameters([Parameter("node.pair_tolerance_ms", value=2.5),
                              Parameter("node.path_max_length", value=7)])
    assert r.successful, r.reason
    assert n.inputs.pairer.tolerance_ns == 2_500_000
    assert n._out._path.maxlen == 7
    assert not n._config_dirty and not any("re-initialises" in m for _, m in n.log.lines)
    r = n._on_set_parameters([Parameter("tracking.radius_px", value=9.0)])
    assert r.successful, r.reason
    assert n._config_dirty and any("re-initialises" in m for _, m in n.log.lines)


def test_a_new_epoch_resets_the_odometry_and_the_twist_once(node, seq):  # noqa: F811
    resets = []

    class Pipe(StereoOdometry):
        def reset(self):
            resets.append(1)
            return super().reset()
    n = node(pipeline_factory=Pipe)
    forgets = []
    real = n._out.forget_motion
    n._out.forget_motion = lambda: (forgets.append(1), real())
    give_infos(n, seq.calib)
    for k, epoch in enumerate((0, 0, 1, 1, 1)):
        n.process_pair(*pair_msgs(seq, k), time.monotonic(), epoch)
    assert n.counters["processed"] == 5
    assert len(resets) == 1 and len(forgets) == 1


def test_latencies_are_in_milliseconds(node, seq):  # noqa: F811
    n = node()
    give_infos(n, seq.calib)
    _, lm, rm = pair_msgs(seq, 0)
    stamp = n.get_clock().now().nanoseconds - 200_000_000           # stamped 0.2 s ago
    lm.header.stamp = rm.header.stamp = cv.ns_to_stamp(stamp)
    t0 = time.perf_counter()
    n.process_pair(stamp, lm, rm, time.monotonic() - 0.5)           # received 0.5 s ago
    took_ms = (time.perf_counter() - t0) * 1e3 + 50.0
    assert n.counters["processed"] == 1
    assert 200.0 <= n.t_stamp_latency_ms.last < 200.0 + took_ms
    assert 500.0 <= n.t_recv_latency_ms.last < 500.0 + took_ms
