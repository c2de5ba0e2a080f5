"""One live session of the demo pipeline (``seeme-demo``, ``seeme-bench``): seeme_node with its parameters
(``node_parameters``: config/seeme_node.yaml, a checkpoint, validated overrides), the simulated headset, interactee
estimator and scene cloud of ``seeme_ros/sim`` (or a rosbag2 replayed instead) and the recording observer of
``demo_nodes``, on one SingleThreadedExecutor in this process (the node's windows run on its own worker thread).
``run_session(settings)`` returns what the observer saw (``SessionResult``); scoring is ``eval/session_score.py``,
figures ``eval/session_figures.py``.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DEFAULT_DURATION_S = 20.0
INPUT_TOPICS = ("/headset/image", "/headset/pose", "/interactee/body", "/scene/points")


class DemoError(RuntimeError):
    """A failure with a message for the user; ``code`` is the exit status."""

    def __init__(self, message: str, code: int = 2):
        super().__init__(message)
        self.code = code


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


def fmt_value(x, spec=".0f", unit="") -> str:
    """``x`` formatted with ``spec`` and ``unit``, or "-" when it is missing or not finite."""
    return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:{spec}}{unit}"


def run_session(settings: SessionSettings, stop: threading.Event | None = None, out=None) -> SessionResult:
    """Run the pipeline once (rclpy init .. shutdown inside) and return what the observer saw."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from seeme_ros.eval.session_score import Scorer
    from seeme_ros.ros import demo_nodes as dn
    from seeme_ros.ros.node import SeemeNode
    from seeme_ros.sim.world import FrameClock, synthetic_source

    out = out or sys.stdout
    stop = stop or threading.Event()
    source = None
    if settings.bag is None:
        duration = DEFAULT_DURATION_S if settings.duration_s is None else settings.duration_s
        try:
            source = synthetic_source(settings.seed, duration, settings.scenario)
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
            clock = FrameClock(source.fps)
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
            from seeme_ros.ros.playback import play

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
    mpjpe = scorer.running_mpjpe()
    return (f"[{elapsed:5.1f}{total} s] frames {len(sent)}  estimates {len(d.estimates)} ({rate:4.1f}/s)  "
            f"latency p50 {fmt_value(p50, '.0f', ' ms')} p95 {fmt_value(p95, '.0f', ' ms')}  "
            f"MPJPE {fmt_value(mpjpe, '.0f', ' mm')}  pending {len(sent) - len(d.estimates)}")  # fmt: skip
