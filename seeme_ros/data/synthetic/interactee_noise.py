"""The EgoHMR-style interactee estimate: what a camera-side body estimator would report of the interactee
(``noisy_interactee``: SO(3) rotation noise, distance-dependent translation noise stronger along the viewing ray, a
noisy shape, dropouts and out-of-view frames). Used by the generator's consumers (training windows, evaluation
inputs, the demo's simulated estimator) on any SMPL sequence, not only on synthetic episodes."""

from __future__ import annotations

import math

import numpy as np

from seeme_ros.body import rotations as rot
from seeme_ros.body.params import SmplSequence
from seeme_ros.data import motion as mo
from seeme_ros.data.synthetic.config import InteracteeNoise, SyntheticConfig, default_config


def noisy_interactee(seq: SmplSequence, rng: np.random.Generator, cfg: InteracteeNoise | SyntheticConfig | None = None,
                     camera_pos: np.ndarray | None = None, camera_quat: np.ndarray | None = None,
                     fps: float = 30.0) -> tuple[SmplSequence, np.ndarray]:
    """An EgoHMR-style estimate of ``seq``: (noisy sequence, valid (T,) bool).

    Rotation noise on SO(3) (``exp(w) @ R`` per joint and frame, temporally correlated), translation noise whose
    standard deviation grows with the distance to the camera and is larger along the viewing ray, a noisy body shape,
    and dropouts: random gaps, plus frames where the interactee's pelvis is outside the camera's horizontal field of
    view (when ``camera_quat`` is given). Invalid frames hold the last valid estimate (the first valid one before it).
    Without ``camera_pos`` distances are measured from the origin of ``seq``'s frame (the canonical window frame puts
    the camera there).
    """
    if cfg is None:
        cfg = default_config().noise
    elif isinstance(cfg, SyntheticConfig):
        fps = cfg.fps
        cfg = cfg.noise
    t = len(seq)
    corr = cfg.correlation_frames

    def noise(shape, sigma):
        x = rng.normal(0.0, 1.0, size=shape)
        if corr > 0:
            x = mo.smooth(x, corr)
            x /= max(float(np.std(x)), 1e-9)
        return x * sigma

    go = rot.np_aa_to_mat(noise((t, 3), math.radians(cfg.orient_sigma_deg))) @ rot.np_aa_to_mat(
        seq.global_orient.astype(np.float64))
    bp = rot.np_aa_to_mat(noise((t, 23, 3), math.radians(cfg.pose_sigma_deg))) @ rot.np_aa_to_mat(
        seq.body_pose.astype(np.float64))
    pelvis = seq.transl.astype(np.float64)
    cam = np.zeros((t, 3)) if camera_pos is None else np.asarray(camera_pos, np.float64).reshape(-1, 3)
    ray = pelvis - cam
    dist = np.linalg.norm(ray, axis=1, keepdims=True)
    ray_u = ray / np.maximum(dist, 1e-9)
    sigma = cfg.transl_sigma_m + cfg.transl_sigma_per_m * dist
    dt = noise((t, 3), 1.0) * sigma
    dt = dt + (cfg.depth_factor - 1.0) * (dt * ray_u).sum(1, keepdims=True) * ray_u
    transl = pelvis + dt
    betas = seq.betas.astype(np.float64) + rng.normal(0.0, cfg.betas_sigma, size=seq.betas.shape)
    valid = np.ones(t, bool)
    if cfg.dropout_rate_hz > 0:
        k = rng.poisson(cfg.dropout_rate_hz * t / fps)
        for s in rng.integers(0, t, size=k):
            valid[s:s + int(rng.integers(cfg.dropout_frames[0], cfg.dropout_frames[1] + 1))] = False
    if camera_quat is not None and cfg.fov_deg > 0:
        rc = rot.np_quat_xyzw_to_mat(np.asarray(camera_quat, np.float64).reshape(-1, 4))
        local = np.einsum("tji,tj->ti", rc, ray)  # headset frame: x forward, y left
        valid &= (local[:, 0] > 0) & (np.abs(np.arctan2(local[:, 1], local[:, 0])) < math.radians(cfg.fov_deg) / 2)
    out = SmplSequence(rot.np_mat_to_aa(go), rot.np_mat_to_aa(bp), transl, betas, seq.gender, seq.model)
    if valid.any() and not valid.all():
        idx = np.where(valid, np.arange(t), -1)
        idx = np.maximum.accumulate(idx)
        idx[idx < 0] = int(np.flatnonzero(valid)[0])
        out = SmplSequence(out.global_orient[idx], out.body_pose[idx], out.transl[idx], out.betas, out.gender,
                           out.model)
    return out, valid
