"""A policy fleet on Ray Serve behind the project's own websocket front (``serve --ray``).

Layout::

    robots (WebsocketClientPolicy, openpi clients)
        |  openpi msgpack-numpy websocket: handshake, API key, max_clients, frame limit,
        |  idle / handshake / send timeouts, TLS, schema checks
    PolicyServer (policy_server.server.server, unchanged) serving a FleetPolicy
        |  one Serve call per checked observation (DeploymentHandle, thread per client)
    Ray Serve deployment "PolicyReplica" x N (or autoscaled MIN..MAX), each holding one
        loaded checkpoint; concurrent requests batched per replica (@serve.batch)

So the wire protocol, auth, limits and schema checks are the single-process server's own code
(nothing re-implemented); Ray Serve adds replicas on any node of the cluster, per-replica
batching, autoscaling on ongoing requests, GPUs per replica and replacement of replicas that
die. A request whose replica dies mid-flight is re-sent by :class:`FleetPolicy` (inference
has no side effects) until ``retry_s`` runs out, so the client's session is not interrupted;
if the front process itself restarts, clients reconnect through their own bounded retry.

Ray is imported lazily (inside functions), so importing this module needs no Ray.
"""
from __future__ import annotations

import atexit
import logging
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from typing import Any

__all__ = ["FleetOptions", "FleetPolicy", "parse_autoscale", "start_ray", "deploy_fleet",
           "shutdown_fleet", "APP_NAME"]

APP_NAME = "hermite_vla_fleet"
logger = logging.getLogger("policy_server.fleet")


def parse_autoscale(text: str) -> tuple[int, int]:
    """``"MIN:MAX"`` -> ``(MIN, MAX)`` with ``0 <= MIN <= MAX`` and ``MAX >= 1``.

    Raises:
        ValueError: naming the accepted form.
    """
    lo, sep, hi = text.partition(":")
    try:
        mn, mx = int(lo), int(hi)
    except ValueError:
        mn = mx = -1
    if not sep or mn < 0 or mx < 1 or mn > mx:
        raise ValueError(f"--autoscale {text!r}: expected MIN:MAX replicas with "
                         f"0 <= MIN <= MAX and MAX >= 1, e.g. 1:4")
    return mn, mx


@dataclass(frozen=True)
class FleetOptions:
    """How the fleet is sized and placed.

    Attributes:
        replicas: fixed number of replicas (ignored when ``autoscale`` is set).
        autoscale: ``(min, max)`` replicas, scaled on ongoing requests per replica.
        num_gpus_per_replica: GPUs each replica reserves (> 0: the replica runs on ``cuda``).
        num_cpus_per_replica: CPUs each replica reserves (Ray scheduling only).
        max_batch: largest per-replica batch (Serve batching; 1 = off).
        max_wait_ms: how long a batch's first request waits for company, milliseconds.
        device: torch device of CPU replicas (GPU replicas always use ``cuda``).
        seed: sampler noise seed of every replica.
        retry_s: how long a request is re-sent after its replica died, seconds.
        health_check_period_s: Serve's health-check period of each replica, seconds.
    """

    replicas: int = 1
    autoscale: tuple[int, int] | None = None
    num_gpus_per_replica: float = 0.0
    num_cpus_per_replica: float = 1.0
    max_batch: int = 8
    max_wait_ms: float = 2.0
    device: str = "cpu"
    seed: int = 0
    retry_s: float = 30.0
    health_check_period_s: float = 2.0

    def __post_init__(self) -> None:
        if self.autoscale is None and self.replicas < 1:
            raise ValueError(f"--replicas must be >= 1, got {self.replicas}")
        if self.num_gpus_per_replica < 0 or self.num_cpus_per_replica < 0:
            raise ValueError("--num-gpus-per-replica / CPUs per replica must be >= 0")
        if self.max_batch < 1:
            raise ValueError(f"max_batch must be >= 1, got {self.max_batch}")
        if not 0 <= self.max_wait_ms <= 1000:
            raise ValueError(f"max_wait_ms must be in [0, 1000] ms, got {self.max_wait_ms}")
        if not self.retry_s > 0:
            raise ValueError(f"retry_s must be > 0 s, got {self.retry_s}")

    def deployment_options(self) -> dict[str, Any]:
        """Keyword arguments of ``Deployment.options`` for these settings."""
        opts: dict[str, Any] = {
            "ray_actor_options": {"num_cpus": self.num_cpus_per_replica,
                                  "num_gpus": self.num_gpus_per_replica},
            "max_ongoing_requests": max(2 * self.max_batch, 4),
            "health_check_period_s": self.health_check_period_s,
            "health_check_timeout_s": max(5.0, 3 * self.health_check_period_s),
            "max_constructor_retry_count": 3,
        }
        if self.autoscale is not None:
            mn, mx = self.autoscale
            opts["autoscaling_config"] = {"min_replicas": mn, "max_replicas": mx,
                                          "initial_replicas": max(mn, 1),
                                          "target_ongoing_requests": max(self.max_batch, 1),
                                          "upscale_delay_s": 5.0,  # robots wait on chunks
                                          "downscale_delay_s": 120.0}
        else:
            opts["num_replicas"] = self.replicas
        return opts


def start_ray(address: str | None = None, num_cpus: int | None = None) -> None:
    """Connect to the Ray cluster at ``address`` (``auto``, ``ray://host:10001``,
    ``host:6379``), or start a local instance without a dashboard, its session files under a
    fresh ``/tmp/ray_*`` (``None``: ``RAY_ADDRESS`` when set, else local). Does nothing when
    Ray is already initialised. Note: Ray's own ports (GCS, raylet) listen on every interface
    whatever the node address (Ray's design; 2.61 requires its token, ``~/.ray/auth_token``);
    the websocket front binds ``server.host`` (127.0.0.1 by default)."""
    import ray

    if ray.is_initialized():
        return
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address:
        ray.init(address=address, log_to_driver=False)
        return
    tmp = tempfile.mkdtemp(prefix="ray_", dir="/tmp")  # short: unix socket paths
    # registered before ray.init, so it runs after Ray's own exit hook (atexit is LIFO)
    atexit.register(shutil.rmtree, tmp, ignore_errors=True)
    ray.init(num_cpus=num_cpus, include_dashboard=False, _temp_dir=tmp, log_to_driver=False)


def deploy_fleet(checkpoint: str, options: FleetOptions, timeout_s: float = 300.0):
    """Start Serve (no HTTP proxy: the websocket front is ours) and deploy the replicas.

    Returns:
        the ``DeploymentHandle`` of the replicas, once all initial replicas are running.
    """
    from ray import serve

    from policy_server.server.ray_replica import PolicyReplica

    serve.start(proxy_location="Disabled")
    device = "cuda" if options.num_gpus_per_replica > 0 else options.device
    app = PolicyReplica.options(**options.deployment_options()).bind(
        checkpoint, device, options.seed, options.max_batch, options.max_wait_ms / 1e3)
    return serve.run(app, name=APP_NAME, route_prefix=None)


def shutdown_fleet() -> None:
    """Delete the fleet's Serve application (replicas stop; the Ray instance stays)."""
    from ray import serve

    try:
        serve.delete(APP_NAME)
    except Exception:  # already gone / Serve not running
        logger.debug("serve.delete(%s) failed", APP_NAME, exc_info=True)


def _lost_replica_errors() -> tuple[type[BaseException], ...]:
    import ray.exceptions as rex
    import ray.serve.exceptions as sex

    return (rex.RayActorError, rex.ActorUnavailableError, sex.ReplicaUnavailableError,
            sex.DeploymentUnavailableError, sex.BackPressureError)


class FleetPolicy:
    """A :class:`policy_server.policy.Policy` whose inference runs on a Serve deployment.

    Served by the unchanged :class:`~policy_server.server.server.PolicyServer`; give that
    server ``max_batch=1`` and one inference thread per client (:func:`front_config`) so each
    request becomes its own Serve call and batching happens on the replicas.

    Args:
        handle: the ``DeploymentHandle`` from :func:`deploy_fleet`.
        options: the fleet's settings (recorded in the metadata's ``fleet`` block).
        request_timeout_s: limit on one Serve call, seconds.
    """

    def __init__(self, handle: Any, options: FleetOptions,
                 request_timeout_s: float = 60.0) -> None:
        self._handle = handle
        self._opts = options
        self._timeout = request_timeout_s
        self._lost = _lost_replica_errors()
        meta = handle.metadata.remote().result(timeout_s=request_timeout_s)
        sizing = ({"autoscale": list(options.autoscale)} if options.autoscale is not None
                  else {"replicas": options.replicas})
        meta["fleet"] = {"engine": "ray-serve", **sizing, "max_batch": options.max_batch,
                         "max_wait_ms": options.max_wait_ms,
                         "num_gpus_per_replica": options.num_gpus_per_replica}
        self._metadata = meta
        self.resent = 0  # requests re-sent after their replica was lost

    @property
    def metadata(self) -> dict[str, Any]:
        return self._metadata

    def reset(self) -> None:
        """Nothing to reset here: replicas keep their own noise generators."""

    def infer(self, observation: dict[str, Any]) -> dict[str, Any]:
        """Run one observation on some replica; re-send it while replicas are being replaced.

        Raises:
            ServerUnavailableError: no replica answered within ``retry_s``.
            Exception: the policy's own failure (not retried).
        """
        from policy_server.server.errors import ServerUnavailableError

        deadline = time.monotonic() + self._opts.retry_s
        delay, resent = 0.05, 0
        while True:
            try:
                result = self._handle.infer.remote(observation).result(timeout_s=self._timeout)
                if isinstance(result, dict) and isinstance(result.get("fleet"), dict):
                    result["fleet"]["resent"] = resent  # times this request was re-sent
                return result
            except self._lost as exc:
                if time.monotonic() + delay > deadline:
                    raise ServerUnavailableError(
                        f"no Serve replica answered within retry_s={self._opts.retry_s:g} s; "
                        f"last error: {type(exc).__name__}") from None
                self.resent += 1
                resent += 1
                logger.warning("replica lost (%s); re-sending the request",
                               type(exc).__name__)
                time.sleep(delay)
                delay = min(2 * delay, 1.0)


def front_config(cfg: Any, options: FleetOptions) -> Any:
    """The front server's config: no front batching (``max_batch=1``), one inference thread
    per possible client (each waits on its Serve call), everything else as configured."""
    import dataclasses

    return dataclasses.replace(cfg, max_batch=1, inference_threads=cfg.max_clients)
