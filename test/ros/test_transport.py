"""The Fast DDS profile default (fpc_ros/ros/transport.py, launch_scripts/env.sh) and the FIFO hand-off
of node.queue: all (fpc_ros/ros/fifo.py), without DDS."""
import subprocess
import threading
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from fpc_ros.errors import InputError
from fpc_ros.ros import transport
from fpc_ros.ros.fifo import FifoSlot

REPO = Path(__file__).resolve().parents[2]
NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def test_profile_is_shared_memory_and_loopback_only():
    root = ET.parse(transport.profile_path()).getroot()
    kinds = {d.findtext("f:transport_id", namespaces=NS): d for d in root.iterfind(".//f:transport_descriptor", NS)}
    shm = [d for d in kinds.values() if d.findtext("f:type", namespaces=NS) == "SHM"]
    assert shm and int(shm[0].findtext("f:segment_size", namespaces=NS)) >= 4 * 1241 * 376  # whole images fit
    udp = [d for d in kinds.values() if d.findtext("f:type", namespaces=NS) == "UDPv4"]
    assert [a.text for a in udp[0].iterfind(".//f:address", NS)] == ["127.0.0.1"]
    part = root.find(".//f:participant", NS)
    assert part.get("is_default_profile") == "true"
    assert part.findtext(".//f:useBuiltinTransports", namespaces=NS) == "false"
    assert {t.text for t in part.iterfind(".//f:userTransports/f:transport_id", NS)} == set(kinds)


@pytest.mark.parametrize("env,expected", [
    ({}, True),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}, True),
    ({"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"}, False),       # the user's own profile is kept
    ({"FASTDDS_DEFAULT_PROFILES_FILE": "/mine.xml"}, False),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}, False),            # loopback-only UDP would cut the robot off
    ({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, False),
])
def test_default_env_rules(env, expected):
    out = transport.default_env(dict(env))
    if expected:
        assert out["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(transport.profile_path())
    else:
        assert out.get("FASTRTPS_DEFAULT_PROFILES_FILE") == env.get("FASTRTPS_DEFAULT_PROFILES_FILE")


@pytest.mark.parametrize("preset,expected", [
    ("", str(REPO / "config" / "fastdds_localhost.xml")),
    ("FASTRTPS_DEFAULT_PROFILES_FILE=/mine.xml", "/mine.xml"),
    ("ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET", ""),
])
def test_env_sh_sets_the_profile_only_when_the_user_has_none(preset, expected):
    # the venv exists with the extras launch_scripts/test.sh installs, so sourcing env.sh installs nothing
    r = subprocess.run(["env", "-u", "FASTRTPS_DEFAULT_PROFILES_FILE", "-u", "FASTDDS_DEFAULT_PROFILES_FILE",
                        "-u", "ROS_AUTOMATIC_DISCOVERY_RANGE", "-u", "RMW_IMPLEMENTATION", *([preset] if preset else []),
                        "bash", "-c", f"source {REPO}/launch_scripts/env.sh ros,train,dev >/dev/null 2>&1; "
                        "echo \"[$FASTRTPS_DEFAULT_PROFILES_FILE]\""], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip().splitlines()[-1] == f"[{expected}]", r.stdout + r.stderr


def test_fifo_keeps_order_and_counts_what_it_drops():
    q = FifoSlot(3)
    assert [q.put(k) for k in range(5)] == [False, False, False, True, True]
    assert q.dropped == 2 and q.full and len(q) == 3
    assert [q.take(0) for _ in range(3)] == [2, 3, 4] and q.take(0) is None
    q.put(7)
    assert q.clear() and q.dropped == 3 and q.take(0) is None
    with pytest.raises(InputError, match="node.queue_size"):
        FifoSlot(0)


def test_fifo_close_wakes_a_waiting_taker():
    q = FifoSlot(2)
    out = []
    t = threading.Thread(target=lambda: out.append(q.take(5.0)))
    t.start()
    q.close()
    t.join(2.0)
    assert not t.is_alive() and out == [None]
