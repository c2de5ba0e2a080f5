"""One synthetic episode prepared for a live session (``SyntheticSource``: the wearer's ground truth, the headset
trajectory, the interactee as the simulated estimator reports it and its ground truth, the scene cloud) and the
session's frame clock (``FrameClock``: the stamp of headset frame i)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from seeme_ros.body import fk
from seeme_ros.body.params import SmplSequence


@dataclass
class SyntheticSource:
    """One synthetic episode prepared for publishing (world frame)."""

    fps: float
    n_frames: int  # frames to publish
    camera_pos: np.ndarray  # (T, 3)
    camera_quat: np.ndarray  # (T, 4) xyzw
    wearer: SmplSequence  # ground truth
    interactee: SmplSequence  # as the simulated estimator reports it (noisy, held over dropouts)
    interactee_valid: np.ndarray  # (T,) bool: frames the estimator reports
    interactee_true: SmplSequence  # ground truth
    interactee_true_joints: np.ndarray  # (T, 24, 3): drawn into the images
    scene_points: np.ndarray  # (N, 3) float32
    scenario: str
    seed: int


def synthetic_source(seed: int, duration_s: float, scenario: str | None = None, cfg=None) -> SyntheticSource:
    """An episode of the synthetic social world, long enough for ``duration_s`` seconds at the config's fps.

    ``scenario`` (one of ``synthetic.SCENARIOS``) forces the first phase; None draws it from the config's weights.
    The interactee estimate's noise is drawn from a generator seeded with ``seed`` (deterministic).
    """
    from seeme_ros.data import synthetic as syn

    cfg = syn.default_config() if cfg is None else cfg
    if duration_s <= 0:
        raise ValueError(f"duration must be > 0 s, got {duration_s}")
    if scenario is not None:
        if scenario not in syn.SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r} (one of {', '.join(syn.SCENARIOS)})")
        weights = {name: (1.0 if name == scenario else 0.0) for name in syn.SCENARIOS}
        cfg = replace(cfg, scenarios=syn.ScenarioWeights(**weights))
    n = int(round(duration_s * cfg.fps))
    cfg = replace(cfg, episode_seconds=max((n + 2) / cfg.fps, 30.0 / cfg.fps + 1e-6, cfg.episode_seconds))
    ep = syn.generate_episode(seed, cfg)
    noisy, valid = syn.noisy_interactee(ep.interactee, np.random.default_rng([seed, 1]), cfg, ep.camera_pos,
                                        ep.camera_quat)  # fmt: skip
    true_joints, _ = fk.sequence_joints(ep.interactee)
    return SyntheticSource(
        fps=float(ep.fps), n_frames=min(n, ep.num_frames), camera_pos=np.asarray(ep.camera_pos, np.float64),
        camera_quat=np.asarray(ep.camera_quat, np.float64), wearer=ep.wearer, interactee=noisy,
        interactee_valid=np.asarray(valid, bool), interactee_true=ep.interactee, interactee_true_joints=true_joints,
        scene_points=np.asarray(ep.scene_points, np.float32), scenario=ep.scenario, seed=int(seed),
    )  # fmt: skip


@dataclass
class FrameClock:
    """Stamp of headset frame i: ``t0_ns + i * dt``."""

    fps: float
    t0_ns: int = 0

    def stamp(self, i: int) -> int:
        return self.t0_ns + int(round(i * 1e9 / self.fps))

    def index(self, stamp_ns: int) -> int:
        return int(round((stamp_ns - self.t0_ns) * self.fps / 1e9))


def random_window(window_cfg, seed: int = 0, scene_points: int = 600):
    """A canonical window of random but plausible inputs (a slowly turning headset, a jittering interactee 1.5 m in
    front, a uniform scene): what engine timings and engine-equality tests feed the estimator."""
    from seeme_ros.body.rotations import np_mat_to_quat_xyzw, yaw_matrix
    from seeme_ros.window import make_window

    rng = np.random.default_rng(seed)
    F = window_cfg.frames
    cam_pos = np.array([1.0, 2.0, 1.6]) + np.cumsum(rng.normal(0, 0.02, (F, 3)), 0)
    cam_quat = np_mat_to_quat_xyzw(yaw_matrix(0.7 + np.linspace(0, 0.2, F)))
    f32 = np.float32
    inter = SmplSequence(rng.normal(0, 0.3, (F, 3)).astype(f32), rng.normal(0, 0.2, (F, 23, 3)).astype(f32),
                         (rng.normal(0, 0.05, (F, 3)) + [2.5, 2.0, 0.9]).astype(f32), np.zeros(10, f32))  # fmt: skip
    scene = rng.uniform(-4, 4, (scene_points, 3)) + [1.0, 2.0, 0.0]
    return make_window(cam_pos, cam_quat, inter, scene, window_cfg, rng)
