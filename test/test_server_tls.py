"""TLS for the policy server: ``wss://`` with a test CA (``trustme``), on 127.0.0.1 only.

A CA and a server certificate for 127.0.0.1 / localhost are generated per test session; the
real server serves them and the real client verifies them against the CA file.
"""
from __future__ import annotations

import ssl
import urllib.request

import pytest
import trustme

from hermite_vla_ros.cli.main import main
from hermite_vla_ros.cli.serve import plaintext_warnings
from policy_server.server.client import WebsocketClientPolicy
from policy_server.server.config import ClientConfig, ServerConfig
from policy_server.server.errors import ServerUnavailableError
from policy_server.server.server import PolicyServer, ServerThread
from policy_server.server.tls import CertificateError, TLSFileError
from test_server_helpers import TinyTorchPolicy, make_obs

pytestmark = pytest.mark.timeout(60)

KEY = "tls-test-key"


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """(ca_file, cert_file, key_file, other_ca_file) as PEM paths."""
    root = tmp_path_factory.mktemp("pki")
    ca = trustme.CA()
    cert = ca.issue_cert("127.0.0.1", "localhost")
    ca_file, cert_file, key_file = root / "ca.pem", root / "server.pem", root / "server.key"
    ca.cert_pem.write_to_path(str(ca_file))
    cert.private_key_pem.write_to_path(str(key_file))
    cert_file.write_bytes(b"".join(blob.bytes() for blob in cert.cert_chain_pems))
    other = root / "other_ca.pem"
    trustme.CA().cert_pem.write_to_path(str(other))
    return str(ca_file), str(cert_file), str(key_file), str(other)


def _tls_cfg(pki) -> ServerConfig:
    _, cert, key, _ = pki
    return ServerConfig(port=0, tls_cert_file=cert, tls_key_file=key)


def _client(url: str, **kw) -> WebsocketClientPolicy:
    return WebsocketClientPolicy(ClientConfig(url=url, api_key_env="", connect_retries=2,
                                              backoff_s=0.01, **kw), api_key=KEY)


def test_wss_round_trip_verified_against_the_ca_file(pki):
    ca_file = pki[0]
    policy = TinyTorchPolicy()
    with ServerThread(policy, _tls_cfg(pki), api_key=KEY) as srv:
        assert srv.url.startswith("wss://127.0.0.1:")
        client = _client(srv.url, ca_file=ca_file)
        reply = client.infer(make_obs(policy, 3))
        assert reply["actions"].shape == (policy.T, policy.D)
        client.reset()
        client.close()
        # plain HTTP health check over TLS as well
        ctx = ssl.create_default_context(cafile=ca_file)
        with urllib.request.urlopen(f"https://127.0.0.1:{srv.port}/healthz", timeout=5,
                                    context=ctx) as body:
            assert body.read() == b"OK\n"


@pytest.mark.parametrize("which", ["system trust store", "wrong CA"])
def test_client_without_the_right_ca_fails_with_a_certificate_error(pki, which):
    other_ca = pki[3]
    policy = TinyTorchPolicy()
    with ServerThread(policy, _tls_cfg(pki), api_key=KEY) as srv:
        kw = {} if which == "system trust store" else {"ca_file": other_ca}
        with pytest.raises(CertificateError) as info:
            _client(srv.url, **kw)
        msg = str(info.value)
        assert "certificate" in msg and srv.url in msg and "ca_file" in msg, msg
        if kw:
            assert other_ca in msg
        assert isinstance(info.value, ServerUnavailableError)  # the family callers catch
        assert srv.server.accepted == 0  # nothing got past TLS, no frame, no key sent


def test_plain_ws_client_is_not_served_by_a_tls_server(pki):
    policy = TinyTorchPolicy()
    with ServerThread(policy, _tls_cfg(pki), api_key=KEY) as srv:
        plain = srv.url.replace("wss://", "ws://")
        with pytest.raises(ServerUnavailableError):
            _client(plain)
        assert srv.server.accepted == 0


def test_ca_file_with_a_ws_url_is_refused(pki):
    with pytest.raises(ValueError, match="ca_file.*wss://"):
        WebsocketClientPolicy(ClientConfig(url="ws://127.0.0.1:9", ca_file=pki[0],
                                           api_key_env=""), connect_now=False)


def test_missing_ca_file_names_the_file(tmp_path):
    missing = str(tmp_path / "no_ca.pem")
    with pytest.raises(TLSFileError, match="no_ca.pem"):
        WebsocketClientPolicy(ClientConfig(url="wss://127.0.0.1:9", ca_file=missing,
                                           api_key_env=""), connect_now=False)


def test_bad_cert_or_key_files_name_the_file(pki, tmp_path):
    _, cert, key, _ = pki
    junk = tmp_path / "junk.pem"
    junk.write_text("not a certificate\n")
    cases = {
        (str(tmp_path / "missing.pem"), key): "missing.pem",
        (cert, str(tmp_path / "missing.key")): "missing.key",
        (str(junk), key): "junk.pem",
    }
    for (c, k), name in cases.items():
        with pytest.raises(TLSFileError, match=name):
            PolicyServer(TinyTorchPolicy(), ServerConfig(port=0, tls_cert_file=c, tls_key_file=k))
    other = trustme.CA().issue_cert("127.0.0.1")
    other_key = tmp_path / "other.key"
    other.private_key_pem.write_to_path(str(other_key))
    with pytest.raises(TLSFileError, match="does not match"):
        PolicyServer(TinyTorchPolicy(), ServerConfig(port=0, tls_cert_file=cert,
                                                     tls_key_file=str(other_key)))


def test_cert_without_key_is_a_config_error(pki):
    with pytest.raises(ValueError, match="tls_cert_file and server.tls_key_file"):
        ServerConfig(tls_cert_file=pki[1])


def test_serve_cli_missing_cert_prints_one_line(pki, tmp_path, capsys):
    missing = str(tmp_path / "absent_cert.pem")
    rc = main(["serve", "--checkpoint", str(tmp_path / "nope"), "--port", "0",
               "--tls-cert", missing, "--tls-key", pki[2]])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "absent_cert.pem" in err[0] and "tls" in err[0].lower(), err


def test_serve_cli_tls_key_without_cert_prints_one_line(pki, tmp_path, capsys):
    rc = main(["serve", "--checkpoint", str(tmp_path / "nope"), "--tls-key", pki[2]])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--tls-cert" in err[0], err


def test_no_plaintext_warning_with_tls_off_loopback():
    assert not any("TLS" in w for w in plaintext_warnings("192.0.2.10", tls=True, auth=True,
                                                          api_key_env="K"))


def test_policy_node_remote_backend_uses_policy_server_ca_file(pki, tmp_path, monkeypatch):
    from hermite_vla_ros.config import StackConfig
    from hermite_vla_ros.policy.backend import create_policy, untrained_checkpoint
    from hermite_vla_ros.policy.config import PolicyNodeConfig
    from policy_server.local_policy import LocalPolicy

    monkeypatch.delenv("HERMITE_VLA_API_KEY", raising=False)
    base = StackConfig()
    local = LocalPolicy.from_checkpoint(untrained_checkpoint(base, tmp_path), warmup=False)
    with ServerThread(local, _tls_cfg(pki)) as srv:
        cfg = StackConfig(policy=PolicyNodeConfig(backend="remote", url=srv.url,
                                                  server_ca_file=pki[0]))
        remote, desc = create_policy(cfg)
        assert srv.url in desc
        assert remote.metadata["action_spec"]["T"] == base.chunk.T
        remote.reset()  # a round trip over wss (an inference of this model is seconds on CPU)
        remote.close()
        wrong = StackConfig(policy=PolicyNodeConfig(backend="remote", url=srv.url,
                                                    server_ca_file=pki[3]))
        with pytest.raises(CertificateError, match="other_ca.pem"):
            create_policy(wrong)


def test_serve_cli_serves_wss_and_stops_cleanly(pki, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from hermite_vla_ros.config import StackConfig
    from hermite_vla_ros.policy.backend import untrained_checkpoint

    ckpt = untrained_checkpoint(StackConfig(), tmp_path)
    _, cert, key, _ = pki
    env = dict(os.environ, HERMITE_VLA_API_KEY=KEY)
    proc = subprocess.Popen(
        [sys.executable, "-m", "hermite_vla_ros.cli.main", "serve", "--checkpoint", str(ckpt),
         "--port", "0", "--tls-cert", cert, "--tls-key", key, "--log-level", "WARNING"],
        cwd=Path(__file__).resolve().parent.parent, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True)
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("serving "):
                break
        assert lines and lines[-1].startswith("serving "), "".join(lines)
        assert "wss://127.0.0.1:" in lines[-1] and "auth on" in lines[-1], lines[-1]
        port = int(lines[-1].split("wss://127.0.0.1:")[1].split()[0])
        client = _client(f"wss://127.0.0.1:{port}", ca_file=pki[0])
        client.reset()  # a verified, authenticated round trip
        client.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
