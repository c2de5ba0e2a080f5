"""Offline evaluation through the live node's streaming core (``stream.WindowStream``), deterministic and as fast as
the machine allows (no real-time playback).

Each sequence's timestamped inputs (``EvalInputs``) are pushed into a fresh ``WindowStream`` in stamp order (at equal
stamps: headset pose, then interactee, then the frame), and every window job the stream cuts is run synchronously
with ``WindowStream.run`` - the code the node's worker thread runs. The published per-frame estimates are grouped into
consecutive blocks of F frames (with the default stride F these are exactly the model's non-overlapping windows, the
paper's protocol) and each block is scored against the wearer's ground truth with ``metrics.window_metrics``. Every
block counts (no outlier exclusion); blocks with fewer than 3 ground-truth frames cannot be scored and are counted as
skipped. With K > 1 samples the headline is the stream's mean estimate; best-of-K (per window, the sample with the
lowest MPJPE) is an oracle, reported separately.

As in the paper's protocol the wearer's ground-truth shape (betas) is given to forward kinematics
(``Estimator.wearer_betas``). Breakdowns (paper Tables 3 and 4) come from the ground truth: the wearer-interactee
distance bin (``metrics.distance_bin``) and mutual gaze within 30 / 60 degrees (``metrics.mutual_gaze``), where the
true interactee is known.

The settings and the conditions each gives the model are ``conditions.CONDITIONS`` (shared with training
validation); every block is scored by ``eval.scoring.score_window`` (shared with training validation and the demo).
Baselines: "mean_pose" is baseline (a), ``eval.baselines.MeanPoseEstimator`` (the training set's mean pose at the mean
wearer-interactee offset, facing the interactee; fit with ``fit_mean_pose``), run through the same stream and scoring
as the model; "uncond" (null interactee, scene and headset-trajectory tokens) is baseline (b).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from seeme_ros.body.fk import sequence_joints
from seeme_ros.body.params import SmplSequence
from seeme_ros.conditions import CONDITIONS, MODEL_SETTINGS, SETTINGS
from seeme_ros.eval.baselines import MEAN_POSE_EPISODES, MeanPoseEstimator, fit_mean_pose
from seeme_ros.eval.inputs import BODY_ID, EvalInputs, match_stamps
from seeme_ros.eval.scoring import score_window
from seeme_ros.live import settings
from seeme_ros.live.settings import LiveSettings as StreamConfig
from seeme_ros.live.stream import WindowStream
from seeme_ros.metrics import DISTANCE_BINS, METRIC_KEYS, MetricAccumulator

__all__ = ["BASELINES", "MEAN_POSE_EPISODES", "SETTINGS", "EvalOptions", "EvalResult", "MeanPoseEstimator",
           "evaluate", "fit_mean_pose", "replay", "score_sequence"]  # fmt: skip
# setting -> (baseline label, description) for the settings that are the model card's baselines
BASELINES = {
    "mean_pose": ("a", "the training set's mean pose at the mean wearer-interactee offset, facing the interactee "
                       "(eval.baselines.MeanPoseBaseline)"),
    "uncond": ("b", "the unconditional model (null interactee, scene and headset-trajectory tokens)"),
}  # fmt: skip
BREAKDOWN_VALUES = {"distance": DISTANCE_BINS, "gaze30": ("yes", "no"), "gaze60": ("yes", "no")}
SCHEMA_VERSION = 1


@dataclass
class EvalOptions:
    """Sampling of an evaluation; the defaults are the node's (``live.settings``), so a bare evaluation scores what
    the node publishes."""

    num_samples: int = settings.default("num_samples")
    steps: int = settings.default("num_inference_steps")  # 0: the checkpoint's own sample_steps
    guidance: float = settings.default("guidance_scale")
    seed: int = settings.default("seed")
    stride: int = 0  # 0: the window length F (non-overlapping windows, as the paper scores)
    warm_strength: float = settings.default("warm_strength")  # acts only when stride < F
    blend_frames: int = settings.default("blend_frames")  # acts only when stride < F
    head_anchor: bool = settings.default("head_anchor")  # the estimated head follows the headset pose


@dataclass
class WindowRecord:
    """One scored block of F published frames."""

    sequence: str
    setting: str
    index: int
    frames: int  # frames with ground truth (scored)
    metrics: dict[str, float]
    best_of_k: dict[str, float] | None
    breakdown: dict[str, str]  # e.g. {"distance": "<1", "gaze30": "no", "gaze60": "yes"} (empty: no interactee GT)
    distance_m: float | None
    per_joint_mm: np.ndarray  # (24,) pelvis-aligned joint error
    per_frame_mpjpe_mm: np.ndarray  # (frames,)
    per_frame_translation_mm: np.ndarray  # (frames,)
    t_s: np.ndarray  # (frames,) seconds since the sequence's first frame
    interactee_used: float  # fraction of the block's frames estimated with the interactee
    scene_used: float = 0.0  # fraction of the block's frames estimated with the scene


@dataclass
class SequenceStats:
    sequence: str
    setting: str
    frames: int = 0
    frames_estimated: int = 0
    frames_without_estimate: int = 0
    frames_without_ground_truth: int = 0  # among the estimated frames
    windows: int = 0
    windows_skipped: int = 0  # blocks with fewer than 3 ground-truth frames
    model_windows: int = 0  # windows the stream ran


def replay(estimator, inputs: EvalInputs, cfg: StreamConfig, interactee_lookahead_ns: int = 0) -> tuple[list, int]:
    """Push ``inputs`` through a fresh ``WindowStream`` and run every window job; returns (frame estimates in
    publication order, windows run). ``interactee_lookahead_ns``: interactee samples are pushed that much earlier
    (the 'future' setting conditions on later interactee frames, which an offline replay has)."""
    stream = WindowStream(cfg, estimator.window_cfg, estimator.body_model)
    if inputs.scene_points is not None and len(inputs.scene_points):
        stream.set_scene(inputs.scene_points)
    n_i = 0 if inputs.interactee is None else len(inputs.inter_stamps_ns)
    keys = np.concatenate([
        inputs.pose_stamps_ns, inputs.inter_stamps_ns[:n_i] - int(interactee_lookahead_ns), inputs.frame_stamps_ns,
    ]).astype(np.int64)  # fmt: skip
    kinds = np.concatenate([
        np.zeros(len(inputs.pose_stamps_ns), np.int8), np.ones(n_i, np.int8),
        np.full(len(inputs.frame_stamps_ns), 2, np.int8),
    ])  # fmt: skip
    idx = np.concatenate([np.arange(len(inputs.pose_stamps_ns)), np.arange(n_i),
                          np.arange(len(inputs.frame_stamps_ns))])  # fmt: skip
    out = []
    windows = 0
    previous = estimator.wearer_betas
    estimator.wearer_betas = np.asarray(inputs.gt.betas, np.float32).copy()  # ground-truth shape, as in the paper
    try:
        for e in np.lexsort((kinds, keys)):
            k, i = int(kinds[e]), int(idx[e])
            if k == 0:
                stream.push_pose(int(inputs.pose_stamps_ns[i]), inputs.pose_pos[i], inputs.pose_quat[i])
            elif k == 1:
                stream.push_interactee(int(inputs.inter_stamps_ns[i]), BODY_ID, inputs.interactee[i],
                                       str(inputs.inter_frame[i]))  # fmt: skip
            else:
                job = stream.push_frame(int(inputs.frame_stamps_ns[i]), arrival=0.0)
                if job is not None:
                    res = stream.run(job, estimator)
                    windows += 1
                    out.extend(res.frames)
    finally:
        estimator.wearer_betas = previous
    return out, windows


def score_sequence(estimator, inputs: EvalInputs, setting: str, opts: EvalOptions) -> tuple[list[WindowRecord],
                                                                                               SequenceStats]:
    """Replay one sequence under one condition setting and score its windows."""
    cond = CONDITIONS[setting]
    F = estimator.window_cfg.frames
    K = opts.num_samples
    cfg = StreamConfig(
        stride=opts.stride or F, num_samples=K, num_inference_steps=opts.steps, guidance_scale=opts.guidance,
        between_frames="window",  # offline: every frame is scored from a window that saw it
        seed=opts.seed, use_scene=cond.scene, use_interactee=cond.interactee, use_camera=cond.camera,
        publish_samples=K > 1,
        warm_strength=0.0 if setting == "mean_pose" else opts.warm_strength, blend_frames=opts.blend_frames,
        head_anchor=opts.head_anchor,
    )  # fmt: skip
    period = 1e9 / inputs.fps
    lookahead = int(round(estimator.window_cfg.interactee_offset * period)) if setting == "future" else 0
    est, n_windows = replay(estimator, inputs, cfg, lookahead)
    bm = estimator.body_model
    stats = SequenceStats(inputs.name, setting, frames=inputs.num_frames, model_windows=n_windows)
    stamps = np.array([f.stamp_ns for f in est], np.int64)
    stats.frames_estimated = int(np.unique(stamps).size)
    stats.frames_without_estimate = inputs.num_frames - int(np.isin(inputs.frame_stamps_ns, stamps).sum())
    gt_idx = match_stamps(stamps, inputs.gt_stamps_ns, period / 4)
    stats.frames_without_ground_truth = int((gt_idx < 0).sum())
    gj, gr = sequence_joints(inputs.gt, bm)
    if inputs.inter_gt is not None and len(inputs.inter_gt_stamps_ns):
        ij, ir = sequence_joints(inputs.inter_gt, bm)
        igt_idx = match_stamps(stamps, inputs.inter_gt_stamps_ns, period / 4)
    else:
        ij = ir = None
        igt_idx = np.full(stamps.shape, -1)
    t0 = int(inputs.frame_stamps_ns[0])
    records = []
    for b, start in enumerate(range(0, len(est) - F + 1, F)):
        block = np.arange(start, start + F)
        sel = block[gt_idx[block] >= 0]
        if sel.size < 3:
            stats.windows_skipped += 1
            continue
        pj = np.stack([est[k].joints for k in sel]).astype(np.float64)
        pr = np.stack([est[k].joint_rots for k in sel]).astype(np.float64)
        tj, tr = gj[gt_idx[sel]].astype(np.float64), gr[gt_idx[sel]].astype(np.float64)
        inter = {}
        if ij is not None and np.all(igt_idx[sel] >= 0):
            ii = igt_idx[sel]
            inter = {"interactee_joints": ij[ii], "gt_rots": tr, "interactee_rots": ir[ii]}
        sc = score_window(pj, tj, pr[:, 0], tr[:, 0], inputs.fps, **inter)
        best = None
        if K > 1 and all(est[k].samples is not None for k in sel):
            best = _best_of_k([est[k].samples for k in sel], tj, tr, inputs.fps, bm)
        pa = pj - pj[:, :1]
        ta = tj - tj[:, :1]
        err = np.linalg.norm(pa - ta, axis=-1) * 1000.0  # (n, 24)
        trans = np.linalg.norm((pj[:, 0] - pj[0, 15]) - (tj[:, 0] - tj[0, 15]), axis=-1) * 1000.0
        records.append(WindowRecord(
            sequence=inputs.name, setting=setting, index=b, frames=int(sel.size), metrics=sc.metrics, best_of_k=best,
            breakdown=sc.breakdown, distance_m=sc.distance_m, per_joint_mm=err.mean(0), per_frame_mpjpe_mm=err.mean(1),
            per_frame_translation_mm=trans, t_s=(stamps[sel] - t0) / 1e9,
            interactee_used=float(np.mean([est[k].used_interactee for k in sel])),
            scene_used=float(np.mean([est[k].used_scene for k in sel])),
        ))  # fmt: skip
        stats.windows += 1
    return records, stats


def _best_of_k(samples: list[SmplSequence], tj, tr, fps: float, body_model) -> dict[str, float]:
    """Metrics of the sample with the lowest MPJPE; ``samples[f]`` holds frame f's K hypotheses as K 'frames'."""
    K = len(samples[0])
    best = None
    for k in range(K):
        seq = SmplSequence.concat(s[k] for s in samples)
        j, r = sequence_joints(seq, body_model)
        m = score_window(j.astype(np.float64), tj, r[:, 0].astype(np.float64), tr[:, 0], fps).metrics
        if best is None or m["mpjpe_mm"] < best["mpjpe_mm"]:
            best = dict(m, sample=k)
    return best


# ---- aggregation -------------------------------------------------------------------------------------------------


def _means(res: dict | None) -> dict:
    res = res or {"count": 0}
    out = {k: (float(res[k]) if k in res else None) for k in METRIC_KEYS}
    out["windows"] = int(res.get("count", 0))
    return out


def _breakdowns(acc: MetricAccumulator) -> dict:
    b = acc.breakdown()
    return {key: {v: _means(b.get(key, {}).get(v)) for v in values} for key, values in BREAKDOWN_VALUES.items()}


@dataclass
class EvalResult:
    results: dict  # the JSON document (schema in the README)
    records: list[WindowRecord] = field(default_factory=list)
    stats: list[SequenceStats] = field(default_factory=list)


def evaluate(estimator, sequences: list[EvalInputs], settings=MODEL_SETTINGS, opts: EvalOptions | None = None,
             future_estimator=None, future_unavailable: str = "", checkpoint: str = "", source: str = "",
             progress: bool = False, mean_pose: MeanPoseEstimator | None = None,
             mean_pose_unavailable: str = "") -> EvalResult:  # fmt: skip
    """Score every setting on every sequence. ``future_estimator``: the estimator whose checkpoint conditions on the
    interactee's future frames (``window.interactee_offset > 0``); without one the 'future' setting is reported as
    unavailable with ``future_unavailable`` as the reason. ``mean_pose``: baseline (a) (``MeanPoseEstimator``) for
    the 'mean_pose' setting; without it that setting is unavailable with ``mean_pose_unavailable`` as the reason."""
    opts = opts or EvalOptions()
    unknown = [s for s in settings if s not in SETTINGS]
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown}; choose from {', '.join(SETTINGS)}")
    doc = {
        "schema_version": SCHEMA_VERSION,
        "checkpoint": checkpoint or estimator.checkpoint_id,
        "seed": int(opts.seed),
        "source": source,
        "sequences": len(sequences),
        "num_samples": int(opts.num_samples),
        "steps": int(opts.steps or estimator.sample_steps),
        "guidance": float(opts.guidance),
        "window_frames": int(estimator.window_cfg.frames),
        "stride": int(opts.stride or estimator.window_cfg.frames),
        "warm_strength": float(opts.warm_strength),
        "blend_frames": int(opts.blend_frames),
        "head_anchor": bool(opts.head_anchor),
        "baselines": {a: {"setting": s, "description": d} for s, (a, d) in BASELINES.items()},
        "settings": {},
    }
    F = estimator.window_cfg.frames
    doc["warnings"] = [f"{q.name}: {q.num_frames} frames, shorter than one {F}-frame window: nothing to score"
                       for q in sequences if q.num_frames < F]  # fmt: skip
    out = EvalResult(doc)
    runnable = []
    for s in settings:
        if s == "future" and future_estimator is None:
            doc["settings"][s] = {"available": False, "reason": future_unavailable or "no future checkpoint given"}
        elif s == "mean_pose" and mean_pose is None:
            doc["settings"][s] = {"available": False, "reason": mean_pose_unavailable or "no mean_pose baseline given"}
        else:
            runnable.append(s)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(runnable) * len(sequences), desc="seeme-eval", unit="seq", dynamic_ncols=True)
    try:
        for s in runnable:
            est = {"future": future_estimator, "mean_pose": mean_pose}.get(s, estimator)
            acc, best = MetricAccumulator(), MetricAccumulator()
            counts = defaultdict(int)
            used, used_scene = [], []
            for inputs in sequences:
                recs, st = score_sequence(est, inputs, s, opts)
                for r in recs:
                    acc.add(r.metrics, **r.breakdown)
                    if r.best_of_k is not None:
                        best.add({k: r.best_of_k[k] for k in METRIC_KEYS})
                    used.append(r.interactee_used)
                    used_scene.append(r.scene_used)
                out.records.extend(recs)
                out.stats.append(st)
                for name in ("frames", "frames_estimated", "frames_without_estimate", "frames_without_ground_truth",
                             "windows_skipped", "model_windows"):  # fmt: skip
                    counts[name] += getattr(st, name)
                if bar is not None:
                    bar.set_postfix_str(s)
                    bar.update(1)
            entry = {"available": True, **_means(acc.means())}
            entry["best_of_k"] = None if best.count == 0 else {**_means(best.means()), "k": opts.num_samples,
                                                                "oracle": True, "selected_by": "mpjpe_mm"}
            entry.update(counts)
            entry["interactee_used_fraction"] = float(np.mean(used)) if used else 0.0
            entry["scene_used_fraction"] = float(np.mean(used_scene)) if used_scene else 0.0
            c = CONDITIONS[s]
            entry["conditions"] = {"interactee": c.interactee, "scene": c.scene,
                                   "camera_trajectory": c.camera and bool(est.window_cfg.use_camera_trajectory)}
            entry["checkpoint"] = est.checkpoint_id
            if s in BASELINES:
                entry["baseline"] = BASELINES[s][0]
                entry["description"] = BASELINES[s][1]
            entry["breakdowns"] = _breakdowns(acc)
            doc["settings"][s] = entry
    finally:
        if bar is not None:
            bar.close()
    head = next((s for s in ("full", *settings) if doc["settings"].get(s, {}).get("available")), None)
    doc["breakdowns_setting"] = head
    doc["breakdowns"] = doc["settings"][head]["breakdowns"] if head else {
        key: {v: _means(None) for v in values} for key, values in BREAKDOWN_VALUES.items()}  # fmt: skip
    doc["settings"] = {s: doc["settings"][s] for s in settings}
    return out
