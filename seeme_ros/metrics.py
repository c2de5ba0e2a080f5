"""Evaluation metrics of the public SEE-ME code (numpy), plus PA-MPJPE and the distance / mutual-gaze breakdowns.

Inputs: joints (T, 24, 3) in metres (first 24 SMPL joints), root global rotations (T, 3, 3). Definitions follow the
public SEE-ME evaluation (docs: shared notes, paper.md):
- MPJPE: pelvis-aligned (joint 0 subtracted per frame), 24 joints, mean L2, mm, no Procrustes.
- translation error: each sequence aligned by subtracting its own head joint (15) position at frame 0, then mean
  pelvis L2, mm.
- orientation error: mean over frames of ||I - R_pred R_gt^T||_F of the root global orientation (unitless; for a
  rotation error of angle a it is 2 sqrt(2) |sin(a / 2)|).
- acceleration error: mean over frames and joints of the L2 norm of the difference of second differences of the
  pelvis-aligned joints, x1000, in mm / frame^2 (the public code's unit); times fps^2 gives mm / s^2.
Unlike the public test script, nothing here drops outlier windows: every window counts.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

PELVIS, HEAD = 0, 15
DISTANCE_BINS = ("<1", "1-2", ">2")
METRIC_KEYS = (
    "mpjpe_mm", "pa_mpjpe_mm", "orientation_error", "translation_mm", "accel_mm_per_frame2", "accel_mm_per_s2",
)  # fmt: skip


def _joints(x, name: str) -> np.ndarray:
    x = np.asarray(x, np.float64)
    if x.ndim != 3 or x.shape[-1] != 3:
        raise ValueError(f"{name} must be (T, J, 3) joints, got shape {x.shape}")
    return x


def _pair(pred, gt) -> tuple[np.ndarray, np.ndarray]:
    pred, gt = _joints(pred, "pred"), _joints(gt, "gt")
    if pred.shape != gt.shape:
        raise ValueError(f"pred {pred.shape} and gt {gt.shape} joints differ in shape")
    return pred, gt


def _root_rots(x, name: str) -> np.ndarray:
    """(T, 3, 3) root rotations; (T, 24, 3, 3) global rotations are accepted and joint 0 taken."""
    x = np.asarray(x, np.float64)
    if x.ndim == 4:
        x = x[:, PELVIS]
    if x.ndim != 3 or x.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must be (T, 3, 3) root rotations, got shape {x.shape}")
    return x


def pelvis_aligned(joints) -> np.ndarray:
    joints = np.asarray(joints, np.float64)
    return joints - joints[:, PELVIS : PELVIS + 1]


def mpjpe(pred, gt) -> float:
    """Pelvis-aligned mean per-joint position error (mm)."""
    pred, gt = _pair(pred, gt)
    return float(np.linalg.norm(pelvis_aligned(pred) - pelvis_aligned(gt), axis=-1).mean() * 1000.0)


def translation_error(pred, gt) -> float:
    """Mean pelvis L2 (mm) after aligning each sequence by its own head joint position at frame 0."""
    pred, gt = _pair(pred, gt)
    p = pred[:, PELVIS] - pred[0, HEAD]
    g = gt[:, PELVIS] - gt[0, HEAD]
    return float(np.linalg.norm(p - g, axis=-1).mean() * 1000.0)


def orientation_error(pred_root_rot, gt_root_rot) -> float:
    """Mean ||I - R_pred R_gt^T||_F of the root global orientation (unitless)."""
    p, g = _root_rots(pred_root_rot, "pred_root_rot"), _root_rots(gt_root_rot, "gt_root_rot")
    if p.shape != g.shape:
        raise ValueError(f"pred {p.shape} and gt {g.shape} rotations differ in shape")
    diff = np.eye(3) - p @ np.swapaxes(g, -1, -2)
    return float(np.linalg.norm(diff, axis=(-2, -1)).mean())


def accel_error(pred, gt, fps: float | None = None) -> float:
    """Acceleration error of pelvis-aligned joints: mm / frame^2, or mm / s^2 when ``fps`` is given (x fps^2).

    Needs at least 3 frames.
    """
    pred, gt = _pair(pred, gt)
    if pred.shape[0] < 3:
        raise ValueError(f"accel_error needs at least 3 frames, got {pred.shape[0]}")

    def second_diff(x):
        return x[2:] - 2.0 * x[1:-1] + x[:-2]

    acc = second_diff(pelvis_aligned(pred)) - second_diff(pelvis_aligned(gt))
    per_frame2 = float(np.linalg.norm(acc, axis=-1).mean() * 1000.0)
    return per_frame2 if fps is None else per_frame2 * float(fps) ** 2


def procrustes_align(pred, gt) -> np.ndarray:
    """Per frame, the similarity transform (scale, rotation, translation) of pred (T, J, 3) that best fits gt."""
    pred, gt = _pair(pred, gt)
    mu_p, mu_g = pred.mean(axis=1, keepdims=True), gt.mean(axis=1, keepdims=True)
    x, y = pred - mu_p, gt - mu_g
    cov = np.swapaxes(y, 1, 2) @ x  # (T, 3, 3) = sum y x^T
    u, s, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt))
    fix = np.ones_like(s)
    fix[:, -1] = d
    rot = (u * fix[:, None, :]) @ vt
    var = np.square(x).sum(axis=(1, 2))
    scale = (s * fix).sum(axis=1) / np.maximum(var, 1e-12)
    return scale[:, None, None] * x @ np.swapaxes(rot, 1, 2) + mu_g


def pa_mpjpe(pred, gt) -> float:
    """Per-frame Procrustes-aligned (with scale) MPJPE (mm)."""
    pred, gt = _pair(pred, gt)
    return float(np.linalg.norm(procrustes_align(pred, gt) - gt, axis=-1).mean() * 1000.0)


def window_metrics(pred_joints, gt_joints, pred_root_rot, gt_root_rot, fps: float) -> dict[str, float]:
    """All per-window metrics, keys as in METRIC_KEYS."""
    per_frame2 = accel_error(pred_joints, gt_joints)
    return {
        "mpjpe_mm": mpjpe(pred_joints, gt_joints),
        "pa_mpjpe_mm": pa_mpjpe(pred_joints, gt_joints),
        "orientation_error": orientation_error(pred_root_rot, gt_root_rot),
        "translation_mm": translation_error(pred_joints, gt_joints),
        "accel_mm_per_frame2": per_frame2,
        "accel_mm_per_s2": per_frame2 * float(fps) ** 2,
    }


# ---- breakdowns (computed from ground truth) ---------------------------------------------------------------------


def distance_bin(wearer_joints, interactee_joints) -> str:
    """Interpersonal distance bin: mean over the window of the horizontal (x, y; z is up) pelvis distance, metres.

    "<1" below 1 m, "1-2" from 1 m to 2 m inclusive, ">2" above 2 m.
    """
    w, i = _pair(wearer_joints, interactee_joints)
    d = float(np.linalg.norm(w[:, PELVIS, :2] - i[:, PELVIS, :2], axis=-1).mean())
    return "<1" if d < 1.0 else ("1-2" if d <= 2.0 else ">2")


def _head_forward(rots: np.ndarray) -> np.ndarray:
    """Forward (SMPL head local +z) of the head joint from global rotations (T, 24, 3, 3)."""
    rots = np.asarray(rots, np.float64)
    if rots.ndim != 4 or rots.shape[1] <= HEAD or rots.shape[-2:] != (3, 3):
        raise ValueError(f"global rotations must be (T, 24, 3, 3), got shape {rots.shape}")
    return rots[:, HEAD, :, 2]


def gaze_angles_deg(wearer_rots, wearer_joints, interactee_rots, interactee_joints) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the angle (degrees) between each person's head forward and the direction to the other's head."""
    w, i = _pair(wearer_joints, interactee_joints)
    to_other = i[:, HEAD] - w[:, HEAD]
    to_other /= np.maximum(np.linalg.norm(to_other, axis=-1, keepdims=True), 1e-9)

    def angle(forward, direction):
        forward = forward / np.maximum(np.linalg.norm(forward, axis=-1, keepdims=True), 1e-9)
        return np.degrees(np.arccos(np.clip((forward * direction).sum(-1), -1.0, 1.0)))

    return angle(_head_forward(wearer_rots), to_other), angle(_head_forward(interactee_rots), -to_other)


def mutual_gaze(wearer_rots, wearer_joints, interactee_rots, interactee_joints, threshold_deg: float) -> bool:
    """Whether the two people look at each other during the window.

    Rule: a frame is mutual when the wearer's head forward (head joint's local +z) is within ``threshold_deg`` of the
    3D direction from the wearer's head joint to the interactee's, and the interactee's head forward is within the
    threshold of the opposite direction. The window is mutual when strictly more than half of its frames are.
    Rotations are global rotations (T, 24, 3, 3), joints (T, 24, 3), in one common frame.
    """
    a_w, a_i = gaze_angles_deg(wearer_rots, wearer_joints, interactee_rots, interactee_joints)
    mutual = (a_w <= threshold_deg) & (a_i <= threshold_deg)
    return bool(2 * int(mutual.sum()) > mutual.shape[0])


class MetricAccumulator:
    """Averages per-window metric dicts; every window counts (no outlier exclusion).

    ``add(metrics, distance="<1", gaze_30=True)`` also files the window under each breakdown key and value.
    """

    def __init__(self) -> None:
        self._all = _Mean()
        self._buckets: dict[str, dict[str, _Mean]] = defaultdict(lambda: defaultdict(_Mean))

    def add(self, metrics: dict[str, float], **breakdown) -> None:
        self._all.add(metrics)
        for key, value in breakdown.items():
            self._buckets[key][str(value)].add(metrics)

    @property
    def count(self) -> int:
        return self._all.count

    def means(self) -> dict[str, float]:
        """Mean of every metric over all windows, plus "count"."""
        return self._all.result()

    def breakdown(self) -> dict[str, dict[str, dict[str, float]]]:
        """{breakdown key: {value: means with "count"}}, e.g. out["distance"]["<1"]["mpjpe_mm"]."""
        return {k: {v: m.result() for v, m in sorted(vals.items())} for k, vals in sorted(self._buckets.items())}

    def summary(self) -> dict[str, dict[str, float]]:
        """Flat view: {"all": means, "distance=<1": means, ...}."""
        out = {"all": self.means()}
        for key, vals in self.breakdown().items():
            for value, res in vals.items():
                out[f"{key}={value}"] = res
        return out


class _Mean:
    def __init__(self) -> None:
        self.count = 0
        self._sums: dict[str, float] = defaultdict(float)
        self._counts: dict[str, int] = defaultdict(int)

    def add(self, metrics: dict[str, float]) -> None:
        self.count += 1
        for k, v in metrics.items():
            self._sums[k] += float(v)
            self._counts[k] += 1

    def result(self) -> dict[str, float]:
        out = {k: self._sums[k] / self._counts[k] for k in self._sums}
        out["count"] = self.count
        return out
