"""The training losses, one ``nn.Module`` per stage (so DistributedDataParallel wraps the loss with its model):
``VAEObjective`` (feature reconstruction, FK joints, pelvis translation, KL) and ``DenoiserObjective``
(epsilon-prediction MSE on normalised latents with per-sample condition dropout), plus the frozen VAE's latents of a
whole window set (``encode_windowset``) that the denoiser stage trains on."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from seeme_ros.body.chain import kinematic_chain
from seeme_ros.body.fk import BuiltinSkeleton
from seeme_ros.data.windows import WindowSet
from seeme_ros.model import SeeMe
from seeme_ros.model.denoiser import ConditionInputs
from seeme_ros.model.diffusion import LatentDiffusion
from seeme_ros.model.vae import kl_divergence
from seeme_ros.train.config import CondDropoutConfig, LossConfig


def fk_from_rotmats(local_rots: torch.Tensor, transl: torch.Tensor, betas: torch.Tensor) -> torch.Tensor:
    """Built-in skeleton FK on local rotation matrices (B, F, 24, 3, 3), transl (B, F, 3), betas (B, 10)."""
    rest = BuiltinSkeleton().rest_joints(betas)[:, None].expand(-1, local_rots.shape[1], -1, -1)
    joints, _ = kinematic_chain(local_rots, rest)
    return joints + transl.unsqueeze(-2)


class VAEObjective(nn.Module):
    """Feature reconstruction + FK joints (pelvis-aligned) + pelvis translation + KL."""

    def __init__(self, model: SeeMe, loss: LossConfig):
        super().__init__()
        self.model = model
        self.loss = loss

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        m, lc = self.model, self.loss
        feat = m.features(batch["orient"], batch["pose"], batch["transl"])
        rec, mu, logvar = m.vae(feat, sample=True)
        rec = rec.float()
        raw = m.feat_norm.inverse(rec)
        joints = fk_from_rotmats(m.codec.rotmats(raw), raw[..., -3:], batch["betas"])
        with torch.no_grad():
            gt_rot = m.codec.rotmats(m.codec.encode(batch["orient"], batch["pose"], batch["transl"]))
            gt = fk_from_rotmats(gt_rot, batch["transl"], batch["betas"])
        beta = lc.smooth_beta
        l_feat = F.smooth_l1_loss(rec, feat, beta=1.0)
        l_joints = F.smooth_l1_loss(joints - joints[..., :1, :], gt - gt[..., :1, :], beta=beta)
        l_transl = F.smooth_l1_loss(joints[..., 0, :], gt[..., 0, :], beta=beta)
        l_kl = kl_divergence(mu.float(), logvar.float())
        total = lc.feature * l_feat + lc.joints * l_joints + lc.transl * l_transl + lc.kl * l_kl
        return {"loss": total, "feature": l_feat, "joints": l_joints, "transl": l_transl, "kl": l_kl}


class DenoiserObjective(nn.Module):
    """Epsilon-prediction MSE on normalised latents, with per-sample condition dropout."""

    def __init__(self, model: SeeMe, diffusion: LatentDiffusion, drop: CondDropoutConfig):
        super().__init__()
        self.model = model
        self.diffusion = diffusion
        self.drop = drop

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        m, d = self.model, self.drop
        B = batch["orient"].shape[0]
        dev = batch["orient"].device
        with torch.no_grad():
            if "z_mu" in batch:  # precomputed by the frozen VAE
                mu, mu_i, logvar_i = batch["z_mu"], batch["i_mu"], batch["i_logvar"]
            else:
                mu, _ = m.vae.encode(m.features(batch["orient"], batch["pose"], batch["transl"]))
                mu_i, logvar_i = m.vae.encode(m.features(batch["i_orient"], batch["i_pose"], batch["i_transl"]))
            z0 = m.normalise_latent(mu.float())
            z_i = mu_i.float() + torch.randn_like(mu_i.float()) * torch.exp(0.5 * logvar_i.float())
            z_i = m.normalise_latent(z_i)  # the public code conditions on a posterior sample
        keep_all = torch.rand(B, device=dev) >= d.all
        keep = {
            "interactee": batch["i_present"].bool() & (torch.rand(B, device=dev) >= d.interactee) & keep_all,
            "scene": batch["has_scene"].bool() & (torch.rand(B, device=dev) >= d.scene) & keep_all,
            "camera": (torch.rand(B, device=dev) >= d.camera) & keep_all,
        }
        cond = ConditionInputs(interactee=z_i, scene=batch["scene"], camera=batch["camera"], keep=keep)
        tokens = m.denoiser.encode_conditions(cond, B)
        noise = torch.randn_like(z0)
        t = torch.randint(0, self.diffusion.cfg.train_steps, (B,), device=dev)
        zt = self.diffusion.add_noise(z0, noise, t)
        eps = m.denoiser(zt, t, tokens).float()
        loss = F.mse_loss(eps, noise)
        return {"loss": loss}


@torch.no_grad()
def encode_windowset(model: SeeMe, ws: WindowSet, device, chunk: int = 256) -> dict[str, torch.Tensor]:
    """Posterior mean / log-variance of every wearer and interactee (all variants) window (CPU tensors)."""

    def enc(orient, pose, transl):
        mus, lvs = [], []
        for i in range(0, orient.shape[0], chunk):
            sl = slice(i, i + chunk)
            f = model.features(*(torch.as_tensor(a[sl], device=device) for a in (orient, pose, transl)))
            mu, lv = model.vae.encode(f)
            mus.append(mu.float().cpu())
            lvs.append(lv.float().cpu())
        return torch.cat(mus), torch.cat(lvs)

    wearer_mu, _ = enc(ws.wearer_orient, ws.wearer_pose, ws.wearer_transl)
    inter = [enc(ws.inter_orient[v], ws.inter_pose[v], ws.inter_transl[v]) for v in range(ws.variants)]
    return {
        "wearer_mu": wearer_mu,
        "inter_mu": torch.stack([m for m, _ in inter]),
        "inter_logvar": torch.stack([lv for _, lv in inter]),
    }
