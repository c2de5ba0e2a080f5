"""The simulated EgoHMR-style interactee estimator: on each headset frame it reports the (noisy, see
``data.synthetic.noisy_interactee``) interactee of that frame, in the headset body frame (``headset``, as a camera-side
estimator would) or in the world frame, or nothing while it has lost the person. Publishing is the ROS node's
(``ros/demo_nodes.InteracteeEstimatorSim``)."""

from __future__ import annotations

import numpy as np

from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_aa_to_mat, np_mat_to_aa, np_quat_xyzw_to_mat
from seeme_ros.sim.world import SyntheticSource

INTERACTEE_FRAMES = ("headset", "world")


def to_headset(seq: SmplSequence, cam_pos: np.ndarray, cam_quat: np.ndarray) -> SmplSequence:
    """A world sequence (built-in skeleton: pelvis = transl) in the headset body frame of each frame:
    ``p' = Rc^T (p - c)``, i.e. ``frames.sequence_to_frame`` with a different map per frame."""
    Rt = np.swapaxes(np_quat_xyzw_to_mat(np.asarray(cam_quat, np.float64)), -1, -2)  # (T, 3, 3)
    go = np_mat_to_aa(Rt @ np_aa_to_mat(seq.global_orient.astype(np.float64)))
    tr = np.einsum("tij,tj->ti", Rt, seq.transl.astype(np.float64) - np.asarray(cam_pos, np.float64))
    return SmplSequence(go, seq.body_pose.copy(), tr, seq.betas.copy(), seq.gender, seq.model)


class InteracteeEstimatorModel:
    """What the estimator reports at headset frame i (``report``: a 1-frame sequence in ``frame``, or None)."""

    def __init__(self, source: SyntheticSource, frame: str = "headset"):
        if frame not in INTERACTEE_FRAMES:
            raise ValueError(f"interactee frame must be one of {INTERACTEE_FRAMES}, got {frame!r}")
        self.source = source
        self.frame = frame
        self.seq = source.interactee if frame == "world" else to_headset(source.interactee, source.camera_pos,
                                                                         source.camera_quat)  # fmt: skip

    def in_range(self, i: int) -> bool:
        return 0 <= i < len(self.source.interactee_valid)

    def report(self, i: int) -> SmplSequence | None:
        """Frame i's estimate (1 frame, in ``frame``), or None when tracking is lost."""
        return self.seq[i] if self.source.interactee_valid[i] else None
