"""What one evaluation sequence feeds the stream: timestamped inputs as the node would receive them, plus ground truth.

Every source (the synthetic world, EgoBody, a BVH pair, a rosbag) becomes an ``EvalInputs``; ``runner.py`` replays it
through ``stream.WindowStream`` exactly as the node does. Stamps are integer nanoseconds. Headset frames (the clock)
are what the node steps on; headset poses, interactee samples and ground truth carry their own stamps and may miss
frames (gaps, tracking dropouts).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from seeme_ros.body.params import SmplSequence

T0_NS = 1_700_000_000 * 1_000_000_000  # stamp of frame 0 for sources without clock times (synthetic, BVH, EgoBody)
BODY_ID = "interactee"


@dataclass
class EvalInputs:
    name: str
    fps: float  # nominal headset frame rate (metrics' mm/s^2)
    frame_stamps_ns: np.ndarray  # (T,) int64, headset frames: the clock
    pose_stamps_ns: np.ndarray  # (P,) int64
    pose_pos: np.ndarray  # (P, 3) float64, headset position (world)
    pose_quat: np.ndarray  # (P, 4) float64 xyzw, unit (headset body frame in the world)
    inter_stamps_ns: np.ndarray  # (I,) int64: interactee samples (estimates as the node receives them)
    interactee: SmplSequence | None  # I frames
    inter_frame: np.ndarray  # (I,) str: the frame each sample is in, one of live.inputs.INPUT_FRAMES
    scene_points: np.ndarray | None  # (N, 3) float32 world
    gt_stamps_ns: np.ndarray  # (G,) int64: wearer ground truth
    gt: SmplSequence  # G frames, world
    inter_gt_stamps_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # true interactee
    inter_gt: SmplSequence | None = None  # for the distance / gaze breakdowns
    source: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def num_frames(self) -> int:
        return int(self.frame_stamps_ns.shape[0])


def unit_quats(q) -> np.ndarray:
    """Normalise quaternions exactly as ``ros.conversions.pose_from_msg`` does (float64, divided by the norm), so that
    inputs built here and inputs parsed from a bag are bit-identical."""
    q = np.asarray(q, np.float64).reshape(-1, 4)
    return np.stack([row / float(np.linalg.norm(row)) for row in q])


def match_stamps(frames_ns: np.ndarray, stamps_ns: np.ndarray, tol_ns: float) -> np.ndarray:
    """For each frame stamp, the index of the nearest of ``stamps_ns`` (sorted) within ``tol_ns``, else -1."""
    frames_ns = np.asarray(frames_ns, np.int64)
    stamps_ns = np.asarray(stamps_ns, np.int64)
    if stamps_ns.size == 0:
        return np.full(frames_ns.shape, -1)
    i = np.searchsorted(stamps_ns, frames_ns)
    lo = np.clip(i - 1, 0, stamps_ns.size - 1)
    hi = np.clip(i, 0, stamps_ns.size - 1)
    best = np.where(np.abs(stamps_ns[lo] - frames_ns) <= np.abs(stamps_ns[hi] - frames_ns), lo, hi)
    return np.where(np.abs(stamps_ns[best] - frames_ns) <= tol_ns, best, -1)


def from_episode(ep, name: str | None = None, interactee: str = "noisy", noise_seed: int = 0, noise_cfg=None,
                 source: str = "synthetic") -> EvalInputs:  # fmt: skip
    """An episode (``data.synthetic.Episode``, ``data.windows.EpisodeArrays``, ``data.bvh.BvhPair``): one headset frame,
    pose and ground truth per episode frame.

    interactee: "noisy" feeds an EgoHMR-style estimate (``data.synthetic.noisy_interactee``, seeded by
    ``noise_seed`` and the episode's seed; frames it drops are not sent), "clean" the true interactee every frame.
    """
    n = len(ep.wearer)
    dt = int(round(1e9 / float(ep.fps)))
    stamps = T0_NS + np.arange(n, dtype=np.int64) * dt
    if interactee == "clean":
        inter, valid = ep.interactee, np.ones(n, bool)
    elif interactee == "noisy":
        from seeme_ros.data import synthetic

        cfg = synthetic.default_config() if noise_cfg is None else noise_cfg
        rng = np.random.default_rng((int(noise_seed), int(getattr(ep, "seed", 0)), n))
        inter, valid = synthetic.noisy_interactee(ep.interactee, rng, cfg, camera_pos=ep.camera_pos,
                                                  camera_quat=ep.camera_quat)  # fmt: skip
    else:
        raise ValueError(f"interactee must be 'noisy' or 'clean', not {interactee!r}")
    idx = np.flatnonzero(valid)
    return EvalInputs(
        name=name or f"{source}-{getattr(ep, 'seed', 0)}",
        fps=float(ep.fps),
        frame_stamps_ns=stamps,
        pose_stamps_ns=stamps.copy(),
        pose_pos=np.asarray(ep.camera_pos, np.float64),
        pose_quat=unit_quats(ep.camera_quat),
        inter_stamps_ns=stamps[idx],
        interactee=inter[idx] if idx.size else None,
        inter_frame=np.full(idx.size, "world"),
        scene_points=None if ep.scene_points is None else np.asarray(ep.scene_points, np.float32),
        gt_stamps_ns=stamps.copy(),
        gt=ep.wearer.copy(),
        inter_gt_stamps_ns=stamps.copy(),
        inter_gt=ep.interactee.copy(),
        source=source,
        notes=[f"interactee: {interactee}" + (f" ({n - idx.size} of {n} frames dropped)" if idx.size < n else "")],
    )


def from_real_episode(ep, name: str, interactee: str = "noisy", noise_seed: int = 0, noise_cfg=None) -> EvalInputs:
    """A real-motion-world episode (``data.real_world.real_motion_episode``) fed like ``from_episode``, with the
    wearer's ground truth only on the frames where the wearer moves with a real clip
    (``frame_labels["real_motion"][:, 0]``): the procedural frames are not scored. None when the wearer has no real
    frame."""
    real = np.asarray(ep.frame_labels["real_motion"][:, 0], bool)
    if not real.any():
        return None
    inp = from_episode(ep, name, interactee, noise_seed, noise_cfg, source="real_motion")
    idx = np.flatnonzero(real)
    inp.gt_stamps_ns = inp.gt_stamps_ns[idx]
    inp.gt = ep.wearer[idx]
    inp.notes.append(f"wearer ground truth on the {idx.size} of {real.size} frames played by real clips")
    return inp


def from_egobody(seq) -> EvalInputs:
    """A ``data.egobody.EgoBodySequence``: headset frames and poses at its PV frames, the interactee's ground truth
    where it is observed (``interactee_valid``), the wearer's ground truth where it exists."""
    stamps = T0_NS + np.asarray(seq.stamps_ns, np.int64)
    iv = np.flatnonzero(seq.interactee_valid)
    wv = np.flatnonzero(seq.wearer_valid)
    hp = seq.interactee_has_params if np.size(seq.interactee_has_params) else seq.interactee_valid
    pv = np.flatnonzero(hp)
    return EvalInputs(
        name=seq.recording,
        fps=float(seq.fps),
        frame_stamps_ns=stamps,
        pose_stamps_ns=stamps.copy(),
        pose_pos=np.asarray(seq.camera_pos, np.float64),
        pose_quat=unit_quats(seq.camera_quat),
        inter_stamps_ns=stamps[iv],
        interactee=seq.interactee[iv] if iv.size else None,
        inter_frame=np.full(iv.size, "world"),
        scene_points=np.asarray(seq.scene_points, np.float32),
        gt_stamps_ns=stamps[wv],
        gt=seq.wearer[wv],
        inter_gt_stamps_ns=stamps[pv],
        inter_gt=seq.interactee[pv],
        source="egobody",
        notes=[f"interactee: ground truth where visible ({iv.size} of {len(stamps)} frames)"],
    )
