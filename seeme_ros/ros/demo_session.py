"""One live session of the demo pipeline (``seeme-demo``, ``seeme-bench``): seeme_node with its parameters
(``node_parameters``: config/seeme_node.yaml, a checkpoint, validated overrides), the simulated headset, interactee
estimator and scene cloud of ``seeme_ros/sim`` (or a rosbag2 replayed instead) and the recording observer of
``demo_nodes`` on one SingleThreadedExecutor in this process. seeme_node runs either in a process of its own
(``NodeProcess``: what a user gets; everything about it is read from its /diagnostics and psutil) or on the same
executor (``InProcessNode``: its internals, for tests); its windows run on its own worker thread.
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
NODE_NAME = "seeme_node"  # seeme_ros.ros.node.NODE_NAME (not imported: this module loads without the node)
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
    node_process: bool = False  # seeme_node in its own process (NodeProcess) instead of on this executor
    node_start_timeout_s: float = 120.0  # load + warm-up of a node process on a busy machine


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
    sent_at: dict = field(default_factory=dict)  # stamp -> time.monotonic() the frame was published (this process)
    inference_p50_ms: float | None = None  # the node's (in-process: its worker's last 300 windows; out of process:
    inference_p95_ms: float | None = None  # its last /diagnostics report, the same 300 windows)
    window_p95_ms: float | None = None
    node_process: dict | None = None  # pid and command line of the node process (None: in this process)
    governor: dict = field(default_factory=dict)  # governor_summary() of its /diagnostics reports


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
    """Run the pipeline once (rclpy init .. shutdown inside) and return what the observer saw. With
    ``settings.node_process`` seeme_node runs in a process of its own (``NodeProcess``) and everything about it comes
    from its /diagnostics; otherwise it shares this process and its executor (``InProcessNode``)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from seeme_ros.eval.session_score import Scorer
    from seeme_ros.ros import demo_nodes as dn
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
    target = NodeProcess(settings.params, settings.node_start_timeout_s) if settings.node_process else \
        InProcessNode(settings.params)  # fmt: skip
    try:
        target.start()  # a node process loads while this one builds its nodes
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        ex = SingleThreadedExecutor()
        target.attach(ex, stop)  # a node that does not configure fails here, before anything is written
        if settings.record_to is not None:
            from seeme_ros.data.bags import BagWriter

            writer = BagWriter(settings.record_to, "mcap")
            writer.__enter__()
        observer = dn.Observer(writer, NODE_NAME)
        nodes.append(observer)
        ex.add_node(observer)
        window_frames = target.window_frames(ex, observer, stop)
        scorer = Scorer(observer.data, target.body_model)
        progress = _Progress(settings.progress, out)
        t_first: list[float] = []
        sent_at: dict[int, float] = {}

        def tick(total_s: float | None) -> None:
            now = time.monotonic()
            target.check()
            if not progress.due(now):
                return
            scorer.update()
            progress.show(_progress_line(observer, scorer, sent, sent_at, t_first, total_s, now, window_frames), now)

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
            sent_at = driver.sent_at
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
            # the node (maybe in another process) must subscribe before the first frame goes out
            _wait_connected(ex, settings.connect_timeout_s, stop, [], lambda: observer.count_subscribers(
                clock_topic) >= 2 and observer.count_publishers("/wearer/estimate") >= 1)  # fmt: skip

            def on_publish(m) -> None:
                if m.topic == clock_topic:
                    now = time.monotonic()
                    if not t_first:
                        t_first.append(now)
                    stamp = dn.cdr_stamp_ns(m.rawdata)
                    sent.append(stamp)
                    sent_at.setdefault(stamp, now)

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
            fps = _median_fps(sent) or 30.0
            src = {"bag": str(settings.bag), "topics_replayed": play_topics, "clock_topic": clock_topic}
        interrupted = stop.is_set()
        t_sent_end = time.monotonic()
        # drain: the last windows are still running; once the node has been idle for a while nothing more comes
        # (e.g. frames of a window that never filled, or after the last stride)
        end = time.monotonic() + settings.drain_s
        idle_since = None
        while time.monotonic() < end and not stop.is_set():
            now = time.monotonic()
            idle = target.idle(now, t_sent_end, observer.data)
            idle_since = (idle_since or now) if idle else None
            if idle and (all(s in observer.data.estimates for s in sent) or now - idle_since > 0.5):
                break
            ex.spin_once(timeout_sec=0.01)
            tick(total_s)
        for _ in range(20):  # whatever is already queued (diagnostics, the last markers)
            ex.spin_once(timeout_sec=0.0)
        target.final_report(ex, observer, stop)
        progress.close()
        rep = target.report(observer)
        if rep.get("process") is not None and t_first:  # CPU over the steady state, after the first window filled
            rep["process"]["usage"] = target.usage(t_first[0] + window_frames / fps, t_sent_end)
        return SessionResult(
            mode=mode, sent=list(sent), data=observer.data, fps=float(fps), window_frames=int(window_frames),
            checkpoint_id=rep["checkpoint_id"], device=rep["device"], params=dict(settings.params),
            counters=rep["counters"], inference_ms=rep["inference_ms"], window_ms=rep["window_ms"],
            node_errors=rep["errors"], node_rejected=rep["rejected"], send_s=float(send_s), source=src,
            interactee_published=inter.published if source is not None else None,
            interactee_dropped=inter.dropped if source is not None else None,
            driver_late_ticks=driver.late_ticks if source is not None else None, interrupted=interrupted,
            t_start=t_first[0] if t_first else 0.0, t_end=t_sent_end,
            model_parameters=rep["model_parameters"], sent_at=dict(sent_at),
            inference_p50_ms=rep["inference_p50_ms"], inference_p95_ms=rep["inference_p95_ms"],
            window_p95_ms=rep["window_p95_ms"], node_process=rep.get("process"), governor=rep["governor"],
        )  # fmt: skip
    finally:
        if ex is not None:
            ex.shutdown()
        target.close()
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
        if writer is not None:
            writer.close()
        target.stop_process()


def _pct(values, q) -> float | None:
    return float(np.percentile(list(values), q)) if len(values) else None


def _counter_report(core) -> dict:
    c = core.stream.counters
    return {"frames": c.frames, "windows_started": c.windows_started, "windows_done": c.windows_done,
            "windows_superseded": c.windows_superseded, "frames_overdue": c.frames_overdue,
            "frames_published": c.frames_published,
            "frames_dropped": c.frames_dropped, "resets": c.resets, "duplicate_frames": c.duplicate_frames,
            "interactee_samples": c.interactee_samples, "pose_samples": c.pose_samples,
            "scenes": c.scenes, "published": core.published}  # fmt: skip


# counters key -> its /diagnostics label (ros/diagnostics.py); "frames_published" is the stream's count, the same as
# the node's published count when every frame is published
DIAGNOSTIC_COUNTERS = {
    "frames": "frames", "windows_started": "windows started", "windows_done": "windows done",
    "windows_superseded": "dropped steps (superseded windows)", "frames_overdue": "frames overdue",
    "frames_published": "frames published",
    "frames_dropped": "dropped frames", "resets": "window resets", "duplicate_frames": "duplicate frames",
    "interactee_samples": "interactee samples", "pose_samples": "pose samples", "scenes": "scenes",
    "published": "frames published",
}  # fmt: skip


def governor_summary(history: list[tuple[float, dict]], since: float | None = None) -> dict:
    """The sampling levels the node reported on /diagnostics ("sampling level" "i of n", "sampling"): the last one,
    the highest (most stepped down) and the share of reports at level 0, over the reports after ``since``."""
    levels = []
    for t, v in history:
        if (since is None or t >= since) and "sampling level" in v:
            try:
                i, n = (int(x) for x in v["sampling level"].split(" of "))
            except ValueError:
                continue
            levels.append((i, n, v.get("sampling", "")))
    if not levels:
        return {"reports": 0, "level": None, "levels": None, "sampling": None, "max_level": None,
                "at_level_0": None, "budget_ms": None}  # fmt: skip
    last = history[-1][1]
    return {"reports": len(levels), "level": levels[-1][0], "levels": levels[-1][1] + 1, "sampling": levels[-1][2],
            "max_level": max(i for i, _, _ in levels), "max_sampling": max(levels)[2],
            "at_level_0": sum(1 for i, _, _ in levels if i == 0) / len(levels),
            "budget_ms": _float(last.get("latency budget (ms)"))}  # fmt: skip


def _float(text) -> float | None:
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


def _int(text) -> int | None:
    try:
        return int(text)
    except (TypeError, ValueError):
        return None


class InProcessNode:
    """seeme_node on this process's executor: numbers straight from its internals (tests that need them)."""

    def __init__(self, params: dict):
        self.params = params
        self.node = None
        self.body_model = None

    def start(self) -> None:
        pass

    def attach(self, ex, stop) -> None:
        from rclpy.parameter import Parameter

        from seeme_ros.ros.node import SeemeNode

        self.node = SeemeNode(parameter_overrides=[Parameter(k, value=v) for k, v in self.params.items()])
        core = self.node.core
        if not core.configured:
            raise DemoError(f"seeme_node did not configure: {core.config_error}")
        ex.add_node(self.node)
        self.body_model = core.estimator.body_model

    def window_frames(self, ex, observer, stop) -> int:
        return self.node.core.stream.F

    def check(self) -> None:
        pass

    def idle(self, now: float, sent_end: float, data) -> bool:
        return self.node.core.worker.idle()

    def final_report(self, ex, observer, stop) -> None:
        pass

    def report(self, observer) -> dict:
        core = self.node.core
        w, g = core.worker, core.stream.governor
        return {"checkpoint_id": core.estimator.checkpoint_id, "device": str(core.estimator.device),
                "counters": _counter_report(core), "inference_ms": list(w.inference_ms), "window_ms": list(w.total_ms),
                "inference_p50_ms": _pct(w.inference_ms, 50), "inference_p95_ms": _pct(w.inference_ms, 95),
                "window_p95_ms": _pct(w.total_ms, 95), "errors": dict(core.errors), "rejected": dict(core.rejected),
                "model_parameters": sum(p.numel() for p in core.estimator.model.parameters()),
                "governor": governor_summary(observer.data.diagnostics_history if g is not None else [])}  # fmt: skip

    def close(self) -> None:
        if self.node is not None:
            self.node.shutdown()
            self.node.destroy_node()
            self.node = None

    def stop_process(self) -> None:
        pass


def ros_arg_value(value) -> str:
    """A parameter value as ``--ros-args -p name:=VALUE`` text (YAML, as rcl parses it)."""
    import yaml

    if isinstance(value, str):
        text = yaml.safe_dump(value, default_flow_style=True).strip()
        return text[:-4].strip() if text.endswith("\n...") else text.removesuffix("...").strip()
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


class NodeProcess:
    """seeme_node in a process of its own, the way a user runs it: ``python -m seeme_ros.ros.node --ros-args -p
    name:=value`` with this venv's python and this environment intact (the ROS wheels' bootstrapper re-executes
    Python once with LD_LIBRARY_PATH set and marks it done in the environment; a child with the mark but without the
    library path cannot import rclpy). Only the parameters that differ from config/seeme_node.yaml are passed.
    Everything about the node comes from its output and its /diagnostics; psutil samples its CPU time and memory
    (and the machine's CPU time) every ``period`` s."""

    MODULE = "seeme_ros.ros.node"

    def __init__(self, params: dict, start_timeout_s: float = 120.0, period: float = 0.25):
        from seeme_ros.live import settings

        self.params = dict(params)
        self.args = [f"{k}:={ros_arg_value(v)}" for k, v in self.params.items() if v != settings.default(k)]
        self.start_timeout_s = start_timeout_s
        self.period = period
        self.proc = None
        self.lines: list[str] = []
        self.configured = threading.Event()
        self.failed = threading.Event()
        self.body_model = None  # the node uses the built-in skeleton (no SMPL model given)
        self.samples: list[tuple[float, float, float, float]] = []  # (monotonic, node cpu s, machine busy s, rss)
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._ps = None
        self._deadline = 0.0
        self.returncode = None

    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", self.MODULE]
        if self.args:
            cmd += ["--ros-args"] + [a for arg in self.args for a in ("-p", arg)]
        return cmd

    def start(self) -> None:
        import os
        import subprocess

        import psutil

        self.proc = subprocess.Popen(self.command(), env=dict(os.environ), stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1)  # fmt: skip
        self._ps = psutil.Process(self.proc.pid)
        self._threads = [threading.Thread(target=self._read, name="seeme-node-output", daemon=True),
                         threading.Thread(target=self._sample_loop, name="seeme-node-sampler", daemon=True)]
        for t in self._threads:
            t.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))
            if "configured:" in line:
                self.configured.set()
            elif "configure failed" in line or "invalid parameter" in line:
                self.failed.set()
        self.failed.set()  # the output ended: the process is gone

    def _sample(self) -> None:
        import psutil

        try:
            t = self._ps.cpu_times()
            rss = float(self._ps.memory_info().rss)
        except psutil.Error:
            return
        m = psutil.cpu_times()
        busy = m.user + m.nice + m.system + getattr(m, "irq", 0.0) + getattr(m, "softirq", 0.0) + getattr(
            m, "steal", 0.0)  # fmt: skip
        self.samples.append((time.monotonic(), t.user + t.system, busy, rss))

    def _sample_loop(self) -> None:
        while not self._stop.is_set() and self.proc.poll() is None:
            self._sample()
            self._stop.wait(self.period)

    def tail(self, n: int = 8) -> str:
        return "\n".join(self.lines[-n:])

    def attach(self, ex, stop) -> None:
        """Wait until the node says it configured (its output); DemoError with its reason when it does not."""
        self._deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < self._deadline and not stop.is_set() and not self.configured.is_set():
            if self.failed.is_set():
                time.sleep(0.2)  # the rest of the message
                why = next((ln for ln in reversed(self.lines) if "configure failed" in ln or "invalid" in ln), None)
                raise DemoError(f"seeme_node did not configure: {why or 'exited with status ' + str(self.proc.poll())}"
                                f"\n{self.tail()}")  # fmt: skip
            self.configured.wait(0.05)
        self._timeout(stop, "configure")

    def window_frames(self, ex, observer, stop) -> int:
        """The window length of the node's first /diagnostics report (it comes at 1 Hz)."""
        self._deadline = max(self._deadline, time.monotonic() + 10.0)
        while time.monotonic() < self._deadline and not stop.is_set():
            ex.spin_once(timeout_sec=0.05)
            self.check()
            if frames := _int(observer.data.diagnostics.get("window frames")):
                return frames
        self._timeout(stop, "report on /diagnostics")
        return 0

    def _timeout(self, stop, what: str) -> None:
        if stop.is_set():
            raise DemoError(f"interrupted while waiting for seeme_node to {what}", code=130)
        if time.monotonic() >= self._deadline:
            raise DemoError(f"seeme_node (pid {self.proc.pid}) did not {what} within {self.start_timeout_s:.0f} s:"
                            f"\n{self.tail()}")  # fmt: skip

    def check(self) -> None:
        if self.proc.poll() is not None:
            raise DemoError(f"seeme_node exited with status {self.proc.returncode} while streaming:\n{self.tail()}")

    def idle(self, now: float, sent_end: float, data) -> bool:
        """Its worker is idle as far as this process can tell: no estimate for twice its window p95 (at least
        0.3 s), counted from the last frame sent or the last estimate received, whichever is later."""
        quiet = max(0.3, 2e-3 * (_float(data.diagnostics.get("window p95 (ms)")) or 0.0))
        return now - max(sent_end, data.last_estimate_at or 0.0) > quiet

    def final_report(self, ex, observer, stop) -> None:
        """Wait for a /diagnostics report produced after the end (counters of the whole run; 1 Hz)."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.5 and not stop.is_set():
            ex.spin_once(timeout_sec=0.05)
            if observer.data.diagnostics_at is not None and observer.data.diagnostics_at > t0 + 0.05:
                return

    def report(self, observer) -> dict:
        d = observer.data.diagnostics
        counters = {k: _int(d.get(label)) for k, label in DIAGNOSTIC_COUNTERS.items()}
        return {"checkpoint_id": d.get("checkpoint", ""), "device": d.get("device", ""), "counters": counters,
                "inference_ms": [], "window_ms": [], "inference_p50_ms": _float(d.get("inference p50 (ms)")),
                "inference_p95_ms": _float(d.get("inference p95 (ms)")),
                "window_p95_ms": _float(d.get("window p95 (ms)")),
                "errors": {k.removeprefix("window errors "): _int(v) for k, v in d.items()
                           if k.startswith("window errors ")},
                "rejected": {k.removeprefix("rejected "): _int(v) for k, v in d.items() if k.startswith("rejected ")},
                "model_parameters": self.model_parameters(),
                "governor": governor_summary(observer.data.diagnostics_history),
                "process": {"pid": self.proc.pid, "command": self.command()}}  # fmt: skip

    def model_parameters(self) -> int:
        """Parameter count of the checkpoint the node loads (read here from its safetensors file)."""
        from seeme_ros.model.checkpoint import load_checkpoint, resolve

        try:
            model, _ = load_checkpoint(resolve(self.params.get("checkpoint")),
                                       require_denoiser=True)  # fmt: skip
        except Exception:  # noqa: BLE001 - only a number for the table; the node said whether it loads
            return 0
        return sum(p.numel() for p in model.parameters())

    def usage(self, t0: float, t1: float) -> dict:
        """CPU % of the node (100 = one core) and of the whole machine (100 = every core busy) between two monotonic
        times (nearest samples), and the node's peak RSS over the run."""
        import psutil

        out = {"cpu_percent": None, "machine_cpu_percent": None,
               "peak_rss_mb": max((s[3] for s in self.samples), default=0.0) / 2**20 or None}  # fmt: skip
        if len(self.samples) < 2 or t1 <= t0:
            return out
        a = min(self.samples, key=lambda s: abs(s[0] - t0))
        b = min(self.samples, key=lambda s: abs(s[0] - t1))
        dt = b[0] - a[0]
        if dt > 0:
            out["cpu_percent"] = 100.0 * (b[1] - a[1]) / dt
            out["machine_cpu_percent"] = 100.0 * (b[2] - a[2]) / dt / (psutil.cpu_count() or 1)
        return out

    def close(self) -> None:
        pass

    def stop_process(self, timeout: float = 20.0) -> None:
        """SIGINT (the node shuts down cleanly), then SIGKILL after ``timeout``."""
        import signal
        import subprocess

        self._stop.set()
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        for t in self._threads:
            t.join(2.0)
        self.returncode = self.proc.returncode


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


def _progress_line(observer, scorer, sent, sent_at, t_first, total_s, now, window_frames) -> str:
    """Rate over the last 2 s; latency over the last 3 s of frames after the first window filled."""
    d = observer.data
    elapsed = now - t_first[0] if t_first else 0.0
    recent = [e.received for e in d.estimates.values() if now - e.received <= 2.0]
    rate = len(recent) / min(2.0, max(elapsed, 1e-3)) if recent else 0.0
    recent_sent = sent[max(window_frames - 1, len(sent) - 90):]
    lat = [x for s in recent_sent if (x := observer.latency_ms(s, sent_at)) is not None]
    p50 = float(np.percentile(lat, 50)) if lat else None
    p95 = float(np.percentile(lat, 95)) if lat else None
    total = f"/{total_s:.0f}" if total_s else ""
    mpjpe = scorer.running_mpjpe()
    return (f"[{elapsed:5.1f}{total} s] frames {len(sent)}  estimates {len(d.estimates)} ({rate:4.1f}/s)  "
            f"latency p50 {fmt_value(p50, '.0f', ' ms')} p95 {fmt_value(p95, '.0f', ' ms')}  "
            f"MPJPE {fmt_value(mpjpe, '.0f', ' mm')}  pending {len(sent) - len(d.estimates)}")  # fmt: skip
