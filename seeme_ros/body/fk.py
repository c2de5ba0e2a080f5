"""Forward kinematics: the built-in skeleton, the body-model loader and a numpy convenience for sequences.

A body model has ``forward(global_orient (..., 3), body_pose (..., 23, 3), transl (..., 3), betas (..., 10)) ->
(joints (..., 24, 3), global_rots (..., 24, 3, 3))`` (torch, batched, differentiable) and ``pelvis_offset(betas)``,
the pelvis position in the canonical rest frame (so that pelvis = pelvis_offset + transl). The shared input
broadcasting and kinematic chain live in ``chain.py``; the smplx-backed model in ``smpl_model.py``.
"""

from __future__ import annotations

import numpy as np
import torch

from seeme_ros.body.chain import broadcast_inputs, kinematic_chain
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import aa_to_mat, np_aa_to_mat
from seeme_ros.body.skeleton import NUM_JOINTS, PARENTS, REST_JOINT_FRACTIONS, height_from_betas

_REST_FRACTIONS = torch.from_numpy(np.array(REST_JOINT_FRACTIONS))
_REST_FRACTIONS_NP = np.array(REST_JOINT_FRACTIONS, np.float64)


class BuiltinSkeleton:
    """SMPL-topology skeleton with anthropometric bone lengths (``skeleton.rest_joints``), height from betas[..., 0].

    The rest pelvis sits at the canonical origin, so the world pelvis equals ``transl`` and ``pelvis_offset`` is zero.
    Works on any device and floating dtype (that of ``global_orient``).
    """

    name = "builtin"
    num_joints = NUM_JOINTS

    def rest_joints(self, betas: torch.Tensor) -> torch.Tensor:
        frac = _REST_FRACTIONS.to(dtype=betas.dtype, device=betas.device)
        return frac * height_from_betas(betas)[..., None, None]

    def rest_joints_np(self, betas) -> np.ndarray:
        """``rest_joints`` of numpy betas (..., 10) -> (..., 24, 3) float64."""
        return _REST_FRACTIONS_NP * height_from_betas(np.asarray(betas, np.float64))[..., None, None]

    def forward(self, global_orient, body_pose, transl, betas):
        go, bp, tr, be, _ = broadcast_inputs(global_orient, body_pose, transl, betas)
        local = aa_to_mat(torch.cat([go.unsqueeze(-2), bp], dim=-2))
        joints, rots = kinematic_chain(local, self.rest_joints(be))
        return joints + tr.unsqueeze(-2), rots

    __call__ = forward

    def pelvis_offset(self, betas):
        """Rest pelvis position (..., 3): zeros (numpy in -> numpy out, torch in -> torch out)."""
        if isinstance(betas, torch.Tensor):
            return torch.zeros(*betas.shape[:-1], 3, dtype=betas.dtype, device=betas.device)
        return np.zeros(np.shape(betas)[:-1] + (3,), np.float64)


def load_body_model(smpl_path=None, gender: str = "neutral"):
    """The smplx-backed SMPL model for a user's SMPL ``.pkl`` (file or folder), else the built-in skeleton."""
    if smpl_path is None or str(smpl_path) == "":
        return BuiltinSkeleton()
    from seeme_ros.body.smpl_model import SmplxBody

    return SmplxBody(smpl_path, gender=gender)


def sequence_joints(seq: SmplSequence, body_model=None) -> tuple[np.ndarray, np.ndarray]:
    """Joints (T, 24, 3) and global rotations (T, 24, 3, 3), float32 numpy, of a whole sequence (no gradients).
    The built-in skeleton with one shape runs in numpy (``fk_numpy``, float64: ~10x less time than torch for the
    few frames a live window re-poses), any other body model through its torch ``forward``."""
    model = BuiltinSkeleton() if body_model is None else body_model
    if type(model) is BuiltinSkeleton and np.ndim(seq.betas) == 1:  # not a subclass with its own forward
        go = np.asarray(seq.global_orient, np.float64)
        local = np_aa_to_mat(np.concatenate([go[:, None], np.asarray(seq.body_pose, np.float64)], 1))
        joints, rots = fk_numpy(local, np.asarray(seq.transl, np.float64), model.rest_joints_np(seq.betas))
        return joints.astype(np.float32), rots.astype(np.float32)
    dtype = torch.float64 if isinstance(model, BuiltinSkeleton) else torch.float32
    with torch.no_grad():
        joints, rots = model.forward(
            torch.as_tensor(seq.global_orient, dtype=dtype),
            torch.as_tensor(seq.body_pose, dtype=dtype),
            torch.as_tensor(seq.transl, dtype=dtype),
            torch.as_tensor(seq.betas, dtype=dtype),
        )
    return joints.numpy().astype(np.float32), rots.numpy().astype(np.float32)


def fk_numpy(rot: np.ndarray, transl: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The kinematic chain (``chain.kinematic_chain``) in numpy from local rotation matrices: rot (..., 24, 3, 3),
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
