"""core/stamps.py: the (sec, nanosec) <-> integer nanoseconds conversion is exact for real (large) stamps,
keeps nanosec in [0, 1e9) for stamps before the epoch, and round-trips."""
from types import SimpleNamespace

import pytest

from fpc_ros.core.stamps import NS_PER_S, ns_to_sec_nanosec, stamp_to_ns


@pytest.mark.parametrize("ns, sec, nanosec", [
    (1_700_000_000_999_999_999, 1_700_000_000, 999_999_999),   # a float division rounds this up a second
    (1_317_384_506_000_000_001, 1_317_384_506, 1),
    (2_500_000_000, 2, 500_000_000),
    (-1, -1, 999_999_999),                                     # floor, not truncation towards zero
    (-1_500_000_000, -2, 500_000_000),
    (0, 0, 0),
])
def test_split_is_exact_and_floors(ns, sec, nanosec):
    assert ns_to_sec_nanosec(ns) == (sec, nanosec)
    s, n = ns_to_sec_nanosec(ns)
    assert 0 <= n < NS_PER_S
    assert stamp_to_ns(SimpleNamespace(sec=s, nanosec=n)) == ns


def test_stamp_to_ns_weighs_seconds_by_1e9_and_adds_nanoseconds():
    assert stamp_to_ns(SimpleNamespace(sec=3, nanosec=7)) == 3_000_000_007
    assert stamp_to_ns(SimpleNamespace(sec=1_700_000_000, nanosec=999_999_999)) == 1_700_000_000_999_999_999
    assert isinstance(stamp_to_ns(SimpleNamespace(sec=1.0, nanosec=2.0)), int)
