"""fpc_vo's log lines that a user sees at start-up and under a client in a loop (in this process, domain
slot 58): an unknown parameter name is warned with the closest known one; ~/reset logs rate-limited."""
import pytest
from std_srvs.srv import Trigger

from fpc_ros.ros import params as pm
from fpc_ros.ros.node import RESET_LOG_PERIOD_S

from node_helpers import DRONE, Harness, as_sequence, ros_context


@pytest.fixture(scope="module")
def seq(render_cached):
    return as_sequence(render_cached("drone", **DRONE))


def test_unknown_overrides_name_the_closest_known_parameter():
    known = ["keypoints.top_k", "node.queue_size", "stereo.min_depth_m"]
    lines = pm.unknown_overrides({"keypoints.topk": 1, "stereo.min_depth_m": 2.0, "use_sim_time": True,
                                  "qos_overrides./tf.publisher.depth": 5}, known)
    assert lines == ["unknown parameter 'keypoints.topk' ignored; closest known: 'keypoints.top_k' "
                     "(ros2 param list shows the known ones)"]


def test_unknown_parameter_is_warned_at_start_up(capfd):
    with ros_context(58) as ctx:
        h = Harness(ctx, subscribe=("odom",), cli_args=["--ros-args", "-p", "keypoints.topk:=600",
                                                       "-p", "no.such.param:=3"])
        h.close()
    err = capfd.readouterr().err
    assert "unknown parameter 'keypoints.topk' ignored; closest known: 'keypoints.top_k'" in err, err
    assert "unknown parameter 'no.such.param' ignored; closest known: '" in err
    assert err.count("unknown parameter") == 2      # the known ones (Harness's overrides) are not named


def test_reset_in_a_loop_logs_one_line_per_period(seq, capfd):
    with ros_context(58) as ctx:
        h = Harness(ctx, subscribe=("odom",))
        try:
            h.run(seq, range(3))
            cli = h.tester.create_client(Trigger, "/fpc_vo/reset")
            assert h.spin_until(cli.service_is_ready, 5)
            for _ in range(40):
                fut = cli.call_async(Trigger.Request())
                assert h.spin_until(fut.done, 5) and fut.result().success
            assert h.node.counters["resets"] == 40          # every call counted and answered
        finally:
            h.close()
    err = capfd.readouterr().err
    assert RESET_LOG_PERIOD_S >= 1.0 and err.count("reset: tracking restarts at the current pose") <= 2, err
