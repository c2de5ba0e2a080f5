"""Synthetic sensors around seeme_node and an observer that records and scores it (``seeme-demo``, ``seeme-bench``).

All of them are plain nodes meant for one SingleThreadedExecutor in one process, next to ``SeemeNode`` or with
seeme_node in a process of its own (``demo_session.NodeProcess``, as a headset driver would feed it):

- ``HeadsetDriver``: the clock. A 30 fps ROS timer publishes, per headset frame, a small depth-shaded mono8 image of
  the scene and the interactee (``/headset/image``, sensor-data QoS), the headset pose (``/headset/pose``) and the
  hidden ground truth (``/wearer/ground_truth`` and ``/interactee/ground_truth``, ``seeme_msgs/SmplParams``;
  seeme_node subscribes to neither).
- ``InteracteeEstimatorSim``: an EgoHMR-style estimator. On every headset image it publishes the interactee of that
  image's stamp (``/interactee/body``), with the estimation noise and dropouts of ``synthetic.noisy_interactee``,
  in the headset body frame (``headset``, as a camera-side estimator would) or in the world frame.
- ``SceneCloudPublisher``: the scene cloud once, latched (``/scene/points``, reliable + transient local).
- ``Observer``: subscribes to every input and output topic with ``raw=True``, writes the CDR bytes into a
  ``data.bags.BagWriter`` (optional) and keeps what scoring needs (estimates, ground truth, interactee, poses, image
  arrival times) as numpy, keyed by header stamp.

The simulation behind them (the episode, the camera images, what the estimator reports) is ROS-free, in
``seeme_ros/sim/``; these nodes only stamp and publish it. Stamps are ``t0 + i / fps`` (nanoseconds, system clock at
start): the timer decides *when* a frame goes out, never its stamp; a late tick publishes every frame that is due
(catch-up), so no frame is skipped.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image, PointCloud2

from seeme_ros.body.params import SmplSequence
from seeme_ros.ros import conversions as cv
from seeme_ros.ros import qos
from seeme_ros.ros.diagnostics import values_of
from seeme_ros.sim.headset import HeadsetCamera
from seeme_ros.sim.interactee import InteracteeEstimatorModel
from seeme_ros.sim.world import FrameClock, SyntheticSource

GROUND_TRUTH_TOPIC = "/wearer/ground_truth"
INTERACTEE_TRUTH_TOPIC = "/interactee/ground_truth"  # the true interactee (seeme-eval's distance / gaze breakdowns)
GROUND_TRUTH_QOS = QoSProfile(depth=30, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def cdr_stamp_ns(raw: bytes) -> int:
    """Header stamp of a serialized message that starts with ``std_msgs/Header`` (little-endian CDR), without
    deserializing it: 4 bytes of encapsulation (byte 1: 1 little-endian, 0 big-endian), then stamp.sec (int32) and
    stamp.nanosec (uint32)."""
    order = "little" if raw[1] & 1 else "big"
    sec = int.from_bytes(raw[4:8], order, signed=True)
    nsec = int.from_bytes(raw[8:12], order)
    return sec * 1_000_000_000 + nsec


class HeadsetDriver(Node):
    """Publishes the headset stream (image + pose) and the hidden ground truth at the source's fps."""

    def __init__(self, source: SyntheticSource, clock: FrameClock, name: str = "seeme_demo_headset"):
        super().__init__(name, start_parameter_services=False)
        self.source = source
        self.clock = clock
        self.pub_image = self.create_publisher(Image, "/headset/image", qos.IMAGE)
        self.pub_pose = self.create_publisher(PoseStamped, "/headset/pose", qos.POSE)
        from seeme_msgs.msg import SmplParams

        self.pub_gt = self.create_publisher(SmplParams, GROUND_TRUTH_TOPIC, GROUND_TRUTH_QOS)
        self.pub_igt = self.create_publisher(SmplParams, INTERACTEE_TRUTH_TOPIC, GROUND_TRUTH_QOS)
        self.camera = HeadsetCamera(source)
        self.sent: list[int] = []  # stamps, in order
        self.sent_at: dict[int, float] = {}  # stamp -> time.monotonic() just before its image was published
        self.late_ticks = 0  # ticks that had to publish more than one frame
        self._timer = None
        self._start = 0.0
        self._next = 0

    @property
    def done(self) -> bool:
        return self._next >= self.source.n_frames

    def start(self) -> None:
        """Start the 30 fps timer; frame 0 goes out now with stamp ``clock.t0_ns``."""
        self._start = time.monotonic()
        self._publish(0)
        self._next = 1
        self._timer = self.create_timer(1.0 / self.source.fps, self._tick)

    def stop(self) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None

    def _tick(self) -> None:
        due = min(self.source.n_frames, int((time.monotonic() - self._start) * self.source.fps) + 1)
        if due - self._next > 1:
            self.late_ticks += 1
        while self._next < due:
            self._publish(self._next)
            self._next += 1
        if self.done:
            self.stop()

    def _publish(self, i: int) -> None:
        s = self.source
        stamp = self.clock.stamp(i)
        world = cv.make_header(stamp, "world")
        self.pub_pose.publish(PoseStamped(header=world, pose=cv.pose_to_msg(s.camera_pos[i], s.camera_quat[i])))
        self.pub_gt.publish(cv.smpl_to_msg(s.wearer, i, world))
        self.pub_igt.publish(cv.smpl_to_msg(s.interactee_true, i, world))
        img = self.camera.image(i)
        msg = Image(header=cv.make_header(stamp, "headset_optical"), height=img.shape[0], width=img.shape[1],
                    encoding="mono8", is_bigendian=0, step=img.shape[1])  # fmt: skip
        msg.data = img.tobytes()
        self.sent_at[stamp] = time.monotonic()
        self.pub_image.publish(msg)
        self.sent.append(stamp)


class InteracteeEstimatorSim(Node):
    """Answers every headset image with the (noisy) interactee of that frame, unless the estimator lost it."""

    def __init__(self, source: SyntheticSource, clock: FrameClock, frame: str = "headset", body_id: str = "person_1",
                 name: str = "seeme_demo_interactee"):  # fmt: skip
        super().__init__(name, start_parameter_services=False)
        self.model = InteracteeEstimatorModel(source, frame)
        from seeme_msgs.msg import InteracteeBody

        self._cls = InteracteeBody
        self.source = source
        self.clock = clock
        self.frame = frame
        self.body_id = body_id
        self.published = 0
        self.dropped = 0  # images answered with nothing (tracking lost / out of view)
        self.pub = self.create_publisher(InteracteeBody, "/interactee/body", qos.INTERACTEE)
        self.create_subscription(Image, "/headset/image", self._on_image, qos.IMAGE_CLOCK)  # lose no frame

    def _on_image(self, msg: Image) -> None:
        stamp = cv.stamp_to_ns(msg.header.stamp)
        i = self.clock.index(stamp)
        if not self.model.in_range(i):
            return
        seq = self.model.report(i)
        if seq is None:
            self.dropped += 1
            return
        out = self._cls(body_id=self.body_id, confidence=0.9)
        out.header = cv.make_header(stamp, self.frame)
        out.smpl = cv.smpl_to_msg(seq, 0, out.header)
        self.pub.publish(out)
        self.published += 1


class SceneCloudPublisher(Node):
    """The scene cloud, published once and latched."""

    def __init__(self, points_world: np.ndarray, stamp_ns: int, name: str = "seeme_demo_scene"):
        super().__init__(name, start_parameter_services=False)
        self.pub = self.create_publisher(PointCloud2, "/scene/points", qos.SCENE_LATCHED)
        self.pub.publish(cv.xyz_to_cloud(points_world, cv.make_header(stamp_ns, "world")))


# --- the observer --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TopicSpec:
    topic: str
    msgtype: str  # "pkg/msg/Name"
    qos: QoSProfile  # what its publisher offers


def topic_specs() -> list[TopicSpec]:
    """Every topic the demo records: the node's inputs, the hidden ground truth and the node's outputs."""
    specs = [
        TopicSpec("/headset/image", "sensor_msgs/msg/Image", qos.IMAGE),
        TopicSpec("/headset/pose", "geometry_msgs/msg/PoseStamped", qos.POSE),
        TopicSpec("/interactee/body", "seeme_msgs/msg/InteracteeBody", qos.INTERACTEE),
        TopicSpec("/scene/points", "sensor_msgs/msg/PointCloud2", qos.SCENE_LATCHED),
        TopicSpec(GROUND_TRUTH_TOPIC, "seeme_msgs/msg/SmplParams", GROUND_TRUTH_QOS),
        TopicSpec(INTERACTEE_TRUTH_TOPIC, "seeme_msgs/msg/SmplParams", GROUND_TRUTH_QOS),
        TopicSpec("/wearer/estimate", "seeme_msgs/msg/WearerEstimate", qos.ESTIMATE),
        TopicSpec("/wearer/joints", "geometry_msgs/msg/PoseArray", qos.ESTIMATE),
        TopicSpec("/wearer/markers", "visualization_msgs/msg/MarkerArray", qos.MARKERS),
        TopicSpec("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", qos.DIAGNOSTICS),
    ]
    from seeme_ros.ros.publishing import TFMessage

    if TFMessage is not None:  # a full ROS install
        specs.append(TopicSpec("/tf", "tf2_msgs/msg/TFMessage", qos.ESTIMATE))
    return specs


def _subscription_qos(pub: QoSProfile) -> QoSProfile:
    """A deep queue with the publisher's reliability and durability (a recorder must not lose a burst)."""
    return QoSProfile(depth=max(int(pub.depth), 200), reliability=pub.reliability, durability=pub.durability)


@dataclass
class EstimateRecord:
    joints: np.ndarray  # (24, 3) world
    root_quat: np.ndarray  # (4,) xyzw, global orientation of the pelvis
    node_latency_ms: float  # WearerEstimate.latency_ms: image arrival at the node -> publication
    received: float  # time.monotonic() at the observer
    used_interactee: bool
    used_scene: bool


@dataclass
class BodyRecord:
    frame_id: str
    seq: SmplSequence  # 1 frame, in frame_id


@dataclass
class ObserverData:
    images: dict[int, float] = field(default_factory=dict)  # stamp -> monotonic arrival
    poses: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # stamp -> (pos, quat)
    bodies: dict[int, BodyRecord] = field(default_factory=dict)
    ground_truth: dict[int, SmplSequence] = field(default_factory=dict)  # stamp -> 1-frame world SMPL
    interactee_truth: dict[int, SmplSequence] = field(default_factory=dict)
    estimates: dict[int, EstimateRecord] = field(default_factory=dict)
    duplicate_estimates: int = 0
    last_estimate_at: float | None = None  # time.monotonic() of the last estimate's arrival
    scene: np.ndarray | None = None
    diagnostics: dict[str, str] = field(default_factory=dict)  # the node's last report
    diagnostics_level: int = 0
    diagnostics_message: str = ""
    diagnostics_at: float | None = None  # time.monotonic() the last report arrived
    diagnostics_history: list[tuple[float, dict[str, str]]] = field(default_factory=list)  # (arrival, values)
    counts: dict[str, int] = field(default_factory=dict)  # messages per topic


class Observer(Node):
    """Records every demo topic (raw CDR) and keeps the numbers the demo scores. ``writer``: an open BagWriter or
    None (no recording). ``node_name`` selects whose /diagnostics reports are kept."""

    def __init__(self, writer=None, node_name: str = "seeme_node", name: str = "seeme_demo_observer"):
        super().__init__(name, start_parameter_services=False)
        from seeme_msgs.msg import InteracteeBody, SmplParams, WearerEstimate

        from seeme_ros.ros.playback import msg_class

        self.writer = writer
        self.node_name = node_name
        self.data = ObserverData()
        self._types = {"InteracteeBody": InteracteeBody, "SmplParams": SmplParams, "WearerEstimate": WearerEstimate}
        parsers = {
            "/headset/image": self._on_image,
            "/headset/pose": self._on_pose,
            "/interactee/body": self._on_body,
            "/scene/points": self._on_scene,
            GROUND_TRUTH_TOPIC: self._on_ground_truth,
            INTERACTEE_TRUTH_TOPIC: self._on_interactee_truth,
            "/wearer/estimate": self._on_estimate,
            "/diagnostics": self._on_diagnostics,
        }
        for spec in topic_specs():
            if writer is not None:
                writer.add_topic(spec.topic, spec.msgtype, [qos.qos_to_bag(spec.qos)])
            self.data.counts[spec.topic] = 0
            parse = parsers.get(spec.topic)
            self.create_subscription(msg_class(spec.msgtype), spec.topic,
                                     lambda raw, s=spec.topic, p=parse: self._on_raw(s, raw, p),
                                     _subscription_qos(spec.qos), raw=True)  # fmt: skip

    def _on_raw(self, topic: str, raw: bytes, parse) -> None:
        arrival = time.monotonic()
        if self.writer is not None:
            self.writer.write(topic, time.time_ns(), raw)
        self.data.counts[topic] += 1
        if parse is not None:
            parse(raw, arrival)

    def _on_image(self, raw: bytes, arrival: float) -> None:
        self.data.images.setdefault(cdr_stamp_ns(raw), arrival)

    def _on_pose(self, raw: bytes, arrival: float) -> None:
        msg = deserialize_message(raw, PoseStamped)
        try:
            self.data.poses[cv.stamp_to_ns(msg.header.stamp)] = cv.pose_from_msg(msg.pose)
        except ValueError:
            pass  # the node rejects it too; nothing to score

    def _on_body(self, raw: bytes, arrival: float) -> None:
        msg = deserialize_message(raw, self._types["InteracteeBody"])
        try:
            seq = cv.smpl_from_msg(msg.smpl)
        except ValueError:
            return
        self.data.bodies[cv.stamp_to_ns(msg.header.stamp)] = BodyRecord(msg.header.frame_id, seq)

    def _on_scene(self, raw: bytes, arrival: float) -> None:
        msg = deserialize_message(raw, PointCloud2)
        try:
            self.data.scene = cv.cloud_to_xyz(msg)
        except ValueError:
            pass

    def _on_ground_truth(self, raw: bytes, arrival: float) -> None:
        msg = deserialize_message(raw, self._types["SmplParams"])
        self.data.ground_truth[cv.stamp_to_ns(msg.header.stamp)] = cv.smpl_from_msg(msg)

    def _on_interactee_truth(self, raw: bytes, arrival: float) -> None:
        msg = deserialize_message(raw, self._types["SmplParams"])
        self.data.interactee_truth[cv.stamp_to_ns(msg.header.stamp)] = cv.smpl_from_msg(msg)

    def _on_estimate(self, raw: bytes, arrival: float) -> None:
        msg = deserialize_message(raw, self._types["WearerEstimate"])
        stamp = cv.stamp_to_ns(msg.header.stamp)
        self.data.last_estimate_at = arrival
        if stamp in self.data.estimates:
            self.data.duplicate_estimates += 1
            return
        q = msg.joint_orientations[0] if msg.joint_orientations else None
        self.data.estimates[stamp] = EstimateRecord(
            joints=np.array([[p.x, p.y, p.z] for p in msg.joints], np.float64).reshape(-1, 3),
            root_quat=np.array([q.x, q.y, q.z, q.w] if q is not None else [0.0, 0.0, 0.0, 1.0], np.float64),
            node_latency_ms=float(msg.latency_ms), received=arrival, used_interactee=bool(msg.used_interactee),
            used_scene=bool(msg.used_scene),
        )  # fmt: skip

    def _on_diagnostics(self, raw: bytes, arrival: float) -> None:
        msg = deserialize_message(raw, DiagnosticArray)
        for status in msg.status:
            if status.name.startswith(self.node_name):
                self.data.diagnostics = values_of(status)
                lvl = status.level
                self.data.diagnostics_level = int(lvl[0]) if isinstance(lvl, bytes) else int(lvl)
                self.data.diagnostics_message = status.message
                self.data.diagnostics_at = arrival
                self.data.diagnostics_history.append((arrival, self.data.diagnostics))

    def latency_ms(self, stamp: int, sent_at: dict[int, float] | None = None) -> float | None:
        """Latency of one frame as the feeding process sees it: the headset image's publication (``sent_at``, the
        driver's; else its arrival here) -> the estimate's arrival (ms)."""
        est = self.data.estimates.get(stamp)
        img = sent_at.get(stamp) if sent_at else self.data.images.get(stamp)
        if est is None or img is None:
            return None
        return (est.received - img) * 1e3

