"""package.xml names every ROS package the code imports (a colcon user's rosdep installs only those),
launch_ros for the launch file among them."""
import ast
import re
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROS_NAMES = re.compile(r"^(rclpy|launch|launch_ros|ament_index_python|rcl_interfaces|builtin_interfaces|"
                       r"[a-z0-9_]+_(msgs|srvs|interfaces))$")


def _imported_ros_packages() -> set[str]:
    found = set()
    files = list((REPO / "fpc_ros").rglob("*.py")) + list((REPO / "launch_scripts").glob("*.py"))
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else []
            found |= {n.split(".")[0] for n in names if ROS_NAMES.match(n.split(".")[0])}
    return found


def test_every_imported_ros_package_is_an_exec_depend():
    deps = {e.text for e in ET.parse(REPO / "package.xml").getroot() if e.tag in ("exec_depend", "depend")}
    used = _imported_ros_packages()
    assert {"rclpy", "launch_ros", "tf2_msgs"} <= used
    assert not used - deps, sorted(used - deps)
