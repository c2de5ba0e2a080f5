"""Validation while training, on canonical windows of the val split (no stream): the VAE's reconstructions
(``validate_vae``) and the estimator's windows under the conditioning settings (``validate_denoiser`` via
``evaluate_windowset``, settings from ``conditions.CONDITIONS``). Every window is scored by
``eval.scoring.score_window``, the scorer ``seeme-eval`` and the demo use; the wearer's ground-truth betas are given
to FK, as in the paper. ``seeme-eval`` (``eval/runner.py``) is the stream-level evaluation users run.
"""

from __future__ import annotations

import numpy as np
import torch

from seeme_ros.body.fk import sequence_joints
from seeme_ros.body.params import SmplSequence
from seeme_ros.conditions import CONDITIONS, MODEL_SETTINGS
from seeme_ros.data.windows import WindowSet
from seeme_ros.eval.baselines import MeanPoseBaseline
from seeme_ros.eval.scoring import score_window
from seeme_ros.metrics import MetricAccumulator
from seeme_ros.model import SeeMe
from seeme_ros.train.objectives import fk_from_rotmats
from seeme_ros.window import WindowInputs


@torch.no_grad()
def validate_vae(model: SeeMe, ws: WindowSet, max_windows: int, device, fps: float) -> dict[str, float]:
    """Reconstruction metrics (posterior mean) of the wearer windows."""
    model.eval()
    n = min(len(ws), max_windows)
    idx = np.linspace(0, len(ws) - 1, n).astype(int)
    acc = MetricAccumulator()
    feat_err = []
    for chunk in np.array_split(idx, max(1, n // 64)):
        orient, pose, transl, betas = (
            torch.as_tensor(a[chunk], device=device)
            for a in (ws.wearer_orient, ws.wearer_pose, ws.wearer_transl, ws.wearer_betas)
        )
        feat = model.features(orient, pose, transl)
        mu, _ = model.vae.encode(feat)
        rec = model.vae.decode(mu)
        feat_err.append(float((rec - feat).abs().mean()))
        raw = model.feat_norm.inverse(rec)
        rot = model.codec.rotmats(raw)
        pred = fk_from_rotmats(rot, raw[..., -3:], betas).cpu().numpy()
        gt_rot = model.codec.rotmats(model.codec.encode(orient, pose, transl))
        gt = fk_from_rotmats(gt_rot, transl, betas).cpu().numpy()
        rot, gt_rot = rot[:, :, 0].cpu().numpy(), gt_rot[:, :, 0].cpu().numpy()
        for k in range(len(chunk)):
            acc.add(score_window(pred[k], gt[k], rot[k], gt_rot[k], fps).metrics)
    out = {f"val/{k}": v for k, v in acc.means().items() if k != "count"}
    out["val/feature_l1"] = float(np.mean(feat_err))
    return out


@torch.no_grad()
def validate_denoiser(model: SeeMe, ws: WindowSet, max_windows: int, device, steps: int) -> dict[str, float]:
    from seeme_ros.model.estimator import Estimator

    model.eval()
    est = Estimator(model, device=device)
    res = evaluate_windowset(est, ws, settings=("full", "uncond"), max_windows=max_windows, steps=steps)
    out = {}
    for setting, metrics in res.items():
        for k, v in metrics.items():
            if k != "count":
                out[f"val_{setting}/{k}"] = v
    return out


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


def _add(acc: MetricAccumulator, pred: SmplSequence, gt_joints, gt_rots, fps: float, inter_joints=None) -> None:
    pj, pr = sequence_joints(pred)
    s = score_window(pj, gt_joints, pr[:, 0], gt_rots[:, 0], fps, interactee_joints=inter_joints)
    acc.add(s.metrics, **s.breakdown)


def evaluate_windowset(
    estimator,
    ws,
    settings=MODEL_SETTINGS,
    baselines=(),
    train_windows=None,
    max_windows: int | None = 300,
    num_samples: int = 1,
    steps: int = 0,
    guidance: float = 1.0,
    seed: int = 0,
    breakdown: bool = False,
) -> dict[str, dict[str, float]]:
    """{setting or baseline: mean metrics (+ "count")}. The wearer's ground-truth betas are given to FK, as in the
    paper. `baselines` may hold "mean_pose" (needs `train_windows`, a WindowSet of the training split). `steps`: DDIM
    steps, 0 for the checkpoint's own (``diffusion.sample_steps``)."""
    steps = steps or estimator.cfg.diffusion.sample_steps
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
        ij = sequence_joints(clean_inter)[0] if breakdown and clean_inter is not None else None
        for name in settings:
            est = estimator.estimate(win, num_samples=num_samples, steps=steps, guidance=guidance, seed=seed + wi,
                                     betas=gt.betas, **CONDITIONS[name].estimate_kwargs())  # fmt: skip
            _add(accs[name], est.mean, gj, gr, fps, ij)
        if mean_pose is not None:
            _add(accs["mean_pose"], mean_pose.predict(win, F, gt.betas), gj, gr, fps, ij)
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
