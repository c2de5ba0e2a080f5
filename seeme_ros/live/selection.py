"""Which interactee the wearer is engaged with: a cost per candidate body and a choice with hysteresis.

Owns the engagement rule only; the candidates (bodies resampled to a window's frame stamps, in the world frame) come
from ``live.inputs``. Lower cost = more engaged: horizontal distance to the headset, inflated when the body faces away
from the headset or stands outside its view.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_aa_to_mat, np_quat_xyzw_to_mat

SMPL_FORWARD = np.array([0.0, 0.0, 1.0])  # SMPL canonical body faces +z
HYSTERESIS = 1.25  # the current interactee stays unless another one costs less than 1 / HYSTERESIS of it


@dataclass
class Candidate:
    body_id: str
    cost: float
    seq: SmplSequence  # world frame, at the window's frame stamps
    valid: np.ndarray  # (F,) bool: observed frames


def engagement_cost(cam_pos: np.ndarray, cam_quat: np.ndarray, body: SmplSequence) -> float:
    """Horizontal distance to the camera times (2 - cos) of the facing angle and of the view angle, at the body's last
    frame (facing + centred costs 1x, opposite 3x each)."""
    p = np.asarray(body.transl[-1], np.float64)
    to_cam = np.asarray(cam_pos, np.float64) - p
    to_cam[2] = 0.0
    dist = float(np.linalg.norm(to_cam))
    if dist < 1e-6:
        return 0.0
    facing = np_aa_to_mat(body.global_orient[-1].astype(np.float64)) @ SMPL_FORWARD
    facing[2] = 0.0
    nf = np.linalg.norm(facing)
    cos_face = float(facing @ to_cam / (nf * dist)) if nf > 1e-6 else 0.0
    view = np_quat_xyzw_to_mat(np.asarray(cam_quat, np.float64))[:, 0].copy()
    view[2] = 0.0
    nv = np.linalg.norm(view)
    cos_view = float(view @ (-to_cam) / (nv * dist)) if nv > 1e-6 else 0.0
    return dist * (2.0 - cos_face) * (2.0 - cos_view)


def choose(candidates: list[Candidate], current_id: str) -> Candidate | None:
    """The most engaged candidate; the current interactee is kept unless another is clearly more engaged."""
    if not candidates:
        return None
    best = min(candidates, key=lambda c: c.cost)
    for c in candidates:
        if c.body_id == current_id and c.cost <= HYSTERESIS * best.cost:
            return c
    return best
