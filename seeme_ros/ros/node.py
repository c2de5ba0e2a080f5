"""seeme_node: the wearer's body, live, from the headset stream, the interactee and the scene.

Topics (defaults, remappable): in ``/headset/image`` (the clock), the headset pose (``headset_pose_source``:
``/headset/pose``, TF, or ``/headset/odom``), ``/interactee/body``, ``/scene/points`` (latched), ``/tf`` and
``/tf_static`` (frame changes, ``ros.world``); out ``/wearer/estimate``, ``/wearer/joints``, ``/wearer/markers``,
``/diagnostics`` (and ``/tf`` with the 24 joint frames when tf2_msgs is importable: ``make setup`` builds it).
A re-published scene is parsed and prepared on ``live.scene_feed.SceneFeed``'s thread, at most once per
``scene_min_interval``; after ``flush_timeout`` without frames the last frames get a window (``WindowStream.flush``).
The sliding window itself is ``seeme_ros.live``; this module only turns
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

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, PointCloud2

from seeme_ros.body import frames as body_frames
from seeme_ros.body.rotations import np_mat_to_quat_xyzw, np_quat_xyzw_to_mat
from seeme_ros.live.deadline import FrameDeadline
from seeme_ros.live.scene_feed import SceneFeed
from seeme_ros.live.stream import WindowResult, WindowStream
from seeme_ros.live.worker import StreamWorker
from seeme_ros.ros import conversions as cv
from seeme_ros.ros import params, qos
from seeme_ros.ros.diagnostics import RateMeter, node_report
from seeme_ros.ros.publishing import EstimatePublisher
from seeme_ros.ros.tf_listener import TfListener, TFMessage
from seeme_ros.ros.world import FrameRejected, WorldFrames

PENDING_BODIES = 60  # interactee messages kept while the world frame is still to be adopted (about 2 s at 30 Hz)
RECENT_S = 2.0  # /diagnostics: a condition seen within this many seconds (wall clock) is current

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
        self.deadline: FrameDeadline | None = None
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
        self.frames: WorldFrames | None = None
        self.tf: TfListener | None = None
        self.scene_feed: SceneFeed | None = None
        self._pending_scene = None  # a scene that came before the world frame was known
        self._pending_bodies: deque = deque(maxlen=PENDING_BODIES)  # interactees that came before it
        self._flush_timer = None
        self.withheld = 0  # estimates not published while headset poses are rejected
        self.last_frame_wall: float | None = None  # arrival of the last headset frame (any verdict)
        self.seen: dict[str, float] = {}  # verdict / condition -> last time seen (monotonic)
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
            if settings.headset_pose_source == "tf" and TFMessage is None:
                raise RuntimeError("headset_pose_source 'tf' needs tf2_msgs: run `make setup`")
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
        self.deadline = FrameDeadline(self.stream, lambda frames_: self._publish_latest(frames_, time.perf_counter()))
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
        self.estimator = Estimator.from_checkpoint(settings.checkpoint or None, device=device, engine=settings.engine,
                                                   engine_threads=settings.engine_threads)  # fmt: skip
        if self.estimator.engine_error:
            self.log.warning(f"engine {settings.engine!r} unavailable, using {self.estimator.engine}: "
                             f"{self.estimator.engine_error}")

    def _create_interfaces(self, settings) -> None:
        n = self.node
        from seeme_msgs.msg import InteracteeBody

        if TFMessage is not None:
            self.tf = TfListener(n, settings.history, self._on_tf_update)
        self.frames = WorldFrames(settings.world_frame, settings.camera_frame, self.tf)
        self.output = EstimatePublisher(n, self.lifecycle, self.frames.output_frame, self._count_published)
        self.output.marker_lifetime = settings.marker_lifetime
        self.scene_feed = SceneFeed(self.stream, lambda: self.param("scene_min_interval"),
                                    lambda exc: self._reject("scene", str(exc)))  # fmt: skip
        self._subs = [
            n.create_subscription(Image, "/headset/image", self._on_image, qos.IMAGE_CLOCK),
            n.create_subscription(InteracteeBody, "/interactee/body", self._on_interactee, qos.INTERACTEE),
            n.create_subscription(PointCloud2, "/scene/points", self._on_scene, qos.SCENE_LATCHED),
        ]
        if settings.headset_pose_source == "topic":
            self._subs.append(n.create_subscription(PoseStamped, "/headset/pose", self._on_pose, qos.POSE))
        elif settings.headset_pose_source == "odometry":
            self._subs.append(n.create_subscription(Odometry, "/headset/odom", self._on_odometry, qos.POSE))
        self._flush_timer = n.create_timer(0.1, self._flush_check)

    def cleanup(self) -> None:
        """Stop the worker, destroy interfaces, release the estimator."""
        self.active = False
        if self.worker is not None:
            self.worker.stop()
        if self.deadline is not None:
            self.deadline.stop()
        if self.scene_feed is not None:
            self.scene_feed.stop()
        if self.tf is not None:
            self.tf.destroy()
        if self._flush_timer is not None:
            self.node.destroy_timer(self._flush_timer)
        self.scene_feed, self.tf, self._flush_timer, self._pending_scene = None, None, None, None
        self._pending_bodies.clear()
        for s in self._subs:
            self.node.destroy_subscription(s)
        if self.output is not None:
            self.output.destroy()
        self._subs, self.output = [], None
        self.worker = None
        self.deadline = None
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

    def _push_frame(self, stamp_ns: int, arrival: float) -> None:
        t0 = time.perf_counter()
        self.last_frame_wall = arrival
        with self.stream.output_lock:  # estimates leave in stamp order (the worker publishes under the same lock)
            step = self.stream.step(stamp_ns, arrival)
            self.seen[step.verdict] = arrival
            if step.verdict == "outlier":
                self.rejected["frame_stamp_outlier"] += 1
                self.log.warning(f"rejected headset frame: stamp {stamp_ns / 1e9:.3f} s is far from the running "
                                 "clock (stamp_tolerance)", throttle_duration_sec=5.0)  # fmt: skip
            elif step.verdict == "unstamped":
                self.rejected["frame_stamp_zero"] += 1
                self.log.warning("rejected headset frame: header.stamp is 0", throttle_duration_sec=5.0)
            if self.stream.counters.resets != self._resets_seen:
                self._resets_seen = self.stream.counters.resets
                if self.output is not None:
                    self.output.forget_newest()
                self.rejected["time_backwards"] += 1
                self.log.warning("time went backwards (looping bag?): window reset", throttle_duration_sec=5.0)
            self._publish_latest(step.estimates, t0)
            if step.job is not None:
                self._submit(step.job, t0)

    def _submit(self, job, t0: float) -> None:
        """Queue a window (output lock held); a window it replaces publishes its frames from the latest one."""
        replaced = self.worker.submit(job)
        self.deadline.watch(job)
        if replaced is not None:  # its trigger frame will not get its own window
            self._publish_latest(self.stream.estimate_from_latest(replaced), t0)

    def _flush_check(self) -> None:
        """Timer: after flush_timeout without frames, a window for the frames no window covers yet."""
        if not self.active or self.stream is None or self.last_frame_wall is None:
            return
        if time.monotonic() - self.last_frame_wall < self.param("flush_timeout"):
            return
        with self.stream.output_lock:
            job = self.stream.flush()
            if job is not None:
                self._submit(job, time.perf_counter())

    def _withhold(self, n: int) -> bool:
        """True (and counted) when estimates must not go out: headset poses arrive but are rejected."""
        if self.frames is not None and self.frames.pose_blocked(time.monotonic(), self.param("pose_timeout")):
            self.withheld += n
            return True
        return False

    def _publish_latest(self, frames_, t0: float) -> None:
        """Frames estimated from the latest window, published from the callback (cheap: no FK, no torch); records
        the callback's time since ``t0`` (its start)."""
        if not frames_:
            return
        if self.active and self.output is not None and not self._withhold(len(frames_)):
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

    # --- the headset pose: topic, odometry or TF -------------------------------------------------------------------

    def _adopted(self) -> None:
        """The world frame was just adopted from the first headset pose: say so once; outputs follow it."""
        self.log.info(f"world_frame is empty: adopted {self.frames.world!r}, the frame of the first headset pose "
                      f"(set world_frame to choose another)")  # fmt: skip
        if self.output is not None:
            self.output.world_frame = self.frames.world
        if self._pending_scene is not None:
            msg, self._pending_scene = self._pending_scene, None
            self._on_scene(msg)
        while self._pending_bodies:
            self._on_interactee(self._pending_bodies.popleft())

    def _accept_pose(self, frame_id: str, stamp_ns: int, p, q) -> None:
        now = time.monotonic()
        if stamp_ns == 0:
            self._reject("pose_stamp_zero", "header.stamp is 0")
            self.frames.note_pose(False, now, "header.stamp is 0")
            return
        had_world = bool(self.frames.world)
        try:
            p, q = self.frames.pose_to_world(frame_id, stamp_ns, p, q)
        except FrameRejected as exc:
            self._reject("pose_frame_id", str(exc))
            self.frames.note_pose(False, now, str(exc))
            return
        if not had_world and self.frames.world:
            self._adopted()
        self.frames.note_pose(True, now)
        self.rates["pose"].tick(now)
        self.stream.push_pose(stamp_ns, p, q)

    def _on_pose(self, msg: PoseStamped) -> None:
        if not self.active:
            return
        try:
            p, q = cv.pose_from_msg(msg.pose)
        except ValueError as exc:
            self._reject("pose", str(exc))
            self.frames.note_pose(False, time.monotonic(), str(exc))
            return
        self._accept_pose(msg.header.frame_id, cv.stamp_to_ns(msg.header.stamp), p, q)

    def _on_odometry(self, msg: Odometry) -> None:
        """nav_msgs/Odometry: the pose of child_frame_id in header.frame_id; a child other than camera_frame is
        joined to it through TF (a static mount)."""
        if not self.active:
            return
        stamp = cv.stamp_to_ns(msg.header.stamp)
        try:
            p, q = cv.pose_from_msg(msg.pose.pose)
            child = msg.child_frame_id
            if child and child != self.frames.camera:
                if self.tf is None:
                    raise ValueError(f"child_frame_id {child!r} is not camera_frame {self.frames.camera!r}")
                try:
                    R, t = self.tf.lookup(child, self.frames.camera, stamp)
                except LookupError as exc:
                    raise ValueError(f"child_frame_id {child!r} is not camera_frame {self.frames.camera!r} and TF "
                                     f"has no transform between them ({exc})") from None  # fmt: skip
                Rc = np_quat_xyzw_to_mat(q)
                p, q = Rc @ t + p, np_mat_to_quat_xyzw(Rc @ R)
        except ValueError as exc:
            self._reject("pose", str(exc))
            self.frames.note_pose(False, time.monotonic(), str(exc))
            return
        self._accept_pose(msg.header.frame_id, stamp, p, q)

    def _on_tf_update(self, stamps: list[int], children: set[str]) -> None:
        """headset_pose_source tf: after each /tf message that moves camera_frame, its pose in the world at the
        message's stamps (world_frame empty: the root of camera_frame's tree is adopted)."""
        if not self.active or self.param("headset_pose_source") != "tf":
            return
        chain = self.tf.chain(self.frames.camera)
        if len(chain) < 2 or not children.intersection(chain):
            return
        world = self.frames.world or chain[-1]
        for stamp in stamps:
            if stamp == 0:
                continue
            try:
                R, t = self.tf.lookup(world, self.frames.camera, stamp, own=True)
            except LookupError as exc:
                self._reject("pose_frame_id", f"no TF {world} -> {self.frames.camera}: {exc}")
                self.frames.note_pose(False, time.monotonic(), f"no TF {world} -> {self.frames.camera}: {exc}")
                continue
            self._accept_pose(world, stamp, t, np_mat_to_quat_xyzw(R))

    # --- interactee and scene -------------------------------------------------------------------------------------

    def _on_interactee(self, msg) -> None:
        if not self.active:
            return
        arrival = time.monotonic()
        stamp = cv.stamp_to_ns(msg.header.stamp)
        if stamp == 0:
            self._reject("interactee_stamp_zero", "header.stamp is 0")
            return
        if not self.frames.world and self.frames.camera_kind(msg.header.frame_id) is None:
            self._pending_bodies.append(msg)  # the world frame comes with the first headset pose
            return
        try:
            frame, rigid = self.frames.input_frame(msg.header.frame_id, stamp, "interactee")
        except FrameRejected as exc:
            self._reject("interactee_frame_id", str(exc))
            return
        try:
            seq = cv.smpl_from_msg(msg.smpl)
        except ValueError as exc:
            self._reject("interactee", str(exc))
            return
        if not msg.body_id:
            self._reject("interactee", "empty body_id")
            return
        if rigid is not None:
            seq = body_frames.sequence_to_frame(seq, rigid[0], rigid[1], self.stream.body_model)
        self.rates["interactee"].tick(arrival)
        self.stream.push_interactee(stamp, msg.body_id, seq, frame)
        since_image = arrival - (self.last_image_wall if self.last_image_wall is not None else self.started_wall)
        if since_image > self.param("clock_timeout"):
            self.clock_source = "interactee"
            last = self.stream.last_stamp_ns
            if last is None or stamp != last:
                self._push_frame(stamp, arrival)

    def _on_scene(self, msg: PointCloud2) -> None:
        """Checks the frame here; the parsing, frame change and preparation run on the scene feed's thread."""
        if not self.active:
            return
        stamp = cv.stamp_to_ns(msg.header.stamp)
        frame_id = msg.header.frame_id
        if not self.frames.world and self.frames.camera_kind(frame_id) is None:
            self._pending_scene = msg  # the world frame comes with the first headset pose
            return
        try:
            frame, rigid = self.frames.input_frame(frame_id, stamp, "scene")
        except FrameRejected as exc:
            self._reject("scene_frame_id", str(exc))
            return
        if frame != "world":  # camera / optical: with the headset pose at the cloud's stamp (static: the origin)
            pose = self.stream.pose_at(stamp)
            R, t = (np.eye(3), np.zeros(3)) if pose is None else (np_quat_xyzw_to_mat(pose[1]), pose[0])
            rigid = (R @ body_frames.R_BODY_FROM_OPTICAL if frame == "optical" else R, t)
        max_points = self.param("max_scene_points")
        self.rates["scene"].tick()

        def load():
            pts = cv.cloud_to_xyz(msg, max_points)
            return pts if rigid is None else pts @ rigid[0].T.astype(np.float32) + rigid[1].astype(np.float32)

        self.scene_feed.submit(load)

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
        if not result.frames or not self.active or self.output is None or self._withhold(len(result.frames)):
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
