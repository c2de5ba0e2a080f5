"""Scoring of a live demo session (``ros.demo_session.SessionResult``) against the hidden ground truth: per-frame
arrays in time order (``frame_series``: estimates, ground truth, the interactee moved into the world, latencies),
then ``score``: counts, latency statistics and the error metrics, per frame and over non-overlapping windows of F
consecutive scored frames, each window scored by ``eval.scoring.score_window`` (the scorer of ``seeme-eval`` and
training validation) with the distance breakdown. ``Scorer`` keeps the running MPJPE of the live progress line.
Pure numpy on the observer's records; no ROS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from seeme_ros.eval.scoring import score_window


class Scorer:
    """Per-frame errors of the estimates that have a ground truth (incremental: ``update`` scores new frames)."""

    def __init__(self, data, body_model=None):
        self.data = data
        self.body_model = body_model
        self.mpjpe_mm: dict[int, float] = {}  # pelvis-aligned, per frame

    def update(self) -> None:
        from seeme_ros.metrics import mpjpe

        new = [s for s in self.data.estimates if s not in self.mpjpe_mm and s in self.data.ground_truth]
        if not new:
            return
        joints, _ = world_joints([self.data.ground_truth[s] for s in new], self.body_model)
        for k, s in enumerate(new):
            self.mpjpe_mm[s] = mpjpe(self.data.estimates[s].joints[None], joints[k][None])

    def running_mpjpe(self) -> float:
        return float(np.mean(list(self.mpjpe_mm.values()))) if self.mpjpe_mm else math.nan


def world_joints(seqs, body_model=None) -> tuple[np.ndarray, np.ndarray]:
    """FK of a list of 1-frame SMPL sequences (grouped by shape): joints (N, 24, 3), global rotations (N, 24, 3, 3)."""
    from seeme_ros.body import fk
    from seeme_ros.body.params import SmplSequence

    joints = np.zeros((len(seqs), 24, 3), np.float64)
    rots = np.zeros((len(seqs), 24, 3, 3), np.float64)
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(seqs):
        groups.setdefault((tuple(np.round(s.betas, 6)), s.gender), []).append(i)
    for idx in groups.values():
        j, r = fk.sequence_joints(SmplSequence.concat(seqs[i] for i in idx), body_model)
        joints[idx], rots[idx] = j, r
    return joints, rots


def latency_stats(values) -> dict:
    """Percentiles, mean and max of the finite values (None each when there is none)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], np.float64)
    if v.size == 0:
        return {"frames": 0, "p50": None, "p95": None, "p99": None, "mean": None, "max": None}
    return {"frames": int(v.size), "p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)),
            "p99": float(np.percentile(v, 99)), "mean": float(v.mean()), "max": float(v.max())}  # fmt: skip


@dataclass
class FrameSeries:
    """Everything scored, per frame in time order (frames with an estimate)."""

    stamps: np.ndarray  # (N,) int64
    t: np.ndarray  # (N,) s since the first frame sent
    index: np.ndarray  # (N,) frame number (position in ``sent``)
    est_joints: np.ndarray  # (N, 24, 3)
    est_root: np.ndarray  # (N, 3, 3)
    has_gt: np.ndarray  # (N,) bool
    gt_joints: np.ndarray  # (N, 24, 3) (NaN without ground truth)
    gt_root: np.ndarray  # (N, 3, 3)
    inter_joints: np.ndarray  # (N, 24, 3) interactee, world: the ground truth when recorded, else as reported
    #  (held over gaps, NaN before the first sample)
    inter_truth: bool  # inter_joints is the interactee's ground truth
    inter_seen: np.ndarray  # (N,) bool: a reported interactee sample with this stamp
    cam_pos: np.ndarray  # (N, 3) (NaN without a pose)
    latency_ms: np.ndarray  # (N,) headset frame published (else: its image arrived here) -> estimate arrived here
    node_latency_ms: np.ndarray
    used_interactee: np.ndarray
    used_scene: np.ndarray


def interactee_world(data, body_model=None) -> dict[int, object]:
    """Interactee samples moved into the world frame with the headset pose at their stamp, by the node's own map
    (``live.inputs.track_to_world``: optical -> body -> world); camera-frame samples are left out without a pose."""
    from seeme_ros.body.params import SmplSequence
    from seeme_ros.live import inputs

    stamps = sorted(data.bodies)
    if not stamps:
        return {}
    names = []
    for t in stamps:
        fid = data.bodies[t].frame_id
        names.append("world" if fid == "world" else "optical" if fid.endswith("_optical") else "camera")
    code = np.array([inputs.INPUT_FRAMES.index(n) for n in names])
    poses = None
    if data.poses:
        pose_t = np.asarray(sorted(data.poses), np.int64)
        poses = inputs.Poses(pose_t, np.stack([data.poses[int(t)][0] for t in pose_t]),
                             np.stack([data.poses[int(t)][1] for t in pose_t]))  # fmt: skip
    keep = [k for k, n in enumerate(names) if n == "world" or poses is not None]
    if not keep:
        return {}
    track = inputs.BodyTrack(np.asarray(stamps, np.int64)[keep],
                             SmplSequence.concat(data.bodies[stamps[k]].seq for k in keep), code[keep])  # fmt: skip
    world = inputs.track_to_world(track, poses, body_model)
    return {int(t): world[k] for k, t in enumerate(track.times)}


def frame_series(res, body_model=None) -> FrameSeries:
    """Per-frame arrays of a session (``ros.demo_session.SessionResult``), frames with an estimate in time order."""
    from seeme_ros.body.rotations import np_quat_xyzw_to_mat

    d = res.data
    order = [(i, s) for i, s in enumerate(res.sent) if s in d.estimates]
    n = len(order)
    stamps = np.asarray([s for _, s in order], np.int64)
    t0 = res.sent[0] if res.sent else 0
    nan3 = np.full((n, 24, 3), np.nan)
    gt_j, gt_r = nan3.copy(), np.tile(np.eye(3), (n, 1, 1))
    has_gt = np.asarray([s in d.ground_truth for s in stamps], bool)
    if has_gt.any():
        j, r = world_joints([d.ground_truth[int(s)] for s in stamps[has_gt]], body_model)
        gt_j[has_gt], gt_r[has_gt] = j, r[:, 0]
    reported = interactee_world(d, body_model)
    inter_seen = np.asarray([int(s) in reported for s in stamps], bool)
    inter = d.interactee_truth or reported
    inter_j = nan3.copy()
    if inter:
        keys = sorted(inter)
        j, _ = world_joints([inter[k] for k in keys], body_model)
        pos = np.searchsorted(np.asarray(keys, np.int64), stamps, side="right") - 1  # last sample at or before
        ok = pos >= 0
        inter_j[ok] = j[pos[ok]]
    cam = np.full((n, 3), np.nan)
    for k, s in enumerate(stamps):
        if int(s) in d.poses:
            cam[k] = d.poses[int(s)][0]

    sent_at = getattr(res, "sent_at", None) or {}

    def lat(s):  # from the frame's publication (the feeding process's clock) when known, else its arrival here
        img = sent_at.get(int(s), d.images.get(int(s)))
        return (d.estimates[int(s)].received - img) * 1e3 if img is not None else np.nan

    ests = [d.estimates[int(s)] for s in stamps]
    return FrameSeries(
        stamps=stamps, t=(stamps - t0) / 1e9, index=np.asarray([i for i, _ in order], int),
        est_joints=np.asarray([e.joints for e in ests], np.float64).reshape(n, 24, 3),
        est_root=np_quat_xyzw_to_mat(np.asarray([e.root_quat for e in ests]).reshape(n, 4)) if n else
        np.zeros((0, 3, 3)),
        has_gt=has_gt, gt_joints=gt_j, gt_root=gt_r, inter_joints=inter_j, inter_truth=bool(d.interactee_truth),
        inter_seen=inter_seen, cam_pos=cam,
        latency_ms=np.asarray([lat(s) for s in stamps], np.float64),
        node_latency_ms=np.asarray([e.node_latency_ms for e in ests], np.float64),
        used_interactee=np.asarray([e.used_interactee for e in ests], bool),
        used_scene=np.asarray([e.used_scene for e in ests], bool),
    )  # fmt: skip


def consecutive_runs(index: np.ndarray, mask: np.ndarray) -> list[np.ndarray]:
    """Positions of maximal runs of consecutive frame numbers where ``mask`` holds."""
    runs, cur = [], []
    for k in range(len(index)):
        if mask[k] and (not cur or index[k] == index[cur[-1]] + 1):
            cur.append(k)
        else:
            if cur:
                runs.append(np.asarray(cur))
            cur = [k] if mask[k] else []
    if cur:
        runs.append(np.asarray(cur))
    return runs


def score(res, fs: FrameSeries) -> dict:
    """Counts, latency and (with ground truth) the error metrics of a session."""
    from seeme_ros import metrics as M

    d = res.data
    F = res.window_frames
    sent = set(res.sent)
    steady = fs.index >= F - 1  # the first F - 1 frames wait for the first window to fill
    n_est = len(fs.stamps)
    recv = np.sort([d.estimates[int(s)].received for s in fs.stamps[steady]]) if steady.any() else np.zeros(0)
    rate = float((recv.size - 1) / (recv[-1] - recv[0])) if recv.size > 1 and recv[-1] > recv[0] else None
    out = {
        "frames_sent": len(res.sent),
        "estimates_received": n_est,
        "missing": len(res.sent) - n_est,
        "missing_frames": [i for i, st in enumerate(res.sent) if st not in d.estimates][:50],  # frame numbers
        "frames_seen_by_node": res.counters.get("frames"),
        "duplicate_estimates": d.duplicate_estimates,
        "unexpected_estimates": sum(1 for s in d.estimates if s not in sent),
        "estimate_rate_hz": rate,
        "input_rate_hz": float((len(res.sent) - 1) / res.send_s) if res.send_s > 0 and len(res.sent) > 1 else None,
        "latency_ms": {**latency_stats(fs.latency_ms[steady]),
                       "definition": "headset image published by the feeding process (bag replay / synthetic driver) "
                                     "-> /wearer/estimate arrival in that process, frames after the first window "
                                     f"filled (frame >= {F - 1})"},
        "node_latency_ms": {**latency_stats(fs.node_latency_ms[steady]),
                            "definition": "WearerEstimate.latency_ms (image arrival at the node -> publication)"},
        "fill_latency_ms": {**latency_stats(fs.latency_ms[~steady]),
                            "definition": f"the first {F - 1} frames, published by the first window"},
        "used_interactee_fraction": float(fs.used_interactee.mean()) if n_est else None,
        "used_scene_fraction": float(fs.used_scene.mean()) if n_est else None,
    }  # fmt: skip
    gt = fs.has_gt
    if not gt.any():
        out["metrics"] = None
        return out
    pe, pg = fs.est_joints[gt], fs.gt_joints[gt]
    per_frame = np.linalg.norm(M.pelvis_aligned(pe) - M.pelvis_aligned(pg), axis=-1).mean(-1) * 1e3
    world = np.linalg.norm(pe - pg, axis=-1) * 1e3
    acc = M.MetricAccumulator()
    for run in consecutive_runs(fs.index, gt & steady):
        for k in range(0, len(run) - F + 1, F):  # non-overlapping windows of F frames
            w = run[k : k + F]
            inter = fs.inter_joints[w] if np.isfinite(fs.inter_joints[w]).all() else None
            s = score_window(fs.est_joints[w], fs.gt_joints[w], fs.est_root[w], fs.gt_root[w], res.fps, inter)
            acc.add(s.metrics, **s.breakdown)
    out["metrics"] = {
        "frames": int(gt.sum()),
        "per_frame": {
            "mpjpe_mm": float(per_frame.mean()),
            "mpjpe_mm_p95": float(np.percentile(per_frame, 95)),
            "world_mpjpe_mm": float(world.mean()),
            "world_pelvis_mm": float(world[:, 0].mean()),
            "orientation_error": M.orientation_error(fs.est_root[gt], fs.gt_root[gt]),
        },
        "windows": ({"window_frames": F, **acc.means()} if acc.count else {"window_frames": F, "count": 0}),
        "by_distance": acc.breakdown().get("distance", {}) if acc.count else {},
        "definitions": "per_frame.mpjpe_mm: pelvis-aligned MPJPE of every scored frame; world_*: no alignment; "
                       "windows: seeme_ros.metrics.window_metrics over non-overlapping windows of window_frames "
                       "consecutive frames (translation error head-aligned per window)",
    }  # fmt: skip
    return out
