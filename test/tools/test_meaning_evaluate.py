"""fpc_eval's default ROS domain without ROS_DOMAIN_ID: 80 + pid mod 20, so 80..99 (an empty variable
counts as unset)."""
from fpc_ros.tools import evaluate


def test_the_default_domain_is_80_plus_the_pid_modulo_20(monkeypatch):
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    for pid, want in ((119, "99"), (120, "80"), (1234567, "87")):
        monkeypatch.setattr(evaluate.os, "getpid", lambda p=pid: p)
        assert evaluate._default_domain() == want
    monkeypatch.setenv("ROS_DOMAIN_ID", "")
    assert evaluate._default_domain() == "87"
    monkeypatch.setenv("ROS_DOMAIN_ID", "17")
    assert evaluate._default_domain() == "17"
