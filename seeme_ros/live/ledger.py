"""The publication ledger: which headset frames were published, from which window, and how windows are joined.

Owns: ``FrameEstimate`` (the wearer at one frame, what the node publishes); the record of published frames (every
frame up to ``last_published`` is published or counted as dropped; frames after it that were already published from
the latest window are in ``early``); the blending reference (recently published frames); the latest completed
window's last frame for ``between_frames="latest"`` (``claim_from_latest``); the previous window for warm starts.

Rules (see ``live.stream`` for the timing model): each frame is published exactly once; a window publishes every
not-yet-published frame it covers; frames that fell out of every window before any estimate are dropped and counted.
Boundary blending carries the offset between the newest already-published frame inside a new window and that
window's own estimate of it into the following ``blend_frames`` frames with a linearly decaying weight (translation
added, rotations corrected on SO(3)). All methods are called with the stream's lock held.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_aa_to_mat, np_mat_to_aa
from seeme_ros.body.skeleton import HEAD

EXTRAPOLATE_EXTRA = 2  # between_frames="latest": extrapolate at most stride + this many frames past a window, then hold


@dataclass
class FrameEstimate:
    """The wearer at one headset frame, world frame."""

    index: int  # frame counter since the last reset
    stamp_ns: int
    arrival: float  # time.monotonic() when the frame arrived
    smpl: SmplSequence  # 1 frame
    joints: np.ndarray  # (24, 3)
    joint_rots: np.ndarray  # (24, 3, 3) global joint rotations
    joint_std: np.ndarray  # (24,), empty with one sample
    samples: SmplSequence | None  # K hypotheses as a K-"frame" sequence, when publish_samples
    interactee_id: str
    used_interactee: bool
    used_scene: bool
    window_index: int
    source: str = "window"  # "window": estimated by a window that contains the frame; "latest": from the latest one
    extrapolated_frames: int = 0  # "latest": frames past the window's last frame (translation extrapolation, clamped)


@dataclass
class LatestFrame:
    """The last frame of the latest completed window and its translation velocity (per frame), world frame."""

    frame: FrameEstimate
    velocity: np.ndarray  # (3,)


def blend(cur: SmplSequence, start: int, ref: SmplSequence, n: int) -> SmplSequence:
    """Carry the offset between ``ref`` (1 frame, already published) and ``cur[start]`` into cur's frames after
    ``start`` with weights n/(n+1), (n-1)/(n+1), ... 1/(n+1); translation additively, rotations on SO(3)."""
    out = cur.copy()
    if n <= 0 or start >= len(cur) - 1:
        return out
    d_tr = ref.transl[0].astype(np.float64) - cur.transl[start].astype(np.float64)
    r_cur = np_aa_to_mat(np.concatenate([cur.global_orient[:, None], cur.body_pose], 1).astype(np.float64))
    r_ref = np_aa_to_mat(np.concatenate([ref.global_orient[:, None], ref.body_pose], 1).astype(np.float64))[0]
    corr = np_mat_to_aa(r_ref @ np.swapaxes(r_cur[start], -1, -2))  # (24, 3): left correction per joint
    stop = min(len(cur), start + 1 + n)
    f = np.arange(start + 1, stop)
    w = 1.0 - (f - start) / (n + 1.0)
    r = np_aa_to_mat(corr[None] * w[:, None, None]) @ r_cur[f]
    aa = np_mat_to_aa(r)
    out.global_orient[f] = aa[:, 0]
    out.body_pose[f] = aa[:, 1:]
    out.transl[f] = cur.transl[f] + w[:, None] * d_tr
    return out


def hold_extend(seq: SmplSequence, src_idx: list[int | None]) -> SmplSequence:
    """Frames of ``seq`` picked by ``src_idx``; None entries continue after the last picked frame (pose held,
    translation extrapolated at the last velocity)."""
    last = max(i for i in src_idx if i is not None)
    vel = seq.transl[last] - seq.transl[last - 1] if last > 0 else np.zeros(3, np.float32)
    pick, extra, k = [], [], 0
    for i in src_idx:
        if i is None:
            k += 1
        pick.append(last if i is None else i)
        extra.append(k if i is None else 0)
    out = seq[np.asarray(pick)]
    out.transl = out.transl + np.asarray(extra, np.float32)[:, None] * vel
    return out


class Ledger:
    """What was published since the last reset (see the module docstring)."""

    def __init__(self) -> None:
        self.last_published = -1  # every frame up to this index is published (or dropped)
        self.early: set[int] = set()  # frames after last_published already published from the latest window
        self.recent: dict[int, SmplSequence] = {}  # recently published frames (world): the blending reference
        self.latest: LatestFrame | None = None
        self.previous: tuple[list[int], SmplSequence] | None = None  # previous window (indices, world estimate)

    def published(self, idx: int) -> bool:
        return idx <= self.last_published or idx in self.early

    def claim_through(self, frames_: list[tuple[int, int, float]], idx: int, stride: int,
                      head_at=None) -> list[FrameEstimate]:  # fmt: skip
        """Frame ``idx`` and every earlier unpublished frame after the latest window's last frame, in stamp order,
        from the latest window (``claim_from_latest``); ``frames_`` holds (index, stamp_ns, arrival) of the buffered
        frames. Claiming the earlier ones too keeps publication in stamp order: a frame whose window still runs (or
        was superseded) is published now instead of after a later one."""
        lt = self.latest
        if lt is None:
            return []
        lo = max(self.last_published, lt.frame.index)
        out = []
        for i, stamp, arrival in frames_:
            if lo < i <= idx and i not in self.early:
                out.append(self.claim_from_latest(i, stamp, arrival, stride, head_at))
        return out

    def claim_from_latest(self, idx: int, stamp_ns: int, arrival: float, stride: int,
                          head_at=None) -> FrameEstimate | None:  # fmt: skip
        """Frame ``idx`` from the latest window's last frame: pose held, translation (and joints) moved so that the
        head sits at ``head_at(stamp_ns)`` (head anchoring: where the headset pose at that stamp puts it), or, when
        that is None (no anchoring, no pose yet), by the last velocity times the frames since, at most stride +
        EXTRAPOLATE_EXTRA (``hold_extend``'s rule, without FK). Marks the frame published; None when there is no
        window yet or the frame is published already."""
        lt = self.latest
        if lt is None or idx <= lt.frame.index or self.published(idx):
            return None
        k = min(idx - lt.frame.index, stride + EXTRAPOLATE_EXTRA)
        src = lt.frame
        head = head_at(stamp_ns) if head_at is not None else None
        d = lt.velocity * np.float32(k) if head is None else (head - src.joints[HEAD]).astype(np.float32)
        s = src.smpl
        smpl = SmplSequence(s.global_orient, s.body_pose, s.transl + d, s.betas, s.gender)
        samples = None
        if src.samples is not None:
            q = src.samples
            samples = SmplSequence(q.global_orient, q.body_pose, q.transl + d, q.betas, q.gender)
        self.early.add(idx)
        self.recent[idx] = smpl
        return FrameEstimate(
            index=idx, stamp_ns=stamp_ns, arrival=arrival, smpl=smpl, joints=src.joints + d,
            joint_rots=src.joint_rots, joint_std=src.joint_std, samples=samples, interactee_id=src.interactee_id,
            used_interactee=src.used_interactee, used_scene=src.used_scene, window_index=src.window_index,
            source="latest", extrapolated_frames=k,
        )  # fmt: skip

    def plan(self, indices: list[int]) -> tuple[list[int], int | None, SmplSequence | None]:
        """For a window over frame ``indices``: the positions in it still to publish, and the blending reference (the
        index and 1-frame estimate of the newest frame already published before the first of those, inside the
        window), or (None, None)."""
        todo = [k for k, i in enumerate(indices) if not self.published(i)]
        if not todo:
            return todo, None, None
        lo = indices[todo[0]]
        ref = max((i for i in self.recent if indices[0] <= i < lo), default=None)
        return todo, ref, (self.recent[ref] if ref is not None else None)

    def commit(self, indices: list[int], out: list[FrameEstimate], world: SmplSequence, last: FrameEstimate,
               velocity: np.ndarray) -> tuple[list[FrameEstimate], int]:  # fmt: skip
        """Record a finished window: returns (the frames to publish, frames dropped before the window's first)."""
        self.previous = (list(indices), world)
        out = [f for f in out if f.index not in self.early]  # a superseded trigger published from the latest window
        wm = self.last_published
        dropped = sum(1 for i in range(wm + 1, indices[0]) if i not in self.early) if wm >= 0 else 0
        self.last_published = max(wm, indices[-1])
        self.early = {i for i in self.early if i > self.last_published}
        if out:
            self.recent[out[-1].index] = out[-1].smpl
        self.recent = {i: v for i, v in self.recent.items() if i >= self.last_published}
        self.latest = LatestFrame(last, np.asarray(velocity, np.float32))
        return out, dropped
