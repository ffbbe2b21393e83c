"""Check observations against a policy's ``observation_spec`` and build observations from it.

An ``observation_spec`` is nested like the observation; each leaf is
``{"shape": [...], "dtype": "<numpy dtype name> | str"}``::

    {"images": {"scene": {"shape": [224, 224, 3], "dtype": "uint8"}},
     "state": {"shape": [8], "dtype": "float32"},
     "prompt": {"shape": [], "dtype": "str"}}

A dimension of ``None`` or ``-1`` matches any size. Keys are reported as slash paths
(``images/scene``), the same paths the client's key map uses.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from policy_server.server.errors import SchemaError

__all__ = ["check_observation", "validate_spec", "example_observation", "leaf_paths",
           "SchemaError"]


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


def _fmt_shape(shape: Any) -> str:
    return "[" + ", ".join("any" if d is None or d == -1 else str(d) for d in shape) + "]"


def _check_leaf(path: str, value: Any, leaf: Mapping[str, Any], reject_nonfinite: bool) -> None:
    want_dtype, want_shape = leaf["dtype"], list(leaf["shape"])
    if want_dtype == "str":
        if not isinstance(value, str):
            raise SchemaError(f"observation key {path!r}: expected a string, got "
                              f"{type(value).__name__}")
        return
    if not isinstance(value, np.ndarray):
        raise SchemaError(f"observation key {path!r}: expected a {want_dtype} array of shape "
                          f"{_fmt_shape(want_shape)}, got {type(value).__name__}")
    if value.dtype != np.dtype(want_dtype):
        raise SchemaError(f"observation key {path!r}: dtype {value.dtype.name}, expected "
                          f"{np.dtype(want_dtype).name}")
    ok = len(value.shape) == len(want_shape) and all(
        w is None or w == -1 or w == g for w, g in zip(want_shape, value.shape))
    if not ok:
        raise SchemaError(f"observation key {path!r}: shape {list(value.shape)}, expected "
                          f"{_fmt_shape(want_shape)}")
    if reject_nonfinite and value.dtype.kind == "f" and not np.isfinite(value).all():
        raise SchemaError(f"observation key {path!r}: contains NaN or infinite values")


def check_observation(obs: Any, spec: Mapping[str, Any], *, allow_extra: bool = False,
                      reject_nonfinite: bool = True, _prefix: str = "") -> None:
    """Check one decoded observation against ``spec``.

    Args:
        obs: the decoded observation (nested dicts of arrays and strings).
        spec: the policy's ``observation_spec``.
        allow_extra: accept keys the spec does not list (they are passed to the policy).
        reject_nonfinite: refuse float arrays holding NaN/inf.

    Raises:
        SchemaError: the first offending key: missing, unexpected, wrong type, dtype or shape.
    """
    if not isinstance(obs, Mapping):
        where = f"observation key {_prefix.rstrip('/')!r}" if _prefix else "observation"
        raise SchemaError(f"{where}: expected a map of keys {sorted(spec)}, got "
                          f"{type(obs).__name__}")
    for key, node in spec.items():
        path = f"{_prefix}{key}"
        if key not in obs:
            raise SchemaError(f"observation key {path!r} is missing; expected keys at this "
                              f"level: {sorted(spec)}")
        if _is_leaf(node):
            _check_leaf(path, obs[key], node, reject_nonfinite)
        else:
            check_observation(obs[key], node, allow_extra=allow_extra,
                              reject_nonfinite=reject_nonfinite, _prefix=f"{path}/")
    if not allow_extra:
        extra = sorted(str(k) for k in obs if k not in spec)
        if extra:
            raise SchemaError(f"observation key {_prefix + extra[0]!r} is not expected; "
                              f"expected keys at this level: {sorted(spec)}")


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
