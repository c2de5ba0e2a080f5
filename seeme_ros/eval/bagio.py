"""Evaluation bags: ``EvalInputs`` <-> rosbag2 (MCAP or sqlite3) with the node's input topics and the ground truth.

Topics (frames are REP 103 world frames unless noted):

| topic | type | content |
|---|---|---|
| /headset/pose | geometry_msgs/PoseStamped | headset body pose (x forward, y left, z up), frame_id = world |
| /interactee/body | seeme_msgs/InteracteeBody | the interactee as an estimator reports it; frame_id world or headset |
| /scene/points | sensor_msgs/PointCloud2 | scene cloud (x, y, z float32), once, offered transient local (latched) |
| /headset/image | sensor_msgs/Image | optional; when present its stamps are the headset frames |
| /wearer/ground_truth | seeme_msgs/SmplParams | the wearer's body, one per headset frame |
| /interactee/ground_truth | seeme_msgs/SmplParams | optional: the true interactee, for the distance / gaze breakdowns |

No ROS package is needed: writing uses rosbags' Jazzy typestore, reading deserialises with it and parses every message
with the node's own validating parsers (``data/msgparse.py``: ``pose_from_msg``, ``smpl_from_msg``, ``cloud_to_xyz``),
so a bag written from an ``EvalInputs`` reads back bit-identical. A damaged bag raises ``bags.BagError`` (one line,
with the way out); ``salvage=True`` reads what is readable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seeme_ros.body.params import SmplSequence
from seeme_ros.data import msgparse as mp
from seeme_ros.data.bags import BagReader, BagWriter, typestore
from seeme_ros.eval.inputs import BODY_ID, EvalInputs, match_stamps

POSE, INTERACTEE, SCENE, IMAGE = "/headset/pose", "/interactee/body", "/scene/points", "/headset/image"
GROUND_TRUTH, INTERACTEE_GT = "/wearer/ground_truth", "/interactee/ground_truth"
WORLD, HEADSET = "world", "headset"


class BagInputError(ValueError):
    """The bag lacks what an evaluation needs (e.g. the ground-truth topic)."""


def _latched_qos():
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    never = QosTime(0x7FFFFFFF, 0xFFFFFFFF)
    return Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, never, never,
               QosLiveliness.AUTOMATIC, never, False)  # fmt: skip


def _volatile_qos(depth: int = 10):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    never = QosTime(0x7FFFFFFF, 0xFFFFFFFF)
    return Qos(QosHistory.KEEP_LAST, depth, QosReliability.RELIABLE, QosDurability.VOLATILE, never, never,
               QosLiveliness.AUTOMATIC, never, False)  # fmt: skip


class _Msgs:
    """rosbags message constructors (Jazzy + seeme_msgs)."""

    def __init__(self):
        t = typestore().types
        self.t = t

    def header(self, ns: int, frame: str):
        t = self.t
        return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=int(ns) // 1_000_000_000,
                                        nanosec=int(ns) % 1_000_000_000), frame_id=frame)  # fmt: skip

    def smpl(self, seq: SmplSequence, i: int, header):
        return self.t["seeme_msgs/msg/SmplParams"](
            header=header, model="smpl", gender=seq.gender, betas=np.asarray(seq.betas, np.float32).reshape(-1),
            global_orient=np.asarray(seq.global_orient[i], np.float32),
            body_pose=np.asarray(seq.body_pose[i], np.float32).reshape(-1),
            transl=np.asarray(seq.transl[i], np.float32),
        )  # fmt: skip

    def pose(self, ns: int, p, q, frame: str):
        t = self.t
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=t["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
        )
        return t["geometry_msgs/msg/PoseStamped"](header=self.header(ns, frame), pose=pose)

    def cloud(self, ns: int, pts: np.ndarray, frame: str):
        t = self.t
        pf = t["sensor_msgs/msg/PointField"]
        pts = np.ascontiguousarray(np.asarray(pts, np.float32).reshape(-1, 3))
        return t["sensor_msgs/msg/PointCloud2"](
            header=self.header(ns, frame), height=1, width=int(pts.shape[0]),
            fields=[pf(name=c, offset=4 * i, datatype=pf.FLOAT32, count=1) for i, c in enumerate("xyz")],
            is_bigendian=False, point_step=12, row_step=12 * int(pts.shape[0]),
            data=np.frombuffer(pts.tobytes(), np.uint8), is_dense=True,
        )  # fmt: skip

    def image(self, ns: int, rgb: np.ndarray, frame: str):
        rgb = np.ascontiguousarray(rgb, np.uint8)
        h, w = rgb.shape[:2]
        return self.t["sensor_msgs/msg/Image"](
            header=self.header(ns, frame), height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w,
            data=np.frombuffer(rgb.tobytes(), np.uint8),
        )  # fmt: skip


def write_eval_bag(inputs: EvalInputs, path, storage: str = "mcap", images=None, image_frame: str = HEADSET) -> int:
    """Write ``inputs`` as an evaluation bag (``path`` must not exist). ``images``: optional callable
    ``frame index -> (H, W, 3) uint8`` (or None to skip that frame) published on /headset/image at the frame stamps.
    Receive times equal header stamps. Returns the number of messages."""
    m = _Msgs()
    events: list[tuple[int, int, str, object]] = []  # (stamp, order, topic, message)
    t0 = int(inputs.frame_stamps_ns[0])
    if inputs.scene_points is not None:
        events.append((t0, 0, SCENE, m.cloud(t0, inputs.scene_points, WORLD)))
    for ns, p, q in zip(inputs.pose_stamps_ns, inputs.pose_pos, inputs.pose_quat, strict=True):
        events.append((int(ns), 1, POSE, m.pose(int(ns), p, q, WORLD)))
    if inputs.interactee is not None:
        body = m.t["seeme_msgs/msg/InteracteeBody"]
        for i, ns in enumerate(inputs.inter_stamps_ns):
            h = m.header(int(ns), {"world": WORLD, "camera": HEADSET, "optical": f"{HEADSET}_optical"}[
                str(inputs.inter_frame[i])])
            events.append((int(ns), 2, INTERACTEE, body(header=h, body_id=BODY_ID, smpl=m.smpl(inputs.interactee, i, h),
                                                        confidence=float("nan"), vertices=np.zeros(0, np.float32))))
    for i, ns in enumerate(inputs.gt_stamps_ns):
        events.append((int(ns), 3, GROUND_TRUTH, m.smpl(inputs.gt, i, m.header(int(ns), WORLD))))
    if inputs.inter_gt is not None:
        for i, ns in enumerate(inputs.inter_gt_stamps_ns):
            events.append((int(ns), 4, INTERACTEE_GT, m.smpl(inputs.inter_gt, i, m.header(int(ns), WORLD))))
    if images is not None:
        for i, ns in enumerate(inputs.frame_stamps_ns):
            rgb = images(i)
            if rgb is not None:
                events.append((int(ns), 5, IMAGE, m.image(int(ns), rgb, image_frame)))
    events.sort(key=lambda e: (e[0], e[1]))
    types = {POSE: "geometry_msgs/msg/PoseStamped", INTERACTEE: "seeme_msgs/msg/InteracteeBody",
             SCENE: "sensor_msgs/msg/PointCloud2", IMAGE: "sensor_msgs/msg/Image",
             GROUND_TRUTH: "seeme_msgs/msg/SmplParams", INTERACTEE_GT: "seeme_msgs/msg/SmplParams"}  # fmt: skip
    with BagWriter(path, storage) as w:
        for topic in sorted({e[2] for e in events}):
            w.add_topic(topic, types[topic], [_latched_qos() if topic == SCENE else _volatile_qos()])
        for ns, _, topic, msg in events:
            w.write_msg(topic, ns, msg)
        return w.count


@dataclass
class BagSummary:
    """What a bag held, for the report."""

    path: str
    frames: int  # headset frames (the clock)
    clock: str  # topic the frames came from
    poses: int
    interactee_samples: int
    ground_truth: int
    frames_without_ground_truth: int
    rejected: dict[str, int] = field(default_factory=dict)  # message kind -> count that failed to parse
    salvaged: str = ""  # a damaged bag read with salvage=True: what was recovered


def read_eval_bag(path, clock: str = "auto", body_model=None, salvage: bool = False) -> tuple[EvalInputs, BagSummary]:
    """Parse an evaluation bag into ``EvalInputs``.

    clock: the topic whose stamps are the headset frames: "auto" (/headset/image when the bag has it, else
    /headset/pose), "image" or "pose". The world frame is the frame_id of /headset/pose. Ground truth is matched to
    frames by stamp (within a quarter frame). Raises ``BagInputError`` when /wearer/ground_truth is missing and
    ``bags.BagError`` for a damaged bag; ``salvage``: read a damaged bag's readable part (``BagSummary.salvaged``).
    """
    path = Path(path)
    rejected: dict[str, int] = {}

    def reject(kind: str) -> None:
        rejected[kind] = rejected.get(kind, 0) + 1

    with BagReader(path, salvage=salvage) as r:
        salvaged = r.salvaged.summary() if r.salvaged is not None else ""
        topics = r.topics()
        if GROUND_TRUTH not in topics:
            raise BagInputError(
                f"{path}: no {GROUND_TRUTH} topic (seeme_msgs/SmplParams, one per headset frame). seeme-eval scores "
                f"the wearer against it; the bag has: {', '.join(sorted(topics)) or 'no topics'}"
            )
        if POSE not in topics:
            raise BagInputError(f"{path}: no {POSE} topic (geometry_msgs/PoseStamped); the windows need the headset")
        if clock == "auto":
            clock = "image" if IMAGE in topics else "pose"
        clock_topic = {"image": IMAGE, "pose": POSE}.get(clock)
        if clock_topic is None:
            raise ValueError(f"clock must be 'auto', 'image' or 'pose', not {clock!r}")
        if clock_topic not in topics:
            raise BagInputError(f"{path}: clock topic {clock_topic} is not in the bag")
        world = None
        frames_ns, pose_ns, pose_p, pose_q = [], [], [], []
        inter_ns, inter_seqs, inter_frame = [], [], []
        gt_ns, gt_seqs, igt_ns, igt_seqs = [], [], [], []
        scene = None
        wanted = [t for t in (POSE, INTERACTEE, SCENE, IMAGE, GROUND_TRUTH, INTERACTEE_GT) if t in topics]
        for bm in r.messages(wanted):
            try:
                msg = r.deserialize(bm)
                stamp = mp.stamp_to_ns(msg.header.stamp)
                if bm.topic == POSE:
                    world = msg.header.frame_id if world is None else world
                    if msg.header.frame_id != world:
                        raise ValueError("pose frame changed")
                    p, q = mp.pose_from_msg(msg.pose)
                    pose_ns.append(stamp)
                    pose_p.append(p)
                    pose_q.append(q)
                elif bm.topic == IMAGE:
                    frames_ns.append(stamp)
                elif bm.topic == SCENE:
                    scene = mp.cloud_to_xyz(msg)
                elif bm.topic == INTERACTEE:
                    seq = mp.smpl_from_msg(msg.smpl)
                    fid = msg.header.frame_id
                    inter_ns.append(stamp)
                    inter_seqs.append(seq)  # moved into the world by the stream (live.inputs), as in the node
                    inter_frame.append("world" if fid == (world or WORLD) else
                                       "optical" if fid.endswith("_optical") else "camera")
                elif bm.topic == GROUND_TRUTH:
                    gt_ns.append(stamp)
                    gt_seqs.append(mp.smpl_from_msg(msg))
                elif bm.topic == INTERACTEE_GT:
                    igt_ns.append(stamp)
                    igt_seqs.append(mp.smpl_from_msg(msg))
            except ValueError:
                reject(bm.topic)
    if clock == "pose":
        frames_ns = list(pose_ns)
    if not frames_ns:
        raise BagInputError(f"{path}: no headset frames on {clock_topic}")
    if not gt_seqs:
        raise BagInputError(f"{path}: {GROUND_TRUTH} has no parsable message")
    f_ns = np.unique(np.asarray(frames_ns, np.int64))
    period = float(np.median(np.diff(f_ns))) if f_ns.size > 1 else 1e9 / 30.0
    fps = round(1e9 / period, 3)  # integer-ns frame periods: 33333333 ns is 30 fps, not 30.0000003
    order = np.argsort(pose_ns, kind="stable")
    gt_order = np.argsort(gt_ns, kind="stable")
    g_ns = np.asarray(gt_ns, np.int64)[gt_order]
    matched = match_stamps(f_ns, g_ns, period / 4)
    inputs = EvalInputs(
        name=path.stem if path.suffix else path.name,
        fps=fps,
        frame_stamps_ns=f_ns,
        pose_stamps_ns=np.asarray(pose_ns, np.int64)[order],
        pose_pos=np.asarray(pose_p, np.float64).reshape(-1, 3)[order],
        pose_quat=np.asarray(pose_q, np.float64).reshape(-1, 4)[order],
        inter_stamps_ns=np.asarray(inter_ns, np.int64),
        interactee=_stack(inter_seqs),
        inter_frame=np.asarray(inter_frame, dtype=str).reshape(-1),
        scene_points=scene,
        gt_stamps_ns=g_ns,
        gt=_stack([gt_seqs[i] for i in gt_order]),
        inter_gt_stamps_ns=np.asarray(igt_ns, np.int64),
        inter_gt=_stack(igt_seqs),
        source="bag",
    )
    summary = BagSummary(
        path=str(path), frames=int(f_ns.size), clock=clock_topic, poses=len(pose_ns), interactee_samples=len(inter_ns),
        ground_truth=len(gt_ns), frames_without_ground_truth=int((matched < 0).sum()), rejected=rejected,
        salvaged=salvaged,
    )  # fmt: skip
    if salvaged:
        inputs.notes.append(f"salvaged from a damaged bag: {salvaged}")
    if rejected:
        inputs.notes.append("rejected messages: " + ", ".join(f"{k} {v}" for k, v in sorted(rejected.items())))
    return inputs, summary


def _stack(seqs: list[SmplSequence]) -> SmplSequence | None:
    return SmplSequence.concat(seqs) if seqs else None
