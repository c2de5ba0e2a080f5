"""The per-step sampler math in numpy, shared by both inference engines (model/engine.py).

The networks (torch eager or onnxruntime graphs) only predict noise; the DDIM update and the consistency-model update
(LCM, Luo et al. 2023; MotionLCM, Dai et al. 2024) are a few multiply-adds on a (K, L, Dz) latent, done here in numpy
so that an onnxruntime engine holds the GIL only for microseconds between graph calls. The schedule (alphas_cumprod,
DDIM timesteps) comes from diffusers (`LatentDiffusion`), so the numbers are those of `LatentDiffusion.sample`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from seeme_ros.model.diffusion import DiffusionConfig, LatentDiffusion

SIGMA_DATA = 0.5  # LCM boundary-condition constants (diffusers LCMScheduler defaults)
TIMESTEP_SCALING = 10.0


def consistency_boundary(t: int | np.ndarray):
    """LCM's c_skip(t), c_out(t): f(x, t) = c_skip x + c_out x0_pred, so that f(x, 0) = x."""
    s = np.asarray(t, np.float64) * TIMESTEP_SCALING
    return SIGMA_DATA**2 / (s**2 + SIGMA_DATA**2), s / np.sqrt(s**2 + SIGMA_DATA**2)


def lcm_origin_timesteps(cfg: DiffusionConfig) -> np.ndarray:
    """The teacher's DDIM grid the student was distilled on, ascending: k - 1, 2k - 1, ..., train_steps - 1."""
    k = cfg.train_steps // cfg.lcm_origin_steps
    return np.arange(1, cfg.lcm_origin_steps + 1) * k - 1


def lcm_timesteps(cfg: DiffusionConfig, steps: int) -> np.ndarray:
    """`steps` timesteps (descending) picked evenly from the origin grid, starting at the noisiest one."""
    n = cfg.lcm_origin_steps
    if not 1 <= steps <= n:
        raise ValueError(f"consistency sampling takes 1..{n} steps, got {steps}")
    idx = np.floor(np.linspace(0, n, steps, endpoint=False)).astype(int)
    return lcm_origin_timesteps(cfg)[::-1][idx]


class NumpySampler:
    """DDIM or multistep consistency sampling over a `denoise(x, t) -> eps` callable on numpy arrays."""

    def __init__(self, cfg: DiffusionConfig):
        self.cfg = cfg
        self.diffusion = LatentDiffusion(cfg)
        self.alphas = self.diffusion.ddpm.alphas_cumprod.double().numpy()
        self.final_alpha = float(self.alphas[0])  # set_alpha_to_one=False (see diffusion.py)
        self._plans: dict[tuple, np.ndarray] = {}

    def timesteps(self, steps: int, strength: float = 1.0) -> np.ndarray:
        if not 0.0 < strength <= 1.0:
            raise ValueError(f"warm-start strength must be in (0, 1], got {strength}")
        key = (steps, strength)
        if key not in self._plans:
            if self.cfg.sampler == "lcm":
                ts = lcm_timesteps(self.cfg, steps)
                ts = ts[steps - max(1, int(round(strength * steps))) :]
            else:
                ts = self.diffusion.timesteps(steps, strength).numpy()
            self._plans[key] = np.asarray(ts, np.int64)
        return self._plans[key]

    def add_noise(self, x0: np.ndarray, noise: np.ndarray, t: int) -> np.ndarray:
        a = self.alphas[t]
        return (np.sqrt(a) * x0 + np.sqrt(1.0 - a) * noise).astype(np.float32)

    def run(
        self,
        denoise: Callable[[np.ndarray, int], np.ndarray],
        noise: np.ndarray,
        steps: int,
        warm_start: np.ndarray | None = None,
        strength: float = 1.0,
        generator: torch.Generator | None = None,
    ) -> np.ndarray:
        """The clean latent (K, L, Dz) from the initial draw `noise`; `warm_start` (broadcastable) is noised to the
        first timestep of the last round(strength * steps) steps (SDEdit). Fresh noise (consistency re-noising, DDIM
        with eta > 0) comes from `generator`, drawn as torch.randn, so a seed means the same thing in both engines."""
        ts = self.timesteps(steps, strength if warm_start is not None else 1.0)
        x = noise.astype(np.float32)
        if warm_start is not None:
            x = self.add_noise(np.broadcast_to(warm_start, noise.shape), noise, int(ts[0]))
        lcm = self.cfg.sampler == "lcm"
        n = len(ts)
        T = self.cfg.train_steps
        for i, t in enumerate(ts):
            t = int(t)
            eps = denoise(x, t)
            a_t = self.alphas[t]
            x0 = (x - np.sqrt(1.0 - a_t) * eps) / np.sqrt(a_t)
            if lcm:
                c_skip, c_out = consistency_boundary(t)
                x0 = c_skip * x + c_out * x0
                if i == n - 1:
                    return x0.astype(np.float32)
                x = self.add_noise(x0, _randn(x.shape, generator), int(ts[i + 1]))
                continue
            if i == n - 1:  # DDIM: the last step returns the clean prediction (see LatentDiffusion.sample)
                return x0.astype(np.float32)
            t_prev = t - T // steps
            a_prev = self.alphas[t_prev] if t_prev >= 0 else self.final_alpha
            std = 0.0
            if self.cfg.eta > 0:
                var = (1 - a_prev) / (1 - a_t) * (1 - a_t / a_prev)
                std = self.cfg.eta * np.sqrt(var)
            x = np.sqrt(a_prev) * x0 + np.sqrt(1.0 - a_prev - std**2) * eps
            if std > 0:
                x = x + std * _randn(x.shape, generator)
            x = x.astype(np.float32)
        raise AssertionError("unreachable")


def _randn(shape, generator) -> np.ndarray:
    return torch.randn(tuple(shape), generator=generator).numpy()
