"""Forward kinematics: the built-in skeleton, the body-model loader and a numpy convenience for sequences.

A body model has ``forward(global_orient (..., 3), body_pose (..., 23, 3), transl (..., 3), betas (..., 10)) ->
(joints (..., 24, 3), global_rots (..., 24, 3, 3))`` (torch, batched, differentiable) and ``pelvis_offset(betas)``,
the pelvis position in the canonical rest frame (so that pelvis = pelvis_offset + transl).
"""

from __future__ import annotations

import numpy as np
import torch

from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import aa_to_mat
from seeme_ros.body.skeleton import NUM_JOINTS, PARENTS, REST_JOINT_FRACTIONS, height_from_betas


def _broadcast_inputs(global_orient, body_pose, transl, betas):
    """Common batch shape of the four inputs, as torch tensors of global_orient's float dtype and device."""
    ref = global_orient if isinstance(global_orient, torch.Tensor) else torch.as_tensor(global_orient)
    dtype = ref.dtype if ref.is_floating_point() else torch.get_default_dtype()
    go, bp, tr, be = (torch.as_tensor(x, dtype=dtype, device=ref.device) for x in (ref, body_pose, transl, betas))
    if go.shape[-1:] != (3,) or bp.shape[-2:] != (23, 3) or tr.shape[-1:] != (3,) or be.shape[-1:] != (10,):
        raise ValueError(
            f"body model inputs: global_orient {tuple(go.shape)}, body_pose {tuple(bp.shape)}, transl "
            f"{tuple(tr.shape)}, betas {tuple(be.shape)}; expected (..., 3), (..., 23, 3), (..., 3), (..., 10)"
        )
    batch = torch.broadcast_shapes(go.shape[:-1], bp.shape[:-2], tr.shape[:-1], be.shape[:-1])
    return (
        go.expand(*batch, 3),
        bp.expand(*batch, 23, 3),
        tr.expand(*batch, 3),
        be.expand(*batch, 10),
        batch,
    )


def kinematic_chain(local_rots: torch.Tensor, rest: torch.Tensor, parents=PARENTS):
    """Standard SMPL chain. local_rots (..., J, 3, 3), rest joints (..., J, 3) -> posed joints relative to the rest root
    position (the root stays at rest[0]) and global rotations (..., J, 3, 3)."""
    rots = [local_rots[..., 0, :, :]]
    joints = [rest[..., 0, :]]
    for j in range(1, len(parents)):
        p = parents[j]
        rots.append(rots[p] @ local_rots[..., j, :, :])
        offset = (rest[..., j, :] - rest[..., p, :]).unsqueeze(-1)
        joints.append(joints[p] + (rots[p] @ offset).squeeze(-1))
    return torch.stack(joints, dim=-2), torch.stack(rots, dim=-3)


_REST_FRACTIONS = torch.from_numpy(np.array(REST_JOINT_FRACTIONS))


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

    def forward(self, global_orient, body_pose, transl, betas):
        go, bp, tr, be, _ = _broadcast_inputs(global_orient, body_pose, transl, betas)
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
    """Joints (T, 24, 3) and global rotations (T, 24, 3, 3), float32 numpy, of a whole sequence (no gradients)."""
    model = BuiltinSkeleton() if body_model is None else body_model
    dtype = torch.float64 if isinstance(model, BuiltinSkeleton) else torch.float32
    with torch.no_grad():
        joints, rots = model.forward(
            torch.as_tensor(seq.global_orient, dtype=dtype),
            torch.as_tensor(seq.body_pose, dtype=dtype),
            torch.as_tensor(seq.transl, dtype=dtype),
            torch.as_tensor(seq.betas, dtype=dtype),
        )
    return joints.numpy().astype(np.float32), rots.numpy().astype(np.float32)
