"""API-key check of the websocket handshake, as openpi's client sends it.

openpi's ``WebsocketClientPolicy(api_key=...)`` sends the header
``Authorization: Api-Key <key>``. The server compares the key in constant time
(:func:`hmac.compare_digest`) during the HTTP upgrade, so a client without the key never gets
to send a frame.
"""
from __future__ import annotations

import hmac
import os

SCHEME = "Api-Key"

__all__ = ["SCHEME", "authorization_header", "key_matches", "resolve_api_key"]


def authorization_header(api_key: str) -> dict[str, str]:
    """The header a client sends: ``{"Authorization": "Api-Key <key>"}``."""
    return {"Authorization": f"{SCHEME} {api_key}"}


def key_matches(header_value: str | None, api_key: str) -> bool:
    """True when ``header_value`` is ``Api-Key <api_key>`` (scheme case-insensitive).

    The key itself is compared with :func:`hmac.compare_digest` (time independent of where
    the first differing byte is).
    """
    if not header_value:
        return False
    scheme, _, provided = header_value.strip().partition(" ")
    provided_ok = hmac.compare_digest(provided.strip().encode("utf-8"), api_key.encode("utf-8"))
    return scheme.lower() == SCHEME.lower() and provided_ok


def resolve_api_key(env_var: str, explicit: str | None = None) -> str | None:
    """The key to require: ``explicit`` if given, else the value of environment variable
    ``env_var`` (when set and non-empty), else None (no authentication)."""
    if explicit:
        return explicit
    if env_var:
        value = os.environ.get(env_var, "").strip()
        return value or None
    return None
