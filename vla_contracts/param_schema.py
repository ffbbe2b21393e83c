"""Parameter schema of the config dataclasses: type, default, description, range, run-time.

In the manner of ros2_controllers' ``generate_parameter_library``: each config field is one
parameter, and everything a user or a tool needs to know about it is derived from one place:

- **type and default**: the dataclass field (``float``, ``int``, ``bool``, ``str``,
  ``Literal[...]``, ``tuple[X, ...]``, fixed ``tuple[X, Y, Z]``, ``X | None``);
- **description**: the field's entry in the class docstring's ``Attributes:`` section;
- **range**: the field's :func:`param` metadata (bounds, allowed values, length, unique
  items); a ``float`` (or each float of a tuple) must also be finite unless ``finite=False``;
- **run time**: ``runtime=True`` marks a parameter that may change while its node runs
  (``ros2 param set``); every other one is read-only.

:func:`check_params` is what a config dataclass's ``__post_init__`` calls to apply the
ranges; :func:`check_value` checks one value; :func:`schema` lists the :class:`ParamSpec` of
every parameter of a dataclass tree, from which the nodes build their rclpy
``ParameterDescriptor``\\ s (``hermite_vla_ros/nodes/param_descriptors.py``). A value out of
range raises :class:`ParamError` on one line: ``<key> must be <what is allowed>, got
<value>``. Pure Python: no rclpy (``robot_drivers`` and ``policy_server`` import it).
"""
from __future__ import annotations

import dataclasses
import inspect
import math
import re
import types
import typing
from dataclasses import dataclass
from typing import Any, Literal, get_args, get_origin, get_type_hints

__all__ = ["ParamError", "ParamRule", "ParamSpec", "param", "rule_of", "check_value",
           "check_params", "schema", "runtime_keys", "describe_fields"]

METADATA_KEY = "param"


class ParamError(ValueError):
    """A parameter value out of its schema range; the message names key, value and range."""


@dataclass(frozen=True)
class ParamRule:
    """The range of one parameter (every bound optional; for a tuple, per item).

    Attributes:
        ge: smallest allowed value (inclusive).
        gt: values must exceed this (exclusive lower bound).
        le: largest allowed value (inclusive).
        lt: values must stay below this (exclusive upper bound).
        one_of: the allowed values (strings or numbers).
        min_items: a tuple holds at least this many items.
        max_items: a tuple holds at most this many items.
        unique: a tuple's items are all different.
        finite: floats must be finite (no inf); nan is never accepted.
        runtime: the parameter may change while the node runs (else it is read-only).
        allowed: wording of the range for messages and descriptors, when the plain bounds do
            not say what the values mean (e.g. ``0 (= chunk rate) or (0, 1000] Hz``); the
            bounds are still what is checked.
    """

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    one_of: tuple[Any, ...] | None = None
    min_items: int | None = None
    max_items: int | None = None
    unique: bool = False
    finite: bool = True
    runtime: bool = False
    allowed: str | None = None

    @property
    def lower(self) -> float | None:
        """The lower bound (inclusive or not), or None."""
        return self.ge if self.ge is not None else self.gt

    @property
    def upper(self) -> float | None:
        """The upper bound (inclusive or not), or None."""
        return self.le if self.le is not None else self.lt

    def bounds_text(self) -> str:
        """``> 0``, ``>= 1``, ``in (0, 1000]`` or "" without bounds."""
        lo, hi = self.lower, self.upper
        if lo is not None and hi is not None:
            return (f"in {'[' if self.ge is not None else '('}{lo:g}, "
                    f"{hi:g}{']' if self.le is not None else ')'}")
        if lo is not None:
            return f"{'>=' if self.ge is not None else '>'} {lo:g}"
        if hi is not None:
            return f"{'<=' if self.le is not None else '<'} {hi:g}"
        return ""

    def number_ok(self, v: float) -> bool:
        """True when the number ``v`` lies inside the bounds (and is finite when required)."""
        if isinstance(v, float) and self.finite and not math.isfinite(v):
            return False
        if isinstance(v, float) and math.isnan(v):
            return False
        return not ((self.ge is not None and not v >= self.ge)
                    or (self.gt is not None and not v > self.gt)
                    or (self.le is not None and not v <= self.le)
                    or (self.lt is not None and not v < self.lt))


def param(default: Any = dataclasses.MISSING, *, default_factory: Any = dataclasses.MISSING,
          ge: float | None = None, gt: float | None = None, le: float | None = None,
          lt: float | None = None, one_of: tuple[Any, ...] | None = None,
          min_items: int | None = None, max_items: int | None = None, unique: bool = False,
          finite: bool = True, runtime: bool = False, allowed: str | None = None) -> Any:
    """A dataclass field with its parameter range (see :class:`ParamRule` for the arguments).

    Example: ``blend_steps: int = param(6, ge=1, runtime=True)``.
    """
    rule = ParamRule(ge=ge, gt=gt, le=le, lt=lt, one_of=None if one_of is None else tuple(one_of),
                     min_items=min_items, max_items=max_items, unique=unique, finite=finite,
                     runtime=runtime, allowed=allowed)
    return dataclasses.field(default=default, default_factory=default_factory,
                             metadata={METADATA_KEY: rule})


DEFAULT_RULE = ParamRule()


def rule_of(f: dataclasses.Field, hint: Any = None) -> ParamRule:
    """The :class:`ParamRule` of a dataclass field (no bounds when it has none); a
    ``Literal[...]`` type ``hint`` (or a tuple of them) gives the allowed values."""
    rule = f.metadata.get(METADATA_KEY, DEFAULT_RULE)
    if rule.one_of is None and hint is not None:
        hint, _ = _strip_optional(hint)
        items = _item_hints(hint)
        scalar = hint if items is None else items[0]
        if get_origin(scalar) is Literal:
            rule = dataclasses.replace(rule, one_of=get_args(scalar))
    return rule


def _strip_optional(hint: Any) -> tuple[Any, bool]:
    if get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return args[0], type(None) in get_args(hint)
    return hint, False


def _item_hints(hint: Any) -> list[Any] | None:
    """Item types of a tuple hint (one entry for ``tuple[X, ...]``), None for a scalar."""
    if get_origin(hint) is not tuple:
        return None
    args = get_args(hint)
    return [args[0]] if len(args) == 2 and args[1] is Ellipsis else list(args)


def _fixed_length(hint: Any) -> int | None:
    args = get_args(hint)
    if get_origin(hint) is tuple and not (len(args) == 2 and args[1] is Ellipsis):
        return len(args)
    return None


def _kind(hint: Any) -> str:
    """``number``, ``integer``, ``bool``, ``str`` or ``other`` for a scalar hint."""
    if hint is bool:
        return "bool"
    if hint is int:
        return "integer"
    if hint is float:
        return "number"
    if hint is str or get_origin(hint) is Literal:
        return "str"
    return "other"


def allowed_text(rule: ParamRule, hint: Any) -> str:
    """What a value of type ``hint`` under ``rule`` may be, as words (for messages)."""
    hint, _ = _strip_optional(hint)
    items = _item_hints(hint)
    scalar = items[0] if items and len(set(items)) == 1 else (hint if items is None else None)
    kind = _kind(scalar) if scalar is not None else "other"
    if rule.allowed:
        core = rule.allowed
    elif rule.one_of is not None:
        core = f"one of {list(rule.one_of)}"
    else:
        bounds = rule.bounds_text()
        if kind == "number" and rule.finite:
            core = f"a finite number {bounds}".rstrip()
        else:
            core = bounds
    if items is None:
        return core
    n = _fixed_length(hint)
    if n is not None:
        head = f"{n} items"
    elif rule.min_items is not None and rule.max_items is not None:
        head = f"a list of {rule.min_items}..{rule.max_items} items"
    elif rule.min_items is not None:
        head = f"a list of at least {rule.min_items} item{'s' if rule.min_items != 1 else ''}"
    elif rule.max_items is not None:
        head = f"a list of at most {rule.max_items} items"
    else:
        head = "a list"
    parts = [head]
    if rule.unique:
        parts.append("without repeats")
    if core:
        parts.append(f"each {core}")
    return ", ".join(parts)


def _fmt(value: Any) -> str:
    return repr(list(value)) if isinstance(value, tuple) else repr(value)


def check_value(key: str, value: Any, rule: ParamRule, hint: Any = None) -> None:
    """Raise :class:`ParamError` when ``value`` breaks ``rule`` (type ``hint`` is assumed).

    The message is one line: ``<key> must be <allowed>, got <value>``.
    """
    def refuse() -> None:
        allowed = allowed_text(rule, hint if hint is not None else type(value))
        if rule.one_of is not None and not isinstance(value, (tuple, list)):
            raise ParamError(f"{key} = {value!r}: must be {allowed}")
        raise ParamError(f"{key} must be {allowed}, got {_fmt(value)}")

    if value is None:
        return
    if isinstance(value, (tuple, list)):
        if rule.min_items is not None and len(value) < rule.min_items:
            refuse()
        if rule.max_items is not None and len(value) > rule.max_items:
            refuse()
        if rule.unique and len(set(value)) != len(value):
            refuse()
        for v in value:
            if not _scalar_ok(v, rule):
                refuse()
        return
    if not _scalar_ok(value, rule):
        refuse()


def _scalar_ok(v: Any, rule: ParamRule) -> bool:
    if rule.one_of is not None and v not in rule.one_of:
        return False
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return True
    return rule.number_ok(v)


def check_params(obj: Any, section: str, *, skip: tuple[str, ...] = ()) -> None:
    """Check every field of the config dataclass ``obj`` against its schema range (called by
    its ``__post_init__``; ``section`` prefixes the keys in messages, e.g. ``executor``).
    Fields named in ``skip`` are left to a later check (a name looked up in a registry).

    Raises:
        ParamError: the first field out of range, naming ``<section>.<field>``.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        if f.init and f.name not in skip:
            check_value(f"{section}.{f.name}" if section else f.name, getattr(obj, f.name),
                        rule_of(f, hints[f.name]), hints[f.name])


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = get_type_hints(cls)
    return _HINTS[cls]


_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")


def _plain(text: str) -> str:
    """Docstring markup to plain text (``ros2 param describe`` shows it as is)."""
    return _ROLE.sub(r"\1", text).replace("``", "")


def describe_fields(cls: type) -> dict[str, str]:
    """Field name -> its description from the ``Attributes:`` section of ``cls``'s docstring,
    on one line, without reST markup."""
    doc = inspect.getdoc(cls) or ""
    out: dict[str, str] = {}
    lines = doc.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.strip() == "Attributes:")
    except StopIteration:
        return out
    indent: int | None = None
    name = None
    for line in lines[start + 1:]:
        if not line.strip():
            continue
        depth = len(line) - len(line.lstrip())
        if indent is None:
            indent = depth
        if depth < indent:
            break
        text = line.strip()
        if depth == indent and ":" in text:
            name, _, rest = text.partition(":")
            name = name.strip()
            out[name] = rest.strip()
        elif name is not None:
            out[name] = f"{out[name]} {text}".strip()
    return {k: _plain(v) for k, v in out.items()}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a config tree, as a node declares it.

    Attributes:
        name: dotted key (``executor.max_velocity``).
        hint: the field's type hint (``X | None`` kept).
        default: the field's default (a tuple for list parameters).
        description: from the class docstring.
        rule: bounds, allowed values, length, run-time flag.
    """

    name: str
    hint: Any
    default: Any
    description: str
    rule: ParamRule

    @property
    def read_only(self) -> bool:
        """Read-only unless the schema marks the parameter as changeable at run time."""
        return not self.rule.runtime

    @property
    def allowed(self) -> str:
        """What the values may be, in words (also for ``additional_constraints``)."""
        return allowed_text(self.rule, self.hint)

    @property
    def scalar_hint(self) -> Any:
        """The type of the value, or of each item of a tuple (``X | None`` stripped)."""
        hint, _ = _strip_optional(self.hint)
        items = _item_hints(hint)
        return hint if items is None else items[0]

    @property
    def is_list(self) -> bool:
        """True for a tuple-typed parameter (an array ROS parameter)."""
        return _item_hints(_strip_optional(self.hint)[0]) is not None


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def schema(cls: type, prefix: str = "") -> list[ParamSpec]:
    """The :class:`ParamSpec` of every leaf field of the dataclass tree ``cls`` (nested
    dataclasses become dotted sections), in field order."""
    out: list[ParamSpec] = []
    hints = _hints(cls)
    descriptions = describe_fields(cls)
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        name = f"{prefix}.{f.name}" if prefix else f.name
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint):
            out.extend(schema(hint, name))
            continue
        out.append(ParamSpec(name, hint, _default(f), descriptions.get(f.name, ""),
                             rule_of(f, hint)))
    return out


def runtime_keys(cls: type) -> tuple[str, ...]:
    """Fields of ``cls`` marked ``runtime=True`` (changeable while the node runs)."""
    return tuple(f.name for f in dataclasses.fields(cls) if rule_of(f).runtime)
