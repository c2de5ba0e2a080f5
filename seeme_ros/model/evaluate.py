"""Evaluation of an Estimator on canonical windows: condition settings and the two baselines.

Settings: "full" (interactee + scene), "no_scene", "no_interactee", "uncond" (null tokens for both; the headset
trajectory too when the model uses it). Baselines: "mean_pose" (the training set's mean pose placed at the mean
wearer-interactee offset, facing the interactee) and the unconditional model ("uncond"). Metrics are
`seeme_ros.metrics.window_metrics` on the mean estimate vs the wearer's ground truth, every window counted.
`evaluate_windowset` works on a prepared `data.windows.WindowSet`; training validation uses it. The evaluator users run,
`seeme-eval`, goes through the live node's stream instead (`seeme_ros.eval.runner`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from seeme_ros.body.fk import sequence_joints
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_aa_to_mat, np_mat_to_aa, yaw_matrix
from seeme_ros.metrics import MetricAccumulator, distance_bin, window_metrics
from seeme_ros.window import WindowInputs

SETTINGS = {
    "full": {"use_interactee": True, "use_scene": True, "use_camera": True},
    "no_scene": {"use_interactee": True, "use_scene": False, "use_camera": True},
    "no_interactee": {"use_interactee": False, "use_scene": True, "use_camera": True},
    "uncond": {"use_interactee": False, "use_scene": False, "use_camera": False},
}
SMPL_FORWARD = np.array([0.0, 0.0, 1.0])  # the SMPL canonical body faces +z


def _heading(root_mats: np.ndarray) -> np.ndarray:
    fwd = root_mats @ SMPL_FORWARD
    return np.arctan2(fwd[..., 1], fwd[..., 0])


def _chordal_mean_np(mats: np.ndarray) -> np.ndarray:
    """(M, ..., 3, 3) -> (..., 3, 3) projection of the mean onto SO(3)."""
    import roma

    return roma.special_procrustes(torch.as_tensor(mats.mean(0), dtype=torch.float64)).numpy()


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


def windows_from_set(ws, variant: int = 1, max_windows: int | None = None):
    """(WindowInputs, ground-truth wearer SmplSequence, gt interactee transl) per window of a WindowSet; the
    interactee is noisy variant `variant` (0 = clean) when the set has it."""
    v = min(variant, ws.variants - 1)
    n = len(ws)
    idx = np.arange(n) if max_windows is None or max_windows >= n else np.linspace(0, n - 1, max_windows).astype(int)
    for i in idx:
        inter = None
        if ws.inter_present[v, i]:
            inter = SmplSequence(ws.inter_orient[v, i], ws.inter_pose[v, i], ws.inter_transl[v, i], ws.inter_betas[i])
        win = WindowInputs(
            R=ws.R[i].astype(np.float64),
            origin=ws.origin[i].astype(np.float64),
            interactee=inter,
            scene=ws.scene[i] if ws.has_scene[i] else None,
            camera=ws.camera[i],
        )
        gt = SmplSequence(ws.wearer_orient[i], ws.wearer_pose[i], ws.wearer_transl[i], ws.wearer_betas[i])
        clean_inter = None
        if ws.inter_present[0, i]:
            clean_inter = SmplSequence(
                ws.inter_orient[0, i], ws.inter_pose[0, i], ws.inter_transl[0, i], ws.inter_betas[i]
            )
        yield win, gt, clean_inter


def _score(pred: SmplSequence, gt: SmplSequence, gt_joints, gt_rots, fps, acc: MetricAccumulator, breakdown):
    pj, pr = sequence_joints(pred)
    acc.add(window_metrics(pj, gt_joints, pr[:, 0], gt_rots[:, 0], fps), **breakdown)


def evaluate_windowset(
    estimator,
    ws,
    settings=("full", "no_scene", "no_interactee", "uncond"),
    baselines=(),
    train_windows=None,
    max_windows: int | None = 300,
    num_samples: int = 1,
    steps: int = 20,
    guidance: float = 1.0,
    seed: int = 0,
    breakdown: bool = False,
) -> dict[str, dict[str, float]]:
    """{setting or baseline: mean metrics (+ "count")}. The wearer's ground-truth betas are given to FK, as in the
    paper. `baselines` may hold "mean_pose" (needs `train_windows`, a WindowSet of the training split)."""
    fps = estimator.window_cfg.fps
    accs = {name: MetricAccumulator() for name in (*settings, *baselines)}
    mean_pose = None
    if "mean_pose" in baselines:
        if train_windows is None:
            raise ValueError("the mean_pose baseline needs train_windows")
        mean_pose = MeanPoseBaseline.fit(train_windows)
    F = estimator.window_cfg.frames
    for wi, (win, gt, clean_inter) in enumerate(windows_from_set(ws, 1, max_windows)):
        gj, gr = sequence_joints(gt)
        extra = {}
        if breakdown and clean_inter is not None:
            ij, _ = sequence_joints(clean_inter)
            extra["distance"] = distance_bin(gj, ij)
        for name in settings:
            opts = SETTINGS[name]
            est = estimator.estimate(
                win, num_samples=num_samples, steps=steps, guidance=guidance, seed=seed + wi, betas=gt.betas, **opts
            )
            _score(est.mean, gt, gj, gr, fps, accs[name], extra)
        if mean_pose is not None:
            _score(mean_pose.predict(win, F, gt.betas), gt, gj, gr, fps, accs["mean_pose"], extra)
    out = {}
    for name, acc in accs.items():
        out[name] = acc.means()
        if breakdown:
            for key, vals in acc.breakdown().items():
                for value, res in vals.items():
                    out[f"{name}[{key}={value}]"] = res
    return out


def format_table(results: dict[str, dict[str, float]]) -> str:
    keys = ("mpjpe_mm", "pa_mpjpe_mm", "translation_mm", "orientation_error", "accel_mm_per_frame2", "count")
    lines = ["| setting | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for name, m in results.items():
        cells = [f"{m[k]:.3f}" if k == "orientation_error" else f"{m[k]:.1f}" for k in keys[:-1]]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {int(m['count'])} |")
    return "\n".join(lines)
