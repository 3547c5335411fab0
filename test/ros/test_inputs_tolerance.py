"""StereoInput's pairer takes node.pair_tolerance_ms in milliseconds from the start (a wrong unit pairs
images 1000x too far apart, or never pairs a rig whose cameras are a few ms apart)."""
import pytest

pytest.importorskip("rclpy")
from fpc_ros.ros.inputs import StereoInput  # noqa: E402
from fpc_ros.ros.params import NODE_PARAMS  # noqa: E402


class _Node:
    """The little of a node StereoInput touches at construction."""

    def create_subscription(self, *a, **kw):
        return object()

    def create_timer(self, *a, **kw):
        return object()


def _params(**over):
    s = {name: spec.default for name, spec in NODE_PARAMS.items()}
    s.update(over)
    return s


@pytest.mark.parametrize("ms", [2.5, 0.0, 40.0])
def test_start_up_pair_tolerance_is_in_milliseconds(ms):
    inp = StereoInput(_Node(), _params(**{"node.pair_tolerance_ms": ms, "node.image_qos": "reliable"}), {})
    assert inp.pairer.tolerance_ns == int(round(ms * 1e6))
    # and it pairs accordingly: a right image ms - 0.1 ms after the left pairs, one 0.2 ms beyond does not
    if ms > 0:
        p = inp.pairer
        assert p.push("left", 10**9, "L") is None
        assert p.push("right", 10**9 + int((ms - 0.1) * 1e6), "R") is not None
        assert p.push("left", 2 * 10**9, "L") is None
        assert p.push("right", 2 * 10**9 + int((ms + 0.2) * 1e6), "R") is None
