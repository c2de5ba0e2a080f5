"""Per-frame motion features: SMPL parameters <-> a flat vector, and z-normalisation with dataset statistics.

A frame is root orientation, 23 local joint rotations and root translation (SMPL-24). The rotation feature is
configurable: "axis_angle" (3 numbers per joint, as the public SEE-ME code: 75 per frame) or "6d" (first two columns of
the rotation matrix, body.rotations.mat_to_6d: 147 per frame). Layout: [root rotation, 23 body rotations, transl].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch

from seeme_ros.body.rotations import aa_to_mat, mat_to_6d, mat_to_aa, sixd_to_mat

NUM_ROT = 24  # root + 23 body joints

ROT_DIMS = {"axis_angle": 3, "6d": 6}


@dataclass(frozen=True)
class FeatureConfig:
    rotation: Literal["axis_angle", "6d"] = "6d"


class FeatureCodec:
    """SMPL parameters (torch) <-> per-frame feature vectors (..., D)."""

    def __init__(self, cfg: FeatureConfig):
        self.cfg = cfg
        self.rot_dim = ROT_DIMS[cfg.rotation]
        self.dim = NUM_ROT * self.rot_dim + 3

    def encode(self, global_orient: torch.Tensor, body_pose: torch.Tensor, transl: torch.Tensor) -> torch.Tensor:
        """global_orient (..., 3), body_pose (..., 23, 3), transl (..., 3) axis-angle -> (..., D)."""
        aa = torch.cat([global_orient.unsqueeze(-2), body_pose], dim=-2)  # (..., 24, 3)
        rot = aa if self.cfg.rotation == "axis_angle" else mat_to_6d(aa_to_mat(aa))
        return torch.cat([rot.flatten(-2), transl], dim=-1)

    def rotmats(self, feat: torch.Tensor) -> torch.Tensor:
        """(..., D) -> local rotation matrices (..., 24, 3, 3) (root first); differentiable."""
        rot = feat[..., : NUM_ROT * self.rot_dim].unflatten(-1, (NUM_ROT, self.rot_dim))
        return aa_to_mat(rot) if self.cfg.rotation == "axis_angle" else sixd_to_mat(rot)

    def decode(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(..., D) -> (global_orient (..., 3), body_pose (..., 23, 3), transl (..., 3)) axis-angle, angles <= pi."""
        if self.cfg.rotation == "axis_angle":
            aa = feat[..., : NUM_ROT * 3].unflatten(-1, (NUM_ROT, 3))
            aa = mat_to_aa(aa_to_mat(aa))  # wrap to the principal angle
        else:
            aa = mat_to_aa(self.rotmats(feat))
        return aa[..., 0, :], aa[..., 1:, :], feat[..., -3:]


class Normalizer(torch.nn.Module):
    """Feature z-normalisation with stored mean / std (buffers, saved with the checkpoint)."""

    def __init__(self, dim: int, eps: float = 1e-4):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))
        self.eps = eps

    @torch.no_grad()
    def fit(self, x: torch.Tensor) -> None:
        """Set mean / std from samples x (..., dim); std is floored at `eps` (constant features)."""
        flat = x.reshape(-1, x.shape[-1]).double()
        self.mean.copy_(flat.mean(0).float())
        self.std.copy_(flat.std(0).clamp_min(self.eps).float())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def inverse(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean
