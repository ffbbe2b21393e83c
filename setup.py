"""ament_python packaging for hermite_vla_ros.

``colcon build`` installs the node executables to ``lib/hermite_vla_ros`` (see setup.cfg) so
``ros2 run hermite_vla_ros <node>`` finds them; ``pip install -e .`` puts the same console
scripts on the virtual environment's PATH.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "hermite_vla_ros"

NODES = {
    "policy_node": "hermite_vla_ros.nodes.policy_node:main",
    "chunk_executor_node": "hermite_vla_ros.nodes.chunk_executor_node:main",
    "driver_node": "hermite_vla_ros.nodes.driver_node:main",
    "recorder_node": "hermite_vla_ros.nodes.recorder_node:main",
    "teleop_node": "hermite_vla_ros.nodes.teleop_node:main",
    "foxglove_bridge_node": "hermite_vla_ros.nodes.foxglove_bridge_node:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["hermite_vla_ros*", "policy_server*", "robot_drivers*", "vla_contracts*"]),
    package_data={"robot_drivers": ["assets/*", "assets/**/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.json")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
    ]
    + [(f"share/{PACKAGE}/{d}", glob(f"{d}/*")) for d in sorted(glob("models/*"))],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="hermite_vla_ros maintainers",
    maintainer_email="maintainers@hermite-vla-ros.dev",
    description="ROS 2 stack for chunked VLA policies with Hermite trajectory priors",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{name} = {target}" for name, target in NODES.items()]
        + ["hermite-vla = hermite_vla_ros.cli.main:main"],
    },
)
