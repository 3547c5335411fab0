"""The project's Fast DDS profile (config/fastdds_localhost.xml: shared memory with 8 MB segments +
UDPv4 on 127.0.0.1) as the default for processes that keep DDS on this machine.

Large images between two processes over the default transports (512 kB shared-memory segments, so
UDP fragments on loopback) lost up to half of the frames of a best-effort stream; with this
profile none were lost (docs/node.md, "Transport"). A profile the user set is never replaced, and
nothing is set when discovery is not limited to localhost (the profile's UDP is loopback-only).
"""
from __future__ import annotations

import os
from pathlib import Path

PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def profile_path() -> Path:
    """config/fastdds_localhost.xml: in the checkout, or in share/fpc_ros/config when installed."""
    here = Path(__file__).resolve().parents[2] / "config" / "fastdds_localhost.xml"
    if here.is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("fpc_ros")) / "config" / "fastdds_localhost.xml"
    except Exception:  # not installed as a ROS package either
        return here


def default_env(env: dict | None = None) -> dict:
    """``env`` (default os.environ) updated in place with the profile when the rules allow; returned."""
    env = os.environ if env is None else env
    if any(env.get(v) for v in PROFILE_VARS):
        return env
    if env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST").upper() != "LOCALHOST":
        return env
    if env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") not in ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp"):
        return env
    p = profile_path()
    if p.is_file():
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(p)
    return env
