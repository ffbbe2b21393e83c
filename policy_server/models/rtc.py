"""Real-time chunking in the flow sampler (Black et al. 2025), normalised action units.

The sampler is the flow heads' Euler loop (:meth:`FlowMatchingNet.euler`):
``a_t = t eps + (1 - t) a`` from ``t = 1`` (noise) to ``t = 0``, ``x <- x - v / N``, with the
denoised estimate ``a0_hat = x - t v`` (for ``ch`` exactly its x0 prediction
``B theta + r``). Given the prefix ``Y`` (B, T, D) and per-step weights ``w`` (B, T):

- ``hard``: after every step the rows with ``frozen`` set are replaced by
  ``t' eps + (1 - t') Y`` (the same initial noise ``eps``), so at ``t' = 0`` they equal
  ``Y``: replacement inpainting.
- ``guided`` (the paper's eq. 2-4 in this time convention, ``tau = 1 - t``):
  ``g = VJP(a0_hat, x)[w (Y - a0_hat)]``, ``v <- v - min(beta, (1 - tau) / (tau r^2)) g``,
  ``r^2 = (1 - tau)^2 / (tau^2 + (1 - tau)^2)`` (``beta`` where ``tau = 0``).

Hermite ``ch`` head: the prefix stays in trajectory space (the decoded chunk, the same units
as every head's output); the error ``w (Y - a0_hat)`` is pulled back through the decoder
``a0 = B theta + r`` (the Hermite operator ``B`` of :mod:`policy_server.hermite`, then the
theta and residual heads) by the same VJP, so the guidance acts on the coefficients
``theta`` as ``B^T (w e)`` without a coefficient-space prefix (a partial chunk has no
well-posed Hermite fit). Hard inpainting overwrites the decoded rows, so a hard ``ch`` chunk is
``B theta + r`` only after the frozen rows (which the executor skips).

Rows without a prefix have zero weight and no frozen rows: their sample is the plain one
(same noise draws), so a batch may mix requests with and without a prefix.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from policy_server.models.heads.base import FlowMatchingNet


def guidance_weight(t: float, beta: torch.Tensor) -> torch.Tensor:
    """``min(beta, (1 - tau) / (tau r_tau^2))`` at flow time ``t`` (``tau = 1 - t``)."""
    tau = 1.0 - t
    if tau <= 0.0:
        return beta
    ratio = (tau * tau + (1.0 - tau) ** 2) / (tau * (1.0 - tau)) if tau < 1.0 else float("inf")
    return torch.clamp(beta, max=ratio)


@dataclass(frozen=True)
class PrefixGuidance:
    """A batch's real-time-chunking prefixes as tensors (normalised units).

    Attributes:
        target: the prefix on the chunk grid, (B, T, D) (anything where weights are 0).
        weights: soft mask (B, T) for guided rows (0 = no guidance).
        frozen: bool (B, T), rows replaced in hard mode.
        guided: bool (B,), which batch rows use guidance (the others use ``frozen``).
        beta: (B,) guidance clip.
    """

    target: torch.Tensor
    weights: torch.Tensor
    frozen: torch.Tensor
    guided: torch.Tensor
    beta: torch.Tensor


def sample_rtc(net: "FlowMatchingNet", ctx: torch.Tensor, generator: torch.Generator | None,
               prefix: PrefixGuidance) -> torch.Tensor:
    """Euler sampling conditioned on a prefix (normalised units).

    Args:
        net: a head sampled by the flow ODE (``supports_rtc``; ``velocity(x, t, ctx)``).
        ctx: context tokens (B, L, d).
        generator: the noise generator (the same draws as the plain sampler).
        prefix: the prefixes (:class:`PrefixGuidance`).

    Must run with autograd available (``torch.no_grad`` is fine: the VJP enables it locally;
    ``torch.inference_mode`` is not).
    """
    target, weights, frozen = prefix.target, prefix.weights, prefix.frozen
    guided, beta = prefix.guided, prefix.beta
    eps = net.noise(ctx.shape[0], generator, ctx)
    x = eps
    n = net.flow_steps
    w = (weights * guided.view(-1, 1).to(weights.dtype)).unsqueeze(-1)
    hard = (frozen & ~guided.view(-1, 1)).unsqueeze(-1)
    any_guided = bool(guided.any()) and bool((w > 0).any())
    for k in range(n):
        t_now = 1.0 - k / n
        t = torch.full((ctx.shape[0],), t_now, device=ctx.device, dtype=ctx.dtype)
        if any_guided:
            with torch.enable_grad():
                xg = x.detach().requires_grad_(True)
                v = net.velocity(xg, t, ctx)[0]
                a0 = xg - t_now * v
                err = w * (target - a0)
                g = torch.autograd.grad(a0, xg, grad_outputs=err.detach())[0]
            c = guidance_weight(t_now, beta).view(-1, 1, 1).to(x.dtype)
            v = v.detach() - c * g * guided.view(-1, 1, 1).to(x.dtype)
        else:
            v = net.velocity(x, t, ctx)[0]
        x = (x - v / n).detach()
        t_next = 1.0 - (k + 1) / n
        if bool(hard.any()):
            x = torch.where(hard, t_next * eps + (1.0 - t_next) * target, x)
    return x
