"""Exceptions of the websocket protocol, server and client.

All are ``ValueError`` / ``RuntimeError`` / ``ConnectionError`` subclasses so callers that do
not care about the detail can catch the builtin family.
"""
from __future__ import annotations


class CodecError(ValueError):
    """A frame is not valid msgpack-numpy (malformed bytes, refused dtype, size mismatch)."""


class SchemaError(ValueError):
    """An observation does not match the policy's ``observation_spec``; the message names the
    offending key (``images/wrist``), what was received and what is expected."""


class RemotePolicyError(RuntimeError):
    """The server refused a request (text frame + close 1011, or close 1008/1009); carries the
    server's short reason and the close code.

    Attributes:
        reason: the server's text (or close reason).
        code: the websocket close code, or None when unknown.
    """

    def __init__(self, reason: str, code: int | None = None) -> None:
        self.reason = reason
        self.code = code
        suffix = f" (close code {code})" if code is not None else ""
        super().__init__(f"policy server refused the request: {reason}{suffix}")


class AuthError(RemotePolicyError):
    """The server refused the websocket handshake because the API key is missing or wrong."""


class ServerUnavailableError(ConnectionError):
    """No connection to the policy server after the configured number of retries."""


class RequestTimeoutError(TimeoutError):
    """No reply within the per-request timeout; the connection is dropped (a late reply would
    otherwise be read as the answer to the next request)."""


class PolicyOutputError(ValueError):
    """A policy's result is not a usable chunk: its ``actions`` are not a real numeric array
    (complex, object, strings) or hold NaN / infinite values. The message names the dtype or
    the first bad index; the server refuses the request instead of sending the chunk."""


class NonFiniteActionsError(PolicyOutputError):
    """The policy's ``actions`` hold NaN or infinite values (e.g. a network that overflowed)."""
