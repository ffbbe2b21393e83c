"""msgpack + numpy wire codec, byte-compatible with openpi's ``openpi_client.msgpack_numpy``.

An ``np.ndarray`` travels as the map ``{b"__ndarray__": True, b"data": <raw bytes, C order>,
b"dtype": dtype.str (e.g. "<f4", "|u1"), b"shape": [d0, d1, ...]}`` and a numpy scalar as
``{b"__npgeneric__": True, b"data": <python value>, b"dtype": dtype.str}``. Everything else
is plain msgpack (``str`` as str, ``bytes`` as bin, maps with string keys).

Decoding is strict, because frames come from the network:
- only boolean, integer and floating dtypes are accepted (object, void/structured, complex,
  datetime dtypes are refused: object arrays cannot be rebuilt from bytes safely and none of
  the others is part of the protocol), plus text the way openpi's packer sends a prompt: a
  0-d or 1-element unicode (``<U``) or bytes (``|S``) array, or such a numpy scalar
  (``np.str_``); fixed-width text is rebuilt from its bytes, never unpickled. Longer text
  arrays are refused. :mod:`policy_server.server.schema` turns the text into ``str``;
- the byte count must equal ``prod(shape) * itemsize``;
- msgpack extension types are refused; nothing is ever unpickled.

Decoded arrays are writable copies in native byte order, so a policy may work on them in
place: an array sent big-endian (``'>f4'``, e.g. packed on a big-endian host or taken from
network-order sensor bytes) holds well-defined values, and it is converted losslessly rather
than refused (byte order is a wire detail; the observation spec names only the type).
"""
from __future__ import annotations

import functools
import math
from typing import Any

import msgpack
import numpy as np

from policy_server.server.errors import CodecError

__all__ = ["packb", "unpackb", "ALLOWED_DTYPE_KINDS", "CodecError"]

ALLOWED_DTYPE_KINDS = "biuf"  # bool, signed int, unsigned int, float
TEXT_DTYPE_KINDS = "US"  # unicode, bytes: decoded only as one text value (openpi's prompt)
_KIND_NAMES = {"b": "bool", "i": "int", "u": "uint", "f": "float", "c": "complex",
               "O": "object", "V": "void/structured", "S": "bytes", "U": "unicode",
               "M": "datetime", "m": "timedelta"}
_MAX_DIMS = 32
_ND_KEYS = {"__ndarray__", "data", "dtype", "shape"}
_NPG_KEYS = {"__npgeneric__", "data", "dtype"}


def _allowed_text() -> str:
    return "bool, int8..int64, uint8..uint64, float16/32/64"


def _check_dtype(dtype: np.dtype, where: str, text: bool = False) -> None:
    """Refuse dtypes outside :data:`ALLOWED_DTYPE_KINDS` (and :data:`TEXT_DTYPE_KINDS` when
    ``text``: decoding, where a one-element text array is a prompt)."""
    kinds = ALLOWED_DTYPE_KINDS + (TEXT_DTYPE_KINDS if text else "")
    if (dtype.kind not in kinds or dtype.fields is not None
            or dtype.subdtype is not None or dtype.hasobject):
        kind = _KIND_NAMES.get(dtype.kind, dtype.kind)
        extra = "; text: a 0-d or 1-element unicode/bytes array ('<U', '|S')" if text else ""
        raise CodecError(f"{where}: dtype {dtype.str!r} ({kind}) is refused; allowed: "
                         f"{_allowed_text()}{extra}")
    if text and dtype.kind in TEXT_DTYPE_KINDS and dtype.itemsize == 0:
        raise CodecError(f"{where}: text dtype {dtype.str!r} has no width; send e.g. '<U1'")


def _encode_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        _check_dtype(obj.dtype, "array")
        # the array's own buffer (no copy; msgpack copies it once, into the frame)
        data = memoryview(np.ascontiguousarray(obj).reshape(-1).view(np.uint8))
        return {b"__ndarray__": True, b"data": data,
                b"dtype": obj.dtype.str, b"shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        _check_dtype(obj.dtype, "numpy scalar")
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise CodecError(f"cannot encode a {type(obj).__name__}; allowed: dict, list, str, bytes, "
                     f"int, float, bool, None, numpy arrays/scalars ({_allowed_text()})")


def packb(obj: Any) -> bytes:
    """Encode ``obj`` (nested dicts/lists of numpy arrays and plain values) to one frame.

    Raises:
        CodecError: an unsupported type or a refused dtype (the message names it).
    """
    try:
        return msgpack.packb(obj, default=_encode_default, use_bin_type=True)
    except CodecError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:
        raise CodecError(f"cannot encode message: {exc}") from None


def _text(value: Any) -> Any:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else value


def _parse_dtype(raw: Any) -> np.dtype:
    raw = _text(raw)
    if not isinstance(raw, str) or len(raw) > 16:
        raise CodecError(f"array dtype must be a short dtype string such as '<f4', got {raw!r}")
    return _dtype_of(raw)


@functools.lru_cache(maxsize=256)
def _dtype_of(raw: str) -> np.dtype:
    """``np.dtype(raw)`` checked against the allowed kinds, once per distinct string (a
    refusal raises, and so is not cached)."""
    try:
        dtype = np.dtype(raw)
    except (TypeError, ValueError):
        raise CodecError(f"array dtype {raw!r} is not a numpy dtype; allowed: "
                         f"{_allowed_text()}") from None
    _check_dtype(dtype, "array", text=True)
    return dtype


def _fields(obj: dict, expected: set[str], what: str) -> dict:
    """The map's entries by text key, refusing any key set other than ``expected``."""
    get = {_text(k): v for k, v in obj.items()}
    if set(get) != expected:
        raise CodecError(f"{what} map must have exactly the keys {sorted(expected)}, got "
                         f"{sorted(map(str, get))}")
    return get


def _decode_ndarray(obj: dict) -> np.ndarray:
    get = _fields(obj, _ND_KEYS, "array")
    dtype = _parse_dtype(get["dtype"])
    shape = get["shape"]
    if (not isinstance(shape, (list, tuple)) or len(shape) > _MAX_DIMS
            or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0
                       for d in shape)):
        raise CodecError(f"array shape must be a list of at most {_MAX_DIMS} non-negative "
                         f"integers, got {shape!r}")
    data = get["data"]
    if not isinstance(data, (bytes, bytearray)):
        raise CodecError(f"array data must be bytes, got {type(data).__name__}")
    if dtype.kind in TEXT_DTYPE_KINDS and math.prod(shape) > 1:
        raise CodecError(f"text array of shape {list(shape)} is refused; text is accepted as "
                         f"a 0-d or 1-element unicode/bytes array (a prompt)")
    expected = math.prod(shape) * dtype.itemsize
    if len(data) != expected:
        raise CodecError(f"array of shape {list(shape)} and dtype {dtype.str!r} needs "
                         f"{expected} bytes, got {len(data)}")
    arr = np.frombuffer(data, dtype=dtype).reshape(shape)
    if not dtype.isnative:
        return arr.astype(dtype.newbyteorder("="))  # a native copy with the same values
    return arr.copy()


def _decode_npgeneric(obj: dict) -> np.generic:
    get = _fields(obj, _NPG_KEYS, "numpy scalar")
    dtype = _parse_dtype(get["dtype"])
    value = get["data"]
    if dtype.kind in TEXT_DTYPE_KINDS:  # np.str_ / np.bytes_: data is the str / bytes itself
        want = str if dtype.kind == "U" else bytes
        if not isinstance(value, want):
            raise CodecError(f"numpy text scalar of dtype {dtype.str!r} needs "
                             f"{want.__name__} data, got {type(value).__name__}")
        return dtype.type(value)
    if isinstance(value, (dict, list, tuple, bytes, str)) or value is None:
        raise CodecError(f"numpy scalar data must be a number or bool, got {type(value).__name__}")
    try:
        return dtype.type(value)
    except (TypeError, ValueError, OverflowError):
        raise CodecError(f"numpy scalar {value!r} does not fit dtype {dtype.str!r}") from None


def _object_hook(obj: dict) -> Any:
    if b"__ndarray__" in obj or "__ndarray__" in obj:
        return _decode_ndarray(obj)
    if b"__npgeneric__" in obj or "__npgeneric__" in obj:
        return _decode_npgeneric(obj)
    return obj


def _refuse_ext(code: int, data: bytes) -> Any:
    raise CodecError(f"msgpack extension type {code} is refused (the protocol uses none)")


def unpackb(frame: bytes, max_bytes: int | None = None) -> Any:
    """Decode one frame produced by :func:`packb` or by openpi's ``Packer``.

    Args:
        frame: the binary websocket message.
        max_bytes: refuse frames longer than this many bytes (None: no limit here; the server
            already bounds the websocket frame size).

    Raises:
        CodecError: malformed msgpack, trailing bytes, a refused dtype, a size mismatch or an
            extension type; the message says which.
    """
    if not isinstance(frame, (bytes, bytearray, memoryview)):
        raise CodecError(f"a frame must be bytes, got {type(frame).__name__}")
    if max_bytes is not None and len(frame) > max_bytes:
        raise CodecError(f"frame of {len(frame)} bytes exceeds the limit of {max_bytes} bytes")
    try:
        return msgpack.unpackb(bytes(frame), object_hook=_object_hook, ext_hook=_refuse_ext,
                               raw=False, strict_map_key=True)
    except CodecError:
        raise
    except msgpack.ExtraData:
        raise CodecError("malformed msgpack: trailing bytes after the first object") from None
    except (msgpack.UnpackException, ValueError, TypeError) as exc:
        detail = str(exc)[:120] or type(exc).__name__
        raise CodecError(f"malformed msgpack, not a msgpack-numpy frame ({detail})") from None
