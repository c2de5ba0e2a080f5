"""Latent denoiser (SEE-ME stage 2): predicts the noise in a noisy wearer latent from the timestep and the conditions.

Tokens: the L noisy latent tokens, one timestep token, and the condition tokens — interactee (L tokens: its window
through the frozen VAE encoder), scene (1 token: `SceneEncoder` over the window's points) and, optionally, the headset
trajectory (1 token). Each layer self-attends over all of them and cross-attends to the condition tokens (a
`transformer.Block` whose memory is the timestep and condition tokens), then a feed-forward block. An absent or dropped
condition is replaced by its learned null token(s), per sample, so one set of weights serves full / no_scene /
no_interactee / unconditional estimation (and classifier-free guidance). Every size comes from `DenoiserConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from seeme_ros.model.scene_encoder import SceneEncoder, SceneEncoderConfig
from seeme_ros.model.transformer import Stack

CONDITIONS = ("interactee", "scene", "camera")
GUIDANCE_EMBED_SCALE = 100.0  # w -> sinusoidal "timestep" w * 100 (guidance scales ~1-10 spread over the frequencies)


@dataclass(frozen=True)
class DenoiserConfig:
    d_model: int = 256
    layers: int = 9
    heads: int = 4
    ff_dim: int = 1024
    dropout: float = 0.1
    use_interactee: bool = True
    use_scene: bool = True
    # the guidance scale w as an input (an embedding added to the timestep token): a distilled few-step student
    # (train/distill.py) samples with guidance in one batch instead of classifier-free guidance's two
    guidance_embedding: bool = False

    def __post_init__(self) -> None:
        if self.d_model % self.heads:
            raise ValueError(f"denoiser.d_model ({self.d_model}) must be divisible by denoiser.heads ({self.heads})")


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """(B,) integer timesteps -> (B, dim) sinusoidal embedding."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float()[:, None] * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)
    return nn.functional.pad(emb, (0, dim % 2))


@dataclass
class ConditionInputs:
    """Batched raw conditions; a tensor is None when no sample in the batch has it. `keep[name]` (B,) bool says, per
    sample, whether the condition is used (False -> null token)."""

    interactee: torch.Tensor | None = None  # (B, L, Dz) normalised interactee latent
    scene: torch.Tensor | None = None  # (B, N, 3) canonical points
    camera: torch.Tensor | None = None  # (B, F, 9) canonical headset trajectory
    keep: dict[str, torch.Tensor] | None = None


class Denoiser(nn.Module):
    def __init__(self, cfg: DenoiserConfig, scene_cfg: SceneEncoderConfig, latent_dim: int, latent_tokens: int,
                 frames: int, use_camera: bool = False, alphas_cumprod: torch.Tensor | None = None):  # fmt: skip
        super().__init__()
        # skip path: eps = sqrt(1 - alpha_bar_t) * z_t + network. That is the optimal noise estimate for a unit
        # Gaussian z0; the transformer (whose final LayerNorm discards the token's scale) learns the residual.
        # Without it the prediction at large t (where eps ~ z_t) stayed poor and DDIM diverged (measured).
        ab = torch.ones(1000) if alphas_cumprod is None else alphas_cumprod.float()
        self.register_buffer("c_skip", (1.0 - ab).clamp_min(0).sqrt(), persistent=False)
        self.cfg = cfg
        self.latent_dim = latent_dim
        self.latent_tokens = latent_tokens
        self.frames = frames
        d, L = cfg.d_model, latent_tokens
        self.in_proj = nn.Linear(latent_dim, d)
        self.latent_pos = nn.Parameter(torch.randn(L, d) * 0.02)
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.use_camera = use_camera  # window.use_camera_trajectory
        flags = (cfg.use_interactee, cfg.use_scene, use_camera)
        self.conditions = [c for c, on in zip(CONDITIONS, flags, strict=True) if on]
        self.null = nn.ParameterDict()
        self.type_emb = nn.ParameterDict()
        if cfg.use_interactee:
            self.interactee_proj = nn.Sequential(nn.Linear(latent_dim, d), nn.GELU(), nn.Linear(d, d))
            self.null["interactee"] = nn.Parameter(torch.randn(L, d) * 0.02)
            self.type_emb["interactee"] = nn.Parameter(torch.randn(L, d) * 0.02)
        if cfg.use_scene:
            self.scene_encoder = SceneEncoder(scene_cfg, d)
            self.null["scene"] = nn.Parameter(torch.randn(1, d) * 0.02)
            self.type_emb["scene"] = nn.Parameter(torch.randn(1, d) * 0.02)
        if use_camera:
            self.camera_mlp = nn.Sequential(nn.Flatten(1), nn.Linear(frames * 9, d), nn.GELU(), nn.Linear(d, d))
            self.null["camera"] = nn.Parameter(torch.randn(1, d) * 0.02)
            self.type_emb["camera"] = nn.Parameter(torch.randn(1, d) * 0.02)
        self.time_type = nn.Parameter(torch.randn(1, d) * 0.02)
        if cfg.guidance_embedding:
            self.guidance_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
            nn.init.zeros_(self.guidance_mlp[2].weight)  # a fresh student starts as its teacher
            nn.init.zeros_(self.guidance_mlp[2].bias)
        self.blocks = Stack(d, cfg.heads, cfg.ff_dim, cfg.dropout, cfg.layers, cross=True)
        self.out_proj = nn.Linear(d, latent_dim)
        nn.init.zeros_(self.out_proj.weight)
        nn.init.zeros_(self.out_proj.bias)

    def encode_conditions(self, cond: ConditionInputs, batch: int) -> torch.Tensor:
        """Condition tokens (B, C, d) with null tokens where a condition is absent or not kept. Compute once per
        window and reuse across the denoising steps."""
        device = self.latent_pos.device
        keep = cond.keep or {}
        tokens = []
        for name in self.conditions:
            raw = getattr(cond, name)
            null = self.null[name].expand(batch, -1, -1)
            if raw is None:
                tok = null
            else:
                if name == "interactee":
                    tok = self.interactee_proj(raw)
                elif name == "scene":
                    tok = self.scene_encoder(raw)
                else:
                    tok = self.camera_mlp(raw).unsqueeze(1)
                k = keep.get(name)
                if k is not None:
                    tok = torch.where(k.to(device).view(-1, 1, 1), tok, null)
            tokens.append(tok + self.type_emb[name])
        if not tokens:
            return torch.zeros(batch, 0, self.cfg.d_model, device=device)
        return torch.cat(tokens, dim=1)

    def forward(self, z_t: torch.Tensor, t: torch.Tensor, cond_tokens: torch.Tensor,
                guidance: torch.Tensor | None = None) -> torch.Tensor:  # fmt: skip
        """z_t (B, L, Dz) noisy normalised latent, t (B,) timesteps, cond_tokens (B, C, d) -> predicted noise.
        guidance (B,) the guidance scale, for a model with `guidance_embedding` (required there, ignored otherwise)."""
        B, L = z_t.shape[0], self.latent_tokens
        if t.dim() == 0:
            t = t.expand(B)
        emb = self.time_mlp(timestep_embedding(t, self.cfg.d_model))
        if self.cfg.guidance_embedding:
            if guidance is None:
                raise ValueError("this denoiser takes the guidance scale as an input (guidance_embedding)")
            w = guidance.to(z_t.dtype).reshape(-1).expand(B)
            emb = emb + self.guidance_mlp(timestep_embedding(w * GUIDANCE_EMBED_SCALE, self.cfg.d_model))
        time = emb.unsqueeze(1) + self.time_type
        h = torch.cat([self.in_proj(z_t) + self.latent_pos, time, cond_tokens], dim=1)
        memory = torch.cat([time, cond_tokens], dim=1)
        h = self.blocks(h, memory)
        return self.out_proj(h[:, :L]) + self.c_skip[t].view(B, 1, 1) * z_t
