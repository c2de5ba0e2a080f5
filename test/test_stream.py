"""The ROS-free sliding window (seeme_ros.live) with a real, small, untrained Estimator.

``tiny_checkpoint`` is also used by the node tests (they import it from here).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from seeme_ros.body import fk
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_aa_to_mat, np_mat_to_aa
from seeme_ros.live import inputs, selection
from seeme_ros.live.inputs import coverage as _coverage
from seeme_ros.live.inputs import resample_body as _resample_body
from seeme_ros.live.ledger import EXTRAPOLATE_EXTRA
from seeme_ros.live.selection import engagement_cost
from seeme_ros.live.settings import LiveSettings
from seeme_ros.live.stream import WindowStream
from seeme_ros.live.worker import StreamWorker
from seeme_ros.metrics import accel_error

FPS = 30.0


def StreamConfig(**kw) -> LiveSettings:  # noqa: N802 - reads like the settings class it builds
    """Stream settings for these tests: no graceful degradation unless asked (results must not depend on the
    machine's load), frames published by their windows unless a test asks for 'latest'."""
    kw.setdefault("latency_budget", 0.0)
    kw.setdefault("between_frames", "window")  # the tests of "latest" say so
    return LiveSettings(**kw)
DT_NS = int(1e9 / FPS)
T0 = 1_700_000_000 * 1_000_000_000
UPRIGHT = np.array([np.pi / 2, 0.0, 0.0])  # SMPL body upright in a z-up world, facing -y


def tiny_checkpoint(directory, frames: int = 16, seed: int = 0) -> Path:
    """A real SEE-ME checkpoint with small layers and untrained weights (plumbing tests only)."""
    from seeme_ros.model import ModelConfig, SeeMe
    from seeme_ros.model.checkpoint import save_checkpoint
    from seeme_ros.model.denoiser import DenoiserConfig
    from seeme_ros.model.scene_encoder import SceneEncoderConfig
    from seeme_ros.model.vae import VAEConfig
    from seeme_ros.window import WindowConfig

    torch.manual_seed(seed)
    cfg = ModelConfig(
        window=WindowConfig(frames=frames, fps=FPS, scene_points=64),
        vae=VAEConfig(latent_dim=32, d_model=32, layers=1, heads=2, ff_dim=64, dropout=0.0),
        denoiser=DenoiserConfig(d_model=32, layers=1, heads=2, ff_dim=64, dropout=0.0),
        scene_encoder=SceneEncoderConfig(hidden=(16, 32)),
    )
    return save_checkpoint(Path(directory), SeeMe(cfg), {"note": "untrained, for tests"})


@pytest.fixture(scope="module")
def estimator(tmp_path_factory):
    from seeme_ros.model.estimator import Estimator

    return Estimator.from_checkpoint(tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny"))


def body(x, y, yaw_facing=None) -> SmplSequence:
    """Upright body at (x, y, 1.0); facing the world heading ``yaw_facing`` (default -y, i.e. UPRIGHT)."""
    go = UPRIGHT if yaw_facing is None else facing(yaw_facing)
    return SmplSequence(go[None], np.zeros((1, 23, 3)), [[x, y, 1.0]])


def facing(yaw: float) -> np.ndarray:
    rz = np_aa_to_mat(np.array([0.0, 0.0, yaw + np.pi / 2]))  # UPRIGHT faces -y = heading -pi/2
    return np_mat_to_aa(rz @ np_aa_to_mat(UPRIGHT))


def feed(stream, n, start=0, pose=True, bodies=None, period=1):
    """Push n frames (and poses / interactee samples every ``period`` frames); return the jobs due."""
    jobs = []
    for i in range(start, start + n):
        t = T0 + i * DT_NS
        if pose:
            stream.push_pose(t, [0.02 * i, 0.0, 1.6], [0, 0, 0, 1])
        if bodies and i % period == 0:
            for bid, b in bodies.items():
                stream.push_interactee(t, bid, b)
        job = stream.push_frame(t, arrival=time.monotonic())
        if job is not None:
            jobs.append(job)
    return jobs


def test_every_frame_gets_exactly_one_estimate(estimator):
    s = WindowStream(StreamConfig(stride=3, num_inference_steps=2), estimator.window_cfg)
    frames = []
    for job in feed(s, 40, bodies={"a": body(2.0, 0.0)}):
        frames += s.run(job, estimator).frames
    # windows end at frames 15, 18, ..., 39: everything up to 39 is published once, in order
    assert [f.index for f in frames] == list(range(40))
    assert [f.stamp_ns for f in frames] == [T0 + i * DT_NS for i in range(40)]
    assert all(f.joints.shape == (24, 3) and np.all(np.isfinite(f.joints)) for f in frames)
    assert frames[-1].used_interactee and frames[-1].interactee_id == "a"
    assert s.counters.frames_published == 40 and s.counters.frames_dropped == 0
    # the published joints are FK of the published parameters, in the world frame
    j, _ = fk.sequence_joints(frames[-1].smpl)
    np.testing.assert_allclose(j[0], frames[-1].joints, atol=1e-4)


def moving_feed(stream, i, bodies=True):
    """One frame of a wearer walking along +x (headset pose, interactee), through ``step``."""
    t = T0 + i * DT_NS
    stream.push_pose(t, [0.03 * i, 0.0, 1.6], [0, 0, 0, 1])
    if bodies:
        stream.push_interactee(t, "a", body(2.0, 0.0))
    return stream.step(t, arrival=time.monotonic())


def test_between_frames_latest_publishes_at_arrival_from_the_latest_window(estimator):
    stride = 3
    # without head anchoring: the velocity extrapolation (test_head_anchor_... covers the anchored frames)
    s = WindowStream(StreamConfig(stride=stride, num_inference_steps=2, between_frames="latest", head_anchor=False),
                     estimator.window_cfg)  # fmt: skip
    with pytest.raises(RuntimeError, match="step"):
        s.push_frame(T0)
    steps = [moving_feed(s, i) for i in range(16)]
    # before the first window completes nothing can be estimated: the frames wait for it
    assert all(st.estimate is None for st in steps) and steps[-1].job is not None
    first = s.run(steps[-1].job, estimator).frames
    assert [f.index for f in first] == list(range(16)) and all(f.source == "window" for f in first)
    last = first[-1]
    vel = last.smpl.transl[0] - first[-2].smpl.transl[0]  # the first window is not blended: its own velocity
    assert np.linalg.norm(vel) > 0
    published = list(first)
    late = []
    for i in range(16, 24):  # the worker is busy: jobs 18 and 21 wait, so frames up to 23 come from window 15
        st = moving_feed(s, i)
        if (i - 15) % stride == 0:
            assert st.job is not None and st.estimate is None  # a trigger frame waits for its own window ...
            late.append(st.job)
        else:
            assert st.estimate is not None and st.estimate.index == i
        for e in st.estimates:  # ... until the next frame arrives: then it goes first, in stamp order
            assert e.stamp_ns == T0 + e.index * DT_NS and e.source == "latest"
            k = min(e.index - 15, stride + EXTRAPOLATE_EXTRA)  # clamped: beyond that the translation is held
            assert e.extrapolated_frames == k and e.window_index == last.window_index
            np.testing.assert_array_equal(e.smpl.global_orient, last.smpl.global_orient)  # pose held
            np.testing.assert_array_equal(e.smpl.body_pose, last.smpl.body_pose)
            np.testing.assert_allclose(e.smpl.transl[0], last.smpl.transl[0] + k * vel, atol=1e-6)
            np.testing.assert_allclose(e.joints, last.joints + k * vel, atol=1e-6)
            j, _ = fk.sequence_joints(e.smpl)  # the shifted joints are the FK of the published parameters
            np.testing.assert_allclose(j[0], e.joints, atol=1e-4)
            assert e.used_interactee == last.used_interactee and e.interactee_id == last.interactee_id
            published.append(e)
    assert [e.index for e in published] == list(range(24))  # in stamp order, the trigger frames 18 and 21 too
    assert [e.extrapolated_frames for e in published[16:]] == [1, 2, 3, 4, 5, 5, 5, 5]
    w = WindowStream(StreamConfig(stride=stride, between_frames="window"), estimator.window_cfg)
    assert all(moving_feed(w, i).estimates == [] for i in range(20))  # "window": nothing at arrival
    assert s.estimate_from_latest(late[0]) == []  # job 18 was superseded: its frame is out already
    assert s.run(late[1], estimator).frames == []  # window 21: every frame it covers is out; it becomes the latest
    job = moving_feed(s, 24).job
    st = moving_feed(s, 25)  # now from window 21, while window 24 runs: frame 24 first
    assert [e.index for e in st.estimates] == [24, 25] and [e.extrapolated_frames for e in st.estimates] == [3, 4]
    assert all(e.window_index == late[1].window_index for e in st.estimates)
    published += st.estimates
    published += s.run(job, estimator).frames
    assert [f.index for f in published] == list(range(26))  # each frame exactly once, in stamp order
    assert s.counters.frames_published == 26 and s.counters.frames_dropped == 0
    assert s.counters.frames_from_latest == 10 and s.counters.frames_from_window == 16


def test_between_frames_step_is_cheap(estimator, capsys):
    s = WindowStream(StreamConfig(stride=10, num_inference_steps=2, between_frames="latest"),
                     estimator.window_cfg)  # fmt: skip
    job = [st.job for i in range(16) if (st := moving_feed(s, i)).job is not None][-1]
    s.run(job, estimator)
    times = []
    for i in range(16, 25):
        t0 = time.perf_counter()
        st = moving_feed(s, i)
        times.append((time.perf_counter() - t0) * 1e3)
        assert st.estimate is not None
    with capsys.disabled():
        print(f"\nbetween frame (pose + interactee + step from the latest window): median {np.median(times):.3f} ms")
    assert np.median(times) < 2.0


@pytest.mark.parametrize("between", ["window", "latest"])
def test_worker_publishes_every_frame_exactly_once(estimator, between):
    """Frames arrive faster than windows finish (windows superseded): every frame is published once and in stamp
    order, in both modes; with "latest" the frames between windows, and superseded trigger frames, come at
    arrival."""
    s = WindowStream(StreamConfig(stride=2, num_inference_steps=4, between_frames=between), estimator.window_cfg)
    got, lock = [], threading.Lock()

    def on_result(r):
        with lock:
            got.extend(r.frames)

    s.warmup(estimator)
    w = StreamWorker(s, estimator, on_result)
    try:
        for i in range(60):
            with s.output_lock, lock:  # as the node does: step and publish under the stream's output lock
                st = moving_feed(s, i, bodies=False)
                got.extend(st.estimates)
                if st.job is not None and (old := w.submit(st.job)) is not None:
                    got.extend(s.estimate_from_latest(old))
            time.sleep(0.003)
        assert w.wait_idle(60)
    finally:
        w.stop()
    idx = [f.index for f in got]
    c = s.counters
    # once each; a frame is lost (counted as dropped) only when a loaded machine puts the worker a window behind
    assert len(set(idx)) == len(idx) and len(idx) + c.frames_dropped == 60 and idx[-1] == 59, c
    assert idx == sorted(idx), idx  # in stamp order in both modes
    if between == "window":
        assert c.frames_from_latest == 0, c
    else:
        assert c.frames_from_latest > 0, c
    assert w.errors == 0 and c.frames_published == c.frames_from_window + c.frames_from_latest == len(idx)


def test_frame_deadline_publishes_late_trigger_frames_from_the_latest_window(estimator):
    """Windows slower than the deadline: their trigger frames leave from the latest window before their window ends
    (counted as overdue), the late window publishes nothing twice, every frame leaves once and in stamp order; with
    frame_deadline 0 the trigger frames wait."""
    from seeme_ros.live.deadline import FrameDeadline

    class Slow:  # the estimator, 0.25 s per window after the first (which makes a latest window)
        calls = 0

        def __getattr__(self, name):
            return getattr(estimator, name)

        def estimate(self, *a, **kw):
            self.calls += 1
            if self.calls > 1:
                time.sleep(0.25)
            return estimator.estimate(*a, **kw)

    def run(deadline):
        s = WindowStream(StreamConfig(stride=4, num_inference_steps=1, between_frames="latest",
                                      frame_deadline=deadline), estimator.window_cfg)  # fmt: skip
        got, lock, ends = [], threading.Lock(), {}

        def publish(frames_, who):
            with lock:
                got.extend((f, who, time.monotonic()) for f in frames_)

        def on_result(r):
            publish(r.frames, "window")
            ends[r.window_index] = time.monotonic()

        s.warmup(estimator)
        w = StreamWorker(s, Slow(), on_result)
        d = FrameDeadline(s, lambda frames_: publish(frames_, "deadline"))
        jobs = {}
        try:
            for i in range(60):
                with s.output_lock:
                    st = moving_feed(s, i, bodies=False)
                    publish(st.estimates, "arrival")
                    if st.job is not None:
                        jobs[st.job.indices[-1]] = st.job.window_index
                        if (old := w.submit(st.job)) is not None:
                            publish(s.estimate_from_latest(old), "superseded")
                        d.watch(st.job)
                time.sleep(0.01)
            assert w.wait_idle(60)
            time.sleep(0.05)
        finally:
            w.stop()
            d.stop()
        return s, d, got, jobs, ends

    for deadline in (0.02, 0.0):
        s, d, got, jobs, ends = run(deadline)
        idx = [f.index for f, _, _ in got]
        c = s.counters
        assert len(set(idx)) == len(idx) and idx == sorted(idx) and idx[-1] == 59, idx
        late = [(f, t) for f, who, t in got if who == "deadline"]
        if deadline:
            assert late and d.fired == c.frames_overdue == len(late), (d.fired, c)
            for f, t in late:
                assert f.source == "latest"
                if f.index in jobs and jobs[f.index] in ends:  # a trigger frame whose window ran: it left first
                    assert t < ends[jobs[f.index]]
        else:
            assert not late and c.frames_overdue == 0 and d.fired == 0


def test_head_anchor_puts_the_estimated_head_under_the_headset(estimator):
    """With head_anchor the published head joint of every frame is where the headset pose puts the wearer's head;
    without it, wherever the (untrained) model put it. Rotations are the same either way."""
    from seeme_ros.body import frames

    out = {}
    for anchor in (True, False):
        s = WindowStream(StreamConfig(stride=4, num_inference_steps=1, head_anchor=anchor), estimator.window_cfg)
        steps = [moving_feed(s, i) for i in range(20)]
        jobs = [st.job for st in steps if st.job is not None]
        out[anchor] = [f for job in jobs for f in s.run(job, estimator).frames]
    stamps = np.array([f.stamp_ns for f in out[True]])
    pos = np.stack([[0.03 * ((t - T0) // DT_NS), 0.0, 1.6] for t in stamps])
    want = frames.head_from_headset(pos, np.tile([0, 0, 0, 1.0], (len(pos), 1)))
    got = np.stack([f.joints[15] for f in out[True]])
    np.testing.assert_allclose(got, want, atol=1e-4)  # every frame, the blended ones too
    free = np.stack([f.joints[15] for f in out[False]])
    assert np.abs(free - want).max() > 0.05
    for a, b in zip(out[True], out[False], strict=True):
        np.testing.assert_allclose(a.joint_rots, b.joint_rots, atol=1e-5)
    # frames published from the latest window: the held pose under the headset at their own stamp
    s = WindowStream(StreamConfig(stride=4, num_inference_steps=1, between_frames="latest"), estimator.window_cfg)
    steps = [moving_feed(s, i) for i in range(16)]
    s.run(steps[-1].job, estimator)
    late = [f for i in range(16, 19) for f in moving_feed(s, i).estimates]
    assert [f.source for f in late] == ["latest"] * 3
    want = frames.head_from_headset([[0.03 * i, 0.0, 1.6] for i in (16, 17, 18)], np.tile([0, 0, 0, 1.0], (3, 1)))
    np.testing.assert_allclose(np.stack([f.joints[15] for f in late]), want, atol=1e-4)
    # between two pose samples the headset pose is interpolated; past the newest one there is no anchor (extrapolate)
    mid = s._anchored_head(T0 + 17 * DT_NS + DT_NS // 2)
    np.testing.assert_allclose(mid, want[1] + [0.015, 0.0, 0.0], atol=1e-6)
    assert s._anchored_head(T0 + 40 * DT_NS) is None


def test_slerp_resampling_of_interactee():
    """Rotations are interpolated on SO(3): half way between +3.0 rad and -3.0 rad about z is pi, not 0."""
    times = np.array([0.0, 1.0])
    seq = SmplSequence([[0, 0, 3.0], [0, 0, -3.0]], np.zeros((2, 23, 3)), [[0, 0, 0], [2, 0, 0]])
    out = _resample_body(times, seq, np.array([0.5]))
    angle = np.linalg.norm(out.global_orient[0])
    assert abs(angle - np.pi) < 1e-3, out.global_orient
    np.testing.assert_allclose(out.transl[0], [1, 0, 0])


def test_coverage_marks_long_gaps_missing():
    samples = np.array([0.0, 0.1, 0.2, 1.5, 1.6])
    t = np.array([0.05, 0.2, 0.5, 0.9, 1.3, 1.55, 1.9, 2.5])
    np.testing.assert_array_equal(_coverage(samples, t, 0.4), [1, 1, 1, 0, 1, 1, 1, 0])


def test_interactee_missing_or_stale_runs_without_it(estimator):
    cfg = StreamConfig(stride=4, num_inference_steps=2, interactee_timeout=0.3)
    s = WindowStream(cfg, estimator.window_cfg)
    jobs = feed(s, 16, bodies={"a": body(2.0, 0.0)})
    r = s.run(jobs[-1], estimator)
    assert r.used_interactee and r.interactee_id == "a"
    jobs = feed(s, 12, start=16)  # no more samples: 0.4 s later the interactee is stale
    r = s.run(jobs[-1], estimator)
    assert not r.used_interactee and r.interactee_id == ""
    assert all(not f.used_interactee and f.interactee_id == "" for f in r.frames)
    s2 = WindowStream(StreamConfig(stride=4, num_inference_steps=2, use_interactee=False), estimator.window_cfg)
    r = s2.run(feed(s2, 16, bodies={"a": body(2.0, 0.0)})[-1], estimator)
    assert not r.used_interactee


def test_most_engaged_body_is_picked(estimator):
    cam, quat = np.array([0.0, 0.0, 1.6]), np.array([0, 0, 0, 1.0])  # looking along +x
    near_facing = body(1.5, 0.0, yaw_facing=np.pi)  # in front, facing the camera
    near_away = body(1.5, 0.3, yaw_facing=0.0)  # in front, back turned
    behind = body(-1.0, 0.0, yaw_facing=0.0)  # closer, behind the camera
    far = body(4.0, 0.0, yaw_facing=np.pi)
    costs = {k: engagement_cost(cam, quat, b) for k, b in
             dict(near_facing=near_facing, near_away=near_away, behind=behind, far=far).items()}  # fmt: skip
    assert min(costs, key=costs.get) == "near_facing"
    s = WindowStream(StreamConfig(stride=4, num_inference_steps=2), estimator.window_cfg)
    s.push_pose(T0, cam, quat)
    bodies = {"away": near_away, "front": near_facing, "behind": behind}
    r = s.run(feed(s, 20, pose=False, bodies=bodies)[-1], estimator)
    assert r.interactee_id == "front" and r.pose_mode == "stale"


def test_camera_frame_interactee_is_moved_to_world(estimator):
    s = WindowStream(StreamConfig(stride=4, num_inference_steps=2), estimator.window_cfg)
    yaw90 = [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]  # headset looks along world +y
    for i in range(16):
        t = T0 + i * DT_NS
        s.push_pose(t, [2.0, 3.0, 1.6], yaw90)
        s.push_interactee(t, "a", SmplSequence([[0, 0, 0]], np.zeros((1, 23, 3)), [[1.5, 0.0, -0.6]]), "camera")
        job = s.push_frame(t)
    cam_pos, cam_quat, mode = inputs.camera_at_frames(job.poses, job.stamps_ns, s.cfg.pose_timeout)
    chosen = selection.choose(s._candidates(job, cam_pos, cam_quat), "")
    bid, seq, valid = chosen.body_id, chosen.seq, chosen.valid
    assert mode == "tracked" and bid == "a" and valid.all()
    np.testing.assert_allclose(seq.transl[-1], [2.0, 4.5, 1.0], atol=1e-5)
    np.testing.assert_allclose(np_aa_to_mat(seq.global_orient[-1].astype(np.float64)),
                               np_aa_to_mat(np.array([0, 0, np.pi / 2])), atol=1e-5)  # fmt: skip


def test_optical_frame_interactee_equals_camera_frame(estimator):
    """A body reported in the optical frame lands where the same body reported in the body frame does: one composed
    optical -> body -> world map."""
    from seeme_ros.body.frames import R_BODY_FROM_OPTICAL, sequence_to_frame

    body = SmplSequence([[0.3, -0.2, 0.1]], 0.05 * np.ones((1, 23, 3)), [[1.5, 0.2, -0.6]])
    optical = sequence_to_frame(body, R_BODY_FROM_OPTICAL.T, np.zeros(3))  # the same body, optical coordinates
    yaw = [0, 0, np.sin(0.3), np.cos(0.3)]
    out = {}
    for frame, seq in (("camera", body), ("optical", optical)):
        s = WindowStream(StreamConfig(stride=4, num_inference_steps=2), estimator.window_cfg)
        for i in range(16):
            t = T0 + i * DT_NS
            s.push_pose(t, [1.0 + 0.01 * i, 2.0, 1.6], yaw)
            s.push_interactee(t, "a", seq, frame)
            job = s.push_frame(t)
        cam_pos, cam_quat, _ = inputs.camera_at_frames(job.poses, job.stamps_ns, s.cfg.pose_timeout)
        out[frame] = selection.choose(s._candidates(job, cam_pos, cam_quat), "").seq
    np.testing.assert_allclose(out["optical"].transl, out["camera"].transl, atol=1e-5)
    np.testing.assert_allclose(np_aa_to_mat(out["optical"].global_orient.astype(np.float64)),
                               np_aa_to_mat(out["camera"].global_orient.astype(np.float64)), atol=1e-5)  # fmt: skip


def test_no_pose_is_static_camera(estimator):
    s = WindowStream(StreamConfig(stride=4, num_inference_steps=2), estimator.window_cfg)
    r = s.run(feed(s, 16, pose=False)[-1], estimator)
    assert r.pose_mode == "static" and len(r.frames) == 16


def test_time_backwards_resets(estimator):
    s = WindowStream(StreamConfig(stride=4, num_inference_steps=2), estimator.window_cfg)
    jobs = feed(s, 20)
    assert s.push_frame(T0 + 19 * DT_NS) is None and s.counters.duplicate_frames == 1
    jobs2 = feed(s, 16, start=0)  # the bag looped
    assert s.counters.resets == 1
    assert len(jobs2) == 1 and jobs2[0].indices == list(range(16)) and jobs2[0].epoch == jobs[0].epoch + 1
    stale = s.run(jobs[-1], estimator)  # a window of the old epoch publishes nothing
    assert stale.stale and stale.frames == []
    assert [f.index for f in s.run(jobs2[0], estimator).frames] == list(range(16))


def test_scene_is_downsampled_cropped_and_used(estimator):
    cfg = StreamConfig(stride=4, num_inference_steps=2, scene_downsample_points=5000)
    s = WindowStream(cfg, estimator.window_cfg)
    rng = np.random.default_rng(0)
    s.set_scene(np.concatenate([rng.uniform([-3, -3, 0], [3, 3, 2.5], (60_000, 3)), [[500.0, 500.0, 0.0]]]))
    r = s.run(feed(s, 16)[-1], estimator)
    assert r.used_scene and all(f.used_scene for f in r.frames)
    assert len(s._scene.prepared.points) <= 5000
    s.clear_scene()
    r = s.run(feed(s, 4, start=16)[-1], estimator)
    assert not r.used_scene


def test_worker_newest_wins_and_still_covers_every_frame(estimator):
    """Frames arrive faster than windows finish: waiting windows are superseded, yet every frame is published."""
    s = WindowStream(StreamConfig(stride=1, num_inference_steps=4, num_samples=2, publish_samples=True),
                     estimator.window_cfg)  # fmt: skip
    got, lock = [], threading.Lock()

    def on_result(r):
        with lock:
            got.extend(r.frames)

    w = StreamWorker(s, estimator, on_result)
    half = estimator.window_cfg.frames // 2
    try:
        for job in feed(s, 60):
            w.submit(job)
            time.sleep(0.002)
            # faster than the worker, but never a whole window behind it (then frames would be dropped, and counted)
            while not w.idle() and job.indices[-1] - max([f.index for f in got], default=job.indices[0]) >= half:
                time.sleep(0.001)
        assert w.wait_idle(60)
    finally:
        w.stop()
    assert w.superseded > 0 and w.errors == 0
    assert [f.index for f in got] == list(range(60)), s.counters
    assert got[-1].samples is not None and len(got[-1].samples) == 2 and got[-1].joint_std.shape == (24,)


def published_accel(estimator, warm_strength, blend_frames, n=76, stride=4):
    s = WindowStream(StreamConfig(stride=stride, num_samples=1, guidance_scale=1.0, num_inference_steps=4,
                                  warm_strength=warm_strength,
                                  blend_frames=blend_frames, seed=0), estimator.window_cfg)  # fmt: skip
    frames = []
    gt = []
    for i in range(n):
        t = T0 + i * DT_NS
        s.push_pose(t, [0.02 * i, 0.0, 1.6], [0, 0, 0, 1])
        s.push_interactee(t, "a", body(2.0 + 0.02 * i, 0.0))
        gt.append(body(0.02 * i, 0.0, yaw_facing=0.0))
        job = s.push_frame(t)
        if job is not None:
            frames += s.run(job, estimator).frames
    pred = np.stack([f.joints for f in frames])
    gts = SmplSequence(np.concatenate([g.global_orient for g in gt]), np.zeros((n, 23, 3)),
                       np.concatenate([g.transl for g in gt]))  # fmt: skip
    gt_j, _ = fk.sequence_joints(gts)
    return accel_error(pred, gt_j)


def test_warm_start_and_blending_lower_jitter(estimator, capsys):
    independent = published_accel(estimator, 0.0, 0)
    warm = published_accel(estimator, 0.5, 0)
    warm_blend = published_accel(estimator, 0.5, 4)
    with capsys.disabled():
        print(f"\nacceleration error (x1000 per frame^2) over 76 frames, stride 4: independent {independent:.2f}, "
              f"warm start {warm:.2f}, warm start + blending {warm_blend:.2f}")  # fmt: skip
    assert warm_blend < independent


def test_track_to_world_equals_sequence_to_frame_per_sample():
    """The batched map of interactee samples into the world (camera and optical samples, world samples untouched)
    equals frames.sequence_to_frame per sample, also for a body model whose rest pelvis is not at the origin."""
    from seeme_ros.body import frames
    from seeme_ros.body.rotations import np_quat_xyzw_to_mat

    class OffsetBody:
        def pelvis_offset(self, betas):
            return np.array([0.01, 0.9, -0.02])

    rng = np.random.default_rng(0)
    n = 6
    times = np.arange(n, dtype=np.int64) * 33_333_333
    seq = SmplSequence(rng.normal(0, 0.5, (n, 3)), np.zeros((n, 23, 3)), rng.normal(0, 1, (n, 3)))
    pos = rng.normal(0, 1, (n, 3))
    quat = rng.normal(0, 1, (n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    names = ["camera", "world", "optical", "camera", "world", "optical"]
    code = np.array([inputs.INPUT_FRAMES.index(f) for f in names])
    out = inputs.track_to_world(inputs.BodyTrack(times, seq, code), inputs.Poses(times, pos, quat), OffsetBody())
    for i, name in enumerate(names):
        R = np_quat_xyzw_to_mat(quat[i]) @ (frames.R_BODY_FROM_OPTICAL if name == "optical" else np.eye(3))
        ref = seq[i] if name == "world" else frames.sequence_to_frame(seq[i], R, pos[i], OffsetBody())
        np.testing.assert_allclose(out.transl[i], ref.transl[0], atol=1e-5)
        np.testing.assert_allclose(np_aa_to_mat(out.global_orient[i]), np_aa_to_mat(ref.global_orient[0]), atol=1e-5)


def test_governor_steps_down_under_load_and_back_up():
    from seeme_ros.live import governor as gv

    g = gv.Governor(gv.Level(4, 4, 1), max_stride=60, budget_s=0.033)
    assert [str(lv) for lv in g.levels] == ["K=4 steps=4 stride=1", "K=2 steps=4 stride=1", "K=1 steps=4 stride=1",
                                             "K=1 steps=2 stride=1", "K=1 steps=1 stride=1", "K=1 steps=1 stride=2",
                                             "K=1 steps=1 stride=4", "K=1 steps=1 stride=8"]  # fmt: skip
    period = 1 / 30
    # a loaded machine: windows take 60 ms; the governor steps down every WINDOW windows, never below the ladder
    changes = [g.observe(0.060, period) for _ in range(gv.WINDOW * 3)]
    assert sum(changes) == 3 and g.index == 3 and "budget" in g.reason
    # the load goes: windows take 5 ms; after UP_WINDOWS windows of headroom it climbs back, one level at a time
    for _ in range(gv.UP_WINDOWS * 4):
        g.observe(0.005 * g.level.cost() / g.levels[3].cost(), period)
    assert g.index == 0 and "headroom" in g.reason
    off = gv.Governor(gv.Level(4, 4, 1), max_stride=60, budget_s=0.0)
    assert not any(off.observe(1.0, period) for _ in range(50)) and off.index == 0


def test_stream_uses_the_governors_level(estimator):
    s = WindowStream(StreamConfig(stride=1, num_samples=2, num_inference_steps=2, latency_budget=1e-6,
                                  between_frames="latest"), estimator.window_cfg)  # fmt: skip
    triggers = []
    # with "latest" the budget is the time between windows: frames 10 us apart make every window too slow, and the
    # governor walks down the whole ladder
    for i in range(16 + 150):
        t = T0 + i * 10_000
        s.push_pose(t, [0.001 * i, 0.0, 1.6], [0, 0, 0, 1])
        for job in filter(None, [s.step(t, arrival=time.monotonic()).job]):
            triggers.append(job.indices[-1])
            s.observe(job, s.run(job, estimator))  # as StreamWorker does (offline runs never degrade)
    g = s.governor
    assert g.index == len(g.levels) - 1 and str(g.level) == "K=1 steps=1 stride=8" and s.stride == 8
    assert np.diff(triggers)[-2:].tolist() == [8, 8] and np.diff(triggers)[0] == 1  # the stride followed it
    w = WindowStream(StreamConfig(stride=1, num_samples=2, num_inference_steps=2, latency_budget=1e-6,
                                  between_frames="window"), estimator.window_cfg)  # fmt: skip
    for i in range(16 + 60):
        for job in feed(w, 1, start=i):
            w.observe(job, w.run(job, estimator))
    assert str(w.governor.level) == "K=1 steps=1 stride=1" and w.stride == 1  # "window": the stride never grows


# --- the clock gate (live.clock) and the flush -------------------------------------------------------------------


def run_all(stream, estimator, jobs):
    out = []
    for job in jobs:
        out += stream.run(job, estimator).frames
    return out


@pytest.mark.parametrize("outlier", [0, T0 - 10 * 10**9, 2_147_483_000 * 10**9])  # stamp 0, 10 s back, 2038
def test_one_outlier_stamp_is_rejected_without_reset(estimator, outlier):
    s = WindowStream(StreamConfig(stride=4, num_inference_steps=2), estimator.window_cfg)
    jobs = feed(s, 22)
    assert s.push_frame(outlier, arrival=time.monotonic()) is None  # among normal frames
    jobs += feed(s, 12, start=22)
    frames = run_all(s, estimator, jobs)
    assert s.counters.resets == 0 and s.counters.frames == 34
    assert (s.counters.unstamped_frames, s.counters.outlier_frames) == ((1, 0) if outlier == 0 else (0, 1))
    # every accepted frame is published (windows end at 15, 19, ... 31), nothing dropped; 32, 33 by the flush
    assert [f.index for f in frames] == list(range(32)) and s.counters.frames_dropped == 0
    assert [f.index for f in s.run(s.flush(), estimator).frames] == [32, 33]
    assert s.flush() is None  # flushed once


def test_sustained_jump_back_is_a_new_timeline_and_drops_are_counted(estimator):
    s = WindowStream(StreamConfig(stride=4, num_inference_steps=2, new_timeline_frames=5), estimator.window_cfg)
    run_all(s, estimator, feed(s, 18))  # windows at 15 (frames 0..15 published); 16, 17 wait
    jobs = feed(s, 4, start=0)  # the bag looped: four agreeing outliers are not yet a timeline
    assert jobs == [] and s.counters.resets == 0 and s.counters.outlier_frames == 4
    jobs = feed(s, 16, start=4)  # the fifth restarts the stream with all five
    assert s.counters.resets == 1 and s.counters.outlier_frames == 0
    assert s.counters.frames_dropped == 2  # frames 16 and 17 of the old timeline, which no window published
    frames = run_all(s, estimator, jobs)
    assert [f.stamp_ns for f in frames] == [T0 + i * DT_NS for i in range(20)]  # the replayed frames 0..4 too


def test_forward_gap_without_wall_time_joins_the_timeline():
    from seeme_ros.live.clock import FrameGate

    g = FrameGate()
    got = [g.check(T0 + i * DT_NS, 0.0, 1.0, 3).kind for i in range(3)]
    jump = T0 + 100 * 10**9  # 100 s later, offline (arrival 0 throughout): outliers until three agree
    got += [g.check(jump + i * DT_NS, 0.0, 1.0, 3).kind for i in range(3)]
    assert got == ["accept"] * 3 + ["outlier", "outlier", "join"]
    # with wall time to match, the same gap is simply accepted
    g = FrameGate()
    assert g.check(T0, 0.0, 1.0, 3).kind == "accept" and g.check(T0 + 100 * 10**9, 100.0, 1.0, 3).kind == "accept"
    assert g.check(T0, 100.1, 1.0, 3).kind == "outlier"


def test_every_stamp_zero_publishes_nothing(estimator):
    s = WindowStream(StreamConfig(stride=1, num_inference_steps=2), estimator.window_cfg)
    steps = [s.step(0, arrival=time.monotonic()) for _ in range(40)]
    assert all(st.job is None and st.verdict == "unstamped" for st in steps)
    assert s.counters.unstamped_frames == 40 and s.counters.frames == 0 and s.flush() is None


def test_flush_pads_a_stream_shorter_than_the_window(estimator):
    s = WindowStream(StreamConfig(stride=4, num_inference_steps=2), estimator.window_cfg)
    assert feed(s, 7, bodies={"a": body(2.0, 0.0)}) == []  # 7 of 16 frames: no window would ever come
    job = s.flush()
    assert len(job.indices) == 16 and job.indices[:9] == list(range(-9, 0)) and np.all(np.diff(job.stamps_ns) > 0)
    r = s.run(job, estimator)
    assert [f.index for f in r.frames] == list(range(7)) and r.used_interactee
    assert s.counters.flushes == 1 and s.counters.frames_published == 7
    jobs = feed(s, 12, start=7)  # more frames: the stream goes on, nothing published twice
    frames = run_all(s, estimator, jobs) + s.run(s.flush(), estimator).frames
    assert [f.index for f in frames] == list(range(7, 19))


def test_scene_feed_prepares_off_thread_skips_unchanged_and_rate_limits(estimator):
    from seeme_ros.live.scene_feed import SceneFeed

    s = WindowStream(StreamConfig(stride=4, num_inference_steps=2, scene_downsample_points=5000), estimator.window_cfg)
    interval = [0.0]
    errors = []
    feed = SceneFeed(s, lambda: interval[0], errors.append)
    try:
        cloud = np.random.default_rng(0).uniform([-3, -3, 0], [3, 3, 2.5], (20_000, 3)).astype(np.float32)
        feed.submit(lambda: cloud)
        assert feed.wait_idle(10) and s.has_scene and feed.prepared == 1
        assert len(s._scene.prepared.points) <= 5000  # prepared before any window asks for it
        feed.submit(lambda: cloud.copy())  # the same cloud again (a re-sent latched cloud): not prepared again
        assert feed.wait_idle(10) and feed.prepared == 1 and feed.unchanged == 1
        version = s._scene.version

        def bad():
            raise ValueError("point cloud is empty")

        feed.submit(bad)  # a bad cloud is rejected and the good one stays
        assert feed.wait_idle(10) and feed.rejected == 1 and errors and s._scene.version == version
        interval[0] = 0.5  # rate limit: of five clouds in a burst, the newest wins, after the interval
        t0 = time.monotonic()
        for k in range(5):
            feed.submit(lambda k=k: cloud + k)
        assert feed.wait_idle(10)
        assert feed.prepared == 2 and feed.skipped >= 3 and time.monotonic() - t0 >= 0.4
        np.testing.assert_allclose(s._scene.points, cloud + 4)
        r = s.run(feed_frames := feed_jobs(s), estimator)
        assert r.used_scene and feed_frames.scene.version == s._scene.version
    finally:
        feed.stop()


def feed_jobs(stream):
    return feed(stream, 16)[-1]


def test_voxel_down_sample_matches_open3d():
    import open3d as o3d

    from seeme_ros.live.scene import voxel_down_sample

    pts = np.random.default_rng(1).uniform([-5, -5, 0], [5, 5, 2.5], (20_000, 3))
    ref = np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts)).voxel_down_sample(0.3).points)
    ours = voxel_down_sample(pts, 0.3)
    assert ours.shape == ref.shape
    np.testing.assert_allclose(ours[np.lexsort(ours.T)], ref[np.lexsort(ref.T)], atol=1e-12)
