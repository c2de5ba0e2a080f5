"""The window scorer: one window of estimated joints against the wearer's ground truth, with the paper's breakdowns.

Used by every consumer that scores windows: training validation (``train/validation.py``: VAE reconstructions and
canonical-window estimates), ``seeme-eval`` (``eval/runner.py``: blocks of published frames) and the demo
(``eval/session_score.py``: windows of received estimates). Metrics are ``metrics.window_metrics``; the breakdown
keys are ``distance`` (``metrics.distance_bin``, when the interactee's joints are given) and ``gaze30`` / ``gaze60``
(``metrics.mutual_gaze``, when both people's global rotations are given too). Accumulate with
``metrics.MetricAccumulator``: ``acc.add(s.metrics, **s.breakdown)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from seeme_ros.metrics import PELVIS, distance_bin, mutual_gaze, window_metrics

GAZE_THRESHOLDS_DEG = (30, 60)


@dataclass
class WindowScore:
    metrics: dict[str, float]  # keys: metrics.METRIC_KEYS
    breakdown: dict[str, str]  # e.g. {"distance": "<1", "gaze30": "no", "gaze60": "yes"}; empty without interactee
    distance_m: float | None  # mean horizontal pelvis distance to the interactee (None without one)


def score_window(pred_joints, gt_joints, pred_root_rot, gt_root_rot, fps: float, interactee_joints=None,
                 gt_rots=None, interactee_rots=None) -> WindowScore:  # fmt: skip
    """Score one window of T frames.

    ``pred_joints`` / ``gt_joints`` (T, 24, 3) and root rotations (T, 3, 3) of the estimate and the wearer's ground
    truth; ``interactee_joints`` (T, 24, 3): the true interactee, for the distance bin; ``gt_rots`` /
    ``interactee_rots`` (T, 24, 3, 3): global rotations of the wearer's ground truth and the interactee, for mutual
    gaze. All in one common frame.
    """
    metrics = window_metrics(pred_joints, gt_joints, pred_root_rot, gt_root_rot, fps)
    breakdown: dict[str, str] = {}
    distance = None
    if interactee_joints is not None:
        gj = np.asarray(gt_joints, np.float64)
        ij = np.asarray(interactee_joints, np.float64)
        breakdown["distance"] = distance_bin(gj, ij)
        distance = float(np.linalg.norm(gj[:, PELVIS, :2] - ij[:, PELVIS, :2], axis=-1).mean())
        if gt_rots is not None and interactee_rots is not None:
            for th in GAZE_THRESHOLDS_DEG:
                breakdown[f"gaze{th}"] = "yes" if mutual_gaze(gt_rots, gj, interactee_rots, ij, float(th)) else "no"
    return WindowScore(metrics, breakdown, distance)
