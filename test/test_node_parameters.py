"""Node parameter schemas: the descriptors a running node serves match the schema.

The chunk executor and recorder nodes run in-process over FastDDS (localhost); a probe node
reads their descriptors back through each node's ``describe_parameters`` service (what
``ros2 param describe`` calls) and sets parameters through ``set_parameters``.
"""
from __future__ import annotations

import math
import sys

import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from hermite_vla_ros.config import StackConfig
from hermite_vla_ros.executor.config import RUNTIME_KEYS
from hermite_vla_ros.node_params import NODE_SCHEMAS, node_schema
from hermite_vla_ros.nodes.chunk_executor_node import ChunkExecutorNode
from hermite_vla_ros.nodes.recorder_node import RecorderNode
from vla_contracts.param_schema import schema
from ros_fixtures import wait_for


def _client(ros, node_name: str) -> AsyncParameterClient:
    probe = ros.node(f"probe_{node_name}")
    client = AsyncParameterClient(probe, node_name)
    ros.spin()
    wait_for(lambda: client.wait_for_services(timeout_sec=0.1), what=f"{node_name} services")
    return client


def _result(fut, what: str):
    wait_for(fut.done, what=what)
    return fut.result()


def _describe(client, names: list[str]) -> dict:
    got = _result(client.describe_parameters(names), "describe_parameters").descriptors
    return {d.name: d for d in got}


def test_every_parameter_of_every_node_has_a_description_and_one_type():
    for name, node in NODE_SCHEMAS.items():
        specs = node.specs()
        assert len({s.name for s in specs}) == len(specs), name
        missing = [s.name for s in specs if not s.description]
        assert missing == [], f"{name}: no docstring entry for {missing}"
    assert set(NODE_SCHEMAS) == {"chunk_executor_node", "policy_node", "driver_node",
                                 "recorder_node", "teleop_node", "foxglove_bridge_node"}
    with pytest.raises(KeyError, match="known"):
        node_schema("no_node")


def test_only_the_executor_seam_settings_change_at_run_time():
    assert set(RUNTIME_KEYS) == {"blend", "blend_steps", "blend_profile", "ensemble_decay",
                                 "blend_from"}
    assert set(node_schema("chunk_executor_node").runtime_keys()) == {
        f"executor.{k}" for k in RUNTIME_KEYS}
    for name in NODE_SCHEMAS.keys() - {"chunk_executor_node"}:
        assert node_schema(name).runtime_keys() == (), name


def test_the_executor_node_serves_its_schema_as_descriptors(ros):
    node = ros.make(ChunkExecutorNode, params={"chunk.T": 10, "chunk.W": 5})
    client = _client(ros, "chunk_executor_node")
    specs = {s.name: s for s in node_schema("chunk_executor_node").specs()}
    assert {s.name.split(".")[0] for s in specs.values()} == {"chunk", "executor"}
    got = _describe(client, sorted(specs))
    assert set(got) == set(specs)
    for name, spec in specs.items():
        d = got[name]
        assert d.description == spec.description and d.description, name
        assert d.read_only == (name.removeprefix("executor.") not in RUNTIME_KEYS
                               or not name.startswith("executor.")), name
        assert d.additional_constraints == spec.allowed, name

    v = got["executor.max_velocity"]  # a limit: finite and positive, per axis
    assert v.type == ParameterType.PARAMETER_DOUBLE_ARRAY and v.read_only
    assert v.additional_constraints == "6 items, each a finite number > 0"
    (r,) = v.floating_point_range
    assert r.from_value == 0.0 and r.to_value == sys.float_info.max and not v.integer_range
    steps = got["executor.blend_steps"]  # changeable at run time
    assert steps.type == ParameterType.PARAMETER_INTEGER and not steps.read_only
    (ir,) = steps.integer_range
    assert (ir.from_value, ir.to_value, ir.step) == (1, 2**63 - 1, 1)
    prio = got["executor.thread_priority"]
    (ir,) = prio.integer_range
    assert (ir.from_value, ir.to_value) == (0, 99) and "SCHED_FIFO" in prio.additional_constraints
    rate = got["executor.control_rate_hz"]
    (r,) = rate.floating_point_range
    assert (r.from_value, r.to_value) == (0.0, 1000.0)
    assert "one of ['commanded', 'measured']" in got["executor.blend_from"].additional_constraints
    assert got["chunk.T"].read_only and got["chunk.arms"].type == ParameterType.PARAMETER_STRING_ARRAY

    # the declared values are the effective ones (overrides, else the defaults)
    values = _result(client.get_parameters(["chunk.T", "executor.max_jerk"]), "get").values
    assert values[0].integer_value == 10
    assert list(values[1].double_array_value) == list(StackConfig().executor.max_jerk)

    # rclpy refuses a read-only parameter and an out-of-range number itself; a schema range
    # the closed descriptor range cannot express (finite) is refused by the config
    res = _result(client.set_parameters([Parameter("chunk.T", value=20)]), "set").results
    assert not res[0].successful and "read-only" in res[0].reason
    res = _result(client.set_parameters([Parameter("executor.blend_steps", value=0)]), "set").results
    assert not res[0].successful and "executor.blend_steps" in res[0].reason
    res = _result(client.set_parameters([Parameter("executor.ensemble_decay", value=math.inf)]),
                  "set").results
    assert not res[0].successful and "executor.ensemble_decay" in res[0].reason
    assert node.core.cfg.ensemble_decay == StackConfig().executor.ensemble_decay
    res = _result(client.set_parameters([Parameter("executor.blend_steps", value=4)]), "set").results
    assert res[0].successful and node.core.cfg.blend_steps == 4


def test_the_recorder_node_declares_its_own_parameter_too(ros, tmp_path):
    bag = str(tmp_path / "bag")
    node = ros.make(RecorderNode, params={"bag_path": bag}, after_spin="close")
    client = _client(ros, "recorder_node")
    specs = {s.name: s for s in node_schema("recorder_node").specs()}
    assert {s.name.split(".")[0] for s in specs.values()} == {"chunk", "recorder", "bag_path"}
    got = _describe(client, sorted(specs))
    assert all(d.read_only and d.description == specs[n].description for n, d in got.items())
    assert got["bag_path"].type == ParameterType.PARAMETER_STRING
    (r,) = got["recorder.flush_interval_s"].floating_point_range
    assert r.from_value == 0.0 and got["recorder.flush_interval_s"].additional_constraints == (
        "a finite number > 0")
    values = _result(client.get_parameters(["bag_path"]), "get").values
    assert values[0].string_value == bag
    # an empty list is a typed empty array, and every value can be read at once (ros2 param
    # dump): rclpy answers nothing for a request naming a parameter without a value
    assert got["recorder.topics"].type == ParameterType.PARAMETER_STRING_ARRAY
    assert node.cfg.recorder.topics == ()
    values = _result(client.get_parameters(sorted(specs)), "get all").values
    assert len(values) == len(specs)
    topics = values[sorted(specs).index("recorder.topics")]
    assert topics.type == ParameterType.PARAMETER_STRING_ARRAY and list(topics.string_array_value) == []


def test_a_schema_range_reaches_the_descriptor():
    """The descriptor is built from the schema, not written beside it."""
    from hermite_vla_ros.nodes.param_descriptors import descriptor

    spec = next(s for s in schema(StackConfig) if s.name == "driver.mujoco.camera_width")
    d = descriptor(spec, read_only=True)
    (ir,) = d.integer_range
    assert (ir.from_value, ir.to_value) == (8, 1024) and d.additional_constraints == "in [8, 1024]"
