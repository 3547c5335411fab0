"""node.image_qos 'auto' (the default), in this process (domain slot 60): the image subscriptions follow
the publishers' reliability. A best-effort reader of a reliable driver loses most KITTI-size left
images (fpc_ros/tools/bench_delivery.py; docs/node.md, "Delivery"); a reliable reader gets nothing from
a best-effort driver, so one best-effort publisher keeps the subscription best effort."""
from rclpy.parameter import Parameter
from rclpy.qos import ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Image

from fpc_ros.ros import params as pm
from fpc_ros.ros.node import FpcVoNode

from node_helpers import DRONE, Harness, as_sequence, ros_context, spin_until

import pytest


@pytest.fixture(scope="module")
def seq(render_cached):
    return as_sequence(render_cached("drone", **DRONE))


def _reliability(node) -> dict:
    return {side: sub.qos_profile.reliability for side, sub in node.inputs.image_subs.items()}


def test_auto_is_the_default_and_starts_best_effort():
    assert pm.NODE_PARAMS["node.image_qos"].default == "auto"


def test_auto_subscribes_reliable_to_a_reliable_driver_and_processes(seq):
    with ros_context(60) as ctx:
        h = Harness(ctx, {"node.image_qos": "auto"}, subscribe=("odom",))   # Harness publishes reliable
        try:
            assert h.spin_until(lambda: set(_reliability(h.node).values()) == {ReliabilityPolicy.RELIABLE}, 10)
            assert h.spin_until(lambda: all(p.get_subscription_count() > 0 for p in h.pub.values()), 10)
            h.run(seq, range(6))
            assert h.node.counters["processed"] == 6 and h.node.counters["duplicates"] == 0
        finally:
            h.close()


def test_auto_stays_best_effort_while_any_publisher_is_best_effort():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    with ros_context(60) as ctx:
        node = FpcVoNode(context=ctx, parameter_overrides=[Parameter("frontend", value="classical")])
        drv = rclpy.create_node("driver", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(drv)
        try:
            be = [drv.create_publisher(Image, f"stereo/{s}/image_raw", qos_profile_sensor_data) for s in ("left", "right")]
            assert spin_until(ex, lambda: all(p.get_subscription_count() > 0 for p in be), 10)
            spin_until(ex, lambda: False, 1.0)       # several lookups of the publishers
            assert set(_reliability(node).values()) == {ReliabilityPolicy.BEST_EFFORT}
            rel = drv.create_publisher(Image, "stereo/left/image_raw", 10)   # a reliable one beside it
            spin_until(ex, lambda: len(node.get_publishers_info_by_topic("/stereo/left/image_raw")) == 2, 10)
            spin_until(ex, lambda: False, 1.0)
            assert _reliability(node)["left"] == ReliabilityPolicy.BEST_EFFORT and rel.get_subscription_count() == 1
        finally:
            node.close()
            ex.shutdown(timeout_sec=1.0)
            node.destroy_node()
            drv.destroy_node()
