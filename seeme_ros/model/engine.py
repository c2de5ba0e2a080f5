"""Inference engines: the networks of a window as a few pure functions on numpy arrays.

The estimator (model/estimator.py) calls, per window: `encode` (a motion window -> raw VAE posterior mean: the
interactee, or a warm start), the condition encoders (`condition_token`: interactee latent / scene points / headset
trajectory -> tokens, each with its type embedding; `null_token` for an absent one), `denoise` once per sampling step,
and `decode` (normalised latent -> local joint rotation matrices and root translation). The sampler math between the
steps is numpy (model/sampling.py).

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

from seeme_ros.body.skeleton import PARENTS
from seeme_ros.model import SeeMe
from seeme_ros.model.features import NUM_ROT

ENGINES = ("torch", "onnx")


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
    """Normalised latent (B, L, Dz) -> local rotation matrices (B, F, 24, 3, 3) (root first), their axis-angle
    (B, F, 24, 3), root transl (B, F, 3)."""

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
        aa = roma.rotmat_to_rotvec(rot)
        return rot.reshape(-1, F, NUM_ROT, 3, 3), aa.reshape(-1, F, NUM_ROT, 3), raw[..., -3:]


def fk_numpy(rot: np.ndarray, transl: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Built-in skeleton FK (body/fk.kinematic_chain) in numpy from local rotation matrices: rot (..., 24, 3, 3),
    transl (..., 3), rest joints (24, 3) -> joints (..., 24, 3), global rotations (..., 24, 3, 3). 23 batched 3x3
    products: about 1 ms for 5 x 60 frames, where the torch chain costs several."""
    rot = np.ascontiguousarray(np.moveaxis(rot, -3, 0))  # joint-major (24, ..., 3, 3)
    G = np.empty_like(rot)
    J = np.empty(rot.shape[:-1], rot.dtype)
    G[0] = rot[0]
    J[0] = rest[0]
    for j in range(1, len(PARENTS)):
        p = PARENTS[j]
        np.matmul(G[p], rot[j], out=G[j])
        J[j] = J[p] + G[p] @ (rest[j] - rest[p]).astype(rot.dtype)
    return np.moveaxis(J, 0, -2) + transl[..., None, :], np.moveaxis(G, 0, -3)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """np.cross for (..., 3) without its per-call argument handling (a few us each, called 18 times per window)."""
    u0, u1, u2 = u[..., 0], u[..., 1], u[..., 2]
    v0, v1, v2 = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([u1 * v2 - u2 * v1, u2 * v0 - u0 * v2, u0 * v1 - u1 * v0], -1)


def polar_rotation(m: np.ndarray, iters: int = 6) -> np.ndarray:
    """The rotation nearest (Frobenius) to each 3x3 matrix (..., 3, 3): the chordal mean's projection. Newton's polar
    iteration X <- (X + X^-T) / 2 (X^-T from cofactors), SVD (with the determinant fixed to +1) for the matrices
    where it does not converge (near-singular or reflected means of widely spread samples)."""
    x = m.astype(np.float64)
    for _ in range(iters):
        a, b, c = x[..., 0, :], x[..., 1, :], x[..., 2, :]  # rows; cof(X) rows are cross products of rows
        cof = np.stack([_cross(b, c), _cross(c, a), _cross(a, b)], -2)
        det = (a * cof[..., 0, :]).sum(-1)
        x = 0.5 * (x + cof / np.where(np.abs(det) < 1e-6, 1.0, det)[..., None, None])
    err = np.abs(np.swapaxes(x, -1, -2) @ x - np.eye(3)).max((-1, -2))
    bad = (err > 1e-10) | (np.linalg.det(x) < 0)  # not converged to float64 precision: SVD
    if bad.any():
        u, _, vt = np.linalg.svd(m[bad].astype(np.float64))
        u[..., :, -1] *= np.sign(np.linalg.det(u @ vt))[..., None]
        x[bad] = u @ vt
    return x.astype(m.dtype)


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
