"""Motion VAE (SEE-ME / MLD stage 1): an F-frame window of normalised features <-> a Gaussian latent (L x latent_dim).

Encoder: linear input projection (`frame_patch` consecutive frames per token; 1 in the paper), 2L learned
distribution tokens prepended to the frame tokens, sinusoidal positions, a transformer encoder
(model/transformer.py); the outputs at the distribution tokens give mu and log-variance. Decoder: zero motion queries
plus positional encodings cross-attend to the latent tokens through a transformer decoder; a linear head gives the
features. Every size comes from `VAEConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from seeme_ros.model.transformer import Stack


@dataclass(frozen=True)
class VAEConfig:
    latent_dim: int = 256
    latent_tokens: int = 1
    d_model: int = 256
    layers: int = 9
    heads: int = 4
    ff_dim: int = 1024
    dropout: float = 0.1
    frame_patch: int = 1  # consecutive frames per transformer token (1 = one token per frame, as the paper)

    def __post_init__(self) -> None:
        if self.d_model % self.heads:
            raise ValueError(f"vae.d_model ({self.d_model}) must be divisible by vae.heads ({self.heads})")
        if self.frame_patch < 1:
            raise ValueError(f"vae.frame_patch must be >= 1, got {self.frame_patch}")


def sinusoidal(length: int, dim: int) -> torch.Tensor:
    """(length, dim) fixed sinusoidal positional encoding."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    pe = torch.zeros(length, dim)
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)[:, : dim // 2]
    return pe


class MotionVAE(nn.Module):
    def __init__(self, cfg: VAEConfig, feat_dim: int, frames: int):
        super().__init__()
        self.cfg = cfg
        self.feat_dim = feat_dim
        self.frames = frames
        p = cfg.frame_patch
        if frames % p:
            raise ValueError(f"window frames ({frames}) must be a multiple of vae.frame_patch ({p})")
        self.tokens = frames // p
        L, d = cfg.latent_tokens, cfg.d_model
        self.in_proj = nn.Linear(feat_dim * p, d)
        self.dist_tokens = nn.Parameter(torch.randn(2 * L, d) * 0.02)
        self.register_buffer("pos", sinusoidal(self.tokens + 2 * L, d), persistent=False)
        self.encoder = Stack(d, cfg.heads, cfg.ff_dim, cfg.dropout, cfg.layers, cross=False)
        self.to_mu = nn.Linear(d, cfg.latent_dim)
        self.to_logvar = nn.Linear(d, cfg.latent_dim)
        self.from_latent = nn.Linear(cfg.latent_dim, d)
        self.latent_pos = nn.Parameter(torch.randn(L, d) * 0.02)
        self.decoder = Stack(d, cfg.heads, cfg.ff_dim, cfg.dropout, cfg.layers, cross=True)
        self.out_proj = nn.Linear(d, feat_dim * p)

    def encode(self, x: torch.Tensor, valid: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, F, feat_dim) normalised features; valid (B, F) bool (frames to attend to) -> mu, logvar (B, L, Dz)."""
        B, F, _ = x.shape
        if F != self.frames:
            raise ValueError(f"MotionVAE.encode: {F} frames, the model was built for {self.frames}")
        L, T = self.cfg.latent_tokens, self.tokens
        h = self.in_proj(x.reshape(B, T, -1))  # frame_patch consecutive frames per token
        h = torch.cat([self.dist_tokens.expand(B, -1, -1), h], dim=1) + self.pos
        mask = None
        if valid is not None:
            tok_valid = valid.bool().reshape(B, T, -1).any(-1)
            mask = torch.cat([torch.ones(B, 2 * L, dtype=torch.bool, device=x.device), tok_valid], dim=1)
        h = self.encoder(h, mask=mask)
        return self.to_mu(h[:, :L]), self.to_logvar(h[:, L : 2 * L]).clamp(-20.0, 10.0)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """z (B, L, Dz) -> normalised features (B, F, feat_dim)."""
        B = z.shape[0]
        memory = self.from_latent(z) + self.latent_pos
        queries = self.pos[2 * self.cfg.latent_tokens :].expand(B, -1, -1)  # zero motion tokens + positions
        return self.out_proj(self.decoder(queries, memory)).reshape(B, self.frames, self.feat_dim)

    def forward(self, x: torch.Tensor, sample: bool = True):
        """Reconstruction (B, F, feat_dim), mu, logvar; samples z by reparameterisation when `sample`."""
        mu, logvar = self.encode(x)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if sample else mu
        return self.decode(z), mu, logvar


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """Mean over batch of KL(N(mu, var) || N(0, I)), averaged over latent elements."""
    return 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).mean()
