"""Latent diffusion schedule: DDPM for training (noising), DDIM for sampling, both from diffusers.

The schedulers hold no model: training calls `add_noise`; sampling calls `sample(eps_fn, ...)`, which runs DDIM from
pure noise, or, for a warm start, from the warm latent noised to an intermediate timestep (SDEdit): with strength s in
(0, 1], the last round(s * steps) of the `steps` DDIM timesteps are run. The result is the last step's clean
prediction (x0), not its noised prev_sample.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch
from diffusers import DDIMScheduler, DDPMScheduler


@dataclass(frozen=True)
class DiffusionConfig:
    train_steps: int = 1000
    beta_start: float = 0.00085
    beta_end: float = 0.012
    beta_schedule: Literal["scaled_linear", "linear", "squaredcos_cap_v2"] = "scaled_linear"
    prediction_type: Literal["epsilon"] = "epsilon"
    sample_steps: int = 20  # default sampling steps at inference
    eta: float = 0.0  # DDIM stochasticity (0 = deterministic DDIM)
    # "ddim": an epsilon-prediction denoiser sampled by DDIM (guidance = classifier-free, two batches);
    # "lcm": a latent consistency model distilled from one (train/distill.py): multistep consistency sampling on the
    # teacher's `lcm_origin_steps`-step DDIM grid, the guidance scale an input of the network (one batch)
    sampler: Literal["ddim", "lcm"] = "ddim"
    lcm_origin_steps: int = 50


def _kwargs(cfg: DiffusionConfig) -> dict:
    return dict(
        num_train_timesteps=cfg.train_steps,
        beta_start=cfg.beta_start,
        beta_end=cfg.beta_end,
        beta_schedule=cfg.beta_schedule,
        prediction_type=cfg.prediction_type,
        clip_sample=False,
    )


class LatentDiffusion:
    def __init__(self, cfg: DiffusionConfig):
        self.cfg = cfg
        self.ddpm = DDPMScheduler(**_kwargs(cfg))
        # MLD / Stable Diffusion DDIM settings: "leading" spacing with offset 1, final alpha from the first step
        self.ddim = DDIMScheduler(**_kwargs(cfg), set_alpha_to_one=False, steps_offset=1, timestep_spacing="leading")

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return self.ddpm.add_noise(x0, noise, t)

    def sample_timesteps(self, batch: int, generator: torch.Generator | None = None, device="cpu") -> torch.Tensor:
        return torch.randint(0, self.cfg.train_steps, (batch,), generator=generator).to(device)

    def timesteps(self, steps: int, strength: float = 1.0) -> torch.Tensor:
        """DDIM timesteps (descending) for `steps` steps; with strength < 1 only the last round(strength * steps)."""
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        if not 0.0 < strength <= 1.0:
            raise ValueError(f"warm-start strength must be in (0, 1], got {strength}")
        self.ddim.set_timesteps(steps)
        n = max(1, int(round(strength * steps)))
        return self.ddim.timesteps[steps - n :]

    @torch.no_grad()
    def sample(
        self,
        eps_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        noise: torch.Tensor,
        steps: int,
        warm_start: torch.Tensor | None = None,
        strength: float = 1.0,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Run DDIM. eps_fn(x_t, t) -> predicted noise. `noise` is the initial Gaussian draw (B, ...). With
        `warm_start` (broadcastable to noise) the chain starts from add_noise(warm_start, noise, t_start)."""
        ts = self.timesteps(steps, strength if warm_start is not None else 1.0)
        if warm_start is not None:
            x = self.ddpm.add_noise(warm_start.expand_as(noise), noise, ts[:1].expand(noise.shape[0]))
        else:
            x = noise  # init_noise_sigma is 1 for DDIM
        for i, t in enumerate(ts):
            eps = eps_fn(x, t)
            out = self.ddim.step(eps, t, x, eta=self.cfg.eta, generator=generator)
            # the last step returns the clean prediction: with set_alpha_to_one=False, prev_sample would still carry
            # sqrt(1 - alphas_cumprod[0]) ~ 0.03 of noise (the "final alpha" of the first training step)
            x = out.pred_original_sample if i == len(ts) - 1 else out.prev_sample
        return x
