"""config/fpc_vo.rviz shows what fpc_vo publishes: odometry, path, landmarks, TF and the three images."""
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]


def test_rviz_config_names_the_node_outputs():
    cfg = yaml.safe_load((REPO / "config" / "fpc_vo.rviz").read_text())
    vm = cfg["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == "odom"
    shown = {(d["Class"], d.get("Topic", {}).get("Value")) for d in vm["Displays"]}
    want = {("rviz_default_plugins/Odometry", "/odom"), ("rviz_default_plugins/Path", "/path"),
            ("rviz_default_plugins/PointCloud2", "/landmarks"), ("rviz_default_plugins/TF", None),
            ("rviz_default_plugins/Image", "/keypoints/image"), ("rviz_default_plugins/Image", "/matches/image"),
            ("rviz_default_plugins/Image", "/heatmap/image")}
    assert want <= shown, want - shown
    from fpc_ros.ros import node  # the topics exist in the node's documented outputs
    for _cls, topic in want:
        if topic:
            assert topic.lstrip("/") in node.__doc__, topic
