"""Inference: one canonical window (`window.WindowInputs`) -> K sampled wearer motions, their mean and spread.

No ROS here. `Estimator.from_checkpoint(path=None)` loads the shipped checkpoint (seeme_ros/checkpoints/default).
Everything returned is in the window's canonical frame; `window.window_to_world` maps a sequence back to the world.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import roma
import torch

from seeme_ros.body.fk import BuiltinSkeleton
from seeme_ros.body.params import NUM_BETAS, SmplSequence
from seeme_ros.body.rotations import aa_to_mat, mat_to_aa
from seeme_ros.model import SeeMe
from seeme_ros.model.checkpoint import DEFAULT_CHECKPOINT, checkpoint_id, load_checkpoint
from seeme_ros.model.denoiser import ConditionInputs
from seeme_ros.model.diffusion import LatentDiffusion
from seeme_ros.window import WindowInputs


@dataclass
class SmplSamples:
    """K SMPL sequences as stacked arrays (canonical frame)."""

    global_orient: np.ndarray  # (K, F, 3)
    body_pose: np.ndarray  # (K, F, 23, 3)
    transl: np.ndarray  # (K, F, 3)
    betas: np.ndarray  # (10,)

    def __len__(self) -> int:
        return int(self.global_orient.shape[0])

    def sequence(self, k: int) -> SmplSequence:
        return SmplSequence(self.global_orient[k], self.body_pose[k], self.transl[k], self.betas.copy())


@dataclass
class Estimate:
    samples: SmplSamples
    joints: np.ndarray  # (K, F, 24, 3)
    mean: SmplSequence  # F frames: mean translation, chordal-mean rotations
    mean_joints: np.ndarray  # (F, 24, 3): mean of the samples' joint positions
    joint_std: np.ndarray  # (F, 24): RMS distance of the samples' joints to mean_joints; shape (0, 24) when K == 1
    latent: np.ndarray  # (K, D) raw VAE latents (same space as encode_motion), D = latent_tokens * latent_dim
    used_interactee: bool
    used_scene: bool
    used_camera: bool = False


def chordal_mean(rotmats: torch.Tensor, dim: int = 0) -> torch.Tensor:
    """Rotation average minimising the chordal (Frobenius) distance: projection of the arithmetic mean onto SO(3)."""
    return roma.special_procrustes(rotmats.mean(dim=dim))


class Estimator:
    def __init__(self, model: SeeMe, metadata: dict | None = None, device="cpu", body_model=None, ckpt_id: str = ""):
        if model.denoiser is None:
            raise ValueError("Estimator needs a model with a denoiser (a 'full' checkpoint)")
        self.model = model.to(device).eval()
        self.cfg = model.cfg
        self.window_cfg = model.cfg.window
        self.metadata = metadata or {}
        self.device = torch.device(device)
        self.body_model = BuiltinSkeleton() if body_model is None else body_model
        self.checkpoint_id = ckpt_id
        self.diffusion = LatentDiffusion(model.cfg.diffusion)
        self.wearer_betas = np.zeros(NUM_BETAS, np.float32)  # used when estimate() gets no betas
        self.latent_size = model.cfg.vae.latent_tokens * model.cfg.vae.latent_dim

    @classmethod
    def from_checkpoint(cls, path=None, device="cpu", body_model=None) -> Estimator:
        """Load a 'full' checkpoint directory; path=None loads the shipped default checkpoint."""
        d = Path(DEFAULT_CHECKPOINT if path is None else path)
        model, meta = load_checkpoint(d, require_denoiser=True, device=device)
        return cls(model, meta, device=device, body_model=body_model, ckpt_id=checkpoint_id(d))

    # ---- conditions ----------------------------------------------------------------------------------------------
    def _interactee_latent(self, seq: SmplSequence) -> torch.Tensor:
        """(1, L, Dz) normalised posterior mean of an interactee window."""
        dev = self.device
        feat = self.model.features(
            torch.as_tensor(seq.global_orient, device=dev),
            torch.as_tensor(seq.body_pose, device=dev),
            torch.as_tensor(seq.transl, device=dev),
        )
        mu, _ = self.model.vae.encode(feat[None])
        return self.model.normalise_latent(mu)

    def _conditions(self, win: WindowInputs, use_interactee: bool, use_scene: bool, use_camera: bool = True):
        dcfg = self.cfg.denoiser
        F = self.window_cfg.frames
        cond = ConditionInputs()
        used = {"interactee": False, "scene": False, "camera": False}
        if dcfg.use_interactee and use_interactee and win.interactee is not None:
            if len(win.interactee) != F:
                raise ValueError(f"window interactee has {len(win.interactee)} frames, the model expects {F}")
            cond.interactee = self._interactee_latent(win.interactee)
            used["interactee"] = True
        if dcfg.use_scene and use_scene and win.scene is not None:
            pts = np.asarray(win.scene, np.float32)
            if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
                raise ValueError(f"window scene has shape {pts.shape}, expected (N, 3)")
            cond.scene = torch.as_tensor(pts, device=self.device)[None]
            used["scene"] = True
        if self.window_cfg.use_camera_trajectory and use_camera and win.camera is not None:
            cam = np.asarray(win.camera, np.float32)
            if cam.shape != (F, 9):
                raise ValueError(f"window camera has shape {cam.shape}, expected ({F}, 9)")
            cond.camera = torch.as_tensor(cam, device=self.device)[None]
            used["camera"] = True
        return cond, used

    # ---- inference -----------------------------------------------------------------------------------------------
    @torch.inference_mode()
    def estimate(
        self,
        win: WindowInputs,
        num_samples: int = 1,
        steps: int = 20,
        guidance: float = 1.0,
        seed: int = 0,
        warm_start: np.ndarray | None = None,
        warm_strength: float = 0.5,
        use_interactee: bool = True,
        use_scene: bool = True,
        use_camera: bool = True,
        betas: np.ndarray | None = None,
    ) -> Estimate:
        """Sample `num_samples` wearer motions for one window (deterministic for a given seed).

        guidance: classifier-free guidance scale (1.0 = off; > 1 doubles the denoiser batch). warm_start: a (D,) raw
        latent (e.g. `encode_motion` of the previous estimate moved into this window) to start DDIM from at strength
        `warm_strength` (SDEdit). use_interactee / use_scene / use_camera = False ablate a condition (null token; the
        camera only matters for models trained with it). betas: the
        wearer's shape for FK (default `self.wearer_betas`)."""
        if num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {num_samples}")
        K, L, Dz = num_samples, self.cfg.vae.latent_tokens, self.cfg.vae.latent_dim
        model = self.model
        cond, used = self._conditions(win, use_interactee, use_scene, use_camera)
        tokens = model.denoiser.encode_conditions(cond, 1)
        uncond = model.denoiser.encode_conditions(ConditionInputs(), 1) if guidance != 1.0 else None

        def eps_fn(x, t):
            if uncond is None:
                return model.denoiser(x, t, tokens.expand(x.shape[0], -1, -1))
            both = torch.cat([tokens.expand(K, -1, -1), uncond.expand(K, -1, -1)], dim=0)
            e_c, e_u = model.denoiser(torch.cat([x, x], 0), t, both).chunk(2)
            return e_u + guidance * (e_c - e_u)

        gen = torch.Generator().manual_seed(int(seed))
        noise = torch.randn((K, L, Dz), generator=gen).to(self.device)
        warm = None
        if warm_start is not None:
            w = torch.as_tensor(np.asarray(warm_start, np.float32), device=self.device)
            if w.numel() != L * Dz:
                raise ValueError(f"warm_start has {w.numel()} values, the latent has {L * Dz}")
            warm = model.normalise_latent(w.reshape(1, L, Dz))
        z = self.diffusion.sample(eps_fn, noise, steps, warm_start=warm, strength=warm_strength, generator=gen)
        z = model.denormalise_latent(z)
        feat = model.vae.decode(z)
        go, bp, tr = model.params(feat)
        return self._package(go, bp, tr, z, used, betas)

    def _package(self, go, bp, tr, z, used, betas) -> Estimate:
        K = go.shape[0]
        b = np.asarray(self.wearer_betas if betas is None else betas, np.float32).reshape(NUM_BETAS)
        bt = torch.as_tensor(b, device=go.device)
        joints, _ = self.body_model.forward(go, bp, tr, bt)
        rot = aa_to_mat(torch.cat([go.unsqueeze(-2), bp], dim=-2))  # (K, F, 24, 3, 3)
        mean_aa = mat_to_aa(chordal_mean(rot, dim=0)) if K > 1 else mat_to_aa(rot[0])
        mean_tr = tr.mean(0)
        mean_j = joints.mean(0)
        std = ((joints - mean_j).pow(2).sum(-1).mean(0).sqrt()) if K > 1 else joints.new_zeros((0, 24))
        mean_seq = SmplSequence(
            mean_aa[:, 0].cpu().numpy(), mean_aa[:, 1:].cpu().numpy(), mean_tr.cpu().numpy(), b.copy()
        )
        return Estimate(
            samples=SmplSamples(go.cpu().numpy(), bp.cpu().numpy(), tr.cpu().numpy(), b.copy()),
            joints=joints.float().cpu().numpy(),
            mean=mean_seq,
            mean_joints=mean_j.float().cpu().numpy(),
            joint_std=std.float().cpu().numpy(),
            latent=z.reshape(K, -1).float().cpu().numpy(),
            used_interactee=used["interactee"],
            used_scene=used["scene"],
            used_camera=used["camera"],
        )

    @torch.inference_mode()
    def encode_motion(self, seq_canonical: SmplSequence) -> np.ndarray:
        """Posterior-mean VAE latent (D,) of an F-frame canonical motion (for warm starts between windows)."""
        F = self.window_cfg.frames
        if len(seq_canonical) != F:
            raise ValueError(f"encode_motion: {len(seq_canonical)} frames, the model expects {F}")
        dev = self.device
        feat = self.model.features(
            torch.as_tensor(seq_canonical.global_orient, device=dev),
            torch.as_tensor(seq_canonical.body_pose, device=dev),
            torch.as_tensor(seq_canonical.transl, device=dev),
        )
        mu, _ = self.model.vae.encode(feat[None])
        return mu.reshape(-1).float().cpu().numpy()
