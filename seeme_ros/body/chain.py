"""The pieces every body model shares (``fk.BuiltinSkeleton``, ``smpl_model.SmplxBody``): broadcasting the four
parameter inputs to one batch shape, and the SMPL kinematic chain (local -> global rotations, rest joints -> posed
joints). Torch, batched, differentiable; no model of its own, so both body models import it from below."""

from __future__ import annotations

import torch

from seeme_ros.body.skeleton import PARENTS


def broadcast_inputs(global_orient, body_pose, transl, betas):
    """Common batch shape of the four inputs, as torch tensors of global_orient's float dtype and device:
    ``(global_orient (*B, 3), body_pose (*B, 23, 3), transl (*B, 3), betas (*B, 10), B)``."""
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


def global_rotations(local_rots: torch.Tensor, parents=PARENTS) -> torch.Tensor:
    """local_rots (..., J, 3, 3) -> global rotations (..., J, 3, 3) along the SMPL tree."""
    rots = [local_rots[..., 0, :, :]]
    for j in range(1, len(parents)):
        rots.append(rots[parents[j]] @ local_rots[..., j, :, :])
    return torch.stack(rots, dim=-3)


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
