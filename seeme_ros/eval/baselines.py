"""Baseline (a), ``mean_pose``: the training set's mean pose placed at the mean wearer-minus-interactee offset,
facing the interactee (``MeanPoseBaseline``, fit on a ``data.windows.WindowSet`` with ``fit_mean_pose``), and
``MeanPoseEstimator``, the same baseline behind the estimator interface the stream calls, so that ``seeme-eval``
runs it through the live streaming core and scores it like the model. (Baseline (b), ``uncond``, is the model itself
with every condition off: ``conditions.CONDITIONS``.)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from seeme_ros.body.fk import sequence_joints
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import nearest_rotation, np_aa_to_mat, np_mat_to_aa, yaw_matrix
from seeme_ros.model.estimator import Estimate, SmplSamples
from seeme_ros.window import WindowInputs

MEAN_POSE_EPISODES = 100  # synthetic train episodes the mean_pose baseline is fit on (the checkpoint card's protocol)
SMPL_FORWARD = np.array([0.0, 0.0, 1.0])  # the SMPL canonical body faces +z


def _heading(root_mats: np.ndarray) -> np.ndarray:
    fwd = root_mats @ SMPL_FORWARD
    return np.arctan2(fwd[..., 1], fwd[..., 0])


def _chordal_mean_np(mats: np.ndarray) -> np.ndarray:
    """(M, ..., 3, 3) -> (..., 3, 3) projection of the mean onto SO(3)."""
    return nearest_rotation(np.asarray(mats, np.float64).mean(0))


@dataclass
class MeanPoseBaseline:
    """Mean training pose at the mean wearer-minus-interactee pelvis offset (canonical frame), facing the interactee.

    `root_residual` is the mean root rotation with the heading removed (`Rz(-heading) R_root`), `body_pose` the
    chordal mean of every joint's local rotation, `offset` the mean (wearer pelvis - interactee pelvis) in the window
    frame, `height` the mean wearer pelvis z (window frame, i.e. below the headset), `fallback` the mean pelvis
    position for windows without an interactee."""

    root_residual: np.ndarray  # (3, 3)
    body_pose: np.ndarray  # (23, 3) axis-angle
    offset: np.ndarray  # (2,)
    height: float
    fallback: np.ndarray  # (3,)

    @classmethod
    def fit(cls, ws) -> MeanPoseBaseline:
        root = np_aa_to_mat(ws.wearer_orient.reshape(-1, 3).astype(np.float64))
        resid = yaw_matrix(-_heading(root)) @ root
        pose = np_aa_to_mat(ws.wearer_pose.reshape(-1, 23, 3).astype(np.float64))
        present = ws.inter_present[0]
        off = (ws.wearer_transl[present] - ws.inter_transl[0][present])[..., :2].reshape(-1, 2).mean(0)
        return cls(
            root_residual=_chordal_mean_np(resid),
            body_pose=np_mat_to_aa(_chordal_mean_np(pose)),
            offset=off.astype(np.float64),
            height=float(ws.wearer_transl[..., 2].mean()),
            fallback=ws.wearer_transl.reshape(-1, 3).mean(0).astype(np.float64),
        )

    def predict(self, win: WindowInputs, frames: int, betas) -> SmplSequence:
        if win.interactee is None:
            pel = np.repeat(self.fallback[None], frames, 0)
            yaw = np.zeros(frames)
        else:
            ip = win.interactee.transl.astype(np.float64)
            pel = np.concatenate([ip[:, :2] + self.offset, np.full((frames, 1), self.height)], axis=1)
            d = ip[:, :2] - pel[:, :2]
            yaw = np.arctan2(d[:, 1], d[:, 0])
        root = yaw_matrix(yaw) @ self.root_residual
        return SmplSequence(np_mat_to_aa(root), np.repeat(self.body_pose[None], frames, 0), pel, betas)


def fit_mean_pose(window_cfg, episodes: int = MEAN_POSE_EPISODES, stride: int = 0) -> MeanPoseBaseline:
    """Baseline (a) fit on the first ``episodes`` synthetic train episodes (clean wearer and interactee), windows of
    the checkpoint's geometry every ``stride`` frames (0: F, non-overlapping); deterministic."""
    from seeme_ros.data import synthetic
    from seeme_ros.data.windows import build_windows, load_episodes

    eps = load_episodes("train", episodes, synthetic.default_config())
    return MeanPoseBaseline.fit(build_windows(eps, window_cfg, stride or window_cfg.frames))


class MeanPoseEstimator:
    """Baseline (a) behind the part of ``model.estimator.Estimator`` that ``stream.WindowStream`` uses: every window's
    estimate is ``MeanPoseBaseline.predict`` (one deterministic 'sample'; no latent, so no warm start)."""

    def __init__(self, baseline: MeanPoseBaseline, window_cfg, body_model, name: str = "mean_pose"):
        self.baseline = baseline
        self.window_cfg = window_cfg
        self.body_model = body_model
        self.checkpoint_id = name
        self.wearer_betas = np.zeros(10, np.float32)

    sample_steps = 0  # the baseline samples nothing

    def estimate(self, win, num_samples: int = 1, *, warm_start=None, use_interactee: bool = True, betas=None,
                 **ignored) -> Estimate:
        """``Estimator.estimate``'s interface; the sampling settings (steps, guidance, seed, warm_strength) and the
        scene / camera switches in ``ignored`` do not apply to a mean pose."""
        if warm_start is not None:
            raise ValueError("the mean_pose baseline has no latent to warm-start")
        F = self.window_cfg.frames
        b = np.asarray(self.wearer_betas if betas is None else betas, np.float32)
        win = win if use_interactee else replace(win, interactee=None)
        seq = self.baseline.predict(win, F, b)
        joints, _ = sequence_joints(seq, self.body_model)
        return Estimate(
            samples=SmplSamples(seq.global_orient[None], seq.body_pose[None], seq.transl[None], b.copy()),
            joints=joints[None].astype(np.float32), mean=seq, mean_joints=joints.astype(np.float32),
            joint_std=np.zeros((0, 24), np.float32), latent=np.zeros((1, 0), np.float32),
            used_interactee=win.interactee is not None, used_scene=False,
        )  # fmt: skip

    def encode_motion(self, seq_canonical):
        raise ValueError("the mean_pose baseline has no latent to warm-start")
