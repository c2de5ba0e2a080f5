"""Input timelines of the live window: headset poses and interactee bodies, resampled to the headset frame stamps.

Owns: the pose timeline and the per-body interactee timelines (sorted by stamp, pruned by age), their resampling to
the frame stamps of a window (linear positions, SLERP rotations on SO(3), clamped at the ends), the observation
coverage of each frame (``interactee_timeout``), and the one map that brings an interactee sample from the frame it
was reported in into the world: ``optical -> body -> world`` composed into one rotation per sample and applied to all
samples at once (``frames.sequence_to_frames``). Everything here is numpy; nothing knows about messages.

Input frames of an interactee sample (``INPUT_FRAMES``): ``"world"``; ``"camera"``: the headset body frame (REP 103,
x forward); ``"optical"``: that camera's ``_optical`` frame (z forward, x right, y down).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from seeme_ros.body import frames
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import (
    np_aa_to_mat,
    np_mat_to_aa,
    np_mat_to_quat_xyzw,
    np_quat_xyzw_to_mat,
    slerp_resample,
)

NS = 1_000_000_000
INPUT_FRAMES = ("world", "camera", "optical")
_FRAME_CODE = {name: i for i, name in enumerate(INPUT_FRAMES)}


@dataclass
class Poses:
    """Headset poses in the world: times (P,) ns, positions (P, 3), quaternions (P, 4) xyzw."""

    times: np.ndarray
    pos: np.ndarray
    quat: np.ndarray

    def from_stamp(self, t_ns: int) -> Poses:
        """The samples from the last one at or before ``t_ns`` on (all when none is before)."""
        k = max(0, int(np.searchsorted(self.times, t_ns, side="right")) - 1)
        return Poses(self.times[k:], self.pos[k:], self.quat[k:]) if k else self

    def at(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (linear) and quaternions (SLERP) at stamps ``t_ns`` (ns), clamped at the ends."""
        p = self.from_stamp(int(np.min(t_ns)))
        rel = (p.times - p.times[0]).astype(np.float64) / NS
        t = (np.asarray(t_ns, np.int64) - p.times[0]).astype(np.float64) / NS
        return interp_poses(rel, p.pos, p.quat, t)


@dataclass
class BodyTrack:
    """One interactee's samples: times (S,) ns, the SMPL samples (S frames, each in its input frame), frame codes."""

    times: np.ndarray
    seq: SmplSequence
    frame: np.ndarray  # (S,) int: index into INPUT_FRAMES

    def from_stamp(self, t_ns: int) -> BodyTrack:
        """Samples from the last one at or before ``t_ns`` on: the earlier ones bracket no later frame."""
        k = max(0, int(np.searchsorted(self.times, t_ns, side="right")) - 1)
        return BodyTrack(self.times[k:], self.seq[k:], self.frame[k:]) if k else self


def interp_poses(times: np.ndarray, pos: np.ndarray, quat: np.ndarray, t: np.ndarray):
    """Positions (linear) and quaternions (SLERP) at times t (s), clamped at the ends."""
    p = np.stack([np.interp(t, times, pos[:, k]) for k in range(3)], axis=-1)
    rv = np_mat_to_aa(np_quat_xyzw_to_mat(quat))
    rv_t = slerp_resample(times, rv, t) if times.shape[0] > 1 else np.repeat(rv[:1], t.shape[0], 0)
    return p, np_mat_to_quat_xyzw(np_aa_to_mat(rv_t))


def coverage(sample_t: np.ndarray, t: np.ndarray, tol: float) -> np.ndarray:
    """(F,) bool: frame time t is observed: bracketing samples at most tol apart, or the nearest within tol."""
    i = np.searchsorted(sample_t, t, side="left")
    exact = (i < sample_t.size) & (sample_t[np.minimum(i, sample_t.size - 1)] == t)
    prev = np.where(i > 0, sample_t[np.maximum(i - 1, 0)], -np.inf)
    nxt = np.where(i < sample_t.size, sample_t[np.minimum(i, sample_t.size - 1)], np.inf)
    bracket = (nxt - prev) <= tol
    near = np.minimum(t - prev, nxt - t) <= tol
    return exact | bracket | near


def resample_body(times: np.ndarray, seq: SmplSequence, t: np.ndarray) -> SmplSequence:
    """SMPL samples at ``times`` (s) -> frames at ``t`` (linear translation, SLERP rotations; clamped ends)."""
    if times.shape[0] == 1:
        return seq[np.zeros(t.shape[0], int)]
    tr = np.stack([np.interp(t, times, seq.transl[:, k]) for k in range(3)], axis=-1)
    rots = np.concatenate([seq.global_orient[:, None], seq.body_pose], axis=1)  # (S, 24, 3)
    rots_t = slerp_resample(times, rots, t)
    return SmplSequence(rots_t[:, 0], rots_t[:, 1:], tr, seq.betas, seq.gender, seq.model)


def camera_at_frames(poses: Poses | None, stamps_ns: np.ndarray, pose_timeout: float):
    """Headset pose at every frame stamp: (pos (F, 3), quat (F, 4), mode). mode is "tracked", "stale" (the newest
    pose is older than ``pose_timeout`` at the last frame) or "static" (no pose at all: the camera rests at the world
    origin)."""
    t = np.asarray(stamps_ns, np.int64)
    if poses is None:
        quat = np.zeros((len(t), 4))
        quat[:, 3] = 1.0
        return np.zeros((len(t), 3)), quat, "static"
    p, q = poses.at(t)
    mode = "tracked" if (t[-1] - poses.times[-1]) / NS <= pose_timeout else "stale"
    return p, q, mode


def track_to_world(track: BodyTrack, poses: Poses | None, body_model=None) -> SmplSequence:
    """Every sample of ``track`` in the world frame: one composed rigid map per sample (optical -> body -> world for
    optical samples, body -> world for camera samples, identity for world samples), applied in one batched call.
    Without headset poses the camera rests at the world origin (camera frame == world frame)."""
    code = track.frame
    moved = code != _FRAME_CODE["world"]
    if not moved.any():
        return track.seq
    S = len(track.seq)
    R = np.tile(np.eye(3), (S, 1, 1))
    t = np.zeros((S, 3))
    if poses is not None:
        idx = np.flatnonzero(moved)
        p, q = poses.at(track.times[idx])
        R[idx] = np_quat_xyzw_to_mat(q)
        t[idx] = p
    optical = code == _FRAME_CODE["optical"]
    R[optical] = R[optical] @ frames.R_BODY_FROM_OPTICAL
    return frames.sequence_to_frames(track.seq, R, t, body_model)


class PoseTimeline:
    """Headset poses (world), sorted by stamp; out-of-order samples are inserted in place, duplicates ignored."""

    def __init__(self) -> None:
        self._t: list[int] = []
        self._pose: list[tuple[np.ndarray, np.ndarray]] = []

    def __len__(self) -> int:
        return len(self._t)

    def push(self, stamp_ns: int, position, quat_xyzw) -> bool:
        i = bisect.bisect_left(self._t, int(stamp_ns))
        if i < len(self._t) and self._t[i] == int(stamp_ns):
            return False
        self._t.insert(i, int(stamp_ns))
        self._pose.insert(i, (np.asarray(position, np.float64), np.asarray(quat_xyzw, np.float64)))
        return True

    def prune(self, horizon_ns: int) -> None:
        k = bisect.bisect_left(self._t, horizon_ns)
        if k > 1:  # keep one sample before the horizon for interpolation
            del self._t[: k - 1]
            del self._pose[: k - 1]

    def exact(self, stamp_ns: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(position, quaternion) of the sample stamped exactly ``stamp_ns``, if there is one (a driver that stamps
        its pose like its image: no interpolation needed)."""
        i = bisect.bisect_left(self._t, int(stamp_ns))
        return self._pose[i] if i < len(self._t) and self._t[i] == int(stamp_ns) else None

    def snapshot(self, since_ns: int | None = None) -> Poses | None:
        """The samples from the last one at or before ``since_ns`` on (all without it): what one window needs."""
        if not self._t:
            return None
        k = 0 if since_ns is None else max(0, bisect.bisect_right(self._t, since_ns) - 1)
        return Poses(np.asarray(self._t[k:], np.int64), np.stack([p for p, _ in self._pose[k:]]),
                     np.stack([q for _, q in self._pose[k:]]))  # fmt: skip


def _stamp(sample: tuple) -> int:
    return sample[0]


class BodyTimelines:
    """Interactee samples per ``body_id`` (1-frame SMPL each, in its input frame), sorted by stamp."""

    def __init__(self) -> None:
        self._bodies: dict[str, list[tuple[int, SmplSequence, int]]] = {}

    def __len__(self) -> int:
        return len(self._bodies)

    def push(self, stamp_ns: int, body_id: str, seq: SmplSequence, frame: str = "world") -> None:
        if len(seq) != 1:
            raise ValueError(f"push_interactee expects a 1-frame sequence, got {len(seq)} frames")
        if frame not in _FRAME_CODE:
            raise ValueError(f"interactee frame must be one of {', '.join(INPUT_FRAMES)}, got {frame!r}")
        buf = self._bodies.setdefault(body_id, [])
        item = (int(stamp_ns), seq, _FRAME_CODE[frame])
        i = bisect.bisect_left(buf, int(stamp_ns), key=_stamp)
        if i < len(buf) and buf[i][0] == int(stamp_ns):
            buf[i] = item
        else:
            buf.insert(i, item)

    def prune(self, horizon_ns: int) -> None:
        for bid in list(self._bodies):
            buf = self._bodies[bid]
            k = bisect.bisect_left(buf, horizon_ns, key=_stamp)
            if k > 1:
                del buf[: k - 1]
            if buf and buf[-1][0] < horizon_ns:
                del self._bodies[bid]

    def snapshot(self, since_ns: int | None = None) -> dict[str, BodyTrack]:
        """Each body's samples from the last one at or before ``since_ns`` on (all without it)."""
        out = {}
        for bid, buf in self._bodies.items():
            k = 0 if since_ns is None else max(0, bisect.bisect_right(buf, since_ns, key=_stamp) - 1)
            part = buf[k:]
            out[bid] = BodyTrack(np.asarray([s[0] for s in part], np.int64), SmplSequence.concat(s[1] for s in part),
                                 np.asarray([s[2] for s in part], np.int64))  # fmt: skip
        return out
