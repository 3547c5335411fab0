"""ros.outputs: node.path_max_length 1 keeps exactly one pose (the latest)."""
import numpy as np

from test_outputs_mutants import make, publish, result


def test_a_path_of_length_one_holds_the_latest_pose_only(monkeypatch):
    out, node, _ = make(path_max_length=1)
    node.pubs["path"].subs = 1
    s = {"node.lost_covariance": 1e4, "node.path_max_length": 1, "node.path_period_s": 0.0}
    for k in range(3):
        T = np.eye(4)
        T[2, 3] = float(k)
        publish(out, result(T), (k + 1) * 1_000_000_000, s=s)
    last = node.pubs["path"].got[-1]
    assert len(last.poses) == 1
    assert last.poses[0].header.stamp.sec == 3
    out.resize_path(2)
    T = np.eye(4)
    publish(out, result(T), 4_000_000_000, s={**s, "node.path_max_length": 2})
    assert [p.header.stamp.sec for p in node.pubs["path"].got[-1].poses] == [3, 4]
