"""Start-up checks of the policy against the platform, run by the launcher's preflight before
any node starts (no rclpy).

- :func:`check_remote_policy`: a ``remote`` backend's server is reachable and accepts the
  API key; its metadata is returned for the checks policy_node would make later.
- :func:`check_object_poses`: a ``state``-mode policy (privileged simulator object poses)
  needs a driver that publishes ``/sim/objects/<name>/pose``: only a simulated backend
  (the driver registry's ``simulated`` entries) does, and only for its scene's objects
  (``TASK_OBJECTS``).

Each failure is a :class:`StartupError` (a ``ValueError``) with one line naming what was
wrong and what is allowed.
"""
from __future__ import annotations

from vla_contracts import topics as T
from hermite_vla_ros.config import StackConfig
from policy_server.data.objects import TASK_OBJECTS
from robot_drivers import registry as driver_registry


class StartupError(ValueError):
    """The stack cannot start as configured; the message is one line naming the reason."""


def check_object_poses(cfg: StackConfig, metadata: dict, where: str) -> tuple[str, ...]:
    """Refuse a policy that needs scene object poses on a driver that publishes none.

    Args:
        cfg: the platform configuration (``driver.backend``, ``policy.objects``).
        metadata: the policy's metadata (``observation_spec.objects.names``).
        where: the policy, as named in the message (``checkpoint <path>``).

    Returns:
        The objects whose poses policy_node will subscribe (empty for an image policy).

    Raises:
        StartupError: naming the topics the policy needs and the backends that publish them.
    """
    from hermite_vla_ros.policy.backend import policy_objects

    objects = policy_objects(metadata, cfg)
    if objects and not driver_registry.entry(cfg.driver.backend).simulated:
        topics = [T.object_pose(name) for name in objects]
        simulated = [n for n in driver_registry.known_backends()
                     if driver_registry.entry(n).simulated]
        raise StartupError(
            f"{where} observes privileged simulator object poses {topics}, which driver.backend "
            f"{cfg.driver.backend!r} does not publish (only the simulated {simulated} do); "
            "use an image checkpoint (model.observation: images) on a real arm")
    unknown = [name for name in objects if name not in TASK_OBJECTS]
    if unknown:
        raise StartupError(
            f"{where} needs object poses {[T.object_pose(n) for n in unknown]}, which the "
            f"{cfg.driver.backend!r} stand-in never publishes (it publishes "
            f"{[T.object_pose(n) for n in TASK_OBJECTS]}); set policy.objects to some of "
            f"{list(TASK_OBJECTS)} or leave it empty")
    return objects


def check_remote_policy(cfg: StackConfig) -> dict:
    """Connect once to the ``remote`` backend's server (the client's bounded retries), read
    its metadata, close.

    Returns:
        The server's handshake metadata.

    Raises:
        StartupError: naming the URL and what failed (no server, TLS verification, API key
            refused, another refusal, a bad client setting).
    """
    from policy_server.server.client import WebsocketClientPolicy
    from policy_server.server.errors import AuthError, RemotePolicyError, ServerUnavailableError
    from hermite_vla_ros.policy.backend import remote_client_config

    client_cfg = remote_client_config(cfg)
    url = client_cfg.url
    try:
        client = WebsocketClientPolicy(client_cfg)
        try:
            return dict(client.metadata)
        finally:
            client.close()
    except AuthError as exc:
        raise StartupError(
            f"policy server {url}: API key refused ({exc.reason}); set ${client_cfg.api_key_env} "
            "(server.client.api_key_env) to a key the server accepts") from None
    except RemotePolicyError as exc:
        raise StartupError(f"policy server {url}: refused the connection: {exc.reason}") from None
    except ServerUnavailableError as exc:  # CertificateError too
        raise StartupError(f"policy server {url}: {exc}; start it (hermite-vla serve) or set "
                           "policy.url to a running one") from None
    except (OSError, ValueError, TimeoutError) as exc:
        raise StartupError(f"policy server {url}: {type(exc).__name__}: {exc}") from None
