"""Random-shift image augmentation (DrQ, Kostrikov et al. 2020; robomimic's ``CropRandomizer``
plays the same role): pad each image by ``pad`` pixels, repeating its border, and crop it back
to its size at a random offset, i.e. shift it by up to ``pad`` pixels in x and y.

:func:`draw_shifts` takes the offsets of a whole (global) batch from torch's global generator,
which the trainer seeds per step, so a resumed run, and every data-parallel rank's slice of
the batch, get the shifts an uninterrupted single-process run would.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


def draw_shifts(batch: int, cameras: int, pad: int) -> np.ndarray:
    """int64 (batch, cameras, 2) crop offsets (dy, dx) in ``[0, 2 pad]`` per image.

    Raises:
        ValueError: ``pad < 0``.
    """
    if pad < 0:
        raise ValueError(f"random shift pad must be >= 0 pixels, got {pad}")
    return torch.randint(0, 2 * pad + 1, (batch, cameras, 2)).numpy()


def random_shift(images: torch.Tensor, pad: int, offsets: np.ndarray) -> torch.Tensor:
    """(B, C, H, W) images, image i cropped at ``offsets[i] = (dy, dx)`` from its copy padded
    by ``pad`` pixels (border repeated): a shift by ``(pad - dy, pad - dx)`` pixels. ``pad =
    0`` returns ``images`` unchanged."""
    if pad == 0 or images.shape[0] == 0:
        return images
    b, _, h, w = images.shape
    if offsets.shape != (b, 2) or offsets.min() < 0 or offsets.max() > 2 * pad:
        raise ValueError(f"offsets must be (B={b}, 2) in [0, {2 * pad}], got {offsets.shape}")
    padded = F.pad(images, (pad, pad, pad, pad), mode="replicate")
    return torch.stack([padded[i, :, dy:dy + h, dx:dx + w]
                        for i, (dy, dx) in enumerate(offsets.tolist())])
