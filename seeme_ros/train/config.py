"""The train config (``TrainConfig`` and its parts, loaded from config/train/<stage>.yaml with
``config.load_dataclass``) and the model config of the denoiser stage (``denoiser_model_config``)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

from seeme_ros.config import ConfigError
from seeme_ros.data.windows import DataConfig, RealMotionMix
from seeme_ros.model import ModelConfig


@dataclass(frozen=True)
class OptimConfig:
    lr: float = 1e-4
    weight_decay: float = 0.0
    batch_size: int = 64
    steps: int = 2000
    warmup_steps: int = 100
    min_lr_ratio: float = 0.1  # cosine decay to lr * min_lr_ratio
    grad_clip: float = 1.0


@dataclass(frozen=True)
class LossConfig:
    """VAE losses (SmoothL1 with `smooth_beta`, metres for joints / translation) and the KL weight."""

    feature: float = 1.0
    joints: float = 1.0
    transl: float = 1.0
    kl: float = 1e-4
    smooth_beta: float = 0.01


@dataclass(frozen=True)
class CondDropoutConfig:
    """Per-sample condition dropout in denoiser training (learned null tokens); `all` drops every condition."""

    interactee: float = 0.1
    scene: float = 0.1
    camera: float = 0.1
    all: float = 0.1


@dataclass(frozen=True)
class LogConfig:
    log_every: int = 50
    val_every: int = 500
    ckpt_every: int = 500
    val_windows: int = 128
    val_steps: int = 20  # DDIM steps of the denoiser validation


@dataclass(frozen=True)
class TrainConfig:
    stage: Literal["vae", "denoiser"]
    model: str = "default"  # model config; denoiser stage: "" = the VAE checkpoint's (`denoiser_model_config`)
    vae_dir: str = ""  # denoiser stage: directory of the trained VAE
    init_dir: str = ""  # fine-tune: start the trained part from this checkpoint (statistics are refit)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    cond_dropout: CondDropoutConfig = field(default_factory=CondDropoutConfig)
    log: LogConfig = field(default_factory=LogConfig)
    amp: bool = True  # CUDA autocast (bf16); ignored on CPU
    num_workers: int = 0


def denoiser_model_config(vae_cfg: ModelConfig, name: str) -> ModelConfig:
    """The model config of the denoiser stage: the VAE checkpoint's, or `name` (e.g. a variant with the headset
    trajectory or another scene encoder) when its VAE-relevant parts (window frames / fps, features, vae) match."""
    if not name:
        return vae_cfg
    cfg = ModelConfig.load(name)
    mism = [
        k
        for k, a, b in (
            ("window.frames", cfg.window.frames, vae_cfg.window.frames),
            ("window.fps", cfg.window.fps, vae_cfg.window.fps),
            ("features", cfg.features, vae_cfg.features),
            ("vae", cfg.vae, vae_cfg.vae),
        )
        if a != b
    ]
    if mism:
        raise ConfigError(f"model config {name!r} does not match the VAE checkpoint in: {', '.join(mism)}")
    return cfg


def add_real_motion_arguments(p) -> None:
    """--real-fraction / --real-datasets (data.real_motion) of `seeme-train <stage>` and `seeme-train distill`."""
    p.add_argument("--real-fraction", type=float, help="share of real-motion episodes (data.real_motion.fraction)")
    p.add_argument("--real-datasets", help="comma-separated motion-cache datasets (data.real_motion.datasets)")


def real_motion_flags(real: RealMotionMix, args, overrides: dict) -> RealMotionMix:
    """`real` with the command line's --real-fraction / --real-datasets applied (recorded in `overrides`)."""
    if args.real_fraction is not None:
        if not 0.0 <= args.real_fraction <= 1.0:
            raise ConfigError(f"--real-fraction must be in [0, 1], got {args.real_fraction}")
        overrides["data.real_motion.fraction"] = args.real_fraction
        real = replace(real, fraction=args.real_fraction)
    if args.real_datasets is not None:
        names = tuple(n for n in args.real_datasets.split(",") if n)
        overrides["data.real_motion.datasets"] = list(names)
        real = replace(real, datasets=names)
    return real
