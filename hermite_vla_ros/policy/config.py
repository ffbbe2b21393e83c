"""policy_node configuration (section ``policy``)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from hermite_vla_ros.policy.delay import DelaySpec
from vla_contracts.action_prefix import DEFAULT_MAX_GUIDANCE, RTC_SETTINGS
from vla_contracts.param_schema import check_params, param


@dataclass(frozen=True)
class PolicyNodeConfig:
    """How ``policy_node`` gets its chunks.

    Attributes:
        backend: ``local`` (checkpoint loaded in-process) or ``remote`` (policy server URL).
        checkpoint: checkpoint path for ``local``; "" = an untrained checkpoint of the
            configured model created on the fly (said loudly in the log and diagnostics).
        url: policy server address for ``remote`` (``ws://host:port``, ``wss://host:port``
            for a TLS server); "" = the ``server.client.url`` of the same config (timeouts
            and retries come from there).
        server_ca_file: for a ``wss://`` server: PEM file of the CA that signed its
            certificate (the client verifies certificate and host name against it);
            "" = ``server.client.ca_file`` of the same config ("" there too: the system
            trust store).
        device: torch device for ``local`` (``cpu``, ``cuda``, ``cuda:0``).
        cameras: camera names fed to the policy; empty = the policy's own list (metadata
            ``cameras``), else every camera the driver is configured with.
        camera_map: ``policy_name=driver_name`` entries feeding a driver camera to the
            policy under another name (e.g. ``wrist=left_wrist`` on the dual-arm stand-in,
            whose wrist cameras are ``<arm>_wrist``); unmapped cameras keep their name.
        objects: scene objects whose pose topics (``/sim/objects/<name>/pose``, simulated
            driver only) feed a ``state``-mode policy's ``objects`` observation, in its order;
            empty = the policy's own list (observation_spec ``objects.names``). Privileged
            simulator state: no real arm publishes these.
        max_obs_age_s: an observation part older than this (s, node clock) is rejected.
        default_instruction: prompt until one arrives on ``/instruction`` ("" = wait).
        seed: seed of the untrained checkpoint and of the sampler noise.
        torch_threads: torch intra-op CPU threads for ``local`` (0 = torch's default, one per
            core). 1 is the default: next to the driver, executor and recorder on the same
            CPU, more threads oversubscribe the cores (docs/performance.md: "torch threads").
        rtc: real-time chunking (Black et al. 2025): ``off`` (default), ``hard`` (the steps
            the executor runs while the chunk is computed are hard-inpainted) or ``guided``
            (the paper's guided inpainting over the whole overlap with the last chunk). The
            node sends the committed prefix with each request
            (:mod:`hermite_vla_ros.policy.prefix`); only the flow-based heads
            (``flow``, ``reg``, ``ch``) accept it, ``dh`` is refused at start. A bare YAML
            ``off`` (a boolean false) means ``off``.
        rtc_max_guidance: the guidance weight clip beta of ``guided`` (> 0; the paper's 5).
        inject_delay_ms: injected inference delay, ms on the node clock (sim time in
            lock-step): the fixed value, uniform centre or normal mean; 0 = none
            (:mod:`hermite_vla_ros.policy.delay`; ``hermite-vla eval --delay-ms``).
        inject_delay_dist: ``fixed``, ``uniform`` (``inject_delay_ms`` +- spread) or
            ``normal`` (std = spread, clipped at 0); drawn per request, seeded by ``seed``
            and the episode number.
        inject_delay_spread_ms: uniform half-width or normal standard deviation, ms (0 for
            ``fixed``).
        inject_delay_mode: ``floor`` (a chunk is published no earlier than the delay after
            its request arrived: the latency is the delay whatever the load, unless inference
            is slower) or ``add`` (the delay is added after inference).
    """

    backend: Literal["local", "remote"] = "local"
    checkpoint: str = ""
    url: str = ""
    server_ca_file: str = ""
    device: str = "cpu"
    cameras: tuple[str, ...] = ()
    camera_map: tuple[str, ...] = ()
    objects: tuple[str, ...] = ()
    max_obs_age_s: float = param(0.5, gt=0)
    default_instruction: str = ""
    seed: int = 0
    torch_threads: int = param(1, ge=0, allowed=">= 0 (0 = torch's default)")
    # one of RTC_SETTINGS, checked in __post_init__ (Any: a bare YAML `off` is false, and any
    # wrong type gets the list of valid values)
    rtc: Any = param("off", allowed=f"one of {list(RTC_SETTINGS)}")
    rtc_max_guidance: float = param(DEFAULT_MAX_GUIDANCE, gt=0)
    inject_delay_ms: float = param(0.0, ge=0, le=60000)
    inject_delay_dist: Literal["fixed", "uniform", "normal"] = "fixed"
    inject_delay_spread_ms: float = param(0.0, ge=0, le=60000)
    inject_delay_mode: Literal["floor", "add"] = "floor"

    def __post_init__(self) -> None:
        if self.rtc is False:  # YAML 1.1 reads a bare `off` as false
            object.__setattr__(self, "rtc", "off")
        if isinstance(self.rtc, bool) or not isinstance(self.rtc, str) \
                or self.rtc not in RTC_SETTINGS:
            raise ValueError(f"policy.rtc = {self.rtc!r}: must be one of {list(RTC_SETTINGS)}")
        check_params(self, "policy")
        try:
            self.delay_spec()
        except ValueError as exc:
            raise ValueError(f"policy.inject_delay_*: {exc}") from None
        for entry in self.camera_map:
            if entry.count("=") != 1 or not all(entry.split("=")):
                raise ValueError(f"policy.camera_map entry {entry!r} must look like "
                                 "'policy_name=driver_name'")
        if self.url and not self.url.startswith(("ws://", "wss://")):
            raise ValueError(f"policy.url must start with ws:// or wss://, got {self.url!r}")

    def delay_spec(self) -> DelaySpec:
        """The injected-delay setting (:class:`~hermite_vla_ros.policy.delay.DelaySpec`)."""
        return DelaySpec(self.inject_delay_ms, self.inject_delay_dist,
                         self.inject_delay_spread_ms)

    def camera_source(self, name: str) -> str:
        """Driver camera feeding the policy camera ``name``."""
        return dict(e.split("=") for e in self.camera_map).get(name, name)
