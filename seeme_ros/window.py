"""The canonical window: model inputs for one F-frame window, shared by training, evaluation and the node.

The canonical window frame has its origin at the wearer's headset position at the window's first frame, x along that
headset's heading projected on the horizontal plane, z up (docs/architecture.md). `make_window` maps the world-frame
inputs (headset trajectory, interactee SMPL sequence, scene points) into that frame; `window_to_world` maps an estimate
back. Because every input is expressed relative to the wearer's own camera, anything built on these inputs is
equivariant to a rotation of the world about z plus a translation.

Interactee offset: with `interactee_offset = k`, the model is conditioned on the interactee's frames
`[s + k, s + k + F)` for a window starting at frame `s` (paper Table 5, "future frames").
`interactee_slice(start, cfg)` gives that range; the caller passes exactly those F frames to `make_window`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from seeme_ros.body import frames
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_mat_to_6d, np_quat_xyzw_to_mat


@dataclass(frozen=True)
class WindowConfig:
    """Window geometry; lives in the `window:` section of config/model/*.yaml and in every checkpoint."""

    frames: int = 60  # F, frames per window
    fps: float = 30.0
    scene_points: int = 1024  # N, scene points given to the model
    scene_crop_radius: float = 3.0  # metres, horizontal distance to the people (headset path, interactee pelvis)
    interactee_offset: int = 0  # frames the interactee window is shifted into the future
    use_camera_trajectory: bool = False  # give the headset trajectory to the model as a condition

    def __post_init__(self) -> None:
        if self.frames < 2:
            raise ValueError(f"WindowConfig.frames must be >= 2, got {self.frames}")
        if self.fps <= 0:
            raise ValueError(f"WindowConfig.fps must be > 0, got {self.fps}")
        if self.scene_points < 1:
            raise ValueError(f"WindowConfig.scene_points must be >= 1, got {self.scene_points}")
        if self.scene_crop_radius <= 0:
            raise ValueError(f"WindowConfig.scene_crop_radius must be > 0, got {self.scene_crop_radius}")
        if self.interactee_offset < 0:
            raise ValueError(f"WindowConfig.interactee_offset must be >= 0, got {self.interactee_offset}")

    @classmethod
    def from_dict(cls, d: dict) -> WindowConfig:
        from seeme_ros.config import load_dataclass

        return load_dataclass(cls, d, "window")

    @property
    def span(self) -> int:
        """Frames of input needed after the window start: F plus the interactee offset."""
        return self.frames + self.interactee_offset


@dataclass
class WindowInputs:
    """Model inputs of one window, in the canonical frame. `R`, `origin` map canonical -> world:
    `p_world = R @ p_can + origin`."""

    R: np.ndarray  # (3, 3)
    origin: np.ndarray  # (3,)
    interactee: SmplSequence | None  # F frames, canonical
    scene: np.ndarray | None  # (N, 3) float32, canonical
    camera: np.ndarray | None  # (F, 9) float32: headset position (3) + 6D rotation (body.rotations.mat_to_6d)
    interactee_valid: np.ndarray | None = None  # (F,) bool, frames the interactee was observed (others were filled)

    @property
    def frames(self) -> int:
        if self.camera is not None:
            return int(self.camera.shape[0])
        if self.interactee is not None:
            return len(self.interactee)
        raise ValueError("WindowInputs has neither camera nor interactee; the frame count is unknown")


def interactee_slice(start: int, cfg: WindowConfig) -> slice:
    """Frames of the interactee to condition the window starting at `start` on (honours `interactee_offset`)."""
    s = start + cfg.interactee_offset
    return slice(s, s + cfg.frames)


def _fill_invalid(seq: SmplSequence, valid: np.ndarray) -> SmplSequence:
    """Replace unobserved frames by the nearest observed frame (ties go to the earlier one)."""
    idx_valid = np.flatnonzero(valid)
    frames_idx = np.arange(len(seq))
    pos = np.searchsorted(idx_valid, frames_idx)
    left = idx_valid[np.clip(pos - 1, 0, len(idx_valid) - 1)]
    right = idx_valid[np.clip(pos, 0, len(idx_valid) - 1)]
    src = np.where(np.abs(frames_idx - left) <= np.abs(right - frames_idx), left, right)
    return SmplSequence(
        seq.global_orient[src], seq.body_pose[src], seq.transl[src], seq.betas.copy(), seq.gender, seq.model
    )


def crop_scene(points: np.ndarray, anchors_xy: np.ndarray, cfg: WindowConfig, rng: np.random.Generator) -> np.ndarray:
    """Indices of exactly N points drawn (without replacement when enough remain) among those within
    `scene_crop_radius` (horizontal distance) of any anchor; empty when none is. Horizontal distances are the same in
    the world and the canonical frame, so the crop can run on world points."""
    pts = np.asarray(points)
    if pts.shape[0] == 0:
        return np.zeros(0, np.int64)
    a = np.asarray(anchors_xy, dtype=np.float64)
    step = max(1, a.shape[0] // 16)  # anchors move slowly within a window; 16 of them bound the crop well
    a = a[::step]
    r = cfg.scene_crop_radius
    x, y = pts[:, 0], pts[:, 1]
    lo, hi = a.min(0) - r, a.max(0) + r
    cand = np.flatnonzero((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]))
    cx, cy = x[cand], y[cand]
    d2 = np.full(cand.shape[0], np.inf)
    for ax, ay in a:
        np.minimum(d2, (cx - ax) ** 2 + (cy - ay) ** 2, out=d2)
    keep = cand[d2 <= r * r]
    if keep.size == 0:
        return keep
    n = cfg.scene_points
    return keep[rng.choice(keep.size, size=n, replace=keep.size < n)]


def make_window(
    camera_pos: np.ndarray,
    camera_quat: np.ndarray,
    interactee: SmplSequence | None,
    scene_points: np.ndarray | None,
    cfg: WindowConfig,
    rng: np.random.Generator | None = None,
    interactee_valid: np.ndarray | None = None,
    body_model=None,
) -> WindowInputs:
    """World-frame inputs of one window -> canonical `WindowInputs`.

    camera_pos (F, 3), camera_quat (F, 4) xyzw: the wearer's headset pose over the window (frame 0 anchors the frame).
    interactee: F frames in the world (already shifted by `interactee_offset`, see `interactee_slice`), or None.
    scene_points (M, 3) world, or None. rng draws the scene subsample (default: a fixed seed, so equal inputs give equal
    windows). interactee_valid (F,) bool: observed frames; the others are filled with the nearest observed frame, and a
    window with no observed frame has no interactee. body_model: for the pelvis offset of a real SMPL model (default:
    the built-in skeleton, whose pelvis is `transl`).
    """
    camera_pos = np.asarray(camera_pos, dtype=np.float64)
    camera_quat = np.asarray(camera_quat, dtype=np.float64)
    f = cfg.frames
    if camera_pos.shape != (f, 3) or camera_quat.shape != (f, 4):
        raise ValueError(
            f"make_window: camera_pos {camera_pos.shape} / camera_quat {camera_quat.shape}, "
            f"expected ({f}, 3) / ({f}, 4)"
        )
    if rng is None:
        rng = np.random.default_rng(0)
    R, origin = frames.canonical_frame(camera_pos[0], camera_quat[0])
    R = np.asarray(R, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64)
    Rt = R.T

    cam_pos_can = frames.points_to_canonical(camera_pos, R, origin)
    cam_rot_can = Rt[None] @ np_quat_xyzw_to_mat(camera_quat)
    camera = np.concatenate([cam_pos_can, np_mat_to_6d(cam_rot_can)], axis=1).astype(np.float32)

    inter_can = None
    valid = None
    if interactee is not None:
        if len(interactee) != f:
            raise ValueError(f"make_window: interactee has {len(interactee)} frames, expected {f}")
        if interactee_valid is not None:
            valid = np.asarray(interactee_valid, dtype=bool).reshape(-1)
            if valid.shape != (f,):
                raise ValueError(f"make_window: interactee_valid has shape {valid.shape}, expected ({f},)")
        if valid is not None and not valid.any():
            valid = None
        else:
            seq = interactee if valid is None or valid.all() else _fill_invalid(interactee, valid)
            inter_can = frames.sequence_to_frame(seq, Rt, -Rt @ origin, body_model)

    scene = None
    if scene_points is not None:
        pts = np.asarray(scene_points).reshape(-1, 3)
        anchors = [camera_pos[:, :2]]
        if inter_can is not None:
            anchors.append(np.asarray(seq.transl, np.float64)[:, :2])  # the (filled) interactee, world frame
        idx = crop_scene(pts, np.concatenate(anchors, 0), cfg, rng)
        if idx.size:
            scene = frames.points_to_canonical(pts[idx], R, origin).astype(np.float32)

    return WindowInputs(R=R, origin=origin, interactee=inter_can, scene=scene, camera=camera, interactee_valid=valid)


def sequence_to_canonical(seq_world: SmplSequence, win: WindowInputs, body_model=None) -> SmplSequence:
    """A world-frame SMPL sequence (e.g. the wearer's ground truth) -> the window's canonical frame."""
    Rt = win.R.T
    return frames.sequence_to_frame(seq_world, Rt, -Rt @ win.origin, body_model)


def window_to_world(seq_canonical: SmplSequence, win: WindowInputs, body_model=None) -> SmplSequence:
    """A canonical-frame SMPL sequence (an estimate) -> the world frame."""
    return frames.sequence_to_frame(seq_canonical, win.R, win.origin, body_model)


def points_to_world(points_can: np.ndarray, win: WindowInputs) -> np.ndarray:
    """(..., 3) canonical points (e.g. estimated joints) -> world."""
    return frames.points_to_world(points_can, win.R, win.origin).astype(np.float32)
