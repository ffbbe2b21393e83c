"""ROS 2 launch file for the hermite_vla_ros stack (machines with ``ros2 launch`` installed).

    ros2 launch hermite_vla_ros stack.launch.py config:=/path/to/franka_sim.yaml \
        bag:=bags/run_001 record:=true checkpoint:=/path/to/checkpoint

Starts the same four nodes as ``hermite-vla stack``, in the same order and with the same
parameters (:func:`hermite_vla_ros.stack.processes.node_overrides`): every node reads
``--params-file <config>``; the nodes other than the driver run with ``use_sim_time:=true``
when the config's driver backend is the MuJoCo stand-in (its driver_node publishes
``/clock``); the recorder writes ``bag``. Episodes are then driven with
``ros2 service call /driver/reset_episode std_srvs/srv/Trigger``, a ``/instruction`` message
and ``ros2 service call /executor/start std_srvs/srv/Trigger`` (what ``hermite-vla stack``
does for you). Ctrl-C stops every node (each exits 0 on SIGINT).

This file imports ``launch`` / ``launch_ros`` and is never imported by the test-suite.
"""
from __future__ import annotations

import os
import time

import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from hermite_vla_ros.stack.processes import START_ORDER, node_overrides

PACKAGE = "hermite_vla_ros"


def _section(config_path: str, name: str) -> dict:
    with open(config_path) as f:
        doc = yaml.safe_load(f) or {}
    return (doc.get("/**", {}).get("ros__parameters", {}) or {}).get(name, {}) or {}


def _nodes(context, *args, **kwargs):
    config = LaunchConfiguration("config").perform(context)
    record = LaunchConfiguration("record").perform(context).lower() in ("1", "true", "yes")
    bag = LaunchConfiguration("bag").perform(context)
    checkpoint = LaunchConfiguration("checkpoint").perform(context)
    driver = _section(config, "driver")
    recorder = _section(config, "recorder")
    sim = driver.get("backend", "mujoco") == "mujoco"
    if record and recorder.get("enabled", True) is False:
        record = False
    if not bag:
        bag = os.path.join(recorder.get("bag_dir", "bags"),
                           time.strftime("run_%Y%m%d_%H%M%S", time.gmtime()))
    actions = []
    for name in START_ORDER:
        if name == "recorder_node" and not record:
            continue
        params: list = [config]
        extra = node_overrides(name, sim=sim, bag=bag, checkpoint=checkpoint)
        if extra:
            params.append(extra)
        actions.append(Node(package=PACKAGE, executable=name, name=name, output="screen",
                            parameters=params, emulate_tty=True))
    return actions


def generate_launch_description() -> LaunchDescription:
    default_config = [FindPackageShare(PACKAGE), "/config/franka_sim.yaml"]
    return LaunchDescription([
        DeclareLaunchArgument("config", default_value=default_config,
                              description="platform YAML (ros__parameters layout)"),
        DeclareLaunchArgument("record", default_value="true", description="start recorder_node"),
        DeclareLaunchArgument("bag", default_value="",
                              description="bag directory (default <recorder.bag_dir>/run_<UTC>)"),
        DeclareLaunchArgument("checkpoint", default_value="",
                              description="policy checkpoint (overrides policy.checkpoint)"),
        OpaqueFunction(function=_nodes),
    ])
