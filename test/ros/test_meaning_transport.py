"""ros.transport.default_env's rules, each on its own: a profile the user set in either variable is
kept, the discovery range is read case-blind, both Fast DDS rmws get the profile, nothing is set
without the profile file."""
from pathlib import Path

from fpc_ros.ros import transport


def test_either_profile_variable_set_by_the_user_is_kept():
    for var in transport.PROFILE_VARS:
        env = {var: "/mine.xml"}
        assert transport.default_env(env) == {var: "/mine.xml"}


def test_discovery_range_is_read_case_blind_and_other_ranges_get_nothing():
    env = transport.default_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": "localhost"})
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(transport.profile_path())
    for r in ("SUBNET", "OFF", "SYSTEM_DEFAULT"):
        assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in transport.default_env({"ROS_AUTOMATIC_DISCOVERY_RANGE": r})
    # unset: localhost, the profile applies
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" in transport.default_env({})


def test_both_fast_dds_rmws_get_the_profile_others_do_not():
    for rmw in ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp"):
        assert "FASTRTPS_DEFAULT_PROFILES_FILE" in transport.default_env({"RMW_IMPLEMENTATION": rmw})
    for rmw in ("rmw_cyclonedds_cpp", "rmw_zenoh_cpp"):
        assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in transport.default_env({"RMW_IMPLEMENTATION": rmw})


def test_no_profile_file_sets_nothing(monkeypatch, tmp_path):
    monkeypatch.setattr(transport, "profile_path", lambda: Path(tmp_path / "missing.xml"))
    assert transport.default_env({}) == {}
