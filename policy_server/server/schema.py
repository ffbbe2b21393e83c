"""Check observations against a policy's ``observation_spec`` and build observations from it.

An ``observation_spec`` is nested like the observation; each leaf is
``{"shape": [...], "dtype": "<numpy dtype name> | str"}``::

    {"images": {"scene": {"shape": [224, 224, 3], "dtype": "uint8"}},
     "state": {"shape": [8], "dtype": "float32"},
     "prompt": {"shape": [], "dtype": "str"}}

A dimension of ``None`` or ``-1`` matches any size. Keys are reported as slash paths
(``images/scene``), the same paths the client's key map uses.

A ``"str"`` leaf (the prompt) accepts every form openpi's own packer produces
(:data:`TEXT_FORMS`: ``str``, UTF-8 ``bytes``, a 0-d or 1-element numpy unicode / bytes array,
whose ``.item()`` openpi's transforms call); :func:`check_observation` returns the
observation with each such value as a plain ``str``. :func:`with_text_forms` writes the
accepted forms into a spec's text leaves (``"accepts"``) for the handshake metadata.

The optional top-level key ``action_prefix`` (real-time chunking,
:mod:`vla_contracts.action_prefix`) is accepted beside the spec's keys and parsed into an
``ActionPrefix`` (a malformed one is a SchemaError).

Numeric values are bounded: a finite value with ``|x| > MAX_ABS_VALUE`` (1e6) is refused, so
a wild state (a 1e30 from a broken sensor or a units bug) gets a clear error instead of an
overflowing network's NaN chunk. Poses (m), quaternions, gripper openings and pixels are all
far inside it.
"""
from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import numpy as np

from policy_server.server.errors import SchemaError
from vla_contracts.action_prefix import PREFIX_KEY, ActionPrefix, PrefixError

__all__ = ["check_observation", "validate_spec", "example_observation", "leaf_paths",
           "with_text_forms", "SchemaError", "MAX_ABS_VALUE", "TEXT_FORMS"]

TEXT_FORMS = ("str", "bytes (UTF-8)", "numpy unicode array '<U', 0-d or 1 element",
              "numpy bytes array '|S' (UTF-8), 0-d or 1 element")
"""What a ``"str"`` leaf accepts (listed in the metadata's ``observation_spec``)."""

MAX_ABS_VALUE = 1e6
"""Largest magnitude a finite numeric observation value may have (inclusive)."""


def _is_leaf(node: Any) -> bool:
    return isinstance(node, Mapping) and "shape" in node and "dtype" in node


def leaf_paths(spec: Mapping[str, Any], prefix: str = "") -> dict[str, Mapping[str, Any]]:
    """Flatten a spec into ``{"images/scene": {"shape": ..., "dtype": ...}, ...}``."""
    out: dict[str, Mapping[str, Any]] = {}
    for key, node in spec.items():
        path = f"{prefix}{key}"
        if _is_leaf(node):
            out[path] = node
        elif isinstance(node, Mapping):
            out.update(leaf_paths(node, f"{path}/"))
        else:
            raise SchemaError(f"observation_spec key {path!r}: expected a mapping with 'shape' "
                              f"and 'dtype' or a nested mapping, got {node!r}")
    return out


def validate_spec(spec: Any) -> dict[str, Mapping[str, Any]]:
    """Check that a spec is well formed; return its flattened leaves.

    Raises:
        SchemaError: naming the malformed key.
    """
    if not isinstance(spec, Mapping) or not spec:
        raise SchemaError(f"observation_spec must be a non-empty mapping, got {spec!r}")
    leaves = leaf_paths(spec)
    for path, leaf in leaves.items():
        shape, dtype = leaf["shape"], leaf["dtype"]
        if not isinstance(shape, (list, tuple)) or not all(
                d is None or (isinstance(d, int) and d >= -1) for d in shape):
            raise SchemaError(f"observation_spec key {path!r}: shape must be a list of sizes "
                              f"(None or -1 for any), got {shape!r}")
        if dtype != "str":
            try:
                np.dtype(dtype)
            except TypeError:
                raise SchemaError(f"observation_spec key {path!r}: dtype {dtype!r} is not a "
                                  f"numpy dtype name or 'str'") from None
    return leaves


def with_text_forms(spec: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``spec`` whose ``"str"`` leaves also carry ``"accepts": list(TEXT_FORMS)``."""
    out: dict[str, Any] = {}
    for key, node in spec.items():
        if _is_leaf(node):
            out[key] = dict(node, accepts=list(TEXT_FORMS)) if node["dtype"] == "str" else node
        else:
            out[key] = with_text_forms(node)
    return out


def text_value(path: str, value: Any) -> str:
    """One of :data:`TEXT_FORMS` -> ``str``; anything else is a SchemaError naming the forms."""
    if isinstance(value, np.ndarray) and value.dtype.kind in "US" and value.size == 1:
        value = value.reshape(()).item()
    if isinstance(value, bytes):
        try:
            value = value.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise SchemaError(f"observation key {path!r}: bytes are not UTF-8 text "
                              f"({exc.reason} at byte {exc.start})") from None
    if isinstance(value, str):
        return str(value)  # np.str_ -> str
    got = (f"a {value.dtype.str!r} array of shape {list(value.shape)}"
           if isinstance(value, np.ndarray) else type(value).__name__)
    raise SchemaError(f"observation key {path!r}: expected text, got {got}; accepted: "
                      f"{', '.join(TEXT_FORMS)}")


def _fmt_shape(shape: Any) -> str:
    return "[" + ", ".join("any" if d is None or d == -1 else str(d) for d in shape) + "]"


@functools.lru_cache(maxsize=64)
def _dtype(name: str) -> np.dtype:
    """``np.dtype(name)`` of a spec leaf, resolved once (specs are fixed per policy)."""
    return np.dtype(name)


@functools.lru_cache(maxsize=64)
def _int_within(dtype: np.dtype, max_abs: float) -> bool:
    """An integer dtype whose whole range lies within ``max_abs`` (no value can exceed it)."""
    return bool(np.iinfo(dtype).max <= max_abs and np.iinfo(dtype).min >= -max_abs)


def _check_magnitude(path: str, value: np.ndarray, max_abs: float) -> None:
    """Refuse finite values beyond ``max_abs`` (integer dtypes that cannot exceed it skip)."""
    kind = value.dtype.kind
    if kind not in "fiu" or (kind in "iu" and _int_within(value.dtype, max_abs)):
        return
    mag = np.abs(value.astype(np.float64)) if kind in "iu" else np.abs(value)
    big = np.isfinite(mag) & (mag > max_abs)
    if big.any():
        first = tuple(int(i) for i in np.argwhere(big)[0])
        where = path.rsplit("/", 1)[-1] + "".join(f"[{i}]" for i in first)
        raise SchemaError(f"observation key {path!r}: {where} = {value[first]:.4g} is out of "
                          f"range; allowed |value| <= {max_abs:g} ({int(big.sum())} values "
                          f"beyond it)")


def _check_leaf(path: str, value: Any, leaf: Mapping[str, Any], reject_nonfinite: bool,
                max_abs: float) -> Any:
    """Check one leaf; returns the value (text leaves as ``str``)."""
    want_dtype, want_shape = leaf["dtype"], list(leaf["shape"])
    if want_dtype == "str":
        return text_value(path, value)
    if not isinstance(value, np.ndarray):
        raise SchemaError(f"observation key {path!r}: expected a {want_dtype} array of shape "
                          f"{_fmt_shape(want_shape)}, got {type(value).__name__}")
    if value.dtype != _dtype(want_dtype):
        want = _dtype(want_dtype)
        got = value.dtype.name
        if value.dtype.newbyteorder("=") == want:  # same type, other byte order
            got = (f"{value.dtype.str!r} ({got}, "
                   f"{'big' if value.dtype.byteorder == '>' else 'little'}-endian)")
            want_text = f"{want.name} in native byte order ({want.str!r})"
        else:
            want_text = want.name
        raise SchemaError(f"observation key {path!r}: dtype {got}, expected {want_text}")
    ok = len(value.shape) == len(want_shape) and all(
        w is None or w == -1 or w == g for w, g in zip(want_shape, value.shape))
    if not ok:
        raise SchemaError(f"observation key {path!r}: shape {list(value.shape)}, expected "
                          f"{_fmt_shape(want_shape)}")
    if reject_nonfinite and value.dtype.kind == "f" and not np.isfinite(value).all():
        raise SchemaError(f"observation key {path!r}: contains NaN or infinite values")
    _check_magnitude(path, value, max_abs)
    return value


def check_observation(obs: Any, spec: Mapping[str, Any], *, allow_extra: bool = False,
                      reject_nonfinite: bool = True, max_abs: float = MAX_ABS_VALUE,
                      _prefix: str = "") -> dict[str, Any]:
    """Check one decoded observation against ``spec``; returns it with every ``"str"``
    leaf as a plain ``str`` (a shallow copy per level; arrays are not copied).

    Args:
        obs: the decoded observation (nested dicts of arrays and strings).
        spec: the policy's ``observation_spec``.
        allow_extra: accept keys the spec does not list (they are passed to the policy).
        reject_nonfinite: refuse float arrays holding NaN/inf.
        max_abs: largest allowed magnitude of a finite numeric value (inclusive).

    Raises:
        SchemaError: the first offending key: missing, unexpected, wrong type, dtype, shape,
            non-finite or out-of-range value, text in none of :data:`TEXT_FORMS`.
    """
    if not isinstance(obs, Mapping):
        where = f"observation key {_prefix.rstrip('/')!r}" if _prefix else "observation"
        raise SchemaError(f"{where}: expected a map of keys {sorted(spec)}, got "
                          f"{type(obs).__name__}")
    out = dict(obs)
    for key, node in spec.items():
        path = f"{_prefix}{key}"
        if key not in obs:
            raise SchemaError(f"observation key {path!r} is missing; expected keys at this "
                              f"level: {sorted(spec)}")
        if _is_leaf(node):
            out[key] = _check_leaf(path, obs[key], node, reject_nonfinite, max_abs)
        else:
            out[key] = check_observation(obs[key], node, allow_extra=allow_extra,
                                         reject_nonfinite=reject_nonfinite, max_abs=max_abs,
                                         _prefix=f"{path}/")
    if not _prefix and PREFIX_KEY in obs and PREFIX_KEY not in spec:
        try:  # the optional real-time-chunking prefix (vla_contracts/action_prefix.py)
            out[PREFIX_KEY] = ActionPrefix.from_wire(obs[PREFIX_KEY])
        except PrefixError as exc:
            raise SchemaError(f"observation key {PREFIX_KEY!r}: {exc}") from None
    if not allow_extra:
        extra = sorted(str(k) for k in obs if k not in spec and (_prefix or k != PREFIX_KEY))
        if extra:
            raise SchemaError(f"observation key {_prefix + extra[0]!r} is not expected; "
                              f"expected keys at this level: {sorted(spec)}")
    return out


def example_observation(spec: Mapping[str, Any], seed: int = 0,
                        prompt: str = "pick up the cube") -> dict[str, Any]:
    """Build a valid observation from a spec alone (random pixels, a unit-quaternion-ish state).

    Wildcard dimensions become 1. Used by benchmarks and by clients that only have the
    handshake metadata.
    """
    rng = np.random.default_rng(seed)
    out: dict[str, Any] = {}
    for key, node in spec.items():
        if not _is_leaf(node):
            out[key] = example_observation(node, seed + 1 + len(out), prompt)
            continue
        if node["dtype"] == "str":
            out[key] = prompt
            continue
        dtype = np.dtype(node["dtype"])
        shape = [1 if d is None or d == -1 else int(d) for d in node["shape"]]
        if dtype.kind == "u":
            out[key] = rng.integers(0, 256, size=shape, dtype=dtype)
        elif dtype.kind in "iu":
            out[key] = rng.integers(-8, 8, size=shape).astype(dtype)
        elif dtype.kind == "b":
            out[key] = rng.random(shape) > 0.5
        else:
            out[key] = rng.uniform(-1.0, 1.0, size=shape).astype(dtype)
    return out
