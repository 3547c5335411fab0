"""ROS 2 launch file for a full ROS 2 Jazzy install (colcon build of fpc_ros):

    ros2 launch fpc_ros fpc_vo.launch.py
    ros2 launch fpc_ros fpc_vo.launch.py params_file:=/path/to/my.yaml namespace:=robot1 \\
        left_image:=/cam0/image_raw right_image:=/cam1/image_raw \\
        left_info:=/cam0/camera_info right_info:=/cam1/camera_info

The params file goes to the node as it is: the shipped presets are keyed '/**', so they apply in any
namespace. With namespace:=robot1 the node's topics are /robot1/odom ..., its inputs
/robot1/stereo/..., and its frames robot1/odom, robot1/base_link, ... (node.frame_prefix 'auto'; set
it in the params file to change it) on the global /tf and /tf_static.

Without a ROS install use launch_scripts/fpc_vo.sh (the project's venv) instead.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.substitutions import EnvironmentVariable, LaunchConfiguration
from launch_ros.actions import Node


def _default_params() -> str:
    try:
        from ament_index_python.packages import get_package_share_directory
        return os.path.join(get_package_share_directory("fpc_ros"), "config", "fpc_vo.yaml")
    except Exception:  # not installed: the checkout's copy
        return os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "config", "fpc_vo.yaml")


def generate_launch_description() -> LaunchDescription:
    args = [
        DeclareLaunchArgument("params_file", default_value=_default_params(),
                              description="ROS params file for fpc_vo"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the node (a robot's name)"),
        DeclareLaunchArgument("left_image", default_value="stereo/left/image_raw"),
        DeclareLaunchArgument("right_image", default_value="stereo/right/image_raw"),
        DeclareLaunchArgument("left_info", default_value="stereo/left/camera_info"),
        DeclareLaunchArgument("right_info", default_value="stereo/right/camera_info"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="follow /clock (bag replay)"),
    ]
    node = Node(
        package="fpc_ros", executable="fpc_vo", name="fpc_vo", namespace=LaunchConfiguration("namespace"),
        output="screen", emulate_tty=True,
        parameters=[LaunchConfiguration("params_file"), {"use_sim_time": LaunchConfiguration("use_sim_time")}],
        remappings=[("stereo/left/image_raw", LaunchConfiguration("left_image")),
                    ("stereo/right/image_raw", LaunchConfiguration("right_image")),
                    ("stereo/left/camera_info", LaunchConfiguration("left_info")),
                    ("stereo/right/camera_info", LaunchConfiguration("right_info"))])
    keep_local = SetEnvironmentVariable(
        "ROS_AUTOMATIC_DISCOVERY_RANGE", EnvironmentVariable("ROS_AUTOMATIC_DISCOVERY_RANGE", default_value="LOCALHOST"))
    actions = [keep_local]
    # Fast DDS shared memory for whole images + loopback UDP, unless the user has a profile or DDS leaves the machine
    profile = os.path.join(os.path.dirname(_default_params()), "fastdds_localhost.xml")
    if (not os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") and not os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE")
            and os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST").upper() == "LOCALHOST"
            and os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp").startswith("rmw_fastrtps")
            and os.path.isfile(profile)):
        actions.append(SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE", profile))
    return LaunchDescription([*actions, *args, node])
