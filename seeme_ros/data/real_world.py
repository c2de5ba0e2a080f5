"""A social world made of real motion: synthetic episodes whose standing people move with real motion capture.

``real_motion_episode(seed, library)`` starts from the synthetic episode of that seed (``data.synthetic``: room,
scenario plan, both people, headset) and, for each person, replaces the frames where the person stands (not walking,
not sitting or about to, not in a hand-over) by a stretch of a real clip from the motion cache
(``data.motion_cache``): a gesturing clip (Bandai respond / call / guide / wave / ...) while that person talks, an
idle clip (ReActIdle) otherwise, so turn-taking stays. The body motion (every joint rotation, the pelvis height and
its sway) is the real clip's; the coupling is imposed on the root only: the clip's mean heading is turned onto the
synthetic person's heading (who faces whom), its mean position moved onto the synthetic person's (low-passed) path
(distance), and its small deviations around those means are kept. Bodies keep the synthetic person's size: the real
clip is scaled by the height ratio (the built-in skeleton is linear in height, so feet stay on the floor).
Where no real clip fits (walking, sitting down, hand-overs, runs shorter than ``min_frames``), the procedural motion
stays. Boundaries are cross-faded over ``blend_frames`` (SLERP of every joint rotation).

The headset pose is recomputed from the new wearer's head with the synthetic episode's tracking jitter re-applied;
contact labels are recomputed; ``frame_labels["real_motion"]`` (T, 2) marks the real frames (wearer, interactee).
Only the public API of ``data.synthetic`` is used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from seeme_ros.body import frames
from seeme_ros.body import rotations as rot
from seeme_ros.body.fk import sequence_joints
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.skeleton import height_from_betas

GESTURE_CONTENTS = ("respond", "call", "guide", "bye", "byebye", "bow", "wave-both-hands", "wave-left-hand",
                    "wave-right-hand", "raise-up-both-hands", "raise-up-left-hand", "raise-up-right-hand")  # fmt: skip


@dataclass
class RealClip:
    clip: str
    seq: SmplSequence  # floor at z = 0 (the cache's)
    kind: str  # "idle" or "gesture"
    height_m: float
    yaw: np.ndarray  # (T,) pelvis heading (unwrapped)


def clip_kind(meta: dict) -> str | None:
    """"idle" (ReActIdle), "gesture" (a standing Bandai content of ``GESTURE_CONTENTS``), else None (not used)."""
    labels = meta.get("labels", {})
    if meta.get("dataset") == "reactidle":
        return "idle"
    if meta.get("dataset") == "bandai" and labels.get("content") in GESTURE_CONTENTS:
        return "gesture"
    return None


def pelvis_yaw(seq: SmplSequence) -> np.ndarray:
    """(T,) unwrapped heading of the pelvis's forward axis (SMPL local +z) about world z."""
    fwd = rot.np_aa_to_mat(seq.global_orient.astype(np.float64))[:, :, 2]
    return np.unwrap(np.arctan2(fwd[:, 1], fwd[:, 0]))


class ClipLibrary:
    """Real clips usable in the social world, by kind. ``from_cache`` reads the train split of a motion cache."""

    def __init__(self, clips: list[tuple[SmplSequence, dict]], fps: float = 30.0):
        self.fps = float(fps)
        self.clips: list[RealClip] = []
        for seq, meta in clips:
            kind = clip_kind(meta)
            if kind is None:
                continue
            if abs(float(meta["fps"]) - self.fps) > 1e-6:
                raise ValueError(f"{meta.get('clip')}: {meta['fps']} fps, the library is {self.fps} fps")
            self.clips.append(RealClip(meta.get("clip", ""), seq, kind, float(height_from_betas(seq.betas)),
                                       pelvis_yaw(seq)))  # fmt: skip

    @classmethod
    def from_cache(cls, root=None, split: str = "train", cfg=None) -> ClipLibrary:
        from seeme_ros.data import motion_cache as mc

        cfg = cfg or mc.load_config()
        train, held = mc.split_clips(root, cfg)
        clips = mc.load_index(root or mc.default_cache_root())["clips"]
        ids = [c for c in {"train": train, "held_out": held}[split] if clip_kind(clips[c])]  # read only usable ones
        return cls(mc.load_clips(ids, root), cfg.fps)

    def count(self, kind: str) -> int:
        return sum(c.kind == kind for c in self.clips)

    def pick(self, kind: str, n: int, rng: np.random.Generator, max_drift_m: float = 0.25,
             max_turn_rad: float = 0.5, tries: int = 20) -> tuple[RealClip, int] | None:  # fmt: skip
        """A (clip, start frame) of ``kind`` with ``n`` frames in which the pelvis stays within ``max_drift_m`` of
        its mean position and turns less than ``max_turn_rad`` (a person standing in place), or None."""
        pool = [c for c in self.clips if c.kind == kind and len(c.seq) >= n]
        for _ in range(tries if pool else 0):
            c = pool[int(rng.integers(len(pool)))]
            s = int(rng.integers(len(c.seq) - n + 1))
            xy = c.seq.transl[s:s + n, :2]
            if np.abs(xy - xy.mean(0)).max() <= max_drift_m and np.ptp(c.yaw[s:s + n]) <= max_turn_rad:
                return c, s
        return None


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


def _dilate(mask: np.ndarray, k: int) -> np.ndarray:
    out = mask.copy()
    for s, e in _runs(mask):
        out[max(0, s - k):e + k] = True
    return out


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    from seeme_ros.data import motion as mo

    return mo.smooth(x, sigma)


def place_clip(real: SmplSequence, real_height: float, real_yaw: np.ndarray, target: SmplSequence,
               target_yaw: np.ndarray, floor_z: float, sigma_frames: float = 15.0) -> SmplSequence:  # fmt: skip
    """The real frames ``real`` (floor z = 0) re-rooted onto ``target`` (same length, the synthetic person): its mean
    heading onto the target's (low-passed) heading, its mean position onto the target's low-passed path, scaled to
    the target's height; body pose unchanged."""
    ratio = float(height_from_betas(target.betas)) / real_height
    mean_yaw = math.atan2(np.sin(real_yaw).mean(), np.cos(real_yaw).mean())
    delta = _smooth(target_yaw, sigma_frames) - mean_yaw  # (n,)
    rz = rot.yaw_matrix(delta)
    go = rz @ rot.np_aa_to_mat(real.global_orient.astype(np.float64))
    dev = (real.transl[:, :2].astype(np.float64) - real.transl[:, :2].mean(0)) * ratio
    xy = _smooth(target.transl[:, :2].astype(np.float64), sigma_frames) + np.einsum("tij,tj->ti", rz[:, :2, :2], dev)
    z = real.transl[:, 2:3].astype(np.float64) * ratio + floor_z
    return SmplSequence(rot.np_mat_to_aa(go), real.body_pose.copy(), np.concatenate([xy, z], 1), target.betas.copy(),
                        target.gender, target.model)  # fmt: skip


def _blend(a: SmplSequence, b: SmplSequence, w: np.ndarray) -> SmplSequence:
    """Per frame: w = 0 -> a, 1 -> b (SLERP of all joint rotations, linear translation)."""
    from seeme_ros.data import motion as mo

    ra = rot.np_aa_to_mat(np.concatenate([a.global_orient[:, None], a.body_pose], 1).astype(np.float64))
    rb = rot.np_aa_to_mat(np.concatenate([b.global_orient[:, None], b.body_pose], 1).astype(np.float64))
    r = rot.np_mat_to_aa(mo.slerp_mats(ra, rb, np.broadcast_to(w[:, None], ra.shape[:2])))
    tr = a.transl * (1 - w[:, None]) + b.transl * w[:, None]
    return SmplSequence(r[:, 0], r[:, 1:], tr, a.betas.copy(), a.gender, a.model)


def _write(seq: SmplSequence, s: int, part: SmplSequence) -> None:
    e = s + len(part)
    seq.global_orient[s:e] = part.global_orient
    seq.body_pose[s:e] = part.body_pose
    seq.transl[s:e] = part.transl


def _contact(joints: np.ndarray, height: float, floor: float, fps: float) -> np.ndarray:
    """(T, 2) soles on the floor, as ``data.synthetic`` labels them (low and slow)."""
    from seeme_ros.data import motion as mo
    from seeme_ros.data import synthetic as sy

    low = mo.sole_heights(joints.astype(np.float64), height) - floor < sy.CONTACT_HEIGHT_M
    speed = np.linalg.norm(np.diff(joints[:, [mo.LEFT_ANKLE, mo.RIGHT_ANKLE], :2], axis=0), axis=-1) * fps
    return low & (np.concatenate([speed[:1], speed]) < sy.CONTACT_SPEED_MPS)


def real_motion_episode(seed: int, library: ClipLibrary, cfg=None, min_frames: int = 45, blend_frames: int = 10,
                        margin_frames: int = 15, rng: np.random.Generator | None = None):  # fmt: skip
    """The synthetic episode of ``seed`` with its standing stretches played by real clips (module docstring).
    Deterministic for (seed, library). Returns a ``data.synthetic.Episode``."""
    from seeme_ros.data import synthetic as sy

    cfg = cfg or sy.default_config()
    ep = sy.generate_episode(seed, cfg)
    if abs(library.fps - ep.fps) > 1e-6:
        raise ValueError(f"library at {library.fps} fps, episodes at {ep.fps} fps")
    rng = rng or np.random.default_rng((int(seed), 0x5EA1))
    n = ep.num_frames
    lab = ep.frame_labels
    people = {"wearer": ep.wearer.copy(), "interactee": ep.interactee.copy()}
    real = np.zeros((n, 2), bool)
    segments = list(ep.segments)
    for k, who in enumerate(("wearer", "interactee")):
        busy = lab["walking"][:, k] | lab[f"{who}_sitting"] | lab["handover"]
        if getattr(ep, f"{who}_seat") is not None:  # sits at some point: sitting down / standing up stay procedural
            busy = np.ones(n, bool)
        free = ~_dilate(busy, margin_frames)
        talking = lab["talker"] == (sy.TALK_WEARER if who == "wearer" else sy.TALK_INTERACTEE)
        syn = people[who]
        syn_yaw = pelvis_yaw(syn)
        for s0, e0 in _runs(free):
            # split the run where the person starts or stops talking, so gestures go with talking
            cuts = [s0] + [t for t in range(s0 + 1, e0) if talking[t] != talking[t - 1]] + [e0]
            for s, e in zip(cuts[:-1], cuts[1:], strict=True):
                if e - s < min_frames:
                    continue
                kind = "gesture" if talking[s] and library.count("gesture") else "idle"
                got = library.pick(kind, e - s, rng)
                if got is None and kind == "gesture":  # no gesture clip that long: an idle one
                    got = library.pick("idle", e - s, rng)
                if got is None:
                    continue
                clip, start = got
                part = place_clip(clip.seq[start:start + e - s], clip.height_m, clip.yaw[start:start + e - s],
                                  syn[s:e], syn_yaw[s:e], ep.room.floor_z)  # fmt: skip
                w = np.ones(e - s)
                b = min(blend_frames, (e - s) // 3)
                if b > 0:
                    ramp = (np.arange(b) + 1.0) / (b + 1.0)
                    if s > 0:
                        w[:b] = ramp
                    if e < n:
                        w[-b:] = ramp[::-1]
                _write(people[who], s, _blend(syn[s:e], part, w))
                real[s:e, k] |= w >= 1.0
                segments.append(sy.Segment(f"real:{clip.clip}@{start}", s, e, who))
    wearer, interactee = people["wearer"], people["interactee"]
    # headset: from the new head, with the synthetic episode's tracking jitter re-applied
    j0, r0 = sequence_joints(ep.wearer)
    p0, q0 = frames.headset_pose_from_head(j0[:, 15], r0[:, 15])
    jw, rw = sequence_joints(wearer)
    p1, q1 = frames.headset_pose_from_head(jw[:, 15], rw[:, 15])
    m0, m1, mc = (rot.np_quat_xyzw_to_mat(np.asarray(q, np.float64)) for q in (q0, q1, ep.camera_quat))
    jitter_rot = np.swapaxes(m0, -1, -2) @ mc  # camera = head-derived pose @ jitter (body frame)
    cam_pos = p1 + (ep.camera_pos - p0)
    cam_quat = rot.np_mat_to_quat_xyzw(m1 @ jitter_rot)
    ji, _ = sequence_joints(interactee)
    labels = dict(lab)
    labels["wearer_contact"] = _contact(jw, float(height_from_betas(wearer.betas)), ep.room.floor_z, ep.fps)
    labels["interactee_contact"] = _contact(ji, float(height_from_betas(interactee.betas)), ep.room.floor_z, ep.fps)
    labels["real_motion"] = real
    return replace(ep, wearer=wearer, interactee=interactee, camera_pos=cam_pos.astype(np.float32),
                   camera_quat=cam_quat.astype(np.float32), scenario=ep.scenario + "+real", segments=segments,
                   frame_labels=labels)  # fmt: skip
