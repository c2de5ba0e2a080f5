"""seeme-demo: the whole live pipeline in one process, scored against the hidden ground truth.

A synthetic headset (30 fps images + pose), a simulated interactee estimator, the latched scene cloud, seeme_node with
the shipped checkpoint and an observer share one SingleThreadedExecutor (the node's windows run on its own worker
thread). The observer records every topic (inputs, outputs and ``/wearer/ground_truth``) into an MCAP rosbag2 and
compares each ``/wearer/estimate`` with the ground truth. With ``--bag`` the inputs (and the ground truth, when the
bag has it) are replayed from a rosbag2 instead.

Output folder: ``bag/`` (MCAP), ``summary.json``, ``skeletons.png`` (top and side views at several instants),
``error.png`` (error and latency over time). Exit status: 0 on success, 1 when the node produced no estimate, 2 for
bad arguments / inputs or a node that did not configure.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np

DEFAULT_DURATION_S = 20.0
INPUT_TOPICS = ("/headset/image", "/headset/pose", "/interactee/body", "/scene/points")
SKELETON_INSTANTS = 4


class DemoError(RuntimeError):
    """A failure with a message for the user; ``code`` is the exit status."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


# --- settings ------------------------------------------------------------------------------------------------------


def parse_param(text: str) -> tuple[str, object]:
    """``NAME=VALUE`` (or ``NAME:=VALUE``) with a YAML-typed value."""
    import yaml

    sep = ":=" if ":=" in text else "="
    if sep not in text:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    name, value = text.split(sep, 1)
    return name.strip(), yaml.safe_load(value)


def node_parameters(checkpoint: str | None = None, overrides: dict | None = None) -> dict:
    """seeme_node's parameters: the settings defaults (config/seeme_node.yaml), then ``checkpoint``, then
    ``overrides`` (validated by the settings schema)."""
    import dataclasses

    from seeme_ros.live import settings

    values = dict(overrides or {})
    if checkpoint:
        values.setdefault("checkpoint", str(checkpoint))
    try:
        return dataclasses.asdict(settings.overrides(settings.defaults(), values))
    except ValueError as exc:
        raise DemoError(f"invalid parameter: {exc}") from None


@dataclass
class SessionSettings:
    duration_s: float | None = None  # None: DEFAULT_DURATION_S synthetic, the whole bag with --bag
    seed: int = 0
    scenario: str | None = None
    bag: Path | None = None
    interactee_frame: str = "headset"
    params: dict = field(default_factory=dict)  # seeme_node parameters (node_parameters())
    record_to: Path | None = None  # bag folder to create; None: no recording
    progress: bool = True
    drain_s: float = 5.0  # wait this long after the last frame for the last estimates
    connect_timeout_s: float = 15.0


@dataclass
class SessionResult:
    mode: str  # "synthetic" | "bag"
    sent: list[int]  # headset frame stamps, in publishing order
    data: object  # demo_nodes.ObserverData
    fps: float
    window_frames: int
    checkpoint_id: str
    device: str
    params: dict
    counters: dict
    inference_ms: list[float]
    window_ms: list[float]
    node_errors: dict
    node_rejected: dict
    send_s: float  # wall seconds from the first to the last frame sent
    source: dict
    interactee_published: int | None = None
    interactee_dropped: int | None = None
    driver_late_ticks: int | None = None
    interrupted: bool = False
    t_start: float = 0.0  # time.monotonic() of the first frame sent
    t_end: float = 0.0  # ... and of the end of sending
    model_parameters: int = 0


class _Progress:
    """The live line: one ``\\r``-updated line on a TTY, a line every ``period`` seconds otherwise."""

    def __init__(self, enabled: bool, stream=None, period: float = 5.0):
        self.stream = stream or sys.stdout
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.period = 0.5 if self.tty else period
        self._last = 0.0
        self._width = 0

    def due(self, now: float) -> bool:
        return self.enabled and now - self._last >= self.period

    def show(self, text: str, now: float) -> None:
        self._last = now
        if self.tty:
            self.stream.write("\r" + text.ljust(self._width))
            self._width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()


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


def _latency_stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], np.float64)
    if v.size == 0:
        return {"frames": 0, "p50": None, "p95": None, "p99": None, "mean": None, "max": None}
    return {"frames": int(v.size), "p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)),
            "p99": float(np.percentile(v, 99)), "mean": float(v.mean()), "max": float(v.max())}  # fmt: skip


def _fmt(x, spec=".0f", unit="") -> str:
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:{spec}}{unit}"


# --- the session ---------------------------------------------------------------------------------------------------


def run_session(settings: SessionSettings, stop: threading.Event | None = None, out=None) -> SessionResult:
    """Run the pipeline once (rclpy init .. shutdown inside) and return what the observer saw."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from seeme_ros.ros import demo_nodes as dn
    from seeme_ros.ros.node import SeemeNode

    out = out or sys.stdout
    stop = stop or threading.Event()
    source = None
    if settings.bag is None:
        duration = DEFAULT_DURATION_S if settings.duration_s is None else settings.duration_s
        try:
            source = dn.synthetic_source(settings.seed, duration, settings.scenario)
        except ValueError as exc:
            raise DemoError(str(exc)) from exc
    else:
        bag_topics = _bag_topics(settings.bag)
    writer = None
    nodes = []
    ex = None
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = SeemeNode(parameter_overrides=[Parameter(k, value=v) for k, v in settings.params.items()])
        nodes.append(node)
        core = node.core
        if not core.configured:
            raise DemoError(f"seeme_node did not configure: {core.config_error}")
        window_frames = core.stream.F
        if settings.record_to is not None:
            from seeme_ros.data.bags import BagWriter

            writer = BagWriter(settings.record_to, "mcap")
            writer.__enter__()
        observer = dn.Observer(writer, node.get_name())
        nodes.append(observer)
        ex = SingleThreadedExecutor()
        for n in nodes:
            ex.add_node(n)
        scorer = Scorer(observer.data, core.estimator.body_model)
        progress = _Progress(settings.progress, out)
        t_first: list[float] = []

        def tick(total_s: float | None) -> None:
            now = time.monotonic()
            if not progress.due(now):
                return
            scorer.update()
            progress.show(_progress_line(observer, scorer, sent, t_first, total_s, now, window_frames), now)

        if source is not None:
            mode = "synthetic"
            clock = dn.FrameClock(source.fps)
            scene = dn.SceneCloudPublisher(source.scene_points, time.time_ns())
            driver = dn.HeadsetDriver(source, clock)
            inter = dn.InteracteeEstimatorSim(source, clock, settings.interactee_frame)
            for n in (scene, driver, inter):
                nodes.append(n)
                ex.add_node(n)
            _wait_connected(ex, settings.connect_timeout_s, stop, [
                (driver.pub_image, 3, "/headset/image"), (driver.pub_pose, 2, "/headset/pose"),
                (driver.pub_gt, 1, dn.GROUND_TRUTH_TOPIC), (driver.pub_igt, 1, dn.INTERACTEE_TRUTH_TOPIC),
                (inter.pub, 2, "/interactee/body"),
                (scene.pub, 2, "/scene/points"),
            ], lambda: observer.count_publishers("/wearer/estimate") >= 1)  # fmt: skip
            sent = driver.sent
            total_s = source.n_frames / source.fps
            clock.t0_ns = time.time_ns()
            driver.start()
            t_first.append(time.monotonic())
            while not driver.done and not stop.is_set():
                ex.spin_once(timeout_sec=0.005)
                tick(total_s)
            driver.stop()
            send_s = time.monotonic() - t_first[0]
            fps = source.fps
            src = {"seed": source.seed, "scenario": source.scenario, "fps": source.fps,
                   "interactee_frame": settings.interactee_frame, "duration_s": total_s}  # fmt: skip
        else:
            mode = "bag"
            from seeme_ros.cli.replay import play

            replayer = rclpy.create_node("seeme_demo_replay", start_parameter_services=False)
            nodes.append(replayer)
            ex.add_node(replayer)
            clock_topic = "/headset/image" if "/headset/image" in bag_topics else "/interactee/body"
            sent = []

            def on_publish(m) -> None:
                if m.topic == clock_topic:
                    if not t_first:
                        t_first.append(time.monotonic())
                    sent.append(dn.cdr_stamp_ns(m.rawdata))

            cap = settings.duration_s
            total_s = cap
            t_start = time.monotonic()
            play_stop = threading.Event()  # the --duration cap or an interruption

            def spin(timeout: float) -> None:
                ex.spin_once(timeout_sec=min(timeout, 0.01))
                if stop.is_set() or (cap is not None and t_first and time.monotonic() - t_first[0] >= cap):
                    play_stop.set()
                tick(total_s)

            play_topics = [t for t in (*INPUT_TOPICS, dn.GROUND_TRUTH_TOPIC, dn.INTERACTEE_TRUTH_TOPIC)
                           if t in bag_topics]  # fmt: skip
            play(replayer, str(settings.bag), topics=play_topics, delay=0.3, stop=play_stop, spin=spin,
                 on_publish=on_publish, wait_subscribers=settings.connect_timeout_s)  # fmt: skip
            send_s = time.monotonic() - (t_first[0] if t_first else t_start)
            fps = _median_fps(sent) or core.estimator.window_cfg.fps
            src = {"bag": str(settings.bag), "topics_replayed": play_topics, "clock_topic": clock_topic}
        interrupted = stop.is_set()
        t_sent_end = time.monotonic()
        # drain: the last windows are still running; once the worker has been idle for a while nothing more comes
        # (e.g. frames of a window that never filled, or after the last stride)
        end = time.monotonic() + settings.drain_s
        idle_since = None
        while time.monotonic() < end and not stop.is_set():
            now = time.monotonic()
            idle = core.worker.idle()
            idle_since = (idle_since or now) if idle else None
            if idle and (all(s in observer.data.estimates for s in sent) or now - idle_since > 0.5):
                break
            ex.spin_once(timeout_sec=0.01)
            tick(total_s)
        for _ in range(20):  # whatever is already queued (diagnostics, the last markers)
            ex.spin_once(timeout_sec=0.0)
        progress.close()
        c = core.stream.counters
        counters = {"frames": c.frames, "windows_started": c.windows_started, "windows_done": c.windows_done,
                    "windows_superseded": c.windows_superseded, "frames_published": c.frames_published,
                    "frames_dropped": c.frames_dropped, "resets": c.resets, "duplicate_frames": c.duplicate_frames,
                    "interactee_samples": c.interactee_samples, "pose_samples": c.pose_samples,
                    "scenes": c.scenes, "published": core.published}  # fmt: skip
        return SessionResult(
            mode=mode, sent=list(sent), data=observer.data, fps=float(fps), window_frames=int(window_frames),
            checkpoint_id=core.estimator.checkpoint_id, device=str(core.estimator.device), params=dict(settings.params),
            counters=counters, inference_ms=list(core.worker.inference_ms), window_ms=list(core.worker.total_ms),
            node_errors=dict(core.errors), node_rejected=dict(core.rejected), send_s=float(send_s), source=src,
            interactee_published=inter.published if source is not None else None,
            interactee_dropped=inter.dropped if source is not None else None,
            driver_late_ticks=driver.late_ticks if source is not None else None, interrupted=interrupted,
            t_start=t_first[0] if t_first else 0.0, t_end=t_sent_end,
            model_parameters=sum(p.numel() for p in core.estimator.model.parameters()),
        )  # fmt: skip
    finally:
        if ex is not None:
            ex.shutdown()
        for n in nodes:
            if hasattr(n, "shutdown") and hasattr(n, "core"):
                n.shutdown()
            n.destroy_node()
        rclpy.try_shutdown()
        if writer is not None:
            writer.close()


def _bag_topics(path: Path) -> dict:
    from seeme_ros.data.bags import BagReader

    if not Path(path).exists():
        raise DemoError(f"bag {path} does not exist")
    try:
        with BagReader(path) as r:
            topics = r.topics()
    except Exception as exc:  # noqa: BLE001 - any unreadable bag is a user error here
        raise DemoError(f"cannot read bag {path}: {type(exc).__name__}: {exc}") from exc
    if "/headset/image" not in topics and "/interactee/body" not in topics:
        raise DemoError(f"bag {path} has neither /headset/image nor /interactee/body (topics: {', '.join(topics)})")
    return topics


def _median_fps(stamps) -> float | None:
    if len(stamps) < 2:
        return None
    dt = np.median(np.diff(np.asarray(stamps, np.int64))) / 1e9
    return float(1.0 / dt) if dt > 0 else None


def _wait_connected(ex, timeout: float, stop, pubs, extra) -> None:
    """Spin until every publisher has its subscribers (and ``extra()``); DemoError after ``timeout``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and not stop.is_set():
        if all(p.get_subscription_count() >= n for p, n, _ in pubs) and extra():
            ex.spin_once(timeout_sec=0.2)  # let matching settle on both sides
            return
        ex.spin_once(timeout_sec=0.02)
    if stop.is_set():
        return
    missing = [f"{t} ({p.get_subscription_count()}/{n} subscribers)" for p, n, t in pubs
               if p.get_subscription_count() < n]  # fmt: skip
    raise DemoError(f"DDS discovery did not complete in {timeout:.0f} s: {', '.join(missing) or '/wearer/estimate'}")


def _progress_line(observer, scorer, sent, t_first, total_s, now, window_frames) -> str:
    """Rate over the last 2 s; latency over the last 3 s of frames after the first window filled."""
    d = observer.data
    elapsed = now - t_first[0] if t_first else 0.0
    recent = [e.received for e in d.estimates.values() if now - e.received <= 2.0]
    rate = len(recent) / min(2.0, max(elapsed, 1e-3)) if recent else 0.0
    lat = [x for s in sent[max(window_frames - 1, len(sent) - 90):] if (x := observer.latency_ms(s)) is not None]
    p50 = float(np.percentile(lat, 50)) if lat else None
    p95 = float(np.percentile(lat, 95)) if lat else None
    total = f"/{total_s:.0f}" if total_s else ""
    return (f"[{elapsed:5.1f}{total} s] frames {len(sent)}  estimates {len(d.estimates)} ({rate:4.1f}/s)  "
            f"latency p50 {_fmt(p50, '.0f', ' ms')} p95 {_fmt(p95, '.0f', ' ms')}  "
            f"MPJPE {_fmt(scorer.running_mpjpe(), '.0f', ' mm')}  pending {len(sent) - len(d.estimates)}")  # fmt: skip


# --- scoring -------------------------------------------------------------------------------------------------------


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
    latency_ms: np.ndarray  # (N,) observer-side (NaN without the image arrival)
    node_latency_ms: np.ndarray
    used_interactee: np.ndarray
    used_scene: np.ndarray


def interactee_world(data, body_model=None) -> dict[int, object]:
    """Interactee samples moved into the world frame with the headset pose at their stamp (exact or nearest)."""
    from seeme_ros.body import frames
    from seeme_ros.body.rotations import np_quat_xyzw_to_mat

    pose_t = np.asarray(sorted(data.poses), np.int64)
    out = {}
    for stamp, rec in data.bodies.items():
        seq = rec.seq
        if rec.frame_id == "world":
            out[stamp] = seq
            continue
        if pose_t.size == 0:
            continue
        if rec.frame_id.endswith("_optical"):
            seq = frames.sequence_to_frame(seq, frames.R_BODY_FROM_OPTICAL, np.zeros(3), body_model)
        k = int(np.clip(np.searchsorted(pose_t, stamp), 0, pose_t.size - 1))
        if k > 0 and abs(pose_t[k - 1] - stamp) < abs(pose_t[k] - stamp):
            k -= 1
        p, q = data.poses[int(pose_t[k])]
        out[stamp] = frames.sequence_to_frame(seq, np_quat_xyzw_to_mat(q), p, body_model)
    return out


def frame_series(res: SessionResult, body_model=None) -> FrameSeries:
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

    def lat(s):
        img = d.images.get(int(s))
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


def _runs(index: np.ndarray, mask: np.ndarray) -> list[np.ndarray]:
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


def score(res: SessionResult, fs: FrameSeries) -> dict:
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
        "latency_ms": {**_latency_stats(fs.latency_ms[steady]),
                       "definition": "headset image arrival -> /wearer/estimate arrival at the observer, frames after "
                                     f"the first window filled (frame >= {F - 1})"},
        "node_latency_ms": {**_latency_stats(fs.node_latency_ms[steady]),
                            "definition": "WearerEstimate.latency_ms (image arrival at the node -> publication)"},
        "fill_latency_ms": {**_latency_stats(fs.latency_ms[~steady]),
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
    for run in _runs(fs.index, gt & steady):
        for k in range(0, len(run) - F + 1, F):  # non-overlapping windows of F frames
            w = run[k : k + F]
            m = M.window_metrics(fs.est_joints[w], fs.gt_joints[w], fs.est_root[w], fs.gt_root[w], res.fps)
            extra = {}
            if np.isfinite(fs.inter_joints[w]).all():
                extra["distance"] = M.distance_bin(fs.gt_joints[w], fs.inter_joints[w])
            acc.add(m, **extra)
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


# --- figures -------------------------------------------------------------------------------------------------------

COLORS = {"gt": "#222222", "est": "#d62728", "inter": "#1f77b4", "scene": "#bbbbbb", "cam": "#2ca02c"}


def _draw_skeleton(ax, pts2d, color, lw=1.8, ls="-", label=None, zorder=3):
    from seeme_ros.body.skeleton import BONES

    for k, (a, b) in enumerate(BONES):
        ax.plot(pts2d[[a, b], 0], pts2d[[a, b], 1], color=color, lw=lw, ls=ls, solid_capstyle="round",
                label=label if k == 0 else None, zorder=zorder)  # fmt: skip
    ax.scatter(pts2d[:, 0], pts2d[:, 1], s=5, color=color, zorder=zorder + 1)


def figure_skeletons(res: SessionResult, fs: FrameSeries, path: Path, title: str) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steady = np.flatnonzero(fs.index >= res.window_frames - 1)
    if steady.size == 0:
        steady = np.arange(len(fs.stamps))
    if steady.size == 0:
        return None
    k = min(SKELETON_INSTANTS, steady.size)
    picks = steady[np.linspace(0, steady.size - 1, k + 2)[1:-1].round().astype(int)] if steady.size > k else steady
    fig, axes = plt.subplots(2, len(picks), figsize=(4.2 * len(picks), 7.8), squeeze=False, layout="constrained",
                             gridspec_kw={"height_ratios": [1.0, 0.62]})
    scene = res.data.scene
    for c, p in enumerate(picks):
        est = fs.est_joints[p]
        gt = fs.gt_joints[p] if fs.has_gt[p] else None
        inter = fs.inter_joints[p] if np.isfinite(fs.inter_joints[p]).all() else None
        ref = gt if gt is not None else est
        centre = ref[0].copy()
        if inter is not None:
            centre[:2] = 0.5 * (ref[0, :2] + inter[0, :2])
        # side view: horizontal axis along wearer -> interactee (or the wearer's left when alone)
        u = (inter[0, :2] - ref[0, :2]) if inter is not None else (ref[16, :2] - ref[17, :2])
        u = u / max(np.linalg.norm(u), 1e-6)
        nrm = np.array([-u[1], u[0]])
        span = 1.6 + (0.5 * np.linalg.norm(inter[0, :2] - ref[0, :2]) if inter is not None else 0.0)
        top, side = axes[0, c], axes[1, c]
        if scene is not None and len(scene):
            rel = scene[:, :2] - centre[:2]
            near = np.all(np.abs(rel) < span, axis=1)
            above = near & (scene[:, 2] > np.percentile(scene[:, 2], 2) + 0.08)  # top view: furniture and walls
            top.scatter(scene[above, 0], scene[above, 1], s=1, color=COLORS["scene"], zorder=1, rasterized=True)
            slab = near & (np.abs(rel @ nrm) < 0.4)
            side.scatter(rel[slab] @ u, scene[slab, 2], s=1, color=COLORS["scene"], zorder=1, rasterized=True)

        def to_side(j, centre=centre, u=u):
            return np.stack([(j[:, :2] - centre[:2]) @ u, j[:, 2]], axis=1)

        inter_label = "interactee (ground truth)" if fs.inter_truth else "interactee (as reported to the node)"
        for joints, key, ls, label in ((gt, "gt", "-", "wearer ground truth"), (est, "est", "-", "wearer estimate"),
                                       (inter, "inter", "--", inter_label)):  # fmt: skip
            if joints is None:
                continue
            _draw_skeleton(top, joints[:, :2], COLORS[key], ls=ls, label=label)
            _draw_skeleton(side, to_side(joints), COLORS[key], ls=ls, label=label)
        if np.isfinite(fs.cam_pos[p]).all():
            cp = fs.cam_pos[p]
            top.scatter([cp[0]], [cp[1]], marker="^", s=40, color=COLORS["cam"], zorder=6, label="headset")
            side.scatter([(cp[:2] - centre[:2]) @ u], [cp[2]], marker="^", s=40, color=COLORS["cam"], zorder=6)
        top.set_xlim(centre[0] - span, centre[0] + span)
        top.set_ylim(centre[1] - span, centre[1] + span)
        z0 = float(np.nanmin(ref[:, 2])) - 0.25
        side.set_xlim(-span, span)
        side.set_ylim(z0, z0 + 2.4)
        for ax in (top, side):
            ax.set_aspect("equal")
            ax.grid(True, lw=0.3, alpha=0.5)
        err = ""
        if gt is not None:
            from seeme_ros.metrics import mpjpe

            err = f"\nMPJPE {mpjpe(est[None], gt[None]):.0f} mm, pelvis {np.linalg.norm(est[0] - gt[0]) * 1e3:.0f} mm"
        top.set_title(f"t = {fs.t[p]:.1f} s (frame {fs.index[p]}){err}", fontsize=10)
        top.set_xlabel("world x (m)")
        top.set_ylabel("world y (m)")
        side.set_xlabel("along wearer -> interactee (m)" if inter is not None else "across the wearer (m)")
        side.set_ylabel("world z (m)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), frameon=False, fontsize=10)
    fig.suptitle(f"{title}\ntop: seen from above (grey: scene above the floor); bottom: side view (grey: scene "
                 "near the vertical plane through both people)", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def figure_errors(res: SessionResult, fs: FrameSeries, path: Path, title: str) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from seeme_ros.metrics import pelvis_aligned

    if len(fs.stamps) == 0:
        return None
    has_gt = fs.has_gt.any()
    fig, axes = plt.subplots(2 if has_gt else 1, 1, figsize=(10, 6.4 if has_gt else 3.4), sharex=True, squeeze=False)
    axes = axes[:, 0]
    fill_t = fs.t[fs.index == res.window_frames - 1]
    if has_gt:
        ax = axes[0]
        g = fs.has_gt
        mp = np.linalg.norm(pelvis_aligned(fs.est_joints[g]) - pelvis_aligned(fs.gt_joints[g]), axis=-1).mean(-1)
        wp = np.linalg.norm(fs.est_joints[g] - fs.gt_joints[g], axis=-1).mean(-1)
        ax.plot(fs.t[g], mp * 1e3, color=COLORS["est"], lw=1.3, label="MPJPE (pelvis-aligned)")
        ax.plot(fs.t[g], wp * 1e3, color="#ff7f0e", lw=1.0, alpha=0.8, label="world joint error (no alignment)")
        ax.set_ylabel("error (mm)")
        ax.set_ylim(bottom=0)
        no_inter = ~fs.used_interactee
        if no_inter.any():
            ax.fill_between(fs.t, 0, 1, where=no_inter, transform=ax.get_xaxis_transform(), color="#1f77b4",
                            alpha=0.12, lw=0, label="window without interactee")  # fmt: skip
        ax.legend(loc="upper right", fontsize=9)
        ax.grid(True, lw=0.3, alpha=0.5)
    ax = axes[-1]
    ax.plot(fs.t, fs.latency_ms, color="#555555", lw=1.0, label="latency (image -> estimate, observer)")
    ax.plot(fs.t, fs.node_latency_ms, color="#9467bd", lw=0.8, alpha=0.7, label="latency reported by the node")
    steady = fs.index >= res.window_frames - 1
    if steady.any() and np.isfinite(fs.latency_ms[steady]).any():
        hi = np.nanpercentile(fs.latency_ms[steady], 99.5)
        ax.set_ylim(0, max(hi * 1.3, 50.0))
    ax.axhline(100.0, color="#d62728", lw=0.8, ls=":", label="100 ms")
    ax.set_ylabel("latency (ms)")
    ax.set_xlabel("time since the first headset frame (s)")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="upper right", fontsize=9)
    for a in axes:
        for t in fill_t:
            a.axvline(t, color="#2ca02c", lw=0.8, ls="--")
    axes[0].set_title(f"{title}\n(dashed green: first window complete; earlier frames wait for it)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --- the command ---------------------------------------------------------------------------------------------------


def parse_args(argv=None):
    from seeme_ros.data.synthetic import SCENARIOS

    p = argparse.ArgumentParser(prog="seeme-demo", description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=None,
                   help=f"seconds of headset stream (default {DEFAULT_DURATION_S:.0f}; with --bag: the whole bag)")
    p.add_argument("--seed", type=int, default=None,
                   help="synthetic episode seed (default: the first test-split episode, unseen in training)")
    p.add_argument("--scenario", choices=SCENARIOS, default=None, help="force the episode's scenario")
    p.add_argument("--bag", type=Path, default=None, help="replay the inputs from this rosbag2 instead")
    p.add_argument("--out", type=Path, default=None, help="output folder (default ./demo_out/<timestamp>)")
    p.add_argument("--checkpoint", default=None, help="checkpoint directory (default: the shipped checkpoint)")
    p.add_argument("--interactee-frame", choices=("headset", "world"), default="headset",
                   help="frame of the simulated interactee estimates (default headset, as a camera-side estimator)")
    p.add_argument("-p", "--param", action="append", type=parse_param, default=[], metavar="NAME=VALUE",
                   help="seeme_node parameter override (repeatable), e.g. -p num_inference_steps=10")
    p.add_argument("--no-progress", action="store_true", help="no live progress line")
    args = p.parse_args(argv)
    if args.duration is not None and args.duration <= 0:
        p.error("--duration must be > 0")
    if args.bag is not None and args.scenario is not None:
        p.error("--scenario applies to the synthetic world, not to --bag")
    return args


def _install_signals(stop: threading.Event):
    if threading.current_thread() is not threading.main_thread():
        return {}
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        old[sig] = signal.signal(sig, lambda *_: stop.set())
    return old


def _restore_signals(old) -> None:
    for sig, handler in old.items():
        signal.signal(sig, handler)


def print_summary(summary: dict, out) -> None:
    lat, m = summary["latency_ms"], summary.get("metrics")
    lines = [
        f"seeme-demo: {summary['mode']} run, checkpoint {summary['checkpoint']}",
        f"  frames sent {summary['frames_sent']}, estimates {summary['estimates_received']}, "
        f"missing {summary['missing']}, estimate rate {_fmt(summary['estimate_rate_hz'], '.1f', ' Hz')}",
        f"  latency (after the first window) p50 {_fmt(lat['p50'], '.0f')} / p95 {_fmt(lat['p95'], '.0f')} / "
        f"p99 {_fmt(lat['p99'], '.0f')} ms; windows done {summary['node']['windows_done']}, "
        f"superseded {summary['node']['windows_superseded']}",
    ]
    if m:
        pf, w = m["per_frame"], m["windows"]
        lines.append(f"  MPJPE {pf['mpjpe_mm']:.0f} mm (pelvis-aligned), world joint error {pf['world_mpjpe_mm']:.0f} "
                     f"mm, world pelvis {pf['world_pelvis_mm']:.0f} mm over {m['frames']} frames")  # fmt: skip
        if w.get("count"):
            lines.append(f"  windows ({w['count']} x {w['window_frames']} frames): MPJPE {w['mpjpe_mm']:.0f} mm, "
                         f"PA-MPJPE {w['pa_mpjpe_mm']:.0f} mm, translation {w['translation_mm']:.0f} mm, "
                         f"orientation {w['orientation_error']:.3f}, accel {w['accel_mm_per_frame2']:.1f} mm/f^2")
    else:
        lines.append("  no /wearer/ground_truth: not scored")
    lines.append(f"  output: {summary['out']}")
    out.write("\n".join(lines) + "\n")
    out.flush()


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out_dir = args.out or Path("demo_out") / datetime.now().strftime("%Y%m%d-%H%M%S")
    stop = threading.Event()
    old = _install_signals(stop)
    created = False
    try:
        if out_dir.exists() and any(out_dir.iterdir()):
            raise DemoError(f"output folder {out_dir} exists and is not empty")
        params = node_parameters(args.checkpoint, dict(args.param))
        if args.seed is None:  # an episode the shipped model never saw in training
            from seeme_ros.data.synthetic import split_seeds

            args.seed = split_seeds("test", 1)[0]
        created = not out_dir.exists()
        out_dir.mkdir(parents=True, exist_ok=True)
        settings = SessionSettings(
            duration_s=args.duration, seed=args.seed, scenario=args.scenario, bag=args.bag,
            interactee_frame=args.interactee_frame, params=params, record_to=out_dir / "bag",
            progress=not args.no_progress,
        )  # fmt: skip
        t0 = time.monotonic()
        print(f"seeme-demo: {'replaying ' + str(args.bag) if args.bag else 'synthetic world'} -> {out_dir}", flush=True)
        res = run_session(settings, stop)
        fs = frame_series(res)
        summary = {
            "mode": res.mode,
            "checkpoint": res.checkpoint_id,
            "device": res.device,
            "source": res.source,
            **score(res, fs),
            "node": {**res.counters,
                     "inference_ms_p50": float(np.percentile(res.inference_ms, 50)) if res.inference_ms else None,
                     "window_ms_p95": float(np.percentile(res.window_ms, 95)) if res.window_ms else None,
                     "errors": res.node_errors, "rejected": res.node_rejected,
                     "diagnostics": res.data.diagnostics},  # fmt: skip
            "interactee_estimator": {"published": res.interactee_published, "dropped": res.interactee_dropped},
            "settings": {"duration_s": args.duration, "seed": args.seed, "scenario": args.scenario,
                         "window_frames": res.window_frames, "fps": res.fps, "node_parameters": res.params,
                         "driver_late_ticks": res.driver_late_ticks},  # fmt: skip
            "recorded": dict(res.data.counts),
            "interrupted": res.interrupted,
            "wall_s": time.monotonic() - t0,
            "out": str(out_dir),
        }
        title = (f"seeme-demo {res.mode}: {res.source.get('scenario', res.source.get('bag'))}, "
                 f"checkpoint {res.checkpoint_id}")  # fmt: skip
        figs = [figure_skeletons(res, fs, out_dir / "skeletons.png", title),
                figure_errors(res, fs, out_dir / "error.png", title)]  # fmt: skip
        summary["figures"] = [p.name for p in figs if p is not None]
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
        print_summary(summary, sys.stdout)
        if summary["estimates_received"] == 0:
            diag = res.data.diagnostics_message or "no diagnostics received"
            raise DemoError(f"no estimates received from seeme_node ({res.counters['frames']} frames in, "
                            f"windows done {res.counters['windows_done']}, errors {res.node_errors}; "
                            f"node status: {diag})", code=1)  # fmt: skip
        if res.interrupted:
            print("seeme-demo: interrupted", file=sys.stderr)
            return 130
        return 0
    except DemoError as exc:
        print(f"seeme-demo: error: {exc}", file=sys.stderr)
        if created and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()  # nothing was written
        return exc.code
    finally:
        _restore_signals(old)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


if __name__ == "__main__":
    sys.exit(main())
