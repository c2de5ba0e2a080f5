"""Built-in SMPL-topology skeleton: joint names, kinematic tree and an anthropometric rest pose.

Rest pose: SMPL's canonical frame (y up, body facing +z, the body's left at +x), T-pose with the arms along +-x, pelvis
at the origin, metres. Joint positions are fractions of body height, scaled linearly.

Source of the proportions: segment lengths and landmark heights as fractions of body height H from Drillis & Contini
(1966), as reproduced in D. A. Winter, "Biomechanics and Motor Control of Human Movement", 4th ed., Wiley 2009,
Fig. 4.1: hip (greater trochanter) 0.530H, knee 0.285H, ankle 0.039H, chin 0.870H, shoulder (acromion) 0.818H,
shoulder width 0.259H, hip width 0.191H, upper arm 0.186H, forearm 0.146H, hand 0.108H, foot length 0.152H.
Joint centres are not surface landmarks, so where SMPL's regressed joints sit inside the body the fractions below are
adjusted towards the SMPL neutral template (hip joint centres 0.030H below the trochanter, shoulder joint centres
0.10H from the midline, the head joint between chin and eyes); at 1.70 m this gives head 0.58 m above the pelvis,
ankles 0.86 m below it and hips at +-0.077 m, close to the SMPL neutral template.
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)  # fmt: skip
NUM_JOINTS = 24
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}
PELVIS, HEAD = 0, 15

# SMPL kinematic tree (kintree_table[0] of the official model files), -1 for the root.
PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)
BONES: tuple[tuple[int, int], ...] = tuple((PARENTS[j], j) for j in range(1, NUM_JOINTS))

DEFAULT_HEIGHT_M = 1.70
HEIGHT_PER_BETA0_M = 0.08

# Rest-pose vertical offsets not covered by joints (fractions of H), for floor contact and total height.
PELVIS_HEIGHT_FRACTION = 0.545  # pelvis joint above the floor (the sole) in the rest pose
SOLE_BELOW_ANKLE_FRACTION = 0.039  # Drillis & Contini ankle height: ankle joint above the sole
HEAD_TOP_ABOVE_HEAD_FRACTION = 1.0 - 0.885  # vertex of the skull above the head joint

# Per joint: (lateral x, height above the floor, forward z), fractions of H. Left side at +x.
_UPPER_ARM, _FOREARM, _HALF_HAND = 0.186, 0.146, 0.054
_SHOULDER_X = 0.100
_ARM_Y = 0.805  # shoulder joint centre, just below the acromion (0.818H)
_TABLE = {
    "pelvis": (0.0, PELVIS_HEIGHT_FRACTION, 0.0),
    "left_hip": (0.045, 0.500, 0.0),  # 0.191H hip width; joint centres medial to the trochanters
    "spine1": (0.0, 0.610, -0.005),
    "left_knee": (0.055, 0.285, 0.005),
    "spine2": (0.0, 0.685, 0.0),
    "left_ankle": (0.050, SOLE_BELOW_ANKLE_FRACTION, -0.015),
    "spine3": (0.0, 0.715, 0.010),
    "left_foot": (0.060, 0.012, 0.070),  # ball of the foot, ~0.45 of the 0.152H foot length ahead of the ankle
    "neck": (0.0, 0.845, -0.010),  # below the chin (0.870H)
    "left_collar": (0.045, 0.790, -0.005),
    "head": (0.0, 1.0 - HEAD_TOP_ABOVE_HEAD_FRACTION, 0.020),
    "left_shoulder": (_SHOULDER_X, _ARM_Y, -0.010),
    "left_elbow": (_SHOULDER_X + _UPPER_ARM, _ARM_Y, -0.015),
    "left_wrist": (_SHOULDER_X + _UPPER_ARM + _FOREARM, _ARM_Y, -0.010),
    "left_hand": (_SHOULDER_X + _UPPER_ARM + _FOREARM + _HALF_HAND, _ARM_Y, -0.010),
}


def _build_fractions() -> np.ndarray:
    out = np.zeros((NUM_JOINTS, 3), np.float64)
    for i, name in enumerate(JOINT_NAMES):
        mirror = name.startswith("right_")
        x, y, z = _TABLE["left_" + name[6:] if mirror else name]
        out[i] = (-x if mirror else x, y - PELVIS_HEIGHT_FRACTION, z)
    return out


# (24, 3) rest joints relative to the pelvis, in units of body height.
REST_JOINT_FRACTIONS: np.ndarray = _build_fractions()
REST_JOINT_FRACTIONS.setflags(write=False)


def rest_joints(height_m=DEFAULT_HEIGHT_M) -> np.ndarray:
    """Rest-pose joints (..., 24, 3) in SMPL's canonical frame, pelvis at the origin, for body height(s) (...)."""
    h = np.asarray(height_m, dtype=np.float64)
    return REST_JOINT_FRACTIONS * h[..., None, None]


def pelvis_height(height_m=DEFAULT_HEIGHT_M):
    """Height of the pelvis joint above the floor in the rest pose (metres)."""
    return PELVIS_HEIGHT_FRACTION * np.asarray(height_m, np.float64)


def sole_below_ankle(height_m=DEFAULT_HEIGHT_M):
    """Vertical distance from an ankle joint down to the sole when standing (metres)."""
    return SOLE_BELOW_ANKLE_FRACTION * np.asarray(height_m, np.float64)


def head_top_above_head(height_m=DEFAULT_HEIGHT_M):
    """Vertical distance from the head joint up to the top of the head when upright (metres)."""
    return HEAD_TOP_ABOVE_HEAD_FRACTION * np.asarray(height_m, np.float64)


def height_from_betas(betas):
    """Built-in skeleton's body height (metres) from betas (..., 10): 1.70 + 0.08 * betas[..., 0].

    Works on numpy arrays and torch tensors. This is the built-in skeleton's convention, not SMPL's shape space.
    """
    return DEFAULT_HEIGHT_M + HEIGHT_PER_BETA0_M * betas[..., 0]


def betas_for_height(height_m) -> np.ndarray:
    """Betas (..., 10) float32 whose built-in height is ``height_m``; all other coefficients zero."""
    h = np.asarray(height_m, dtype=np.float64)
    betas = np.zeros(h.shape + (10,), np.float32)
    betas[..., 0] = (h - DEFAULT_HEIGHT_M) / HEIGHT_PER_BETA0_M
    return betas
