"""Rigid frames: the canonical window frame, rigid maps of points and SMPL sequences, and the headset on the head.

Conventions (docs/architecture.md): world is REP 103 (z up); the headset body frame is x forward, y left, z up;
quaternions are xyzw. A frame is given as (R, origin) mapping canonical -> world: ``p_world = R @ p_can + origin``.
"""

from __future__ import annotations

import numpy as np

from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_aa_to_mat, np_mat_to_aa, np_mat_to_quat_xyzw, np_quat_xyzw_to_mat, yaw_matrix
from seeme_ros.body.skeleton import HEAD

# Headset axes expressed in SMPL head-local coordinates (SMPL head: forward +z, up +y, left +x).
# Columns: headset x (forward), y (left), z (up).
HEAD_TO_HEADSET = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
DEFAULT_EYE_OFFSET = (0.09, 0.07)  # (forward, up) metres from the SMPL head joint to the headset origin

_VERTICAL_EPS = 1e-6


# REP 103 optical frame (z forward, x right, y down) -> body frame (x forward, y left, z up): the rotation that moves
# a pose given in a camera's `<frame>_optical` frame into its body frame.
R_BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

def canonical_frame(camera_pos, camera_quat) -> tuple[np.ndarray, np.ndarray]:
    """Canonical window frame of a headset pose: (R (3, 3) yaw-only, origin (3,)), canonical -> world.

    Canonical x is the headset's heading: its x axis (viewing direction) projected on the horizontal plane. When the
    headset looks straight down (or up) that projection vanishes, and the heading is taken from the headset's z axis
    (top of the head), which then points forward (negated when looking straight up). The origin is the full 3D
    headset position, so the floor lies at z = -(headset height) in the canonical frame.
    """
    pos = np.asarray(camera_pos, np.float64).reshape(3)
    rot = np_quat_xyzw_to_mat(np.asarray(camera_quat, np.float64).reshape(4))
    x_axis, z_axis = rot[:, 0], rot[:, 2]
    heading = x_axis[:2]
    if np.linalg.norm(heading) < _VERTICAL_EPS:
        heading = z_axis[:2] * (-1.0 if x_axis[2] > 0 else 1.0)
    return yaw_matrix(np.arctan2(heading[1], heading[0])), pos


def points_to_canonical(points, R, origin) -> np.ndarray:
    """World points (..., 3) -> canonical: ``R^T (p - origin)``."""
    return (np.asarray(points, np.float64) - np.asarray(origin, np.float64)) @ np.asarray(R, np.float64)


def points_to_world(points, R, origin) -> np.ndarray:
    """Canonical points (..., 3) -> world: ``R p + origin``."""
    return np.asarray(points, np.float64) @ np.asarray(R, np.float64).T + np.asarray(origin, np.float64)


def invert_rigid(R, t) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of ``p' = R p + t``: (R^T, -R^T t)."""
    R = np.asarray(R, np.float64)
    return R.T, -R.T @ np.asarray(t, np.float64)


def sequence_to_frame(seq: SmplSequence, R, t, body_model=None) -> SmplSequence:
    """Apply the rigid map ``p' = R p + t`` (R a rotation) to a whole SMPL sequence; returns a new sequence.

    global_orient' = R G; transl' = R (J0 + transl) + t - J0, where J0 = ``body_model.pelvis_offset(betas)`` is the rest
    pelvis (zero for the built-in skeleton), so that every FK joint moves exactly by the map. Body pose and betas are
    unchanged. For the inverse map use ``invert_rigid(R, t)``.
    """
    R = np.asarray(R, np.float64)
    t = np.asarray(t, np.float64).reshape(3)
    j0 = np.zeros(3) if body_model is None else np.asarray(body_model.pelvis_offset(seq.betas), np.float64)
    orient = np_mat_to_aa(R @ np_aa_to_mat(seq.global_orient.astype(np.float64)))
    transl = (j0 + seq.transl.astype(np.float64)) @ R.T + t - j0
    return SmplSequence(orient, seq.body_pose.copy(), transl, seq.betas.copy(), seq.gender, seq.model)


def headset_pose_from_head(head_pos, head_rot, eye_offset=DEFAULT_EYE_OFFSET) -> tuple[np.ndarray, np.ndarray]:
    """Pose of a headset worn on the SMPL head joint: (camera_pos (..., 3), camera_quat (..., 4) xyzw).

    head_pos (..., 3) and head_rot (..., 3, 3) are the head joint's world position and global rotation. The headset
    origin sits ``eye_offset = (forward, up)`` metres from the head joint along the head's local +z (forward) and +y
    (up); its orientation is ``R_head @ HEAD_TO_HEADSET`` (x forward, y left, z up).
    """
    head_pos = np.asarray(head_pos, np.float64)
    head_rot = np.asarray(head_rot, np.float64)
    forward, up = eye_offset
    local = np.array([0.0, up, forward])
    cam_pos = head_pos + head_rot @ local
    cam_rot = head_rot @ HEAD_TO_HEADSET
    return cam_pos, np_mat_to_quat_xyzw(cam_rot)


def head_from_headset(cam_pos, cam_quat, eye_offset=DEFAULT_EYE_OFFSET) -> np.ndarray:
    """The SMPL head joint's position (..., 3) under a worn headset at (cam_pos (..., 3), cam_quat (..., 4) xyzw): the
    inverse of ``headset_pose_from_head``."""
    forward, up = eye_offset
    head_rot = np_quat_xyzw_to_mat(np.asarray(cam_quat, np.float64)) @ HEAD_TO_HEADSET.T
    return np.asarray(cam_pos, np.float64) - head_rot @ np.array([0.0, up, forward])


def head_forward(global_rots):
    """Unit forward vector (..., 3) of the head (joint 15's local +z) from global rotations (..., 24, 3, 3)."""
    return global_rots[..., HEAD, :, 2]


def sequence_to_frames(seq: SmplSequence, R, t, body_model=None) -> SmplSequence:
    """``sequence_to_frame`` with one rigid map per frame: R (T, 3, 3), t (T, 3) (e.g. a moving camera -> world)."""
    R = np.asarray(R, np.float64)
    t = np.asarray(t, np.float64)
    if R.shape != (len(seq), 3, 3) or t.shape != (len(seq), 3):
        raise ValueError(f"sequence_to_frames: R {R.shape} / t {t.shape} for {len(seq)} frames")
    j0 = np.zeros(3) if body_model is None else np.asarray(body_model.pelvis_offset(seq.betas), np.float64)
    orient = np_mat_to_aa(R @ np_aa_to_mat(seq.global_orient.astype(np.float64)))
    transl = np.einsum("tij,tj->ti", R, j0 + seq.transl.astype(np.float64)) + t - j0
    return SmplSequence(orient, seq.body_pose.copy(), transl, seq.betas.copy(), seq.gender, seq.model)
