"""Self-published /diagnostics (diagnostic_updater is not available as a wheel): rate meters and a status builder."""

from __future__ import annotations

import time
from collections import deque

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header


class RateMeter:
    """Message rate over the last ``window_s`` seconds and the age of the last message (monotonic clock)."""

    def __init__(self, window_s: float = 5.0):
        self.window_s = window_s
        self._t: deque[float] = deque(maxlen=10_000)
        self.last: float | None = None
        self.count = 0

    def tick(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        self._t.append(now)
        self.last = now
        self.count += 1

    def rate(self, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        while self._t and now - self._t[0] > self.window_s:
            self._t.popleft()
        if len(self._t) < 2:
            return 0.0
        span = max(now - self._t[0], self._t[-1] - self._t[0])
        return (len(self._t) - 1) / span if span > 0 else 0.0

    def age(self, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        return float("inf") if self.last is None else now - self.last


class DiagnosticsReport:
    """One DiagnosticStatus: the worst level raised wins; messages are joined."""

    def __init__(self, name: str, hardware_id: str):
        self.name = name
        self.hardware_id = hardware_id
        self.level = DiagnosticStatus.OK
        self.messages: list[str] = []
        self.values: list[KeyValue] = []

    def _raise(self, level: bytes, message: str) -> None:
        self.level = max(self.level, level)
        self.messages.append(message)

    def warn(self, message: str) -> None:
        self._raise(DiagnosticStatus.WARN, message)

    def error(self, message: str) -> None:
        self._raise(DiagnosticStatus.ERROR, message)

    def add(self, key: str, value: str) -> None:
        self.values.append(KeyValue(key=key, value=value))

    def status(self) -> DiagnosticStatus:
        return DiagnosticStatus(
            level=self.level,
            name=self.name,
            message="; ".join(self.messages) or "ok",
            hardware_id=self.hardware_id,
            values=self.values,
        )

    def array(self, stamp) -> DiagnosticArray:
        return DiagnosticArray(header=Header(stamp=stamp), status=[self.status()])


def values_of(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def node_report(core) -> DiagnosticArray:
    """The node's 1 Hz status (``seeme_ros.ros.node.SeemeCore``): input rates and ages, window fill and counters,
    inference and latency percentiles, device and checkpoint, the conditions in use, rejected inputs, errors."""
    from seeme_ros.live.worker import percentile

    now = time.monotonic()
    node = core.node
    rep = DiagnosticsReport(f"{node.get_name()}: wearer estimator", node.get_fully_qualified_name())
    if not core.configured:
        rep.error(f"not configured: {core.config_error or 'waiting for configure'}")
    elif not core.active:
        rep.warn("inactive")
    for k, meter in core.rates.items():
        rep.add(f"rate {k} (Hz)", f"{meter.rate(now):.2f}")
        rep.add(f"age {k} (s)", f"{meter.age(now):.3f}" if meter.last is not None else "never")
    stream = core.stream
    if stream is not None:
        c = stream.counters
        rep.add("window fill", f"{stream.fill:.2f}")
        rep.add("window frames", str(stream.F))
        rep.add("stride", str(stream.cfg.stride))
        rep.add("frames", str(c.frames))
        rep.add("frames published", str(core.published))
        rep.add("between frames", stream.cfg.between_frames)
        rep.add("frames published from the latest window", str(core.published_latest))
        rep.add("frames published by their own window", str(core.published_window))
        rep.add("dropped frames", str(c.frames_dropped))
        rep.add("dropped steps (superseded windows)", str(c.windows_superseded))
        rep.add("window resets", str(c.resets))
        rep.add("outlier frames (stamp far from the running clock)", str(c.outlier_frames))
        rep.add("unstamped frames (stamp 0)", str(c.unstamped_frames))
        rep.add("flushed windows (end of input)", str(c.flushes))
        # what an out-of-process client (seeme-demo, seeme-bench) reads back
        for key in ("windows_started", "windows_done", "frames_overdue", "duplicate_frames", "interactee_samples",
                    "pose_samples", "scenes"):  # fmt: skip
            rep.add(key.replace("_", " "), str(getattr(c, key)))
        rep.add("scene loaded", str(stream.has_scene))
        g = stream.governor
        if g is not None:
            rep.add("sampling level", f"{g.index} of {len(g.levels) - 1}")
            rep.add("sampling", str(g.level))
            rep.add("latency budget (ms)", f"{g.budget_s * 1e3:.0f}")
            if g.index > 0:
                rep.warn(f"sampling stepped down to {g.level} ({g.reason})")
    _frames_and_inputs(core, rep, now)
    if core.worker is not None:
        rep.add("inference p50 (ms)", f"{percentile(core.worker.inference_ms, 50):.1f}")
        rep.add("inference p95 (ms)", f"{percentile(core.worker.inference_ms, 95):.1f}")
        rep.add("window p95 (ms)", f"{percentile(core.worker.total_ms, 95):.1f}")
    rep.add("latency p50 (ms)", f"{percentile(core.latency_ms, 50):.1f}")
    rep.add("latency p95 (ms)", f"{percentile(core.latency_ms, 95):.1f}")
    if core.latest_publish_ms:
        rep.add("latest-window publish p95 (ms)", f"{percentile(core.latest_publish_ms, 95):.2f}")
    if core.estimator is not None:
        rep.add("device", str(core.estimator.device))
        rep.add("engine", core.estimator.engine)
        if core.estimator.engine_error:
            rep.warn(f"engine fell back to {core.estimator.engine}: {core.estimator.engine_error}")
        rep.add("checkpoint", core.estimator.checkpoint_id)
    clock = core.clock_source if core.rates["image"].last is not None or core.clock_source != "image" else "none"
    rep.add("clock", clock)
    if core.configured and core.active and clock == "interactee":
        rep.warn("no headset images: stepping on interactee stamps")
    r = core.last_result
    if r is not None:
        rep.add("used interactee", str(r.used_interactee))
        rep.add("interactee id", r.interactee_id)
        rep.add("used scene", str(r.used_scene))
        rep.add("warm start", str(r.warm_started))
        rep.add("headset pose", r.pose_mode)
        if r.pose_mode == "static":
            rep.warn("no headset pose: static camera at the world origin")
        elif r.pose_mode == "stale":
            rep.warn("headset pose is stale")
    for k, v in sorted(core.rejected.items()):
        rep.add(f"rejected {k}", str(v))
    for k, v in sorted(core.errors.items()):
        rep.add(f"window errors {k}", str(v))
    if core.errors:
        rep.warn("windows failed")
    return rep.array(node.get_clock().now().to_msg())


def _frames_and_inputs(core, rep: DiagnosticsReport, now: float) -> None:
    """World frame, headset pose source, TF, withheld estimates, stamps and the scene feed (``ros.node``)."""
    from seeme_ros.live.worker import percentile
    from seeme_ros.ros.node import RECENT_S

    def recent(key: str) -> bool:
        return now - core.seen.get(key, -float("inf")) <= RECENT_S

    frames = core.frames
    if frames is not None:
        if frames.configured:
            rep.add("world frame", frames.configured)
        elif frames.adopted:
            rep.add("world frame", f"{frames.adopted} (adopted from the first headset pose; world_frame is empty)")
        else:
            rep.add("world frame", f"unknown (world_frame is empty, no headset pose yet): outputs in {frames.camera}")
        rep.add("headset pose source", str(core.param("headset_pose_source")))
        if blocked := frames.pose_blocked(now, core.param("pose_timeout")):
            rep.error(blocked)
    rep.add("estimates withheld (headset poses rejected)", str(core.withheld))
    if core.tf is not None:
        rep.add("tf backend", core.tf.backend)
        rep.add("tf frames", str(len(core.tf.own.frames())))
        rep.add("rejected tf transforms", str(core.tf.rejected))
    if core.configured and core.active:
        if recent("unstamped") and not recent("accept"):
            rep.error("headset frames have header.stamp 0: nothing can be estimated (stamp the images)")
        elif recent("duplicate") and not recent("accept"):
            rep.error("every headset frame repeats the previous stamp: nothing can be estimated")
        elif recent("outlier"):
            rep.warn("headset frames with stamps far from the running clock were rejected (stamp_tolerance)")
    feed = core.scene_feed
    if feed is not None:
        rep.add("scene clouds prepared", str(feed.prepared))
        rep.add("scene clouds unchanged (not prepared again)", str(feed.unchanged))
        rep.add("scene clouds skipped (rate limit: scene_min_interval)", str(feed.skipped))
        if feed.prepare_ms:
            rep.add("scene prepare p95 (ms)", f"{percentile(feed.prepare_ms, 95):.1f}")
