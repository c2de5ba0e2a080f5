"""Scene point encoder: a shared per-point MLP, max-pooled over the points, projected to the denoiser width.

A trainable PointNet-style encoder (the public SEE-ME code uses a frozen pretrained PointNet plus a trainable linear
layer; no pretrained weights ship here, so the whole encoder trains with the denoiser). Input: (B, N, 3) points in the
canonical window frame, metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class SceneEncoderConfig:
    hidden: tuple[int, ...] = (64, 128, 256)  # widths of the shared per-point MLP
    scale: float = 0.3  # points are multiplied by this before the MLP (metres -> roughly unit range)


class SceneEncoder(nn.Module):
    def __init__(self, cfg: SceneEncoderConfig, out_dim: int):
        super().__init__()
        self.cfg = cfg
        dims = (3, *cfg.hidden)
        layers: list[nn.Module] = []
        for i in range(len(dims) - 1):
            layers += [nn.Linear(dims[i], dims[i + 1]), nn.ReLU()]  # PointNet-style; no per-point norm (CPU cost)
        self.point_mlp = nn.Sequential(*layers)
        self.proj = nn.Sequential(nn.Linear(dims[-1], out_dim), nn.GELU(), nn.Linear(out_dim, out_dim))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points (B, N, 3) -> one token (B, 1, out_dim)."""
        h = self.point_mlp(points * self.cfg.scale)
        return self.proj(h.max(dim=1).values).unsqueeze(1)
