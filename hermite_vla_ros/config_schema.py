"""Build frozen config dataclasses from plain mappings, with errors that name the key.

Type hints drive validation: ``int``, ``float``, ``bool``, ``str``, ``Literal[...]`` (the
allowed values are listed in the error), ``tuple[X, ...]``, fixed ``tuple[X, Y, Z]``,
``dict[str, X]``, ``X | None`` and nested dataclasses. Unknown keys are rejected with the list
of known ones. Ranges come from each field's schema (:mod:`vla_contracts.param_schema`: bounds,
allowed values, length, finite floats) and are checked here under the full dotted key; a
``ValueError`` from a dataclass's ``__post_init__`` (the cross-field checks) is re-raised
naming the section. Pure Python: no rclpy.
"""
from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

from vla_contracts.param_schema import ParamError, check_value, rule_of

C = TypeVar("C")


class ConfigError(ParamError):
    """A configuration key or value is invalid; the message names key, value and what is allowed."""


def error_line(exc: BaseException | str) -> str:
    """An error message on one line (YAML and rcl parser messages span several)."""
    return " ".join(str(exc).split())


def _coerce(value: Any, hint: Any, where: str) -> Any:
    origin = get_origin(hint)
    if origin is Literal:
        allowed = list(get_args(hint))
        if value not in allowed:
            raise ConfigError(f"{where} = {value!r}: must be one of {allowed}")
        return value
    if origin in (typing.Union, types.UnionType):
        args = [a for a in get_args(hint) if a is not type(None)]
        if value is None:
            if type(None) in get_args(hint):
                return None
            raise ConfigError(f"{where} = None: a value is required")
        errors = []
        for arg in args:
            try:
                return _coerce(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{where} = {value!r}: {errors}")
    if dataclasses.is_dataclass(hint):
        return build(hint, value, where)
    if origin is tuple:
        args = get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where} = {value!r}: must be a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where} = {list(value)!r}: must have exactly {len(args)} items")
        return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if origin in (dict, Mapping):
        key_t, val_t = get_args(hint) or (str, Any)
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where} = {value!r}: must be a mapping")
        return {str(k): _coerce(v, val_t, f"{where}.{k}") for k, v in value.items()}
    if hint is Any:
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: must be true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: must be an integer")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} = {value!r}: must be a number")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} = {value!r}: must be a string")
        return value
    raise ConfigError(f"{where}: unsupported config type {hint!r}")


def build(cls: type[C], data: Mapping[str, Any] | None, where: str) -> C:
    """Instantiate dataclass ``cls`` from ``data``; missing keys take the field defaults.

    Raises:
        ConfigError: unknown key, wrong type, a value outside the field's schema range, or a
            failed ``__post_init__`` check; the message starts with the dotted key ``where``.
    """
    if data is None:
        data = {}
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where} = {data!r}: must be a mapping of {cls.__name__} keys")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys: {sorted(fields)}")
    kwargs = {k: _coerce(v, hints[k], f"{where}.{k}") for k, v in data.items()}
    for k, v in kwargs.items():
        try:
            check_value(f"{where}.{k}", v, rule_of(fields[k], hints[k]), hints[k])
        except ParamError as exc:
            raise ConfigError(str(exc)) from None
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def to_mapping(obj: Any) -> Any:
    """Dataclass tree -> plain dicts/lists (inverse of :func:`build`)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_mapping(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_mapping(v) for v in obj]
    if isinstance(obj, Mapping):
        return {k: to_mapping(v) for k, v in obj.items()}
    return obj
