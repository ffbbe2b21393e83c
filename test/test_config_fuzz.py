"""Bounded fuzz over every config key of the schema: a bad value gets one clear line.

For each parameter of :class:`~hermite_vla_ros.config.StackConfig` (drawn from the schema,
``vla_contracts.param_schema``), hypothesis draws values outside the schema range, of the
wrong type, inf / nan, and unknown keys beside it. Each must be refused by
:func:`~hermite_vla_ros.config.from_mapping` with a ``ConfigError`` (a ValueError) on one line
that names the key; no other exception, no acceptance.

The schema is not its own oracle: a second check, independent of the stated ranges, says that
every parameter whose name carries a unit or marks a limit (``*_s``, ``*_hz``, ``*_m``,
``max_*``, ...) refuses negative values, so removing a range from the schema fails here.
"""
from __future__ import annotations

import math
import re
import types
import typing

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hermite_vla_ros.config import ConfigError, StackConfig, from_mapping
from hermite_vla_ros.node_params import NODE_SCHEMAS, node_schema
from vla_contracts.param_schema import ParamSpec, schema

SPECS = schema(StackConfig)
BOUNDED = settings(max_examples=8, deadline=None, derandomize=True,
                   suppress_health_check=[HealthCheck.too_slow])

# names of quantities that are never negative: durations, rates, sizes, limits, counts
NON_NEGATIVE = re.compile(r"(_s|_hz|_m|_mb|_kb|_ms|_rad|_steps|_samples|_window|_depth|_bytes"
                          r"|_threads|_tokens|_factor|_every|velocity|acceleration|jerk|force"
                          r"|gain|speed)$|(^|[._])max_")
SIGNED = re.compile(r"workspace_(min|max)$|tcp_(xyz|rpy)$|\.home$")


def _tree(key: str, value) -> dict:
    """``a.b.c`` = value as nested mappings (the ``ros__parameters`` layout)."""
    *parents, leaf = key.split(".")
    tree: dict = {leaf: value}
    for part in reversed(parents):
        tree = {part: tree}
    return tree


def _refused(key: str, value, *, names: tuple[str, ...] | None = None) -> str:
    """Build a StackConfig with ``key = value``; assert one clear line naming the key."""
    try:
        cfg = from_mapping(_tree(key, value), "fuzz.yaml")
    except ConfigError as exc:
        msg = str(exc)
    else:
        pytest.fail(f"{key} = {value!r} accepted: {getattr(cfg, key.split('.')[0])}")
    assert "\n" not in msg, msg
    parent, _, leaf = key.rpartition(".")
    # the full dotted key, or (a check of the section itself) the section path and the field
    if names is None and key not in msg:
        names = (f"{parent}:", leaf) if parent else (key,)
    for needle in names or (key,):
        assert needle in msg, f"{key} = {value!r}: {msg!r} does not name {needle!r}"
    return msg


def _numeric(spec: ParamSpec) -> bool:
    return spec.scalar_hint in (int, float)


def _length(spec: ParamSpec) -> int | None:
    """The fixed length of a ``tuple[X, Y, Z]`` parameter (``| None`` allowed), else None."""
    hint = spec.hint
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        hint = next(a for a in typing.get_args(hint) if a is not type(None))
    args = typing.get_args(hint)
    return None if len(args) == 2 and args[1] is Ellipsis else len(args)


def _wrap(spec: ParamSpec, item):
    """A value of ``spec``'s shape holding ``item`` first (a list for tuple parameters, the
    other items from the default)."""
    if not spec.is_list:
        return item
    default = list(spec.default or ())
    size = _length(spec) or max(len(default), 1)
    rest = default[1:size] if len(default) >= size else [item] * (size - 1)
    return [item, *rest]


def _out_of_range(spec: ParamSpec) -> st.SearchStrategy:
    """Scalars (or items) outside ``spec``'s bounds or allowed values."""
    rule, kind = spec.rule, spec.scalar_hint
    options = []
    if rule.one_of is not None:
        options.append(st.text(min_size=1, max_size=8).filter(lambda s: s not in rule.one_of))
    if kind in (int, float) and rule.one_of is None:
        lo, hi = rule.lower, rule.upper
        if kind is int:
            if lo is not None:
                top = int(lo) - (1 if rule.ge is not None else 0)
                options.append(st.integers(max_value=top, min_value=top - 10**6))
            if hi is not None:
                bottom = int(hi) + (1 if rule.le is not None else 0)
                options.append(st.integers(min_value=bottom, max_value=bottom + 10**6))
        else:
            if lo is not None:
                below = st.floats(max_value=lo, exclude_max=rule.ge is not None,
                                  min_value=lo - 1e6, allow_nan=False)
                options.append(below)
            if hi is not None:
                options.append(st.floats(min_value=hi, exclude_min=rule.le is not None,
                                         max_value=hi + 1e6, allow_nan=False))
    return st.one_of(options) if options else st.nothing()


def _has_range(spec: ParamSpec) -> bool:
    r = spec.rule
    return r.one_of is not None or (_numeric(spec) and (r.lower is not None
                                                        or r.upper is not None))


def _wrong_type(spec: ParamSpec) -> st.SearchStrategy:
    kind = spec.scalar_hint
    if kind is bool:
        items = st.sampled_from([0, 1, "yes", 2.5])
    elif kind is int:
        items = st.one_of(st.floats(allow_nan=False).filter(lambda x: x != int(x)
                                                            if math.isfinite(x) else True),
                          st.text(max_size=5), st.booleans())
    elif kind is float:
        items = st.one_of(st.text(max_size=5), st.booleans())
    else:
        items = st.one_of(st.integers(), st.floats(allow_nan=False), st.booleans())
    scalar_value = items.map(lambda v: _wrap(spec, v))
    if spec.is_list:  # a scalar where a list belongs, or a mapping
        return st.one_of(scalar_value, st.just({"a": 1}), st.integers().map(lambda v: v))
    return st.one_of(scalar_value, st.just([1, 2]), st.just({"a": 1}))


RANGED = [s for s in SPECS if _has_range(s)]
FLOATS = [s for s in SPECS if s.scalar_hint is float]
QUANTITIES = [s for s in SPECS if _numeric(s) and NON_NEGATIVE.search(s.name)
              and not SIGNED.search(s.name)]


def test_the_fuzz_sees_every_section_and_the_limits():
    sections = {s.name.split(".")[0] for s in SPECS}
    assert sections == set(StackConfig.__dataclass_fields__)
    names = {s.name for s in QUANTITIES}
    assert {"executor.max_velocity", "executor.max_jerk", "executor.stop_max_acceleration",
            "chunk.rate_hz", "driver.command_timeout_s"} <= names
    assert len(RANGED) > 80 and len(QUANTITIES) > 60


@pytest.mark.parametrize("spec", RANGED, ids=lambda s: s.name)
@BOUNDED
@given(data=st.data())
def test_out_of_range_is_refused_naming_the_key(spec, data):
    item = data.draw(_out_of_range(spec), label="item")
    _refused(spec.name, _wrap(spec, item))


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.name)
@BOUNDED
@given(data=st.data())
def test_wrong_type_is_refused_naming_the_key(spec, data):
    if spec.name == "policy.rtc":  # Any: a bare YAML `off` (false) means "off"
        value = data.draw(st.one_of(st.integers(), st.floats(allow_nan=False), st.just(True)))
    elif spec.scalar_hint is str and not spec.is_list and spec.rule.one_of is None:
        value = data.draw(st.one_of(st.integers(), st.floats(allow_nan=False), st.booleans(),
                                    st.just([1])))
    else:
        value = data.draw(_wrong_type(spec), label="value")
    _refused(spec.name, value)


SIZED = [s for s in SPECS if s.is_list and (s.rule.min_items or s.rule.unique or _length(s))]


@pytest.mark.parametrize("spec", SIZED, ids=lambda s: s.name)
@BOUNDED
@given(data=st.data())
def test_a_list_of_the_wrong_length_or_with_repeats_is_refused(spec, data):
    default = list(spec.default or [])
    n = _length(spec)
    options = []
    if n is not None:
        item = default[0] if default else 0.0
        options.append(st.integers(0, 8).filter(lambda k: k != n).map(lambda k: [item] * k))
    if spec.rule.min_items:
        options.append(st.just([]))
    if spec.rule.unique and default:
        options.append(st.just([default[0], default[0]]))
    _refused(spec.name, data.draw(st.one_of(options)))


@pytest.mark.parametrize("spec", FLOATS, ids=lambda s: s.name)
@BOUNDED
@given(item=st.sampled_from([math.inf, -math.inf, math.nan]))
def test_inf_and_nan_are_refused_naming_the_key(spec, item):
    _refused(spec.name, _wrap(spec, item))


@pytest.mark.parametrize("spec", QUANTITIES, ids=lambda s: s.name)
@BOUNDED
@given(data=st.data())
def test_a_quantity_or_limit_is_never_negative(spec, data):
    """Independent of the stated ranges: durations, rates, sizes and limits refuse < 0."""
    if spec.scalar_hint is int:
        item = data.draw(st.integers(min_value=-10**6, max_value=-1))
    else:
        item = data.draw(st.floats(min_value=-1e6, max_value=-1e-9))
    _refused(spec.name, _wrap(spec, item))


@pytest.mark.parametrize("section", sorted(StackConfig.__dataclass_fields__))
@BOUNDED
@given(leaf=st.from_regex(r"[a-z][a-z_]{0,12}", fullmatch=True), value=st.integers())
def test_an_unknown_key_is_refused_naming_it_and_the_known_ones(section, leaf, value):
    known = {s.name.split(".")[1] for s in SPECS if s.name.startswith(section + ".")}
    if leaf in known:
        return
    msg = _refused(f"{section}.{leaf}", value, names=(section, repr(leaf), "known keys"))
    assert msg.startswith("fuzz.yaml: "), msg


NODE_EXTRAS = [(node.node, s) for node in NODE_SCHEMAS.values() for cls, prefix in node.extras
               for s in schema(cls, prefix)]


def _extra_refused(node: str, key: str, value) -> None:
    try:
        node_schema(node).extra_values({key: value})
    except ValueError as exc:  # ConfigError, TeleopConfigError
        msg = str(exc)
    else:
        pytest.fail(f"{node}: {key} = {value!r} accepted")
    assert "\n" not in msg and key in msg, msg


@pytest.mark.parametrize("node, spec", NODE_EXTRAS, ids=lambda v: getattr(v, "name", v))
@BOUNDED
@given(data=st.data())
def test_a_nodes_own_parameters_refuse_bad_values_naming_the_key(node, spec, data):
    strategies = [_wrong_type(spec) if spec.scalar_hint is not str else
                  st.one_of(st.integers(), st.floats(allow_nan=False), st.booleans())]
    if _has_range(spec):
        strategies.append(_out_of_range(spec))
    if spec.scalar_hint is float:
        strategies.append(st.sampled_from([math.inf, math.nan]))
    _extra_refused(node, spec.name, data.draw(st.one_of(strategies)))


def test_the_nodes_own_parameters_are_fuzzed():
    names = {s.name for _, s in NODE_EXTRAS}
    assert {"foxglove_port", "foxglove_host", "bag_path", "teleop.max_speed_m_s",
            "teleop.deadband", "teleop.buttons"} <= names
