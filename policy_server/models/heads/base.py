"""The head interface every action head implements (normalised action units throughout).

A head is the deployed network (``checkpoint.save_checkpoint`` stores its parameters) and
owns what differs between heads, in the manner of openpi's ``BaseModel``:

- ``compute_loss(batch, flow_inputs, parts)``: the training loss and its named terms;
- ``sample_actions(ctx, generator, prefix)``: one chunk (B, T, D) from the context tokens;
- capability flags: ``supports_rtc`` (the sampler takes a real-time-chunking prefix);
- optional hooks: ``check_training`` (configuration checks that only training needs),
  ``training_parts`` (training-only modules kept outside the deployed network, stored in a
  training checkpoint's train state under ``aux.``), ``load_stats`` (what the head takes
  from the dataset statistics).

Shared pieces: the observation encoder (``context``), the chunk layout (``assemble``), the
trajectory basis and the seeded noise draw. :class:`FlowMatchingNet` adds the Euler flow
sampler (docs/method.md section 3) and real-time chunking for heads that define a velocity.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Callable, ClassVar

import torch
from torch import nn

from policy_server.bases import LinearBasis, make_basis
from policy_server.models.config import ModelConfig
from policy_server.models.encoder import ObservationEncoder
from vla_contracts.chunk_spec import STATE_PER_ARM, ChunkSpec

if TYPE_CHECKING:
    from policy_server.models.rtc import PrefixGuidance
    from policy_server.normalization import Stats

FlowInputs = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor, torch.Tensor]]
"""``a (B, T, D) -> (eps, t (B,), a_t)``: the flow noise, times and noised chunk of a batch."""
Terms = dict[str, torch.Tensor]


def flow_inputs(a: torch.Tensor, t_min: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Noise ``eps ~ N(0, I)``, times ``t ~ U[t_min, 1)`` and ``a_t = t eps + (1 - t) a``
    (docs/method.md section 3), drawn from torch's global generator in this order."""
    eps = torch.randn_like(a)
    t = torch.rand(a.shape[0], device=a.device, dtype=a.dtype) * (1 - t_min)
    t = t + t_min
    tb = t.view(-1, 1, 1)
    return eps, t, tb * eps + (1 - tb) * a


def mlp(d_in: int, hidden: int, d_out: int) -> nn.Sequential:
    """Two-layer MLP (GELU)."""
    return nn.Sequential(nn.Linear(d_in, hidden), nn.GELU(), nn.Linear(hidden, d_out))


class PolicyNet(nn.Module):
    """Base of every head: the observation encoder, the chunk layout and the interface."""

    supports_rtc: ClassVar[bool] = False
    """Whether :meth:`sample_actions` takes a real-time-chunking prefix (a flow ODE)."""

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig) -> None:
        super().__init__()
        self.T, self.D, self.D_c = spec.T, spec.D, spec.D_c
        self.n_grip = len(spec.gripper_index)
        self.flow_steps = cfg.flow_steps
        self.basis: LinearBasis = make_basis(cfg.basis, spec.T, spec.K)
        self.register_buffer("smooth_idx", torch.tensor(spec.smooth_index), persistent=False)
        self.register_buffer("grip_idx", torch.tensor(spec.gripper_index), persistent=False)
        perm = torch.argsort(torch.tensor(spec.smooth_index + spec.gripper_index))
        self.register_buffer("perm", perm, persistent=False)
        self.encoder = ObservationEncoder(cfg, STATE_PER_ARM * len(spec.arms))

    # ------------------------------------------------------------------ hooks
    @classmethod
    def check_training(cls, spec: ChunkSpec, cfg: ModelConfig) -> None:
        """Raise ``ValueError`` for a configuration this head cannot train (default: none)."""

    def training_parts(self, spec: ChunkSpec, cfg: ModelConfig) -> nn.Module | None:
        """Training-only modules, passed back to :meth:`compute_loss` as ``parts`` and never
        deployed (default: none)."""
        return None

    def load_stats(self, stats: "Stats") -> None:
        """Take what the head needs from the dataset statistics (default: nothing)."""

    # ------------------------------------------------------------------ shared pieces
    def context(self, images: dict[str, torch.Tensor], state: torch.Tensor,
                tokens: torch.Tensor) -> torch.Tensor:
        return self.encoder(images, state, tokens)

    def assemble(self, smooth: torch.Tensor, grip: torch.Tensor) -> torch.Tensor:
        """(..., T, D_c) smooth + (..., T, n_grip) gripper -> (..., T, D) in channel order."""
        return torch.cat([smooth, grip], -1).index_select(-1, self.perm)

    def basis_matrix(self, like: torch.Tensor) -> torch.Tensor:
        return self.basis.matrix(like.device, like.dtype)

    def noise(self, batch: int, generator: torch.Generator | None, like: torch.Tensor):
        eps = torch.randn(batch, self.T, self.D, generator=generator, dtype=torch.float32)
        return eps.to(device=like.device, dtype=like.dtype)

    def batch_context(self, batch: dict) -> torch.Tensor:
        """Context tokens of a training batch (``images``, ``state``, ``tokens``)."""
        return self.context(batch["images"], batch["state"], batch["tokens"])

    # ------------------------------------------------------------------ the interface
    def compute_loss(self, batch: dict, flow_inputs: FlowInputs,
                     parts: nn.Module | None = None) -> tuple[torch.Tensor, Terms]:
        """Total loss and its named terms (tensors) for one batch.

        Args:
            batch: ``images`` {cam: (B, 3, h, w)}, ``state`` (B, S), ``tokens`` (B, L),
                ``actions`` (B, T, D) normalised.
            flow_inputs: draws the flow noise and times (:func:`flow_inputs`; a data-parallel
                run draws the global batch's and keeps its slice).
            parts: what :meth:`training_parts` returned.
        """
        raise NotImplementedError(f"{type(self).__name__} defines no compute_loss")

    def sample_actions(self, ctx: torch.Tensor, generator: torch.Generator | None = None,
                       prefix: "PrefixGuidance | None" = None) -> torch.Tensor:
        """One chunk (B, T, D) per context row; ``prefix``: a real-time-chunking prefix
        (only where ``supports_rtc``)."""
        raise NotImplementedError(f"{type(self).__name__} defines no sample_actions")

    def _refuse_prefix(self, prefix: "PrefixGuidance | None") -> None:
        if prefix is not None:
            raise ValueError(f"{type(self).__name__} does not support real-time chunking "
                             "(supports_rtc is False): sample it without a prefix")


class FlowMatchingNet(PolicyNet):
    """A head sampled by the flow ODE: it defines ``velocity(a_t, t, ctx) -> (v, extra)``;
    sampling is the Euler loop, and a prefix is inpainted (:mod:`policy_server.models.rtc`)."""

    supports_rtc = True

    def velocity(self, a_t: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor):
        raise NotImplementedError(f"{type(self).__name__} defines no velocity")

    def euler(self, ctx: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """docs/method.md section 3: from eps at t = 1, N Euler steps of -1/N down to t = 0."""
        x = self.noise(ctx.shape[0], generator, ctx)
        n = self.flow_steps
        for k in range(n):
            t = torch.full((ctx.shape[0],), 1.0 - k / n, device=ctx.device, dtype=ctx.dtype)
            x = x - self.velocity(x, t, ctx)[0] / n
        return x

    def sample_actions(self, ctx: torch.Tensor, generator: torch.Generator | None = None,
                       prefix: "PrefixGuidance | None" = None) -> torch.Tensor:
        if prefix is None:
            return self.euler(ctx, generator)
        from policy_server.models.rtc import sample_rtc

        return sample_rtc(self, ctx, generator, prefix)
