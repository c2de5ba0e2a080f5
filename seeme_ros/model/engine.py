"""Inference engines: the networks of a window as a few pure functions on numpy arrays.

The estimator (model/estimator.py) calls, per window: `encode` (a motion window -> raw VAE posterior mean: the
interactee, or a warm start), the condition encoders (`condition_token`: interactee latent / scene points / headset
trajectory -> tokens, each with its type embedding; `null_token` for an absent one), `denoise` once per sampling step,
and `decode` (normalised latents -> the samples' local joint rotations and root translations, and their
chordal-mean rotations). The sampler math between the steps is numpy (model/sampling.py).

Two engines implement the same functions from the same `nn.Module` wrappers below:
  - `TorchNets`: eager PyTorch (training, fallback, any device);
  - `OnnxNets` (model/onnx_engine.py): the wrappers exported to ONNX and run by onnxruntime, which releases the GIL
    for the whole call instead of between every tiny op.
"""

from __future__ import annotations

import numpy as np
import roma
import torch
from torch import nn

from seeme_ros.model import SeeMe
from seeme_ros.model.features import NUM_ROT

ENGINES = ("torch", "onnx")
POLAR_ITERS = 4  # enough for the means of K nearby samples (measured); the rest go to body.rotations.nearest_rotation


# ---- the graphs (nn.Module wrappers shared by both engines) -------------------------------------------------------


class EncodeGraph(nn.Module):
    """global_orient (B, F, 3), body_pose (B, F, 23, 3), transl (B, F, 3) -> raw VAE posterior mean (B, L, Dz)."""

    def __init__(self, model: SeeMe):
        super().__init__()
        self.model = model

    def forward(self, global_orient, body_pose, transl):
        return self.model.vae.encode(self.model.features(global_orient, body_pose, transl))[0]


class InteracteeGraph(nn.Module):
    """Raw interactee latent (B, L, Dz) -> its condition tokens (B, L, d) (normalised, projected, typed)."""

    def __init__(self, model: SeeMe):
        super().__init__()
        self.model = model

    def forward(self, mu):
        den = self.model.denoiser
        return den.interactee_proj(self.model.normalise_latent(mu)) + den.type_emb["interactee"]


class SceneGraph(nn.Module):
    """Canonical scene points (B, N, 3) -> the scene token (B, 1, d)."""

    def __init__(self, model: SeeMe):
        super().__init__()
        self.model = model

    def forward(self, points):
        den = self.model.denoiser
        return den.scene_encoder(points) + den.type_emb["scene"]


class CameraGraph(nn.Module):
    """Canonical headset trajectory (B, F, 9) -> the camera token (B, 1, d)."""

    def __init__(self, model: SeeMe):
        super().__init__()
        self.model = model

    def forward(self, camera):
        den = self.model.denoiser
        return den.camera_mlp(camera).unsqueeze(1) + den.type_emb["camera"]


class DenoiseGraph(nn.Module):
    """z_t (B, L, Dz), t (B,) int64, condition tokens (B, C, d)[, guidance (B,)] -> predicted noise (B, L, Dz)."""

    def __init__(self, model: SeeMe):
        super().__init__()
        self.model = model

    def forward(self, z_t, t, cond, guidance=None):
        return self.model.denoiser(z_t, t, cond, guidance)


class DecodeGraph(nn.Module):
    """Normalised latents of B samples (B, L, Dz) -> the samples' local rotation matrices (B, F, 24, 3, 3) (root
    first) and root translations (B, F, 3), and their chordal-mean local rotations (F, 24, 3, 3) (``polar`` of the mean
    matrix), the published point estimate. Axis-angle and forward kinematics are left to the caller
    (``model.estimator``, numpy): only the mean's axis-angle is needed per window, and onnxruntime's MatMul on
    thousands of 3x3 matrices (the FK chain) is slower than numpy's (measured: 2.8 vs 1.2 ms for 5 x 60 frames)."""

    def __init__(self, model: SeeMe):
        super().__init__()
        self.model = model

    def forward(self, z):
        m = self.model
        raw = m.feat_norm.inverse(m.vae.decode(m.denormalise_latent(z)))
        # codec.rotmats on a flat (B * F * 24, rot_dim) batch: the exporter traces the shape arithmetic of the
        # batched helpers as constants; -1 keeps the batch size dynamic
        rd, F = m.codec.rot_dim, m.cfg.window.frames
        flat = raw[..., : NUM_ROT * rd].reshape(-1, rd)
        if m.codec.cfg.rotation == "6d":
            rot = roma.special_gramschmidt(flat.reshape(-1, 2, 3).transpose(-1, -2), epsilon=1e-8)
        else:
            rot = roma.rotvec_to_rotmat(flat)
        rot = rot.reshape(-1, F, NUM_ROT, 3, 3)
        return rot, raw[..., -3:], polar(rot.mean(0))


def _cross(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    u0, u1, u2 = u[..., 0], u[..., 1], u[..., 2]
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    return torch.stack([u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0], -1)


def polar(m: torch.Tensor, iters: int = POLAR_ITERS) -> torch.Tensor:
    """The rotation nearest (Frobenius) to each 3x3 matrix (..., 3, 3), the chordal mean's projection, by Newton's
    polar iteration X <- (X + X^-T) / 2 with X^-T from cofactors (elementwise ops only: it exports to ONNX, which has
    no SVD). Quadratic convergence for the means of nearby rotations; a near-singular or reflected mean (samples
    spread over more than ~90 degrees) does not converge: ``unconverged`` finds those and
    ``body.rotations.nearest_rotation`` repairs them."""
    x = m
    for _ in range(iters):
        a, b, c = x[..., 0, :], x[..., 1, :], x[..., 2, :]  # rows; the rows of cof(X) are cross products of rows
        cof = torch.stack([_cross(b, c), _cross(c, a), _cross(a, b)], -2)
        det = (a * cof[..., 0, :]).sum(-1)
        det = torch.where(det.abs() < 1e-6, torch.ones_like(det), det)
        x = 0.5 * (x + cof / det[..., None, None])
    return x


def unconverged(x: np.ndarray, tol: float = 1e-4) -> np.ndarray:
    """(...,) mask of the matrices of ``polar``'s output that are not rotations (float32 tolerance)."""
    err = np.abs(np.swapaxes(x, -1, -2) @ x - np.eye(3, dtype=x.dtype)).max((-1, -2))
    return (err > tol) | (np.linalg.det(x) < 0)


def condition_graph(model: SeeMe, name: str) -> nn.Module:
    return {"interactee": InteracteeGraph, "scene": SceneGraph, "camera": CameraGraph}[name](model)


def null_tokens(model: SeeMe) -> dict[str, np.ndarray]:
    """Per condition the (1, n, d) tokens of an absent condition: its learned null token(s) plus its type embedding."""
    den = model.denoiser
    with torch.no_grad():
        return {c: (den.null[c] + den.type_emb[c]).unsqueeze(0).float().cpu().numpy() for c in den.conditions}


# ---- eager engine --------------------------------------------------------------------------------------------------


class TorchNets:
    """The graphs run eagerly in PyTorch (numpy in, numpy out)."""

    name = "torch"

    def __init__(self, model: SeeMe, device="cpu"):
        self.model = model
        self.device = torch.device(device)
        self.guided_input = model.cfg.denoiser.guidance_embedding
        self._encode = EncodeGraph(model)
        self._cond = {c: condition_graph(model, c) for c in model.denoiser.conditions}
        self._denoise = DenoiseGraph(model)
        self._decode = DecodeGraph(model)

    def _t(self, x) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device)

    @staticmethod
    def _np(x: torch.Tensor) -> np.ndarray:
        return x.float().cpu().numpy()

    @torch.inference_mode()
    def encode(self, global_orient, body_pose, transl) -> np.ndarray:
        return self._np(self._encode(self._t(global_orient), self._t(body_pose), self._t(transl)))

    @torch.inference_mode()
    def condition_token(self, name: str, raw: np.ndarray) -> np.ndarray:
        return self._np(self._cond[name](self._t(raw)))

    def null_token(self, name: str) -> np.ndarray:
        return null_tokens(self.model)[name]  # read live: the weights may be training

    @torch.inference_mode()
    def denoise(self, z, t, cond, guidance=None) -> np.ndarray:
        w = None if guidance is None else self._t(guidance)
        return self._np(self._denoise(self._t(z), self._t(t), self._t(cond), w))

    @torch.inference_mode()
    def decode(self, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(self._np(x) for x in self._decode(self._t(z)))
