"""SEE-ME model: motion VAE + latent diffusion conditioned on the interactee, the scene (optionally the headset path).

`ModelConfig` is the `config/model/*.yaml` schema (also stored as config.json in every checkpoint). `SeeMe` bundles the
networks with the normalisation statistics: feature mean / std (z-normalised VAE inputs) and latent mean / std (the
diffusion runs on normalised latents). I/O lives in `checkpoint.py`; inference in `estimator.py`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from seeme_ros.config import load_dataclass, load_yaml
from seeme_ros.model.denoiser import Denoiser, DenoiserConfig
from seeme_ros.model.diffusion import DiffusionConfig, LatentDiffusion
from seeme_ros.model.features import FeatureCodec, FeatureConfig, Normalizer
from seeme_ros.model.scene_encoder import SceneEncoderConfig
from seeme_ros.model.vae import MotionVAE, VAEConfig
from seeme_ros.window import WindowConfig


@dataclass(frozen=True)
class ModelConfig:
    window: WindowConfig = field(default_factory=WindowConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    vae: VAEConfig = field(default_factory=VAEConfig)
    denoiser: DenoiserConfig = field(default_factory=DenoiserConfig)
    scene_encoder: SceneEncoderConfig = field(default_factory=SceneEncoderConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        return load_dataclass(cls, d, "model")

    @classmethod
    def load(cls, name_or_path) -> ModelConfig:
        """`"default"`, `"model/paper"` or a YAML path."""
        name = str(name_or_path)
        if "/" not in name and not name.endswith((".yaml", ".yml")):
            name = f"model/{name}"
        return cls.from_dict(load_yaml(name))


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


class SeeMe(nn.Module):
    """VAE + denoiser + statistics. The statistics are buffers, saved in the checkpoint's stats file."""

    def __init__(self, cfg: ModelConfig, with_denoiser: bool = True):
        super().__init__()
        self.cfg = cfg
        self.codec = FeatureCodec(cfg.features)
        F = cfg.window.frames
        self.feat_norm = Normalizer(self.codec.dim)
        self.vae = MotionVAE(cfg.vae, self.codec.dim, F)
        L, Dz = cfg.vae.latent_tokens, cfg.vae.latent_dim
        self.register_buffer("latent_mean", torch.zeros(L, Dz))
        self.register_buffer("latent_std", torch.ones(()))
        self.denoiser = (
            Denoiser(
                cfg.denoiser,
                cfg.scene_encoder,
                Dz,
                L,
                F,
                cfg.window.use_camera_trajectory,
                LatentDiffusion(cfg.diffusion).ddpm.alphas_cumprod,
            )
            if with_denoiser
            else None
        )

    # ---- features ------------------------------------------------------------------------------------------------
    def features(self, global_orient, body_pose, transl) -> torch.Tensor:
        """SMPL parameters (..., F, ...) -> normalised features (..., F, D)."""
        return self.feat_norm(self.codec.encode(global_orient, body_pose, transl))

    def params(self, feat_norm: torch.Tensor):
        """Normalised features -> (global_orient, body_pose, transl) axis-angle."""
        return self.codec.decode(self.feat_norm.inverse(feat_norm))

    # ---- latents -------------------------------------------------------------------------------------------------
    def normalise_latent(self, z: torch.Tensor) -> torch.Tensor:
        return (z - self.latent_mean) / self.latent_std

    def denormalise_latent(self, z: torch.Tensor) -> torch.Tensor:
        return z * self.latent_std + self.latent_mean

    def stats(self) -> dict[str, torch.Tensor]:
        return {
            "feature_mean": self.feat_norm.mean,
            "feature_std": self.feat_norm.std,
            "latent_mean": self.latent_mean,
            "latent_std": self.latent_std,
        }

    @torch.no_grad()
    def load_stats(self, stats: dict[str, torch.Tensor]) -> None:
        own = self.stats()
        for k, v in own.items():
            if k not in stats:
                raise KeyError(f"statistics {k!r} missing")
            if tuple(stats[k].shape) != tuple(v.shape):
                raise ValueError(f"statistics {k!r} has shape {tuple(stats[k].shape)}, expected {tuple(v.shape)}")
            v.copy_(stats[k])

    def weights(self) -> dict[str, torch.Tensor]:
        """Network weights without the statistics buffers."""
        skip = {"feat_norm.mean", "feat_norm.std", "latent_mean", "latent_std"}
        return {k: v for k, v in self.state_dict().items() if k not in skip}
