"""Stamps: integer nanoseconds are the core's one time unit (``stamp_ns``); ROS messages carry a
(sec, nanosec) pair (builtin_interfaces/Time, for rclpy and rosbags messages alike). The conversion
lives here, the lowest layer both datasets/ (bags) and ros/ (the node) reach."""
from __future__ import annotations

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp) -> int:
    """A Time-like ``stamp`` (``.sec``, ``.nanosec``) -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def ns_to_sec_nanosec(stamp_ns: int) -> tuple[int, int]:
    """Integer nanoseconds -> (sec, nanosec), nanosec in [0, 1e9)."""
    return divmod(int(stamp_ns), NS_PER_S)
