"""TLS contexts for ``wss://``: the server's certificate and the client's CA check (stdlib ssl).

Off loopback the API key and the observations must not travel in clear: ``hermite-vla serve
--tls-cert FILE --tls-key FILE`` serves ``wss://``, and the client verifies the server's
certificate (and that it names the host in the URL) against ``client.ca_file``, or against
the system trust store when no CA file is configured.
"""
from __future__ import annotations

import ssl
from pathlib import Path

from policy_server.server.errors import ServerUnavailableError

__all__ = ["TLSFileError", "CertificateError", "server_context", "client_context"]


class TLSFileError(ValueError):
    """A TLS certificate, key or CA file is missing or unusable; the message names the file."""


class CertificateError(ServerUnavailableError):
    """The server's TLS certificate failed verification (wrong CA, expired, other host name).
    Not retried: another attempt would fail the same way."""


def _readable(path: str, what: str) -> str:
    p = Path(path)
    if not p.is_file():
        raise TLSFileError(f"{what} {path!r}: no such file")
    try:
        p.read_bytes()
    except OSError as exc:
        raise TLSFileError(f"{what} {path!r}: cannot read it ({exc.strerror})") from None
    return str(p)


def server_context(cert_file: str, key_file: str) -> ssl.SSLContext:
    """Server context from a PEM certificate chain and its private key (TLS 1.2 or newer).

    Raises:
        TLSFileError: a file is missing or unreadable, not PEM, or the key does not match
            the certificate (the message names the file).
    """
    cert = _readable(cert_file, "server.tls_cert_file")
    key = _readable(key_file, "server.tls_key_file")
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_cert_chain(cert, key)
    except ssl.SSLError as exc:
        if "KEY_VALUES_MISMATCH" in str(exc) or "key values mismatch" in str(exc):
            raise TLSFileError(f"server.tls_key_file {key_file!r} does not match the "
                               f"certificate in server.tls_cert_file {cert_file!r}") from None
        raise TLSFileError(f"server.tls_cert_file {cert_file!r} / server.tls_key_file "
                           f"{key_file!r}: not a PEM certificate chain and private key "
                           f"({exc.reason or exc})") from None
    return ctx


def client_context(ca_file: str) -> ssl.SSLContext:
    """Client context that verifies the server's certificate and host name against
    ``ca_file`` (PEM), or against the system trust store when ``ca_file`` is "".

    Raises:
        TLSFileError: ``ca_file`` is missing, unreadable or holds no PEM certificate.
    """
    if not ca_file:
        return ssl.create_default_context()
    path = _readable(ca_file, "client.ca_file")
    try:
        return ssl.create_default_context(cafile=path)
    except ssl.SSLError as exc:
        raise TLSFileError(f"client.ca_file {ca_file!r}: not a PEM CA certificate "
                           f"({exc.reason or exc})") from None
