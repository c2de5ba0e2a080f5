"""seeme_node: the wearer's body, live, from the headset stream, the interactee and the scene.

Topics (defaults, remappable): in ``/headset/image`` (the clock), ``/headset/pose``, ``/interactee/body``,
``/scene/points`` (latched); out ``/wearer/estimate``, ``/wearer/joints``, ``/wearer/markers``, ``/diagnostics``
(and ``/tf`` when tf2_msgs is importable). The sliding window itself is ``seeme_ros.live``; this module only turns
messages into numpy, validates them, and hands what the worker thread returns to ``ros.publishing``. Parameters:
``ros.params`` (derived from ``live.settings``); diagnostics: ``ros.diagnostics``. Callbacks stay cheap: every
window runs on ``stream.StreamWorker``'s thread; the executor is a SingleThreadedExecutor. With
``between_frames:=latest`` the image callback also publishes the frames that get no window of their own (between
strides, superseded windows) right away from the latest completed window (no FK, no torch; its time is in the
diagnostics as "latest-window publish p95").

``SeemeCore`` holds everything and is shared by the plain node (``SeemeNode``) and the managed one
(``seeme_ros.ros.lifecycle_node``).
"""

from __future__ import annotations

import sys
import time
from collections import Counter, deque

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, PointCloud2

from seeme_ros.live.stream import WindowResult, WindowStream
from seeme_ros.live.worker import StreamWorker
from seeme_ros.ros import conversions as cv
from seeme_ros.ros import params, qos
from seeme_ros.ros.diagnostics import RateMeter, node_report
from seeme_ros.ros.publishing import EstimatePublisher

NODE_NAME = "seeme_node"


class SeemeCore:
    """Parameters, subscriptions, publishers, the stream and its worker for one node (plain or lifecycle)."""

    def __init__(self, node: Node, lifecycle: bool = False):
        self.node = node
        self.lifecycle = lifecycle
        self.log = node.get_logger()
        self.estimator = None
        self.stream: WindowStream | None = None
        self.worker: StreamWorker | None = None
        self.output: EstimatePublisher | None = None
        self.active = False
        self.configured = False
        self.config_error = ""
        self.rejected: Counter[str] = Counter()
        self.errors: Counter[str] = Counter()
        self._subs = []
        self.rates = {k: RateMeter() for k in ("image", "pose", "interactee", "scene", "estimate")}
        self.latency_ms: deque[float] = deque(maxlen=600)
        self.last_result: WindowResult | None = None
        self.last_image_wall: float | None = None
        self.started_wall = time.monotonic()
        self.clock_source = "image"
        self.image_frame = ""
        self.published_window = 0  # frames published by their own window (worker thread)
        self.published_latest = 0  # frames published at arrival from the latest window (executor thread)
        self.latest_publish_ms: deque[float] = deque(maxlen=600)  # callback time of those (claim + publish)
        self._resets_seen = 0
        self._level_changes = 0
        self.bad_parameters = params.declare(node)
        for reason in self.bad_parameters:
            self.log.error(f"invalid parameter: {reason}")
        node.add_on_set_parameters_callback(self._on_set_parameters)
        # /diagnostics, created once: a plain publisher even on the lifecycle node, so that an unconfigured or
        # inactive node still says why
        self._diagnostics = node.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self._timer = node.create_timer(1.0, self.publish_diagnostics)

    @property
    def published(self) -> int:
        return self.published_window + self.published_latest

    # --- parameters -----------------------------------------------------------------------------------------------

    def param(self, name: str):
        return self.node.get_parameter(name).value

    def _on_set_parameters(self, changes: list[Parameter]):
        result = params.check_request(changes, self.configured, self.lifecycle)
        if result.successful and self.stream is not None:
            new = params.read(self.node, {p.name: p.value for p in changes})
            for name in params.runtime_names():
                setattr(self.stream.cfg, name, getattr(new, name))
            if self.output is not None:
                self.output.marker_lifetime = new.marker_lifetime
        return result

    # --- configure / activate -------------------------------------------------------------------------------------

    def configure(self) -> bool:
        """Load the checkpoint and build the stream, worker, publishers and subscriptions. False (and
        ``config_error``) on failure; the node then stays up unconfigured."""
        self.config_error = ""
        try:
            settings = params.read(self.node)
            self._load_estimator(settings)
            self.stream = WindowStream(settings, self.estimator.window_cfg, self.estimator.body_model)
        except Exception as exc:  # noqa: BLE001 - any load failure is reported, the node stays up
            self.config_error = f"{type(exc).__name__}: {exc}"
            self.log.error(f"configure failed: {self.config_error}")
            self.estimator = None
            self.stream = None
            return False
        try:
            warm_s = self.stream.warmup(self.estimator)
        except Exception as exc:  # noqa: BLE001 - e.g. a checkpoint whose networks do not run
            self.config_error = f"warm-up window failed: {type(exc).__name__}: {exc}"
            self.log.error(f"configure failed: {self.config_error}")
            self.estimator = None
            self.stream = None
            return False
        self.worker = StreamWorker(self.stream, self.estimator, self._on_result, self._on_worker_error)
        self._create_interfaces(settings)
        self.configured = True
        self.log.info(
            f"configured: checkpoint {self.estimator.checkpoint_id} on {self.estimator.device}, window "
            f"{self.stream.F} frames, stride {settings.stride}, {settings.num_samples} samples, "
            f"{settings.num_inference_steps or 'checkpoint'} steps (warm-up window {warm_s * 1e3:.0f} ms)"
        )
        return True

    def _load_estimator(self, settings) -> None:
        import torch

        from seeme_ros.model.estimator import Estimator

        device = settings.device
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        if device == "cuda" and not torch.cuda.is_available():
            raise RuntimeError("device 'cuda' requested but torch sees no CUDA device")
        if settings.torch_threads:
            torch.set_num_threads(settings.torch_threads)
        self.estimator = Estimator.from_checkpoint(settings.checkpoint or None, device=device)

    def _create_interfaces(self, settings) -> None:
        n = self.node
        from seeme_msgs.msg import InteracteeBody

        self.output = EstimatePublisher(n, self.lifecycle, settings.world_frame, self._count_published)
        self.output.marker_lifetime = settings.marker_lifetime
        self._subs = [
            n.create_subscription(Image, "/headset/image", self._on_image, qos.IMAGE_CLOCK),
            n.create_subscription(PoseStamped, "/headset/pose", self._on_pose, qos.POSE),
            n.create_subscription(InteracteeBody, "/interactee/body", self._on_interactee, qos.INTERACTEE),
            n.create_subscription(PointCloud2, "/scene/points", self._on_scene, qos.SCENE_LATCHED),
        ]

    def cleanup(self) -> None:
        """Stop the worker, destroy interfaces, release the estimator."""
        self.active = False
        if self.worker is not None:
            self.worker.stop()
        for s in self._subs:
            self.node.destroy_subscription(s)
        if self.output is not None:
            self.output.destroy()
        self._subs, self.output = [], None
        self.worker = None
        self.stream = None
        self.estimator = None
        self.configured = False

    def set_active(self, active: bool) -> None:
        """Inputs are processed only while active; deactivating drops the window (a restart starts afresh)."""
        self.active = active
        if not active and self.stream is not None:
            if self.worker is not None:
                self.worker.wait_idle(5.0)
            self.stream.reset()
            self._resets_seen = self.stream.counters.resets

    # --- input callbacks (executor thread: cheap) -----------------------------------------------------------------

    def _reject(self, kind: str, reason: str) -> None:
        self.rejected[kind] += 1
        self.log.warning(f"rejected {kind}: {reason}", throttle_duration_sec=5.0)

    def _check_world(self, kind: str, frame_id: str) -> bool:
        world = self.param("world_frame")
        if frame_id != world:
            self._reject(f"{kind}_frame_id", f"frame_id {frame_id!r} is not the world frame {world!r}")
            return False
        return True

    def _push_frame(self, stamp_ns: int, arrival: float) -> None:
        t0 = time.perf_counter()
        with self.stream.output_lock:  # estimates leave in stamp order (the worker publishes under the same lock)
            step = self.stream.step(stamp_ns, arrival)
            if self.stream.counters.resets != self._resets_seen:
                self._resets_seen = self.stream.counters.resets
                if self.output is not None:
                    self.output.forget_newest()
                self.rejected["time_backwards"] += 1
                self.log.warning("time went backwards (looping bag?): window reset", throttle_duration_sec=5.0)
            self._publish_latest(step.estimates, t0)
            if step.job is not None:
                replaced = self.worker.submit(step.job)
                if replaced is not None:  # its trigger frame will not get its own window
                    self._publish_latest(self.stream.estimate_superseded(replaced), t0)

    def _publish_latest(self, frames_, t0: float) -> None:
        """Frames estimated from the latest window, published from the callback (cheap: no FK, no torch); records
        the callback's time since ``t0`` (its start)."""
        if not frames_:
            return
        if self.active and self.output is not None:
            self.output.publish(frames_, visuals=False)
            self.published_latest += len(frames_)
        self.latest_publish_ms.append((time.perf_counter() - t0) * 1e3)

    def _on_image(self, msg: Image) -> None:
        if not self.active:
            return
        arrival = time.monotonic()
        self.rates["image"].tick(arrival)
        self.last_image_wall = arrival
        self.image_frame = msg.header.frame_id
        self.clock_source = "image"
        self._push_frame(cv.stamp_to_ns(msg.header.stamp), arrival)

    def _on_pose(self, msg: PoseStamped) -> None:
        if not self.active:
            return
        if not self._check_world("pose", msg.header.frame_id):
            return
        try:
            p, q = cv.pose_from_msg(msg.pose)
        except ValueError as exc:
            self._reject("pose", str(exc))
            return
        self.rates["pose"].tick()
        self.stream.push_pose(cv.stamp_to_ns(msg.header.stamp), p, q)

    def _on_interactee(self, msg) -> None:
        if not self.active:
            return
        arrival = time.monotonic()
        frame_id = msg.header.frame_id
        world, cam = self.param("world_frame"), self.param("camera_frame")
        frame = {world: "world", cam: "camera", f"{cam}_optical": "optical"}.get(frame_id)
        if frame is None:
            self._reject("interactee_frame_id", f"frame_id {frame_id!r} is neither {world!r} nor {cam!r}")
            return
        try:
            seq = cv.smpl_from_msg(msg.smpl)
        except ValueError as exc:
            self._reject("interactee", str(exc))
            return
        if not msg.body_id:
            self._reject("interactee", "empty body_id")
            return
        stamp = cv.stamp_to_ns(msg.header.stamp)
        self.rates["interactee"].tick(arrival)
        self.stream.push_interactee(stamp, msg.body_id, seq, frame)
        since_image = arrival - (self.last_image_wall if self.last_image_wall is not None else self.started_wall)
        if since_image > self.param("clock_timeout"):
            self.clock_source = "interactee"
            last = self.stream.last_stamp_ns
            if last is None or stamp != last:
                self._push_frame(stamp, arrival)

    def _on_scene(self, msg: PointCloud2) -> None:
        if not self.active:
            return
        if not self._check_world("scene", msg.header.frame_id):
            return
        try:
            pts = cv.cloud_to_xyz(msg, self.param("max_scene_points"))
        except ValueError as exc:
            self._reject("scene", str(exc))
            return
        self.rates["scene"].tick()
        self.stream.set_scene(pts)

    # --- outputs (worker thread) ----------------------------------------------------------------------------------

    def _on_worker_error(self, exc: Exception) -> None:
        self.errors[type(exc).__name__] += 1
        self.log.error(f"window failed: {type(exc).__name__}: {exc}", throttle_duration_sec=5.0)

    def _on_result(self, result: WindowResult) -> None:
        self.last_result = result
        g = self.stream.governor if self.stream is not None else None
        if g is not None and g.changes != self._level_changes:
            self._level_changes = g.changes
            self.log.warning(f"sampling now {g.level} (level {g.index}): {g.reason}")
        if not result.frames or not self.active or self.output is None:
            return
        self.output.publish(result.frames)
        self.published_window += len(result.frames)

    def _count_published(self, latency_ms: float) -> None:
        self.latency_ms.append(latency_ms)
        self.rates["estimate"].tick()

    def publish_diagnostics(self) -> None:
        self._diagnostics.publish(self.diagnostics())

    def diagnostics(self) -> DiagnosticArray:
        return node_report(self)


class SeemeNode(Node):
    """The plain node: configures and activates itself at construction (a failed load leaves it up, idle)."""

    NAME = NODE_NAME

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.core = SeemeCore(self)
        if not self.core.bad_parameters and self.core.configure():
            self.core.set_active(True)

    def shutdown(self) -> None:
        self.core.cleanup()


def spin_node(node: Node, stop=None) -> None:
    """Spin on a SingleThreadedExecutor until Ctrl-C / external shutdown (or ``stop`` is set)."""
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        while rclpy.ok() and (stop is None or not stop.is_set()):
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        ex.remove_node(node)
        ex.shutdown()


def start(node_cls, args=None):
    """rclpy.init and the node, or a one-line error and exit code 2 for a bad parameter (file)."""
    argv = sys.argv if args is None else args
    files = " (params file " + ", ".join(params.params_files(argv)) + ")" if params.params_files(argv) else ""
    try:
        rclpy.init(args=args)
    except Exception as exc:  # noqa: BLE001 - rclpy's parser error for a params file that is not valid YAML
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"{node_cls.NAME}: cannot read the parameters{files}: {first}", file=sys.stderr)
        raise SystemExit(2) from None
    node = node_cls()
    if node.core.bad_parameters:
        print(f"{node_cls.NAME}: invalid parameter{files}: " + "; ".join(node.core.bad_parameters), file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        raise SystemExit(2)
    return node


def run(node_cls, args=None) -> None:
    """init, spin until Ctrl-C / external shutdown, clean up (the console scripts' body)."""
    try:
        node = start(node_cls, args)
    except KeyboardInterrupt:
        rclpy.try_shutdown()
        return
    try:
        spin_node(node)
    finally:
        node.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


def main(args=None) -> None:
    run(SeemeNode, args)


if __name__ == "__main__":
    main()
