"""StereoPairer: a pair carries the LEFT image's stamp, whichever side arrives last (the odometry's frame
time is the left camera's; the right one may be off by up to the tolerance)."""
from fpc_ros.ros.pairing import StereoPairer


def test_the_pair_stamp_is_the_left_images_in_either_arrival_order():
    p = StereoPairer(tolerance_ns=5)
    assert p.push("right", 1000, "R0") is None
    assert p.push("left", 1003, "L0") == (1003, "L0", "R0", 0)       # left completes: its own stamp
    assert p.push("left", 2000, "L1") is None
    assert p.push("right", 2004, "R1") == (2000, "L1", "R1", 0)      # right completes: still the left's
    assert p.push("right", 2998, "R2") is None
    assert p.push("left", 3002, "L2") == (3002, "L2", "R2", 0)
