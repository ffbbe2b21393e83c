"""Observation encoder standing in for the vision-language backbone.

Context tokens ``c`` (B x N_ctx x d): per camera ``image_tokens^2`` tokens from a small CNN
(shared weights, a learned per-camera embedding added), one proprioception token, one
instruction token, always the last (``INSTRUCTION_TOKEN``). Images enter as float in [-1, 1],
shape (B, 3, H, W).

With ``model.language_film`` the instruction token also FiLM-conditions every conv stage of
the CNN (the visual features depend on what was asked), and the action expert adds it to its
queries (:class:`policy_server.models.expert.ActionExpert`).

The CNN is sized for a CPU (GroupNorm, spatial softmax: the kind robomimic and diffusion
policy use on small data): at 96 x 96 with channels (16, 32, 64, 128) it costs about 11 M
multiply-adds per image, where a ResNet-18 costs about 330 M.

``model.observation = "state"`` (privileged simulator state): no image encoder; an MLP maps
the normalised state vector (proprioception + object poses) to ``state_tokens`` tokens, plus
the instruction token.
"""
from __future__ import annotations

import torch
from torch import nn

from policy_server.models.config import ModelConfig
from policy_server.models.text import TextEncoder

INSTRUCTION_TOKEN = -1
"""Index of the instruction token in the context tokens (both observation modes)."""


class SpatialSoftmax(nn.Module):
    """Feature maps (B, C, h, w) -> a 1x1 conv to ``keypoints`` maps, a softmax over each
    map's pixels, and the expected (x, y) position in [-1, 1] of each: (B, 2 * keypoints)
    (Levine et al. 2016; robomimic's and diffusion policy's image encoders).

    ``size`` is the (h, w) of the maps it will see: their pixel positions are built once, as
    a buffer that moves with the module and is not saved in checkpoints; maps of another size
    get positions built for them on the call.
    """

    def __init__(self, channels: int, keypoints: int, size: tuple[int, int]) -> None:
        super().__init__()
        self.to_maps = nn.Conv2d(channels, keypoints, 1)
        self.log_temperature = nn.Parameter(torch.zeros(()))
        self.size = (int(size[0]), int(size[1]))
        self.register_buffer("positions", self.pixel_positions(*self.size), persistent=False)

    @staticmethod
    def pixel_positions(h: int, w: int, device: torch.device | str | None = None,
                        dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """(h * w, 2) (x, y) of each pixel in [-1, 1], row-major."""
        ys = torch.linspace(-1.0, 1.0, h, device=device, dtype=dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=device, dtype=dtype)
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
        return torch.stack([grid_x.flatten(), grid_y.flatten()], -1)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        maps = self.to_maps(f)
        b, k, h, w = maps.shape
        attn = torch.softmax(maps.flatten(2) / self.log_temperature.exp(), -1)  # (B, k, h*w)
        pos = self.positions
        if (h, w) != self.size or pos.dtype != f.dtype or pos.device != f.device:
            pos = self.pixel_positions(h, w, f.device, f.dtype)
        return (attn @ pos).flatten(1)


class ImageEncoder(nn.Module):
    """Stride-2 conv stages (GroupNorm, optional FiLM, GELU), reduced to ``grid^2`` tokens by
    a spatial softmax (``pool = "spatial_softmax"``) or average pooling (``"avg"``).

    With ``film_dim`` set, :meth:`forward` takes a conditioning vector (B, film_dim) (the
    instruction) that scales and shifts every stage's normalised channels: ``x * (1 + gamma)
    + beta`` (FiLM, Perez et al. 2018). ``image_size`` is the (H, W) of the images it is
    built for (the spatial softmax's pixel positions are built for its maps once).
    """

    def __init__(self, channels: tuple[int, ...], grid: int, d_model: int,
                 pool: str = "avg", keypoints: int = 32, film_dim: int | None = None,
                 image_size: tuple[int, int] = (96, 96)) -> None:
        super().__init__()
        layers: list[nn.Module] = []  # conv, norm, act per stage (checkpoint keys conv.<n>)
        c_in = 3
        for i, c in enumerate(channels):
            k = 5 if i == 0 else 3
            layers += [nn.Conv2d(c_in, c, k, stride=2, padding=k // 2),
                       nn.GroupNorm(min(8, c), c), nn.GELU()]
            c_in = c
        self.conv = nn.Sequential(*layers)
        self.channels = tuple(channels)
        self.film = nn.Linear(film_dim, 2 * sum(channels)) if film_dim else None
        self.grid, self.d_model, self.pool_kind = grid, d_model, pool
        if pool == "spatial_softmax":
            with torch.no_grad():  # the size of the last stage's maps
                size = tuple(self.conv(torch.zeros(1, 3, *image_size)).shape[2:])
            self.keypoints = SpatialSoftmax(c_in, keypoints, size)
            self.proj = nn.Linear(2 * keypoints, grid * grid * d_model)
        else:
            self.pool = nn.AdaptiveAvgPool2d(grid)
            self.proj = nn.Linear(c_in, d_model)

    def forward(self, x: torch.Tensor, cond: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 3, H, W) [+ cond (B, film_dim)] -> (B, grid^2, d_model)."""
        film = None
        if self.film is not None:
            if cond is None:
                raise ValueError("this image encoder is FiLM-conditioned: pass cond")
            film = torch.split(self.film(cond), [c for c in self.channels for _ in (0, 1)], -1)
        for i in range(len(self.channels)):
            x = self.conv[3 * i + 1](self.conv[3 * i](x))
            if film is not None:
                gamma, beta = film[2 * i], film[2 * i + 1]
                x = x * (1.0 + gamma[:, :, None, None]) + beta[:, :, None, None]
            x = self.conv[3 * i + 2](x)
        if self.pool_kind == "spatial_softmax":
            return self.proj(self.keypoints(x)).view(-1, self.grid * self.grid, self.d_model)
        return self.proj(self.pool(x).flatten(2).transpose(1, 2))


class StateEncoder(nn.Module):
    """``state`` mode: normalised state vector -> ``n_tokens`` context tokens (3-layer MLP)."""

    def __init__(self, state_dim: int, d_model: int, n_tokens: int) -> None:
        super().__init__()
        self.n_tokens, self.d_model = n_tokens, d_model
        hidden = 2 * d_model
        self.mlp = nn.Sequential(nn.Linear(state_dim, hidden), nn.GELU(),
                                 nn.Linear(hidden, hidden), nn.GELU(),
                                 nn.Linear(hidden, n_tokens * d_model))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """(B, S) -> (B, n_tokens, d_model)."""
        return self.mlp(state).view(-1, self.n_tokens, self.d_model)


class ObservationEncoder(nn.Module):
    """Images + proprioception + instruction -> context tokens (``state`` mode: state MLP
    tokens + instruction)."""

    def __init__(self, cfg: ModelConfig, state_dim: int) -> None:
        super().__init__()
        self.mode = cfg.observation
        self.text = TextEncoder(cfg.text_encoder, cfg.vocab_size, cfg.d_model)
        self.norm = nn.LayerNorm(cfg.d_model)
        if self.mode == "state":
            from policy_server.data.objects import OBJECT_POSE_DIM

            self.cameras: tuple[str, ...] = ()
            self.state_mlp = StateEncoder(state_dim + OBJECT_POSE_DIM * len(cfg.objects),
                                          cfg.d_model, cfg.state_tokens)
            return
        self.cameras = tuple(cfg.cameras)
        self.image = ImageEncoder(tuple(cfg.cnn_channels), cfg.image_tokens, cfg.d_model,
                                  cfg.image_pool, cfg.keypoints,
                                  cfg.d_model if cfg.language_film else None,
                                  tuple(cfg.image_size))
        self.camera_embed = nn.Parameter(torch.zeros(len(self.cameras), 1, cfg.d_model))
        self.state = nn.Sequential(nn.Linear(state_dim, cfg.d_model), nn.GELU(),
                                   nn.Linear(cfg.d_model, cfg.d_model))

    @property
    def n_tokens_per_camera(self) -> int:
        return self.image.grid ** 2

    def forward(self, images: dict[str, torch.Tensor], state: torch.Tensor,
                tokens: torch.Tensor) -> torch.Tensor:
        """Return context tokens (B, N_ctx, d_model); ``state`` (B, S) is the model's state
        vector (with the object poses in the ``state`` mode, where ``images`` is unused)."""
        if self.mode == "state":
            return self.norm(torch.cat([self.state_mlp(state), self.text(tokens)], 1))
        batch = state.shape[0]
        lang = self.text(tokens)
        stacked = torch.cat([images[c] for c in self.cameras], 0)
        cond = lang[:, 0].repeat(len(self.cameras), 1) if self.image.film is not None else None
        feats = self.image(stacked, cond).view(len(self.cameras), batch, -1,
                                               self.camera_embed.shape[-1])
        feats = feats + self.camera_embed.unsqueeze(1)
        img_tokens = feats.permute(1, 0, 2, 3).reshape(batch, -1, feats.shape[-1])
        ctx = torch.cat([img_tokens, self.state(state).unsqueeze(1), lang], 1)
        return self.norm(ctx)
