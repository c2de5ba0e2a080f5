"""seeme_node: the wearer's body, live, from the headset stream, the interactee and the scene.

Topics (defaults, remappable): in ``/headset/image`` (the clock), ``/headset/pose``, ``/interactee/body``,
``/scene/points`` (latched); out ``/wearer/estimate``, ``/wearer/joints``, ``/wearer/markers``, ``/diagnostics``
(and ``/tf`` when tf2_msgs is importable). The sliding window itself is ``seeme_ros.stream``; this module only turns
messages into numpy, validates them, and publishes what the worker thread returns. Callbacks stay cheap: every
window runs on ``stream.StreamWorker``'s thread; the executor is a SingleThreadedExecutor. With
``between_frames:=latest`` the image callback also publishes the frames that get no window of their own (between
strides, superseded windows) right away from the latest completed window (no FK, no torch; its time is in the
diagnostics as "latest-window publish p95").

``SeemeCore`` holds everything and is shared by the plain node (``SeemeNode``) and the managed one
(``seeme_ros.ros.lifecycle_node``).
"""

from __future__ import annotations

import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image, PointCloud2
from visualization_msgs.msg import MarkerArray

from seeme_ros.body import frames
from seeme_ros.ros import conversions as cv
from seeme_ros.ros import qos
from seeme_ros.ros.diagnostics import DiagnosticsReport, RateMeter
from seeme_ros.ros.markers import skeleton_markers
from seeme_ros.stream import StreamConfig, StreamWorker, WindowResult, WindowStream, percentile

try:  # a full ROS install; not available as wheels
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the installation
    TFMessage = None

NODE_NAME = "seeme_node"


@dataclass(frozen=True)
class Param:
    name: str
    default: object
    description: str
    runtime: bool  # may change while the estimator runs (otherwise: set before configure / at start)
    check: object = None  # value -> reason (str) or None
    int_range: tuple[int, int] | None = None
    float_range: tuple[float, float] | None = None


def _one_of(*values):
    return lambda v: None if v in values else f"must be one of {', '.join(map(repr, values))}"


def _frame_name(v):
    if not v or v.startswith("/") or any(c.isspace() for c in v):
        return "must be a non-empty frame name without a leading '/' or spaces"
    return None


def _checkpoint(v):
    if v == "":
        return None
    return None if Path(v).is_dir() else f"checkpoint directory {v!r} does not exist"


PARAMS: tuple[Param, ...] = (
    Param("checkpoint", "", "Checkpoint directory; empty = the shipped checkpoint (seeme_ros/checkpoints/default).",
          False, _checkpoint),
    Param("device", "cpu", "Torch device: cpu, cuda or auto (cuda when available).", False,
          _one_of("cpu", "cuda", "auto")),
    Param("window_frames", 0, "Frames per window; 0 = the checkpoint's (any other value must equal it).", False,
          int_range=(0, 1000)),
    Param("stride", 2, "A new window every this many headset frames (frames in between: see between_frames). 2 "
          "gave a lower p95 latency than 1 on 2 CPU cores (seeme-bench live, README).",
          False, int_range=(1, 1000)),
    Param("between_frames", "window", "Frames that start no window (between strides, or whose window was superseded): "
          "'latest' = published at arrival from the latest completed window (its last pose held, translation "
          "extrapolated at its last velocity for at most stride + 2 frames, no FK); 'window' = published by the next "
          "window that covers them (later, from a window that saw them). 'latest' lowers latency but can publish "
          "estimates out of stamp order (each stamp still exactly once): a known limitation.", True,
          _one_of("latest", "window")),
    Param("num_samples", 1, "Diffusion samples per window (> 1 gives joint_std and samples).", True, int_range=(1, 64)),
    Param("num_inference_steps", 20, "DDIM steps per window.", True, int_range=(1, 1000)),
    Param("guidance_scale", 1.0, "Classifier-free guidance scale (1.0 = off, > 1 doubles the denoiser batch).", True,
          float_range=(0.0, 20.0)),
    Param("seed", 0, "Random seed of the sampler and the scene subsampling.", True, int_range=(0, 2**31 - 1)),
    Param("use_scene", True, "Condition on /scene/points when a cloud is available.", True),
    Param("use_interactee", True, "Condition on /interactee/body when a fresh body is available.", True),
    Param("scene_points", 0, "Scene points per window; 0 = the checkpoint's.", False, int_range=(0, 1_000_000)),
    Param("scene_crop_radius", 0.0, "Horizontal crop radius around the people (m); 0 = the checkpoint's.", False,
          float_range=(0.0, 100.0)),
    Param("interactee_timeout", 0.5, "Longest interactee gap bridged (s); older means missing / stale.", True,
          float_range=(0.001, 60.0)),
    Param("clock_timeout", 1.0, "Without a headset image for this long (s) the node steps on interactee stamps.", True,
          float_range=(0.01, 3600.0)),
    Param("world_frame", "world", "Frame of the headset pose, the scene and every output.", False, _frame_name),
    Param("camera_frame", "headset", "Frame of the headset body (REP 103, x forward); inputs in this frame (or its "
          "'<camera_frame>_optical' frame) are moved into the world with the headset pose.", False, _frame_name),
    Param("publish_samples", False, "Put the K diffusion samples into every WearerEstimate.", True),
    Param("warm_strength", 0.0, "Warm start from the previous window (0 = off; measured: 0.5 cost +48 mm MPJPE "
          "with the shipped checkpoint; blend_frames alone removes most of the seam jitter).", True,
          float_range=(0.0, 1.0)),
    Param("blend_frames", 4, "Frames over which a window boundary offset is blended out (0 = off).", True,
          int_range=(0, 1000)),
    Param("max_scene_points", 5_000_000, "Clouds with more points are rejected.", True, int_range=(1, 100_000_000)),
    Param("marker_lifetime", 0.5, "Lifetime of /wearer/markers (s).", True, float_range=(0.0, 3600.0)),
    Param("torch_threads", 1, "torch.set_num_threads for the estimator (process-wide); 0 = torch's default (one per "
          "core). 1 leaves the other cores to the executor: on 2 cores torch's default makes windows several times "
          "slower.", False,
          int_range=(0, 256)),
)  # fmt: skip
PARAM_BY_NAME = {p.name: p for p in PARAMS}


def _descriptor(p: Param) -> ParameterDescriptor:
    d = ParameterDescriptor(description=p.description)
    if p.int_range is not None:
        d.integer_range = [IntegerRange(from_value=p.int_range[0], to_value=p.int_range[1], step=1)]
    if p.float_range is not None:
        d.floating_point_range = [FloatingPointRange(from_value=p.float_range[0], to_value=p.float_range[1], step=0.0)]
    return d


def validate_value(p: Param, value) -> str | None:
    """Reason a value is invalid, or None."""
    expected = type(p.default)
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, expected) or (expected is int and isinstance(value, bool)):
        return f"{p.name} must be a {expected.__name__}, got {type(value).__name__}"
    if p.int_range is not None and not p.int_range[0] <= value <= p.int_range[1]:
        return f"{p.name} must be in [{p.int_range[0]}, {p.int_range[1]}], got {value}"
    if p.float_range is not None and not (np.isfinite(value) and p.float_range[0] <= value <= p.float_range[1]):
        return f"{p.name} must be in [{p.float_range[0]}, {p.float_range[1]}], got {value}"
    if p.check is not None:
        reason = p.check(value)
        if reason:
            return f"{p.name} {reason}"
    return None


class SeemeCore:
    """Parameters, subscriptions, publishers, the stream and its worker for one node (plain or lifecycle)."""

    def __init__(self, node: Node, lifecycle: bool = False):
        self.node = node
        self.lifecycle = lifecycle
        self.log = node.get_logger()
        self.estimator = None
        self.stream: WindowStream | None = None
        self.worker: StreamWorker | None = None
        self.active = False
        self.configured = False
        self.config_error = ""
        self.rejected: Counter[str] = Counter()
        self.errors: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._subs = []
        self._pubs = {}
        self._timer = None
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
        self._marker_stamp = -1  # markers / TF follow the newest published frame
        self._resets_seen = 0
        for p in PARAMS:
            node.declare_parameter(p.name, p.default, _descriptor(p))
        bad = [r for p in PARAMS if (r := validate_value(p, self.param(p.name)))]
        for reason in bad:
            self.log.error(f"invalid parameter: {reason}")
        self._bad_initial = bad
        node.add_on_set_parameters_callback(self._on_set_parameters)

    @property
    def published(self) -> int:
        return self.published_window + self.published_latest

    # --- parameters -----------------------------------------------------------------------------------------------

    def param(self, name: str):
        return self.node.get_parameter(name).value

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        for prm in params:
            spec = PARAM_BY_NAME.get(prm.name)
            if spec is None:
                continue  # e.g. use_sim_time
            reason = validate_value(spec, prm.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            if not spec.runtime and self.configured:
                how = "cleanup and configure again" if self.lifecycle else "restart the node"
                return SetParametersResult(successful=False, reason=f"{prm.name} is read at start-up; {how}")
        if self.stream is not None:
            self._apply_runtime({p.name: p.value for p in params if p.name in PARAM_BY_NAME})
        return SetParametersResult(successful=True)

    def _stream_config(self, values: dict | None = None) -> StreamConfig:
        v = {p.name: self.param(p.name) for p in PARAMS}
        v.update(values or {})
        return StreamConfig(
            window_frames=v["window_frames"], stride=v["stride"], num_samples=v["num_samples"],
            num_inference_steps=v["num_inference_steps"], guidance_scale=float(v["guidance_scale"]), seed=v["seed"],
            use_scene=v["use_scene"], use_interactee=v["use_interactee"], scene_points=v["scene_points"],
            scene_crop_radius=float(v["scene_crop_radius"]), interactee_timeout=float(v["interactee_timeout"]),
            warm_strength=float(v["warm_strength"]), blend_frames=v["blend_frames"],
            publish_samples=v["publish_samples"], between_frames=v["between_frames"],
        )  # fmt: skip

    def _apply_runtime(self, values: dict) -> None:
        new = self._stream_config(values)
        cfg = self.stream.cfg
        for name in ("num_samples", "num_inference_steps", "guidance_scale", "seed", "use_scene", "use_interactee",
                     "interactee_timeout", "warm_strength", "blend_frames", "publish_samples",
                     "between_frames"):  # fmt: skip
            setattr(cfg, name, getattr(new, name))

    # --- configure / activate -------------------------------------------------------------------------------------

    def configure(self) -> bool:
        """Load the checkpoint and build the stream, worker, publishers and subscriptions. False (and
        ``config_error``) on failure; the node then stays up unconfigured."""
        self.config_error = ""
        try:
            bad = [r for p in PARAMS if (r := validate_value(p, self.param(p.name)))]
            if bad:
                raise ValueError("; ".join(bad))
            self._load_estimator()
            self.stream = WindowStream(self._stream_config(), self.estimator.window_cfg, self.estimator.body_model)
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
        self._create_interfaces()
        self.configured = True
        self.log.info(
            f"configured: checkpoint {self.estimator.checkpoint_id} on {self.estimator.device}, window "
            f"{self.stream.F} frames, stride {self.stream.cfg.stride}, {self.stream.cfg.num_inference_steps} steps "
            f"(warm-up window {warm_s * 1e3:.0f} ms)"
        )
        return True

    def _load_estimator(self) -> None:
        import torch

        from seeme_ros.model.estimator import Estimator

        device = self.param("device")
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        if device == "cuda" and not torch.cuda.is_available():
            raise RuntimeError("device 'cuda' requested but torch sees no CUDA device")
        if self.param("torch_threads"):
            torch.set_num_threads(self.param("torch_threads"))
        path = self.param("checkpoint") or None
        self.estimator = Estimator.from_checkpoint(path, device=device)

    def _create_interfaces(self) -> None:
        n = self.node
        make_pub = n.create_lifecycle_publisher if self.lifecycle else n.create_publisher
        from seeme_msgs.msg import InteracteeBody, WearerEstimate

        self._pubs = {
            "estimate": make_pub(WearerEstimate, "/wearer/estimate", qos.ESTIMATE),
            "joints": make_pub(PoseArray, "/wearer/joints", qos.ESTIMATE),
            "markers": make_pub(MarkerArray, "/wearer/markers", qos.MARKERS),
            # a plain publisher even on the lifecycle node: an inactive node still reports its state
            "diagnostics": n.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS),
        }
        if TFMessage is not None:
            self._pubs["tf"] = make_pub(TFMessage, "/tf", qos.ESTIMATE)
        self._subs = [
            n.create_subscription(Image, "/headset/image", self._on_image, qos.IMAGE_CLOCK),
            n.create_subscription(PoseStamped, "/headset/pose", self._on_pose, qos.POSE),
            n.create_subscription(InteracteeBody, "/interactee/body", self._on_interactee, qos.INTERACTEE),
            n.create_subscription(PointCloud2, "/scene/points", self._on_scene, qos.SCENE_LATCHED),
        ]
        self._timer = n.create_timer(1.0, self.publish_diagnostics)

    def cleanup(self) -> None:
        """Stop the worker, destroy interfaces, release the estimator."""
        self.active = False
        if self.worker is not None:
            self.worker.stop()
        for s in self._subs:
            self.node.destroy_subscription(s)
        for name, p in self._pubs.items():
            if self.lifecycle and name != "diagnostics":
                self.node.destroy_lifecycle_publisher(p)
            else:
                self.node.destroy_publisher(p)
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
        self._subs, self._pubs, self._timer = [], {}, None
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
        step = self.stream.step(stamp_ns, arrival)
        if self.stream.counters.resets != self._resets_seen:
            self._resets_seen = self.stream.counters.resets
            self._marker_stamp = -1
            self.rejected["time_backwards"] += 1
            self.log.warning("time went backwards (looping bag?): window reset", throttle_duration_sec=5.0)
        if step.estimate is not None:
            self._publish_latest(step.estimate, t0)
        if step.job is not None:
            replaced = self.worker.submit(step.job)
            if replaced is not None:  # its trigger frame will not get its own window
                estimate = self.stream.estimate_superseded(replaced)
                if estimate is not None:
                    self._publish_latest(estimate, t0)

    def _publish_latest(self, frame, t0: float) -> None:
        """A frame estimated from the latest window, published from the callback (cheap: no FK, no torch); records
        the callback's time since ``t0`` (its start)."""
        if self.active and self._pubs:
            self._publish([frame], visuals=False)
            self.published_latest += 1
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
        if frame_id not in (world, cam, f"{cam}_optical"):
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
        if frame_id == f"{cam}_optical":
            seq = frames.sequence_to_frame(seq, frames.R_BODY_FROM_OPTICAL, np.zeros(3), self.estimator.body_model)
        stamp = cv.stamp_to_ns(msg.header.stamp)
        self.rates["interactee"].tick(arrival)
        self.stream.push_interactee(stamp, msg.body_id, seq, in_camera_frame=frame_id != world)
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
        if not result.frames or not self.active or not self._pubs:
            return
        self._publish(result.frames)
        self.published_window += len(result.frames)

    def _publish(self, frames_, visuals: bool = True) -> None:
        """Estimate + joints of every frame; with ``visuals`` markers and TF of the last one when it is the newest
        such frame. Frames from the latest window skip the visuals (they would double the callback's time; markers
        and TF then follow the windows, at 30 / stride Hz)."""
        world = self.param("world_frame")
        pubs = self._pubs
        from seeme_msgs.msg import WearerEstimate

        for f in frames_:
            header = cv.make_header(f.stamp_ns, world)
            msg = cv.wearer_estimate_msg(f, header, WearerEstimate)
            latency = (time.monotonic() - f.arrival) * 1e3
            msg.latency_ms = float(latency)
            pubs["estimate"].publish(msg)
            pubs["joints"].publish(cv.joints_pose_array(f, header))
            self.latency_ms.append(latency)
            self.rates["estimate"].tick()
        if not visuals:
            return
        last = frames_[-1]
        with self._lock:
            newest = last.stamp_ns > self._marker_stamp
            if newest:
                self._marker_stamp = last.stamp_ns
        if not newest:
            return
        header = cv.make_header(last.stamp_ns, world)
        pubs["markers"].publish(skeleton_markers(last.joints, header, self.param("marker_lifetime")))
        if "tf" in pubs:
            from seeme_ros.ros.markers import joint_transforms

            pubs["tf"].publish(TFMessage(transforms=joint_transforms(last, header, "wearer")))

    def publish_diagnostics(self) -> None:
        if "diagnostics" not in self._pubs:
            return
        self._pubs["diagnostics"].publish(self.diagnostics())

    def diagnostics(self) -> DiagnosticArray:
        now = time.monotonic()
        rep = DiagnosticsReport(f"{self.node.get_name()}: wearer estimator", self.node.get_fully_qualified_name())
        if not self.configured:
            rep.error(f"not configured: {self.config_error or 'waiting for configure'}")
        elif not self.active:
            rep.warn("inactive")
        for k, meter in self.rates.items():
            rep.add(f"rate {k} (Hz)", f"{meter.rate(now):.2f}")
            rep.add(f"age {k} (s)", f"{meter.age(now):.3f}" if meter.last is not None else "never")
        if self.stream is not None:
            c = self.stream.counters
            rep.add("window fill", f"{self.stream.fill:.2f}")
            rep.add("window frames", str(self.stream.F))
            rep.add("stride", str(self.stream.cfg.stride))
            rep.add("frames", str(c.frames))
            rep.add("frames published", str(self.published))
            rep.add("between frames", self.stream.cfg.between_frames)
            rep.add("frames published from the latest window", str(self.published_latest))
            rep.add("frames published by their own window", str(self.published_window))
            rep.add("dropped frames", str(c.frames_dropped))
            rep.add("dropped steps (superseded windows)", str(c.windows_superseded))
            rep.add("window resets", str(c.resets))
            rep.add("scene loaded", str(self.stream.has_scene))
        if self.worker is not None:
            rep.add("inference p50 (ms)", f"{percentile(self.worker.inference_ms, 50):.1f}")
            rep.add("inference p95 (ms)", f"{percentile(self.worker.inference_ms, 95):.1f}")
            rep.add("window p95 (ms)", f"{percentile(self.worker.total_ms, 95):.1f}")
        rep.add("latency p50 (ms)", f"{percentile(self.latency_ms, 50):.1f}")
        rep.add("latency p95 (ms)", f"{percentile(self.latency_ms, 95):.1f}")
        if self.latest_publish_ms:
            rep.add("latest-window publish p95 (ms)", f"{percentile(self.latest_publish_ms, 95):.2f}")
        if self.estimator is not None:
            rep.add("device", str(self.estimator.device))
            rep.add("checkpoint", self.estimator.checkpoint_id)
        clock = self.clock_source if self.rates["image"].last is not None or self.clock_source != "image" else "none"
        rep.add("clock", clock)
        if self.configured and self.active and clock == "interactee":
            rep.warn("no headset images: stepping on interactee stamps")
        r = self.last_result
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
        for k, v in sorted(self.rejected.items()):
            rep.add(f"rejected {k}", str(v))
        for k, v in sorted(self.errors.items()):
            rep.add(f"window errors {k}", str(v))
        if self.errors:
            rep.warn("windows failed")
        return rep.array(self.node.get_clock().now().to_msg())


class SeemeNode(Node):
    """The plain node: configures and activates itself at construction (a failed load leaves it up, idle)."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.core = SeemeCore(self)
        if self.core.configure():
            self.core.set_active(True)
        else:
            self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
            self._diag_timer = self.create_timer(1.0, lambda: self._diag_pub.publish(self.core.diagnostics()))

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


def main(args=None) -> None:
    rclpy.init(args=args)
    node = SeemeNode()
    try:
        spin_node(node)
    finally:
        node.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
