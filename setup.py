"""fpc_ros: an ament_python package (colcon build) that also installs with pip."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "fpc_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    description="Descriptor-free stereo visual odometry with FPC-Net for ROS 2 Jazzy",
    license="Apache-2.0",
    python_requires=">=3.10",
    packages=find_packages(include=["fpc_ros", "fpc_ros.*"]),
    package_data={"fpc_ros.models": ["*.onnx", "*.md"]},
    include_package_data=True,
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml") + glob("config/*.xml") + glob("config/*.rviz")),
        ("share/" + PACKAGE + "/launch_scripts", glob("launch_scripts/*")),
    ],
    install_requires=[
        "numpy>=1.24,<3",
        # OpenCV 5 drops BRISK/AKAZE/KAZE/AGAST from the main module and renumbers constants.
        "opencv-python-headless>=4.10,<5",
        "onnxruntime>=1.17,<2",
        "rosbags>=0.10,<1",
        "pyyaml>=6,<7",
        "tqdm>=4.60,<5",
        "matplotlib>=3.7,<4",
    ],
    extras_require={
        # rclpy and messages from PyPI; a full ROS 2 Jazzy install provides these itself.
        "ros": [
            "ros-jazzy-rclpy[fastrtps]==7.1.6",
            "ros-jazzy-common-interfaces",
            "ros-jazzy-sensor-msgs",
            "ros-jazzy-nav-msgs",
            "ros-jazzy-geometry-msgs",
            "ros-jazzy-diagnostic-msgs",
            "ros-jazzy-std-srvs",
            "ros-jazzy-visualization-msgs",
            "ros-jazzy-rosgraph-msgs",
        ],
        # torch pinned: an unpinned torch pulls a multi-GB CUDA build.
        "train": ["torch==2.13.0", "onnx>=1.16,<2", "onnxscript>=0.1"],
        # ruff: the lint gate in launch_scripts/test.sh; mutmut: python -m fpc_ros.eval.mutation (not CI)
        "dev": ["pytest>=7", "evo>=1.28,<2", "ruff>=0.6,<1", "mutmut>=3.3,<4"],
        # fpc_sweep on Ray (docs/evaluation.md); without it the sweep runs in a local process pool
        "sweep": ["ray[default]==2.60.0"],
    },
    zip_safe=False,
    entry_points={
        "console_scripts": [
            "fpc_demo = fpc_ros.demo:main",
            "fpc_render = fpc_ros.datasets.synthetic:main",
            "fpc_convert = fpc_ros.datasets.convert:main",
            "fpc_train = fpc_ros.train.train:main",
            "fpc_make_labels = fpc_ros.train.teacher:main",
            "fpc_export_onnx = fpc_ros.train.export:main",
            "fpc_bench_model = fpc_ros.eval.bench_model:main",
            "fpc_bench_detectors = fpc_ros.eval.bench_detectors:main",
            "fpc_bench_vo = fpc_ros.eval.bench_vo:main",
            "fpc_vo = fpc_ros.ros.node:main",
            "fpc_bench_node = fpc_ros.tools.bench_node:main",
            "fpc_replay = fpc_ros.tools.replay:main",
            "fpc_record = fpc_ros.tools.record:main",
            "fpc_eval = fpc_ros.tools.evaluate:main",
            "fpc_sweep = fpc_ros.tools.sweep:main",
        ],
    },
)
