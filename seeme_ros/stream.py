"""The live sliding window, without ROS: timestamped numpy inputs in, one estimate per headset frame out.

``WindowStream`` is the state machine (thread-safe pushes, a pure ``run(job)`` for the worker); ``StreamWorker`` runs
windows on a plain thread fed by a one-slot queue (newest window wins, superseded windows are counted). The ROS node
(`seeme_ros.ros.node`), the demo and offline replays all drive the same two objects.

Timing model. Every headset frame is one step (``step``). Once ``window_frames`` frames are buffered, every ``stride``
frames a window job is cut from the last F frames. When the window ending at frame t is estimated, every
not-yet-published frame up to t is published from it, each with its own stamp, so each frame gets exactly one estimate
(frames older than a window's first frame, possible only when the worker falls more than a window behind, are counted
as dropped frames). Frames that start no window (between strides), and trigger frames whose window was superseded in the
worker's queue (``estimate_superseded``), are published according to ``between_frames``:

- ``"window"``: they wait for the next window that covers them (every estimate comes from a window that saw the frame).
- ``"latest"``: once a window has completed, they are published at once, on the caller's thread, from the latest
  completed window: its last frame with the pose held and the translation extrapolated at its last velocity (the
  ``_hold_extend`` rule) for at most ``stride + EXTRAPOLATE_EXTRA`` frames, then held; the joints are that frame's
  joints shifted by the same offset (no FK). Before the first window completes they wait as in ``"window"``. A trigger
  frame is still published by its own window, so publication can run out of stamp order (a between frame may be
  published while the window of the frame before it still runs); each frame is still published exactly once.

Inputs between frames. The headset pose is interpolated to each frame stamp (linear position, SLERP rotation); with no
pose at all the camera is static at the world origin (``degraded`` flag). Interactee samples of each body are resampled
to the frame stamps with SLERP on SO(3) (``body.rotations.slerp_resample``); a frame is observed when samples bracket it
no more than ``interactee_timeout`` apart, or the nearest sample is within ``interactee_timeout`` (hold at the ends).
With no observed frame, or the newest sample older than the timeout at the window's last frame, the window runs
without the interactee. The scene cloud is voxel-downsampled with open3d once per cloud, then cropped and subsampled
into each window's canonical frame (`window.make_window`), i.e. encoded once per cloud and window.

Continuity between windows. (1) Warm start: the previous window's estimate, moved into the new canonical frame and
extended by holding its last pose, is encoded (``Estimator.encode_motion``) and passed as ``warm_start``.
(2) Boundary blending: the difference between the new window and what was already published at the newest published
frame before the window's first new frame is carried into the following ``blend_frames`` frames with a linearly
decaying weight (translation added, rotations corrected on SO(3)), so the published stream has no step at a window
boundary.
"""

from __future__ import annotations

import bisect
import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from seeme_ros.body import fk, frames
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import (
    np_aa_to_mat,
    np_mat_to_aa,
    np_mat_to_quat_xyzw,
    np_quat_xyzw_to_mat,
    slerp_resample,
)
from seeme_ros.window import WindowConfig, WindowInputs, make_window, window_to_world

NS = 1_000_000_000
BETWEEN_FRAMES = ("latest", "window")
EXTRAPOLATE_EXTRA = 2  # between_frames="latest": extrapolate at most stride + this many frames past a window, then hold
SMPL_FORWARD = np.array([0.0, 0.0, 1.0])  # SMPL canonical body faces +z


@dataclass
class StreamConfig:
    """Live-window settings (the node's parameters); the model's window geometry comes from the checkpoint."""

    window_frames: int = 0  # 0: the checkpoint's F; otherwise must equal it
    stride: int = 1
    num_samples: int = 1
    num_inference_steps: int = 20
    guidance_scale: float = 1.0
    seed: int = 0
    use_scene: bool = True
    use_interactee: bool = True
    use_camera: bool = True  # the headset-trajectory condition (checkpoints trained with it; conditions.py)
    scene_points: int = 0  # 0: the checkpoint's N
    scene_crop_radius: float = 0.0  # 0: the checkpoint's radius
    interactee_timeout: float = 0.5  # s
    pose_timeout: float = 0.5  # s: a headset pose older than this at a frame marks the pose stale
    warm_strength: float = 0.0  # 0 disables the warm start (measured: 0.5 hurt MPJPE by 48 mm, README)
    blend_frames: int = 4  # 0 disables boundary blending
    publish_samples: bool = False
    scene_max_points: int = 50_000  # voxel-downsample clouds above this
    history_s: float = 10.0  # how long pose / interactee samples are kept
    # frames that start no window: "window" = published by the next window covering them (callers that run every
    # window themselves, e.g. the offline evaluation); "latest" = at once from the latest window (``step``)
    between_frames: str = "window"

    def validate(self) -> StreamConfig:
        checks = [
            (self.window_frames >= 0, "window_frames must be >= 0 (0 = checkpoint's)"),
            (self.stride >= 1, "stride must be >= 1"),
            (1 <= self.num_samples <= 64, "num_samples must be in 1..64"),
            (1 <= self.num_inference_steps <= 1000, "num_inference_steps must be in 1..1000"),
            (0.0 <= self.guidance_scale <= 20.0, "guidance_scale must be in 0..20"),
            (self.scene_points >= 0, "scene_points must be >= 0 (0 = checkpoint's)"),
            (self.scene_crop_radius >= 0.0, "scene_crop_radius must be >= 0 (0 = checkpoint's)"),
            (self.interactee_timeout > 0.0, "interactee_timeout must be > 0"),
            (self.pose_timeout > 0.0, "pose_timeout must be > 0"),
            (0.0 <= self.warm_strength <= 1.0, "warm_strength must be in 0..1"),
            (self.blend_frames >= 0, "blend_frames must be >= 0"),
            (self.between_frames in BETWEEN_FRAMES, f"between_frames must be one of {', '.join(BETWEEN_FRAMES)}"),
        ]
        for ok, reason in checks:
            if not ok:
                raise ValueError(reason)
        if self.window_frames and self.stride > self.window_frames:
            raise ValueError(f"stride ({self.stride}) must not exceed window_frames ({self.window_frames})")
        return self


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
class FrameStep:
    """What one headset frame gives the caller: a window to run and / or this frame's estimate right away."""

    job: WindowJob | None = None  # a window is due (submit it to the worker)
    estimate: FrameEstimate | None = None  # between_frames="latest": this frame from the latest window


@dataclass
class _Latest:
    """The last frame of the latest completed window, ready for ``between_frames="latest"`` (world frame)."""

    index: int
    smpl: SmplSequence  # 1 frame, as published
    joints: np.ndarray  # (24, 3)
    joint_rots: np.ndarray  # (24, 3, 3)
    joint_std: np.ndarray
    samples: SmplSequence | None
    velocity: np.ndarray  # (3,) translation per frame of the window's estimate at its last frame
    interactee_id: str
    used_interactee: bool
    used_scene: bool
    window_index: int


@dataclass
class WindowResult:
    frames: list[FrameEstimate]
    window_index: int
    inference_ms: float  # Estimator.estimate only
    total_ms: float  # the whole run (inputs, estimate, blending, FK)
    used_interactee: bool
    used_scene: bool
    interactee_id: str
    pose_mode: str  # "tracked" | "stale" | "static"
    warm_started: bool
    dropped_frames: int  # frames skipped because they fell out of the window before any estimate
    stale: bool = False  # the stream was reset while this window ran; nothing to publish


@dataclass
class WindowJob:
    epoch: int
    window_index: int
    indices: list[int]
    stamps_ns: list[int]
    arrivals: list[float]
    poses: tuple[np.ndarray, np.ndarray, np.ndarray] | None  # times (P,), pos (P, 3), quat (P, 4)
    bodies: dict[str, tuple[np.ndarray, SmplSequence, np.ndarray]]  # id -> times (S,), world seq (S), in_camera (S,)
    scene: _Scene | None


@dataclass
class _Scene:
    version: int
    points: np.ndarray  # world, as received
    prepared: object | None = None  # open3d PointCloud, voxel-downsampled
    lock: threading.Lock = field(default_factory=threading.Lock)


@dataclass
class StreamCounters:
    frames: int = 0
    windows_started: int = 0
    windows_done: int = 0
    windows_superseded: int = 0
    frames_published: int = 0
    frames_from_window: int = 0  # published by a window that contains the frame
    frames_from_latest: int = 0  # published at arrival from the latest window (between_frames="latest")
    frames_dropped: int = 0
    resets: int = 0
    duplicate_frames: int = 0
    interactee_samples: int = 0
    pose_samples: int = 0
    scenes: int = 0


def _prepare_scene(points: np.ndarray, max_points: int):
    """open3d cloud of a world cloud, voxel-downsampled until it has at most ``max_points`` points."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if len(pcd.points) <= max_points:
        return pcd
    pts = np.asarray(pcd.points)
    extent = np.maximum(pts.max(0) - pts.min(0), 1e-3)
    # start at the voxel that would give max_points on a filled surface of this extent, grow until it fits
    voxel = max(float(np.sqrt(np.prod(np.sort(extent)[1:]) / max_points)), 1e-3)
    down = pcd.voxel_down_sample(voxel)
    while len(down.points) > max_points:
        voxel *= 1.5
        down = pcd.voxel_down_sample(voxel)
    return down


def _crop_scene(pcd, anchors: np.ndarray, radius: float) -> np.ndarray:
    """Points of the open3d cloud inside the world box around the anchors grown by ``radius`` (a superset of the
    window's horizontal crop, which ``window.make_window`` then applies exactly)."""
    import open3d as o3d

    lo = anchors.min(0) - radius
    hi = anchors.max(0) + radius
    lo[2], hi[2] = -1e6, 1e6  # the window crop is horizontal
    return np.asarray(pcd.crop(o3d.geometry.AxisAlignedBoundingBox(lo, hi)).points, np.float32)


def _from(poses: tuple[np.ndarray, np.ndarray, np.ndarray], t_ns: int):
    """The pose samples from the last one at or before ``t_ns`` on (all when none is before)."""
    pt, pos, quat = poses
    k = max(0, int(np.searchsorted(pt, t_ns, side="right")) - 1)
    return (pt[k:], pos[k:], quat[k:]) if k else poses


def _interp_poses(times: np.ndarray, pos: np.ndarray, quat: np.ndarray, t: np.ndarray):
    """Positions (linear) and quaternions (SLERP) at times t, clamped at the ends."""
    p = np.stack([np.interp(t, times, pos[:, k]) for k in range(3)], axis=-1)
    rv = np_mat_to_aa(np_quat_xyzw_to_mat(quat))
    rv_t = slerp_resample(times, rv, t) if times.shape[0] > 1 else np.repeat(rv[:1], t.shape[0], 0)
    return p, np_mat_to_quat_xyzw(np_aa_to_mat(rv_t))


def _coverage(sample_t: np.ndarray, t: np.ndarray, tol: float) -> np.ndarray:
    """(F,) bool: frame time t is observed: bracketing samples at most tol apart, or the nearest within tol."""
    i = np.searchsorted(sample_t, t, side="left")
    exact = (i < sample_t.size) & (sample_t[np.minimum(i, sample_t.size - 1)] == t)
    prev = np.where(i > 0, sample_t[np.maximum(i - 1, 0)], -np.inf)
    nxt = np.where(i < sample_t.size, sample_t[np.minimum(i, sample_t.size - 1)], np.inf)
    bracket = (nxt - prev) <= tol
    near = np.minimum(t - prev, nxt - t) <= tol
    return exact | bracket | near


def _resample_body(times: np.ndarray, seq: SmplSequence, t: np.ndarray) -> SmplSequence:
    """World SMPL samples at ``times`` -> frames at ``t`` (linear translation, SLERP rotations; clamped ends)."""
    if times.shape[0] == 1:
        idx = np.zeros(t.shape[0], int)
        return SmplSequence(seq.global_orient[idx], seq.body_pose[idx], seq.transl[idx], seq.betas, seq.gender)
    tr = np.stack([np.interp(t, times, seq.transl[:, k]) for k in range(3)], axis=-1)
    rots = np.concatenate([seq.global_orient[:, None], seq.body_pose], axis=1)  # (S, 24, 3)
    rots_t = slerp_resample(times, rots, t)
    return SmplSequence(rots_t[:, 0], rots_t[:, 1:], tr, seq.betas, seq.gender)


def engagement_cost(cam_pos: np.ndarray, cam_quat: np.ndarray, body: SmplSequence) -> float:
    """Lower = more engaged: horizontal distance to the camera, inflated when the body faces away from the camera or
    stands outside its view (both as 2 - cos(angle), so facing + centred costs 1x, opposite 3x each)."""
    p = np.asarray(body.transl[-1], np.float64)
    to_cam = np.asarray(cam_pos, np.float64) - p
    to_cam[2] = 0.0
    dist = float(np.linalg.norm(to_cam))
    if dist < 1e-6:
        return 0.0
    facing = np_aa_to_mat(body.global_orient[-1].astype(np.float64)) @ SMPL_FORWARD
    facing[2] = 0.0
    nf = np.linalg.norm(facing)
    cos_face = float(facing @ to_cam / (nf * dist)) if nf > 1e-6 else 0.0
    view = np_quat_xyzw_to_mat(np.asarray(cam_quat, np.float64))[:, 0].copy()
    view[2] = 0.0
    nv = np.linalg.norm(view)
    cos_view = float(view @ (-to_cam) / (nv * dist)) if nv > 1e-6 else 0.0
    return dist * (2.0 - cos_face) * (2.0 - cos_view)


def _blend(cur: SmplSequence, start: int, ref: SmplSequence, n: int) -> SmplSequence:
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
    for f in range(start + 1, stop):
        w = 1.0 - (f - start) / (n + 1.0)
        r = np_aa_to_mat(corr * w) @ r_cur[f]
        aa = np_mat_to_aa(r)
        out.global_orient[f] = aa[0]
        out.body_pose[f] = aa[1:]
        out.transl[f] = cur.transl[f] + w * d_tr
    return out


def _hold_extend(seq: SmplSequence, src_idx: list[int | None]) -> SmplSequence:
    """Frames of ``seq`` picked by ``src_idx``; None entries continue after the last picked frame (pose held,
    translation extrapolated at the last velocity)."""
    last = max(i for i in src_idx if i is not None)
    vel = seq.transl[last] - seq.transl[last - 1] if last > 0 else np.zeros(3, np.float32)
    go, bp, tr = [], [], []
    k = 0
    for i in src_idx:
        if i is None:
            k += 1
            i, extra = last, vel * k
        else:
            extra = 0.0
        go.append(seq.global_orient[i])
        bp.append(seq.body_pose[i])
        tr.append(seq.transl[i] + extra)
    return SmplSequence(np.stack(go), np.stack(bp), np.stack(tr), seq.betas, seq.gender)


class WindowStream:
    """Sliding window over a headset stream. Push methods are cheap and thread-safe; ``run`` does the work."""

    def __init__(self, cfg: StreamConfig, window_cfg: WindowConfig, body_model=None):
        cfg.validate()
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
        self._lock = threading.Lock()
        self._scene: _Scene | None = None
        self._scene_version = 0
        self._reset_state()

    # --- state ----------------------------------------------------------------------------------------------------

    def _reset_state(self) -> None:
        self.epoch = getattr(self, "epoch", -1) + 1
        self._frames: deque[tuple[int, int, float]] = deque(maxlen=self.F)  # (index, stamp_ns, arrival)
        self._next_index = 0
        self._last_job_index = -1
        self._window_index = 0
        self._pose_t: list[int] = []
        self._pose: list[tuple[np.ndarray, np.ndarray]] = []
        self._bodies: dict[str, list[tuple[int, SmplSequence, bool]]] = {}
        self._last_published = -1  # every frame up to this index is published (or dropped)
        self._early: set[int] = set()  # frames after _last_published already published from the latest window
        self._pub_smpl: dict[int, SmplSequence] = {}  # recently published frames (world): the blending reference
        self._latest: _Latest | None = None  # the latest completed window's last frame
        self._prev: tuple[list[int], SmplSequence] | None = None  # previous window (indices, world estimate)
        self._interactee_id = ""

    def reset(self) -> None:
        """Forget the stream (time went backwards, e.g. a looping bag). The scene cloud is kept."""
        with self._lock:
            self._reset_state()
            self.counters.resets += 1

    @property
    def last_stamp_ns(self) -> int | None:
        with self._lock:
            return self._frames[-1][1] if self._frames else None

    @property
    def fill(self) -> float:
        with self._lock:
            return len(self._frames) / self.F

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
        Time going backwards resets the stream first (the frame then starts a new one); a repeated stamp is
        ignored."""
        arrival = time.monotonic() if arrival is None else arrival
        reset = False
        with self._lock:
            if self._frames and stamp_ns == self._frames[-1][1]:
                self.counters.duplicate_frames += 1
                return FrameStep()
            if self._frames and stamp_ns < self._frames[-1][1]:
                self._reset_state()
                self.counters.resets += 1
                reset = True
            idx = self._next_index
            self._next_index += 1
            self._frames.append((idx, int(stamp_ns), arrival))
            self.counters.frames += 1
            self._prune(int(stamp_ns))
            job = None
            if len(self._frames) == self.F and (
                self._last_job_index < 0 or idx - self._last_job_index >= self.cfg.stride
            ):
                job = self._make_job()
            estimate = None
            if job is None and self.cfg.between_frames == "latest":
                estimate = self._claim_from_latest(idx, int(stamp_ns), arrival)
        if reset:
            self.last_reset_reason = "time went backwards"
        return FrameStep(job, estimate)

    def estimate_superseded(self, job: WindowJob) -> FrameEstimate | None:
        """A job that will not run (replaced by a newer one in the worker's queue): with between_frames="latest",
        its trigger frame from the latest window, to publish now. None when the frame waits for the newer window
        ("window" mode, no window completed yet, an old epoch, or already published)."""
        with self._lock:
            if self.cfg.between_frames != "latest" or job.epoch != self.epoch:
                return None
            return self._claim_from_latest(job.indices[-1], job.stamps_ns[-1], job.arrivals[-1])

    def _claim_from_latest(self, idx: int, stamp_ns: int, arrival: float) -> FrameEstimate | None:
        """Frame ``idx`` from the latest window's last frame: pose held, translation (and joints) moved by the last
        velocity times the frames since, at most stride + EXTRAPOLATE_EXTRA (``_hold_extend``'s rule, without FK).
        Marks the frame published. Lock held; cheap (a few small numpy ops)."""
        lt = self._latest
        if lt is None or idx <= lt.index or idx <= self._last_published or idx in self._early:
            return None
        k = min(idx - lt.index, self.cfg.stride + EXTRAPOLATE_EXTRA)
        d = lt.velocity * np.float32(k)
        s = lt.smpl
        smpl = SmplSequence(s.global_orient, s.body_pose, s.transl + d, s.betas, s.gender)
        samples = None
        if lt.samples is not None:
            q = lt.samples
            samples = SmplSequence(q.global_orient, q.body_pose, q.transl + d, q.betas, q.gender)
        self._early.add(idx)
        self._pub_smpl[idx] = smpl
        self.counters.frames_published += 1
        self.counters.frames_from_latest += 1
        return FrameEstimate(
            index=idx, stamp_ns=stamp_ns, arrival=arrival, smpl=smpl, joints=lt.joints + d, joint_rots=lt.joint_rots,
            joint_std=lt.joint_std, samples=samples, interactee_id=lt.interactee_id,
            used_interactee=lt.used_interactee, used_scene=lt.used_scene, window_index=lt.window_index,
            source="latest", extrapolated_frames=k,
        )  # fmt: skip

    def push_pose(self, stamp_ns: int, position, quat_xyzw) -> bool:
        """Headset pose in the world frame. Out-of-order samples are inserted in place; duplicates ignored."""
        with self._lock:
            i = bisect.bisect_left(self._pose_t, int(stamp_ns))
            if i < len(self._pose_t) and self._pose_t[i] == int(stamp_ns):
                return False
            self._pose_t.insert(i, int(stamp_ns))
            self._pose.insert(i, (np.asarray(position, np.float64), np.asarray(quat_xyzw, np.float64)))
            self.counters.pose_samples += 1
            return True

    def push_interactee(self, stamp_ns: int, body_id: str, seq: SmplSequence, in_camera_frame: bool = False) -> bool:
        """One interactee sample (1-frame SMPL) in the world frame, or in the headset camera frame when
        ``in_camera_frame`` (moved into the world with the headset pose at that stamp when the window is built)."""
        if len(seq) != 1:
            raise ValueError(f"push_interactee expects a 1-frame sequence, got {len(seq)} frames")
        with self._lock:
            buf = self._bodies.setdefault(body_id, [])
            times = [s[0] for s in buf]
            i = bisect.bisect_left(times, int(stamp_ns))
            if i < len(buf) and buf[i][0] == int(stamp_ns):
                buf[i] = (int(stamp_ns), seq, bool(in_camera_frame))
            else:
                buf.insert(i, (int(stamp_ns), seq, bool(in_camera_frame)))
            self.counters.interactee_samples += 1
            return True

    def set_scene(self, points_world: np.ndarray) -> None:
        """A new scene cloud (world frame); prepared lazily on the worker, once."""
        pts = np.asarray(points_world, np.float32).reshape(-1, 3)
        with self._lock:
            self._scene_version += 1
            self._scene = _Scene(self._scene_version, pts)
            self.counters.scenes += 1

    def clear_scene(self) -> None:
        with self._lock:
            self._scene = None

    @property
    def has_scene(self) -> bool:
        return self._scene is not None

    def _prune(self, now_ns: int) -> None:
        horizon = now_ns - int(self.cfg.history_s * NS)
        if self._frames:
            horizon = min(horizon, self._frames[0][1] - int(self.cfg.interactee_timeout * NS) - NS)
        k = bisect.bisect_left(self._pose_t, horizon)
        if k > 1:  # keep one sample before the horizon for interpolation
            del self._pose_t[: k - 1]
            del self._pose[: k - 1]
        for bid in list(self._bodies):
            buf = self._bodies[bid]
            k = bisect.bisect_left([s[0] for s in buf], horizon)
            if k > 1:
                del buf[: k - 1]
            if buf and buf[-1][0] < horizon:
                del self._bodies[bid]

    def _make_job(self) -> WindowJob:
        frames_ = list(self._frames)
        self._last_job_index = frames_[-1][0]
        self._window_index += 1
        self.counters.windows_started += 1
        poses = None
        if self._pose_t:
            poses = (
                np.asarray(self._pose_t, np.int64),
                np.stack([p for p, _ in self._pose]),
                np.stack([q for _, q in self._pose]),
            )
        bodies = {}
        if self.cfg.use_interactee:
            for bid, buf in self._bodies.items():
                seqs = [s[1] for s in buf]
                seq = SmplSequence(
                    np.concatenate([s.global_orient for s in seqs]),
                    np.concatenate([s.body_pose for s in seqs]),
                    np.concatenate([s.transl for s in seqs]),
                    seqs[-1].betas,
                    seqs[-1].gender,
                )
                bodies[bid] = (np.asarray([s[0] for s in buf], np.int64), seq, np.asarray([s[2] for s in buf]))
        return WindowJob(
            epoch=self.epoch,
            window_index=self._window_index,
            indices=[f[0] for f in frames_],
            stamps_ns=[f[1] for f in frames_],
            arrivals=[f[2] for f in frames_],
            poses=poses,
            bodies=bodies,
            scene=self._scene if self.cfg.use_scene else None,
        )

    # --- the work (worker thread) ---------------------------------------------------------------------------------

    def _camera(self, job: WindowJob) -> tuple[np.ndarray, np.ndarray, str]:
        t = np.asarray(job.stamps_ns, np.int64)
        if job.poses is None:
            quat = np.zeros((len(t), 4))
            quat[:, 3] = 1.0
            return np.zeros((len(t), 3)), quat, "static"
        pt, pos, quat = _from(job.poses, int(t[0]))
        rel = (pt - pt[0]).astype(np.float64) / NS
        p, q = _interp_poses(rel, pos, quat, (t - pt[0]).astype(np.float64) / NS)
        mode = "tracked" if (t[-1] - pt[-1]) / NS <= self.cfg.pose_timeout else "stale"
        return p, q, mode

    def _interactee(self, job: WindowJob, cam_pos, cam_quat) -> tuple[str, SmplSequence | None, np.ndarray | None]:
        """Pick the most engaged body with observed frames; its world sequence at the frame stamps + valid mask."""
        if not job.bodies:
            return "", None, None
        t0 = job.stamps_ns[0]
        tf = (np.asarray(job.stamps_ns, np.int64) - t0).astype(np.float64) / NS
        if self.window_cfg.interactee_offset:  # condition on later frames: extrapolate stamps at the median rate
            dt = float(np.median(np.diff(tf))) if tf.size > 1 else 1.0 / self.window_cfg.fps
            tf = tf + self.window_cfg.interactee_offset * dt
        tol = self.cfg.interactee_timeout
        candidates = []
        for bid, (times, seq, in_cam) in job.bodies.items():
            # samples from the last one before the window's first frame on: the rest bracket no frame of the window
            k = max(0, int(np.searchsorted(times, t0 + int(tf[0] * NS), side="right")) - 1)
            if k:
                times, seq, in_cam = times[k:], seq[k:], in_cam[k:]
            ts = (times - t0).astype(np.float64) / NS
            if tf[-1] - ts[-1] > tol:  # stale
                continue
            valid = _coverage(ts, tf, tol)
            if not valid.any():
                continue
            if in_cam.any():
                seq = self._camera_to_world(job, times, seq, in_cam)
            res = _resample_body(ts, seq, tf)
            last = int(np.flatnonzero(valid)[-1])
            cost = engagement_cost(cam_pos[last], cam_quat[last], res[last])
            candidates.append((cost, bid, res, valid))
        if not candidates:
            return "", None, None
        candidates.sort(key=lambda c: c[0])
        best = candidates[0]
        for c in candidates:  # hysteresis: keep the current interactee unless another is clearly more engaged
            if c[1] == self._interactee_id and c[0] <= 1.25 * best[0]:
                best = c
        return best[1], best[2], best[3]

    def _camera_to_world(self, job: WindowJob, times, seq: SmplSequence, in_cam: np.ndarray) -> SmplSequence:
        if job.poses is None:  # static camera at the origin: camera frame == world frame
            return seq
        pt, pos, quat = _from(job.poses, int(times[0]))
        p, q = _interp_poses((pt - pt[0]) / NS, pos, quat, (times - pt[0]) / NS)
        idx = np.flatnonzero(in_cam)
        out = seq.copy()
        # frames.sequence_to_frame for every sample at once: G' = R G, t' = R (j0 + t) + p - j0
        R = np_quat_xyzw_to_mat(q[idx])  # (S, 3, 3)
        bm = self.body_model
        j0 = np.zeros(3) if bm is None else np.asarray(bm.pelvis_offset(seq.betas), np.float64).reshape(3)
        go = np_aa_to_mat(seq.global_orient[idx].astype(np.float64))
        out.global_orient[idx] = np_mat_to_aa(R @ go)
        out.transl[idx] = np.einsum("sij,sj->si", R, j0 + seq.transl[idx].astype(np.float64)) + p[idx] - j0
        return out

    def _scene_points(self, scene: _Scene | None, anchors: np.ndarray) -> np.ndarray | None:
        if scene is None:
            return None
        with scene.lock:
            if scene.prepared is None:
                scene.prepared = _prepare_scene(scene.points, self.cfg.scene_max_points)
            pcd = scene.prepared
        pts = _crop_scene(pcd, anchors, self.window_cfg.scene_crop_radius)
        return pts if pts.shape[0] else None

    def _warm_start(self, estimator, job: WindowJob, win: WindowInputs):
        if self.cfg.warm_strength <= 0 or self._prev is None:
            return None
        prev_idx, prev_world = self._prev
        pos = {i: k for k, i in enumerate(prev_idx)}
        src = [pos.get(i) for i in job.indices]
        if sum(s is not None for s in src) < self.F // 2 or src[0] is None:
            return None
        warm_world = _hold_extend(prev_world, src)
        Rt = win.R.T
        warm_can = frames.sequence_to_frame(warm_world, Rt, -Rt @ win.origin, self.body_model)
        return estimator.encode_motion(warm_can)

    def run(self, job: WindowJob, estimator) -> WindowResult:
        """Estimate one window and return the frames it publishes (worker thread; one job at a time)."""
        t_start = time.perf_counter()
        cam_pos, cam_quat, pose_mode = self._camera(job)
        bid, inter_world, valid = self._interactee(job, cam_pos, cam_quat)
        anchors = cam_pos if inter_world is None else np.concatenate([cam_pos, inter_world.transl], 0)
        scene = self._scene_points(job.scene, anchors)
        rng = np.random.default_rng(self.cfg.seed + job.window_index)
        win = make_window(cam_pos, cam_quat, inter_world, scene, self.window_cfg, rng, valid, self.body_model)
        warm = self._warm_start(estimator, job, win)
        t_inf = time.perf_counter()
        est = estimator.estimate(
            win,
            num_samples=self.cfg.num_samples,
            steps=self.cfg.num_inference_steps,
            guidance=self.cfg.guidance_scale,
            seed=self.cfg.seed,
            warm_start=warm,
            warm_strength=self.cfg.warm_strength,
            use_camera=self.cfg.use_camera,
        )
        inference_ms = (time.perf_counter() - t_inf) * 1e3
        world = window_to_world(est.mean, win, self.body_model)
        raw = world
        used_inter = bool(est.used_interactee)
        if used_inter:
            self._interactee_id = bid
        F = len(job.indices)
        with self._lock:
            if job.epoch != self.epoch:
                return WindowResult(
                    [], job.window_index, inference_ms, 0.0, False, False, "", pose_mode, False, 0, stale=True
                )
            last_pub = self._last_published
            todo = [k for k, i in enumerate(job.indices) if i > last_pub and i not in self._early]
            # blending reference: the newest frame already published before the first new one, inside this window
            lo = job.indices[todo[0]] if todo else None
            ref_idx = max((i for i in self._pub_smpl if lo is not None and job.indices[0] <= i < lo), default=None)
            published_ref = self._pub_smpl[ref_idx] if ref_idx is not None else None
        first = job.indices[0]
        if published_ref is not None and self.cfg.blend_frames > 0:
            world = _blend(world, ref_idx - first, published_ref, self.cfg.blend_frames)
        # FK from the first new frame to the window's end (the last frame also feeds between_frames="latest")
        k0 = todo[0] if todo else F - 1
        joints, rots = fk.sequence_joints(world[k0:], self.body_model)
        std = est.joint_std if np.size(est.joint_std) else None
        samples_world = None
        if self.cfg.publish_samples and est.joints.shape[0] > 1:
            samples_world = self._samples_world(est, win)

        def frame(k: int) -> FrameEstimate:
            samples = None
            if samples_world is not None:
                samples = SmplSequence(
                    samples_world.global_orient[:, k],
                    samples_world.body_pose[:, k],
                    samples_world.transl[:, k],
                    world.betas,
                    world.gender,
                )
            return FrameEstimate(
                index=job.indices[k], stamp_ns=job.stamps_ns[k], arrival=job.arrivals[k], smpl=world[k],
                joints=joints[k - k0], joint_rots=rots[k - k0],
                joint_std=np.asarray(std[k], np.float32) if std is not None else np.zeros(0, np.float32),
                samples=samples, interactee_id=bid if used_inter else "", used_interactee=used_inter,
                used_scene=bool(est.used_scene), window_index=job.window_index,
            )  # fmt: skip

        out = [frame(k) for k in todo]
        last = out[-1] if todo and todo[-1] == F - 1 else frame(F - 1)
        vel = raw.transl[-1] - raw.transl[-2] if F > 1 else np.zeros(3, np.float32)
        dropped = 0
        with self._lock:
            self.counters.windows_done += 1
            if job.epoch == self.epoch:
                self._prev = (list(job.indices), world)
                # a frame published from the latest window meanwhile (a superseded trigger) is not published again
                out = [f for f in out if f.index not in self._early]
                wm = self._last_published
                if wm >= 0:
                    dropped = sum(1 for i in range(wm + 1, first) if i not in self._early)
                self._last_published = max(wm, job.indices[-1])
                self._early = {i for i in self._early if i > self._last_published}
                if out:
                    self._pub_smpl[out[-1].index] = out[-1].smpl
                self._pub_smpl = {i: v for i, v in self._pub_smpl.items() if i >= self._last_published}
                self._latest = _Latest(
                    last.index, last.smpl, last.joints, last.joint_rots, last.joint_std, last.samples,
                    np.asarray(vel, np.float32), last.interactee_id, last.used_interactee, last.used_scene,
                    job.window_index,
                )  # fmt: skip
                self.counters.frames_published += len(out)
                self.counters.frames_from_window += len(out)
                self.counters.frames_dropped += dropped
            else:
                out = []
        total_ms = (time.perf_counter() - t_start) * 1e3
        return WindowResult(
            out,
            job.window_index,
            inference_ms,
            total_ms,
            used_inter,
            bool(est.used_scene),
            bid if used_inter else "",
            pose_mode,
            warm is not None,
            dropped,
        )

    def warmup(self, estimator) -> float:
        """Run one throw-away window (static camera, a small scene, an interactee) so that the first real window
        does not pay for lazy imports and first-call allocations. Touches no stream state; returns its seconds."""
        t0 = time.perf_counter()
        quat = np.zeros((self.F, 4))
        quat[:, 3] = 1.0
        inter = SmplSequence(np.tile([[np.pi / 2, 0.0, 0.0]], (self.F, 1)), np.zeros((self.F, 23, 3)),
                             np.tile([[2.0, 0.0, 1.0]], (self.F, 1)))  # fmt: skip
        pcd = _prepare_scene(np.random.default_rng(0).uniform(-2, 2, (256, 3)), self.cfg.scene_max_points)
        scene = _crop_scene(pcd, np.zeros((1, 3)), self.window_cfg.scene_crop_radius)
        win = make_window(np.zeros((self.F, 3)), quat, inter, scene, self.window_cfg, None, None, self.body_model)
        est = estimator.estimate(win, num_samples=self.cfg.num_samples, steps=self.cfg.num_inference_steps,
                                 guidance=self.cfg.guidance_scale, seed=self.cfg.seed)  # fmt: skip
        estimator.encode_motion(est.mean)
        fk.sequence_joints(window_to_world(est.mean, win, self.body_model), self.body_model)
        return time.perf_counter() - t0

    def _samples_world(self, est, win: WindowInputs):
        """All K samples in the world frame as arrays (K, F, ...) packed in a SmplSequence-like holder."""

        def get(name):
            return est.samples[name] if isinstance(est.samples, dict) else getattr(est.samples, name)

        k = get("global_orient").shape[0]
        go, bp, tr = [], [], []
        for s in range(k):
            seq = SmplSequence(
                get("global_orient")[s], get("body_pose")[s], get("transl")[s], est.mean.betas, est.mean.gender
            )
            w = window_to_world(seq, win, self.body_model)
            go.append(w.global_orient)
            bp.append(w.body_pose)
            tr.append(w.transl)
        return _Stacked(np.stack(go), np.stack(bp), np.stack(tr))


@dataclass
class _Stacked:
    global_orient: np.ndarray  # (K, F, 3)
    body_pose: np.ndarray  # (K, F, 23, 3)
    transl: np.ndarray  # (K, F, 3)


class StreamWorker:
    """Runs window jobs on one plain thread. ``submit`` never blocks: a waiting job is replaced by a newer one
    (counted in ``superseded``). ``on_result(WindowResult)`` and ``on_error(Exception)`` run on the worker thread."""

    def __init__(self, stream: WindowStream, estimator, on_result, on_error=None, name: str = "seeme-window"):
        self.stream = stream
        self.estimator = estimator
        self.on_result = on_result
        self.on_error = on_error
        self._cv = threading.Condition()
        self._pending: WindowJob | None = None
        self._stop = False
        self._busy = False
        self.superseded = 0
        self.errors = 0
        self.inference_ms: deque[float] = deque(maxlen=300)
        self.total_ms: deque[float] = deque(maxlen=300)
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: WindowJob) -> WindowJob | None:
        """Queue ``job``; returns the waiting job it replaced (it will not run), if any."""
        with self._cv:
            old = self._pending
            if old is not None:
                self.superseded += 1
                self.stream.counters.windows_superseded += 1
            self._pending = job
            self._cv.notify()
        return old

    def idle(self) -> bool:
        with self._cv:
            return self._pending is None and not self._busy

    def wait_idle(self, timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.idle():
                return True
            time.sleep(0.005)
        return self.idle()

    def stop(self, timeout: float = 10.0) -> None:
        with self._cv:
            self._stop = True
            self._pending = None
            self._cv.notify()
        self._thread.join(timeout)

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                job, self._pending = self._pending, None
                self._busy = True
            try:
                result = self.stream.run(job, self.estimator)
                if not result.stale:
                    self.inference_ms.append(result.inference_ms)
                    self.total_ms.append(result.total_ms)
                self.on_result(result)
            except Exception as exc:  # noqa: BLE001 - a bad window must not kill the worker
                self.errors += 1
                if self.on_error is not None:
                    self.on_error(exc)
            finally:
                with self._cv:
                    self._busy = False


def percentile(values, q: float) -> float:
    """q-th percentile of a sequence (NaN when empty)."""
    v = list(values)
    return float(np.percentile(v, q)) if v else math.nan
