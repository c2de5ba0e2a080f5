"""The live sliding window, without ROS: timestamped numpy inputs in, one estimate per headset frame out.

``WindowStream`` is the orchestrator: thread-safe pushes (``push_pose``, ``push_interactee``, ``set_scene``), the
clock (``step`` per headset frame), and ``run(job, estimator)`` for the worker thread, which composes the stages:

    live.inputs     pose and body timelines -> the window's camera track and world-frame interactee candidates
    live.selection  which candidate is the engaged interactee
    live.scene      the prepared cloud, cropped around the window's people
    window          world -> canonical ``WindowInputs``
    live.worker     the estimator call (and ``StreamWorker``, the thread that runs ``run``)
    live.ledger     what is published: blending between windows, the 'latest' claims, dropped frames

The ROS node (`seeme_ros.ros.node`), the demo and offline replays all drive the same objects.

Timing model. Every headset frame is one step (``step``). Once ``window_frames`` frames are buffered, every ``stride``
frames a window job is cut from the last F frames. When the window ending at frame t is estimated, every
not-yet-published frame up to t is published from it, each with its own stamp, so each frame gets exactly one estimate
(frames older than a window's first frame, possible only when the worker falls more than a window behind, are counted
as dropped frames). Frames that start no window (between strides), and trigger frames whose window was superseded in the
worker's queue or missed ``frame_deadline`` (``estimate_from_latest``), are published according to ``between_frames``:

- ``"window"``: they wait for the next window that covers them (every estimate comes from a window that saw the frame).
- ``"latest"``: once a window has completed, they are published at once, on the caller's thread, from the latest
  completed window (``Ledger.claim_from_latest``). Before the first window completes they wait as in ``"window"``.
  A trigger frame is published by its own window, unless a later frame arrives first or ``frame_deadline`` passes
  (``live.deadline``): it then leaves from the latest window too. Publication is in stamp order (a claim takes the
  earlier unpublished frames with it) and each frame is published exactly once.

Inputs between frames: see ``live.inputs`` (resampling, coverage, frames of the interactee samples). With no pose at
all the camera is static at the world origin (``pose_mode == "static"``). With no observed interactee frame, or the
newest sample older than ``interactee_timeout`` at the window's last frame, the window runs without the interactee.

Head anchoring (``head_anchor``). The wearer wears the headset, so while the headset is tracked each frame's
estimate is shifted rigidly so that its head joint sits where the headset pose puts the head
(``body.frames.head_from_headset``, the headset eye offset); poses and rotations are unchanged, and the shift comes
after boundary blending, so every published head is on the track.

Continuity between windows. (1) Warm start (``warm_strength`` > 0): the previous window's estimate, moved into the new
canonical frame and extended by holding its last pose, is encoded (``Estimator.encode_motion``) and passed as
``warm_start``. (2) Boundary blending (``live.ledger.blend``).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from seeme_ros.body import fk, frames
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.skeleton import HEAD
from seeme_ros.live import governor, inputs, scene, selection, worker
from seeme_ros.live.clock import FrameGate
from seeme_ros.live.inputs import NS, BodyTimelines, BodyTrack, Poses, PoseTimeline
from seeme_ros.live.ledger import FrameEstimate, Ledger, blend, hold_extend
from seeme_ros.live.settings import LiveSettings
from seeme_ros.model.estimator import SmplSamples
from seeme_ros.window import WindowConfig, WindowInputs, make_window, window_to_world


@dataclass
class FrameStep:
    """What one headset frame gives the caller: a window to run and / or estimates to publish right away."""

    job: WindowJob | None = None  # a window is due (submit it to the worker)
    # this frame and, with between_frames="latest", earlier frames whose windows still run (or that joined with it
    # after a gap), from the latest window, in stamp order: publish them now, under ``WindowStream.output_lock``
    # when a worker publishes concurrently
    estimates: list[FrameEstimate] = field(default_factory=list)
    verdict: str = "accept"  # live.clock: accept | duplicate | unstamped | outlier | restart | join
    _index: int = -1

    @property
    def estimate(self) -> FrameEstimate | None:
        """This step's own frame from the latest window, if it was published at arrival."""
        return self.estimates[-1] if self.estimates and self.estimates[-1].index == self._index else None


@dataclass
class WindowJob:
    """A snapshot of everything one window needs, cut on the caller's thread, run on the worker's."""

    epoch: int
    window_index: int
    indices: list[int]
    stamps_ns: list[int]
    arrivals: list[float]
    poses: Poses | None
    bodies: dict[str, BodyTrack]
    scene: scene.Scene | None


@dataclass
class WindowResult:
    frames: list[FrameEstimate]
    window_index: int
    inference_ms: float  # the estimator call only
    total_ms: float  # the whole run (inputs, estimate, blending, FK)
    used_interactee: bool
    used_scene: bool
    interactee_id: str
    pose_mode: str  # "tracked" | "stale" | "static"
    warm_started: bool
    dropped_frames: int  # frames skipped because they fell out of the window before any estimate
    stale: bool = False  # the stream was reset while this window ran; nothing to publish
    committed: bool = True  # False between ``compute`` and ``commit``: ``frames`` are candidates, not yet recorded
    _commit: tuple | None = None  # what ``commit`` records: (epoch, indices, world, last frame, velocity)


@dataclass
class StreamCounters:
    frames: int = 0
    windows_started: int = 0
    windows_done: int = 0
    windows_superseded: int = 0
    frames_published: int = 0
    frames_from_window: int = 0  # published by a window that contains the frame
    frames_from_latest: int = 0  # published at arrival from the latest window (between_frames="latest")
    frames_overdue: int = 0  # of those, trigger frames whose window missed frame_deadline (live.deadline)
    frames_dropped: int = 0
    resets: int = 0
    duplicate_frames: int = 0
    outlier_frames: int = 0  # rejected by the clock gate (live.clock) and never part of a timeline
    unstamped_frames: int = 0  # stamp 0
    flushes: int = 0  # windows run at the end of input (flush)
    interactee_samples: int = 0
    pose_samples: int = 0
    scenes: int = 0


class WindowStream:
    """Sliding window over a headset stream. Push methods are cheap and thread-safe; ``run`` does the work."""

    def __init__(self, cfg: LiveSettings, window_cfg: WindowConfig, body_model=None):
        if cfg.window_frames and cfg.window_frames != window_cfg.frames:
            raise ValueError(
                f"window_frames={cfg.window_frames} but the checkpoint's model was built for {window_cfg.frames} "
                "frames (use 0 for the checkpoint's)"
            )
        if cfg.stride > window_cfg.frames:
            raise ValueError(f"stride ({cfg.stride}) must not exceed the window ({window_cfg.frames} frames)")
        overrides = {}
        if cfg.scene_points:
            overrides["scene_points"] = cfg.scene_points
        if cfg.scene_crop_radius:
            overrides["scene_crop_radius"] = cfg.scene_crop_radius
        self.cfg = cfg
        self.window_cfg = replace(window_cfg, **overrides)
        self.F = self.window_cfg.frames
        self.body_model = body_model
        self.counters = StreamCounters()
        self.last_reset_reason = ""
        # Held by whoever publishes (the worker from ``commit`` to the end of publishing a window's frames, the clock's
        # caller around ``step``), so that estimates leave in stamp order. Outer to the internal ``_lock``.
        self.output_lock = threading.Lock()
        self._lock = threading.Lock()
        self._scene: scene.Scene | None = None
        self._scene_version = 0
        self._gate = FrameGate()
        self.epoch = -1
        self.governor: governor.Governor | None = None  # built at the first window (needs the checkpoint's steps)
        self._reset_state()

    # --- state ----------------------------------------------------------------------------------------------------

    def _reset_state(self) -> None:
        self.epoch += 1
        self._frames: deque[tuple[int, int, float]] = deque(maxlen=self.F)  # (index, stamp_ns, arrival)
        self._next_index = 0
        self._last_job_index = -1
        self._window_index = 0
        self._poses = PoseTimeline()
        self._bodies = BodyTimelines()
        self._ledger = Ledger()
        self._interactee_id = ""

    def reset(self) -> None:
        """Forget the stream (time went backwards, e.g. a looping bag). The scene cloud is kept."""
        with self._lock:
            self._reset_state()
            self._gate.reset()
            self.counters.resets += 1

    @property
    def last_stamp_ns(self) -> int | None:
        with self._lock:
            return self._frames[-1][1] if self._frames else None

    @property
    def fill(self) -> float:
        with self._lock:
            return len(self._frames) / self.F

    @property
    def stride(self) -> int:
        """The stride in effect: the configured one, or the governor's while it has stepped down."""
        g = self.governor
        return g.level.stride if g is not None and g.index > 0 else self.cfg.stride

    def observe(self, job: WindowJob, result: WindowResult) -> bool:
        """A live window's time, for the governor (``StreamWorker`` calls it; offline callers of ``run`` never
        degrade). True when the sampling level changed."""
        if self.governor is None or result.stale:
            return False
        period = float(np.median(np.diff(job.stamps_ns))) / NS if len(job.stamps_ns) > 1 else 1 / self.window_cfg.fps
        return self.governor.observe(result.total_ms / 1e3, period)

    def _level(self, estimator) -> governor.Level:
        """The sampling level of the next window; the governor follows runtime changes of K and the steps."""
        base = governor.Level(self.cfg.num_samples, worker.sample_steps(estimator, self.cfg), self.cfg.stride)
        # a longer stride only helps when the frames between windows leave at once ("latest"); with "window" they
        # would wait for the next window, so the ladder stops at the configured stride
        max_stride = self.F if self.cfg.between_frames == "latest" else self.cfg.stride
        g = self.governor
        bound = self.cfg.between_frames == "window"
        if (g is None or g.levels[0] != base or g.budget_s != self.cfg.latency_budget or g.max_stride != max_stride
                or g.latency_bound != bound):  # fmt: skip
            self.governor = g = governor.Governor(base, max_stride, self.cfg.latency_budget, bound)
        return g.level

    # --- inputs ---------------------------------------------------------------------------------------------------

    def push_frame(self, stamp_ns: int, arrival: float | None = None) -> WindowJob | None:
        """``step`` for callers that publish only window results (between_frames="window", e.g. an offline replay
        running every window itself): the window job due at this frame, if any."""
        if self.cfg.between_frames != "window":
            raise RuntimeError("between_frames='latest' publishes frames from step(); call step(), not push_frame()")
        return self.step(stamp_ns, arrival).job

    def step(self, stamp_ns: int, arrival: float | None = None) -> FrameStep:
        """A headset frame (the clock): the window job due at this frame, if any, and with between_frames="latest"
        this frame's estimate from the latest completed window when the frame starts no window (publish it now).
        Stamps pass ``live.clock.FrameGate`` first: a repeated stamp is ignored, stamp 0 and single outliers are
        rejected and counted (the window is kept), a run of ``new_timeline_frames`` agreeing outliers is a new
        timeline (backwards: the stream restarts with them, the frames not yet published are counted as dropped)."""
        arrival = time.monotonic() if arrival is None else arrival
        stamp_ns = int(stamp_ns)
        c = self.counters
        with self._lock:
            v = self._gate.check(stamp_ns, arrival, self.cfg.stamp_tolerance, self.cfg.new_timeline_frames)
            if v.kind in ("duplicate", "unstamped", "outlier"):
                if v.kind == "duplicate":
                    c.duplicate_frames += 1
                elif v.kind == "unstamped":
                    c.unstamped_frames += 1
                else:
                    c.outlier_frames += 1
                return FrameStep(verdict=v.kind)
            c.outlier_frames -= len(v.replay)  # they were counted as outliers; they join a timeline after all
            if v.kind == "restart":
                self._restart("time went backwards")
            job, estimates = None, []
            for s_ns, a in v.replay:
                st = self._accept(s_ns, a)
                job = st.job or job
                estimates += st.estimates
            st = self._accept(stamp_ns, arrival)
        return FrameStep(st.job or job, estimates + st.estimates, v.kind, st._index)

    def _accept(self, stamp_ns: int, arrival: float) -> FrameStep:
        """One frame onto the timeline (lock held): the job due at it, its 'latest' estimate."""
        idx = self._next_index
        self._next_index += 1
        self._frames.append((idx, stamp_ns, arrival))
        self.counters.frames += 1
        self._prune(stamp_ns)
        job = None
        if len(self._frames) == self.F and (self._last_job_index < 0 or idx - self._last_job_index >= self.stride):
            job = self._make_job()
        estimates = []
        if self.cfg.between_frames == "latest":
            # a trigger frame waits for its own window; earlier frames whose windows still run do not
            estimates = self._claim(idx - 1 if job is not None else idx)
        return FrameStep(job, estimates, _index=idx)

    def _restart(self, reason: str) -> None:
        """A new timeline (lock held): frames of the old one that no window published are counted as dropped."""
        led = self._ledger
        self.counters.frames_dropped += sum(1 for i in range(led.last_published + 1, self._next_index)
                                            if i not in led.early)  # fmt: skip
        self._reset_state()
        self.counters.resets += 1
        self.last_reset_reason = reason

    def flush(self) -> WindowJob | None:
        """End of input (or no frame for a while): a window ending at the last frame when it is not estimated yet
        and no window already covers it; None otherwise. With fewer than ``window_frames`` frames since the start
        the window is padded at its start by holding the first frame (stamps extrapolated backwards at the median
        frame interval; the padding frames have negative indices, which the ledger treats as published)."""
        with self._lock:
            if not self._frames:
                return None
            idx = self._frames[-1][0]
            if self._last_job_index >= idx or self._ledger.published(idx):
                return None
            frames_ = list(self._frames)
            if len(frames_) < self.F:
                stamps = np.asarray([f[1] for f in frames_], np.int64)
                dt = int(np.median(np.diff(stamps))) if len(stamps) > 1 else int(NS / self.window_cfg.fps)
                i0, s0, a0 = frames_[0]
                pad = self.F - len(frames_)
                frames_ = [(i0 - k, s0 - k * max(dt, 1), a0) for k in range(pad, 0, -1)] + frames_
            self.counters.flushes += 1
            return self._job_of(frames_)

    def set_prepared_scene(self, points_world: np.ndarray, prepared) -> None:
        """A scene cloud (world frame) already prepared (``live.scene.prepare``) off the caller's thread, e.g. by
        ``live.scene_feed.SceneFeed``: windows use it without preparing anything."""
        pts = np.asarray(points_world, np.float32).reshape(-1, 3)
        with self._lock:
            self._scene_version += 1
            self._scene = scene.Scene(self._scene_version, pts, prepared)
            self.counters.scenes += 1

    def pose_at(self, stamp_ns: int):
        """The headset pose (position, quaternion xyzw) at ``stamp_ns`` from the pose timeline, or None."""
        with self._lock:
            poses = self._poses.snapshot()
        if poses is None:
            return None
        p, q = poses.at(np.asarray([stamp_ns], np.int64))
        return p[0], q[0]

    def estimate_from_latest(self, job: WindowJob) -> list[FrameEstimate]:
        """A job whose window will not publish its trigger frame in time (replaced by a newer one in the worker's
        queue, or late: ``live.deadline``): with between_frames="latest", its trigger frame (and earlier unpublished
        frames) from the latest window, to publish now. Empty when the frame waits for a window ("window" mode, no
        window completed yet, an old epoch) or is published already."""
        with self._lock:
            if self.cfg.between_frames != "latest" or job.epoch != self.epoch:
                return []
            return self._claim(job.indices[-1])

    def _claim(self, idx: int) -> list[FrameEstimate]:
        head_at = self._anchored_head if self.cfg.head_anchor else None
        est = self._ledger.claim_through(list(self._frames), idx, self.stride, head_at)
        self.counters.frames_published += len(est)
        self.counters.frames_from_latest += len(est)
        return est

    def _anchored_head(self, stamp_ns: int):
        """(lock held) Where the headset pose puts the wearer's head at ``stamp_ns`` (head anchoring of the frames
        published from the latest window), or None without a pose at or after that stamp (then the velocity
        extrapolates) or one within ``pose_timeout`` before it."""
        eye = (self.cfg.headset_eye_forward, self.cfg.headset_eye_up)
        if (pose := self._poses.exact(stamp_ns)) is not None:  # the usual case: 20x cheaper than interpolating
            return frames.head_from_headset(pose[0], pose[1], eye)
        poses = self._poses.snapshot(stamp_ns)
        if poses is None or poses.times[-1] < stamp_ns or (stamp_ns - poses.times[0]) / NS > self.cfg.pose_timeout:
            return None
        p, q = poses.at(np.asarray([stamp_ns], np.int64))
        return frames.head_from_headset(p[0], q[0], eye)

    def push_pose(self, stamp_ns: int, position, quat_xyzw) -> bool:
        """Headset pose in the world frame. Out-of-order samples are inserted in place; duplicates ignored."""
        with self._lock:
            added = self._poses.push(stamp_ns, position, quat_xyzw)
            self.counters.pose_samples += int(added)
            return added

    def push_interactee(self, stamp_ns: int, body_id: str, seq: SmplSequence, frame: str = "world") -> bool:
        """One interactee sample (1-frame SMPL) in ``frame``: "world", "camera" (the headset body frame) or "optical"
        (its optical frame); camera-frame samples are moved into the world with the headset pose at their stamp
        when the window is built (``live.inputs.track_to_world``)."""
        with self._lock:
            self._bodies.push(stamp_ns, body_id, seq, frame)
            self.counters.interactee_samples += 1
            return True

    def set_scene(self, points_world: np.ndarray) -> None:
        """A new scene cloud (world frame); prepared lazily on the worker, once."""
        pts = np.asarray(points_world, np.float32).reshape(-1, 3)
        with self._lock:
            self._scene_version += 1
            self._scene = scene.Scene(self._scene_version, pts)
            self.counters.scenes += 1

    def clear_scene(self) -> None:
        with self._lock:
            self._scene = None

    @property
    def has_scene(self) -> bool:
        return self._scene is not None

    def _prune(self, now_ns: int) -> None:
        horizon = now_ns - int(self.cfg.history * NS)
        if self._frames:
            horizon = min(horizon, self._frames[0][1] - int(self.cfg.interactee_timeout * NS) - NS)
        self._poses.prune(horizon)
        self._bodies.prune(horizon)

    def _make_job(self) -> WindowJob:
        return self._job_of(list(self._frames))

    def _job_of(self, frames_: list[tuple[int, int, float]]) -> WindowJob:
        self._last_job_index = frames_[-1][0]
        self._window_index += 1
        self.counters.windows_started += 1
        # only the samples this window can use (the history keeps more): the interactee timeout before its first frame
        since = frames_[0][1] - int(self.cfg.interactee_timeout * NS) - NS
        return WindowJob(
            epoch=self.epoch,
            window_index=self._window_index,
            indices=[f[0] for f in frames_],
            stamps_ns=[f[1] for f in frames_],
            arrivals=[f[2] for f in frames_],
            poses=self._poses.snapshot(since),
            bodies=self._bodies.snapshot(since) if self.cfg.use_interactee else {},
            scene=self._scene if self.cfg.use_scene else None,
        )

    # --- the work (worker thread) ---------------------------------------------------------------------------------

    def _candidates(self, job: WindowJob, cam_pos, cam_quat) -> list[selection.Candidate]:
        """Bodies with observed frames in the window, in the world frame at the frame stamps."""
        t0 = job.stamps_ns[0]
        tf = (np.asarray(job.stamps_ns, np.int64) - t0).astype(np.float64) / NS
        if self.window_cfg.interactee_offset:  # condition on later frames: extrapolate stamps at the median rate
            dt = float(np.median(np.diff(tf))) if tf.size > 1 else 1.0 / self.window_cfg.fps
            tf = tf + self.window_cfg.interactee_offset * dt
        tol = self.cfg.interactee_timeout
        out = []
        for bid, track in job.bodies.items():
            track = track.from_stamp(t0 + int(tf[0] * NS))
            ts = (track.times - t0).astype(np.float64) / NS
            if tf[-1] - ts[-1] > tol:  # stale
                continue
            valid = inputs.coverage(ts, tf, tol)
            if not valid.any():
                continue
            world = inputs.track_to_world(track, job.poses, self.body_model)
            res = inputs.resample_body(ts, world, tf)
            last = int(np.flatnonzero(valid)[-1])
            out.append(selection.Candidate(bid, selection.engagement_cost(cam_pos[last], cam_quat[last], res[last]),
                                           res, valid))  # fmt: skip
        return out

    def _head_anchor(self, est, win: WindowInputs, world: SmplSequence, joints, k0: int, cam_pos, cam_quat,
                     pose_mode: str):  # fmt: skip
        """(F, 3) world shift per frame that puts the estimate's head joint where the headset pose puts the wearer's
        head (``head_anchor``, only while the headset is tracked), else None. ``joints``: the window's final joints
        from frame ``k0`` on (earlier frames are not blended: their head is the estimator's)."""
        if not self.cfg.head_anchor or pose_mode != "tracked":
            return None
        if est.mean_rotations is not None:  # the estimator's FK of the mean, moved rigidly into the world
            head = np.asarray(est.mean_joints[:, HEAD], np.float64) @ win.R.T + win.origin
        else:
            head = fk.sequence_joints(world, self.body_model)[0][:, HEAD].astype(np.float64)
        head[k0:] = joints[:, HEAD]
        target = frames.head_from_headset(cam_pos, cam_quat, (self.cfg.headset_eye_forward, self.cfg.headset_eye_up))
        return (target - head).astype(np.float32)

    def _warm_start(self, estimator, job: WindowJob, win: WindowInputs, previous):
        if self.cfg.warm_strength <= 0 or previous is None:
            return None
        prev_idx, prev_world = previous
        pos = {i: k for k, i in enumerate(prev_idx)}
        src = [pos.get(i) for i in job.indices]
        if sum(s is not None for s in src) < self.F // 2 or src[0] is None:
            return None
        warm_world = hold_extend(prev_world, src)
        Rt = win.R.T
        warm_can = frames.sequence_to_frame(warm_world, Rt, -Rt @ win.origin, self.body_model)
        return estimator.encode_motion(warm_can)

    def run(self, job: WindowJob, estimator) -> WindowResult:
        """Estimate one window and return the frames it publishes (``compute`` then ``commit``; for callers that
        publish from one thread, e.g. the offline evaluation)."""
        return self.commit(self.compute(job, estimator))

    def compute(self, job: WindowJob, estimator) -> WindowResult:
        """Estimate one window (worker thread; one job at a time); its frames are published once ``commit`` records
        them."""
        t_start = time.perf_counter()
        cam_pos, cam_quat, pose_mode = inputs.camera_at_frames(job.poses, job.stamps_ns, self.cfg.pose_timeout)
        chosen = selection.choose(self._candidates(job, cam_pos, cam_quat), self._interactee_id)
        inter_world = chosen.seq if chosen is not None else None
        anchors = cam_pos if inter_world is None else np.concatenate([cam_pos, inter_world.transl], 0)
        points = None
        if job.scene is not None:
            points = scene.crop(job.scene.prepared_cloud(self.cfg.scene_downsample_points), anchors,
                                self.window_cfg.scene_crop_radius)  # fmt: skip
        rng = np.random.default_rng(self.cfg.seed + job.window_index)
        win = make_window(cam_pos, cam_quat, inter_world, points, self.window_cfg, rng,
                          chosen.valid if chosen is not None else None, self.body_model)  # fmt: skip
        with self._lock:
            previous = self._ledger.previous if job.epoch == self.epoch else None
        warm = self._warm_start(estimator, job, win, previous)
        level = self._level(estimator)
        t_inf = time.perf_counter()
        est = worker.estimate(estimator, win, self.cfg, warm, level)
        inference_ms = (time.perf_counter() - t_inf) * 1e3
        world = window_to_world(est.mean, win, self.body_model)
        raw = world
        used_inter = bool(est.used_interactee)
        bid = chosen.body_id if used_inter else ""
        if used_inter:
            self._interactee_id = bid
        F = len(job.indices)
        with self._lock:
            if job.epoch != self.epoch:
                return WindowResult([], job.window_index, inference_ms, 0.0, False, False, "", pose_mode, False, 0,
                                    stale=True)  # fmt: skip
            todo, ref_idx, published_ref = self._ledger.plan(job.indices)
        first = job.indices[0]
        # joints from the frame the window first publishes to its end (the last frame also feeds "latest"): the
        # estimator's FK of the mean, moved rigidly into the world (FK once per window) ...
        k0 = todo[0] if todo else F - 1
        if est.mean_rotations is not None:
            joints = (np.asarray(est.mean_joints[k0:], np.float64) @ win.R.T + win.origin).astype(np.float32)
            rots = (win.R[None, None] @ np.asarray(est.mean_rotations[k0:], np.float64)).astype(np.float32)
        else:  # an estimator without FK of its mean (e.g. the mean-pose baseline)
            joints, rots = fk.sequence_joints(world[k0:], self.body_model)
        if published_ref is not None and self.cfg.blend_frames > 0:
            start = ref_idx - first
            world = blend(world, start, published_ref, self.cfg.blend_frames)
            # ... except the blended frames, whose parameters changed: FK again for those few only
            lo, hi = max(start + 1, k0), min(F, start + 1 + self.cfg.blend_frames)
            if lo < hi:
                joints[lo - k0 : hi - k0], rots[lo - k0 : hi - k0] = fk.sequence_joints(world[lo:hi], self.body_model)
        # the head follows the headset (after blending, so the published head is exactly there): one rigid shift
        # per frame of the parameters and the joints; rotations are unchanged
        shift = self._head_anchor(est, win, world, joints, k0, cam_pos, cam_quat, pose_mode)
        if shift is not None:
            world = world.copy()
            world.transl = (world.transl + shift).astype(np.float32)
            joints = joints + shift[k0:, None]
            raw = world
        std = est.joint_std if np.size(est.joint_std) else None
        samples_world = None
        if self.cfg.publish_samples and est.joints.shape[0] > 1:
            samples_world = self._samples_world(est, win)
            if shift is not None:
                samples_world.transl = (samples_world.transl + shift[None]).astype(np.float32)

        def frame(k: int) -> FrameEstimate:
            return FrameEstimate(
                index=job.indices[k], stamp_ns=job.stamps_ns[k], arrival=job.arrivals[k], smpl=world[k],
                joints=joints[k - k0], joint_rots=rots[k - k0],
                joint_std=np.asarray(std[k], np.float32) if std is not None else np.zeros(0, np.float32),
                samples=None if samples_world is None else SmplSequence(
                    samples_world.global_orient[:, k], samples_world.body_pose[:, k], samples_world.transl[:, k],
                    world.betas, world.gender),  # the K hypotheses of frame k
                interactee_id=bid, used_interactee=used_inter, used_scene=bool(est.used_scene),
                window_index=job.window_index,
            )  # fmt: skip

        out = [frame(k) for k in todo]
        last = out[-1] if todo and todo[-1] == F - 1 else frame(F - 1)
        vel = raw.transl[-1] - raw.transl[-2] if F > 1 else np.zeros(3, np.float32)
        total_ms = (time.perf_counter() - t_start) * 1e3
        return WindowResult(out, job.window_index, inference_ms, total_ms, used_inter, bool(est.used_scene), bid,
                            pose_mode, warm is not None, 0, committed=False,
                            _commit=(job.epoch, job.indices, world, last, vel))  # fmt: skip

    def commit(self, result: WindowResult) -> WindowResult:
        """Record a computed window in the ledger: ``result.frames`` become the frames to publish now (those not
        published meanwhile from the latest window), ``dropped_frames`` the frames that fell out before any
        estimate. A window of an old epoch (the stream was reset) publishes nothing."""
        if result.committed:
            return result
        epoch, indices, world, last, vel = result._commit
        with self._lock:
            self.counters.windows_done += 1
            if epoch == self.epoch:
                out, dropped = self._ledger.commit(indices, result.frames, world, last, vel)
                self.counters.frames_published += len(out)
                self.counters.frames_from_window += len(out)
                self.counters.frames_dropped += dropped
            else:
                out, dropped = [], 0
        return replace(result, frames=out, dropped_frames=dropped, committed=True, _commit=None)

    def _samples_world(self, est, win: WindowInputs) -> SmplSamples:
        """All K samples in the world frame, stacked (one batched rigid map over K * F frames)."""
        s = est.samples
        K, F = s.global_orient.shape[:2]
        flat = SmplSequence(s.global_orient.reshape(K * F, 3), s.body_pose.reshape(K * F, 23, 3),
                            s.transl.reshape(K * F, 3), est.mean.betas, est.mean.gender)  # fmt: skip
        w = frames.sequence_to_frame(flat, win.R, win.origin, self.body_model)
        return SmplSamples(w.global_orient.reshape(K, F, 3), w.body_pose.reshape(K, F, 23, 3),
                           w.transl.reshape(K, F, 3), est.mean.betas)  # fmt: skip

    def warmup(self, estimator) -> float:
        """Run one throw-away window (static camera, a small scene, an interactee) so that the first real window
        does not pay for lazy imports and first-call allocations. Touches no stream state; returns its seconds."""
        t0 = time.perf_counter()
        quat = np.zeros((self.F, 4))
        quat[:, 3] = 1.0
        inter = SmplSequence(np.tile([[np.pi / 2, 0.0, 0.0]], (self.F, 1)), np.zeros((self.F, 23, 3)),
                             np.tile([[2.0, 0.0, 1.0]], (self.F, 1)))  # fmt: skip
        pcd = scene.prepare(np.random.default_rng(0).uniform(-2, 2, (256, 3)), self.cfg.scene_downsample_points)
        pts = scene.crop(pcd, np.zeros((1, 3)), self.window_cfg.scene_crop_radius)
        win = make_window(np.zeros((self.F, 3)), quat, inter, pts, self.window_cfg, None, None, self.body_model)
        est = worker.estimate(estimator, win, self.cfg.replace(warm_strength=0.0))
        estimator.encode_motion(est.mean)
        fk.sequence_joints(window_to_world(est.mean, win, self.body_model), self.body_model)
        return time.perf_counter() - t0

