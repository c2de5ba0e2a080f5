"""seeme_node in this process, driven by real publishers on a SingleThreadedExecutor (loopback DDS, own domain).

``Harness`` is shared with test_bad_input.py and test_lifecycle.py.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from seeme_msgs.msg import InteracteeBody, WearerEstimate
from sensor_msgs.msg import Image, PointCloud2
from test_stream import DT_NS, T0, UPRIGHT, tiny_checkpoint
from visualization_msgs.msg import MarkerArray

from seeme_ros.body.params import SmplSequence
from seeme_ros.live import settings
from seeme_ros.ros import conversions as cv
from seeme_ros.ros import qos
from seeme_ros.ros.diagnostics import values_of
from seeme_ros.ros.node import SeemeNode

CONFIG = Path(__file__).resolve().parent.parent / "config" / "seeme_node.yaml"


@pytest.fixture(scope="session")
def ckpt(tmp_path_factory):
    return tiny_checkpoint(tmp_path_factory.mktemp("node_ckpt") / "tiny")


@pytest.fixture()
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def node_params(ckpt, **extra) -> list[Parameter]:
    """Test parameters: a tiny checkpoint, 2 steps, one sample without guidance (fast windows on a loaded machine),
    between_frames "window" unless given (every estimate from a window that saw the frame); "latest" is tested
    here explicitly."""
    values = {"checkpoint": str(ckpt), "num_inference_steps": 2, "num_samples": 1, "guidance_scale": 1.0,
              "between_frames": "window", **extra}
    return [Parameter(k, value=v) for k, v in values.items()]


class Harness:
    """A driver node (publishers of every input, subscribers of every output) plus the node under test."""

    def __init__(self, node):
        self.node = node
        self.drv = rclpy.create_node("test_driver")
        d = self.drv
        self.pub_image = d.create_publisher(Image, "/headset/image", qos.IMAGE)
        self.pub_pose = d.create_publisher(PoseStamped, "/headset/pose", qos.POSE)
        self.pub_body = d.create_publisher(InteracteeBody, "/interactee/body", qos.INTERACTEE)
        self.pub_scene = d.create_publisher(PointCloud2, "/scene/points", qos.SCENE_LATCHED)
        self.estimates: list[WearerEstimate] = []
        self.joints: list[PoseArray] = []
        self.markers: list[MarkerArray] = []
        self.diags: list[DiagnosticArray] = []
        d.create_subscription(WearerEstimate, "/wearer/estimate", self.estimates.append, qos.ESTIMATE)
        d.create_subscription(PoseArray, "/wearer/joints", self.joints.append, qos.ESTIMATE)
        d.create_subscription(MarkerArray, "/wearer/markers", self.markers.append, qos.MARKERS)
        d.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, qos.DIAGNOSTICS)
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(node)
        self.ex.add_node(d)
        self.frame = 0

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.005)

    def spin_until(self, pred, timeout: float = 20.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            self.ex.spin_once(timeout_sec=0.01)
        return pred()

    def wait_connected(self, timeout: float = 10.0, subs=("/headset/image", "/headset/pose", "/interactee/body")):
        assert self.spin_until(lambda: all(self.drv.count_subscribers(t) >= 1 for t in subs), timeout)
        assert self.spin_until(lambda: self.drv.count_publishers("/wearer/estimate") >= 1, timeout)
        self.spin_for(0.3)  # let matching settle on both sides

    def stamp(self, i: int) -> int:
        return T0 + i * DT_NS

    def send_scene(self, n=2000, frame_id="world") -> None:
        pts = np.random.default_rng(0).uniform([-4, -4, 0], [4, 4, 2.5], (n, 3))
        self.pub_scene.publish(cv.xyz_to_cloud(pts, cv.make_header(self.stamp(0), frame_id)))

    def body_msg(self, i: int, body_id="a", x=2.0, frame_id="world") -> InteracteeBody:
        seq = SmplSequence(UPRIGHT[None], np.zeros((1, 23, 3)), [[x + 0.01 * i, 0.0, 1.0]])
        m = InteracteeBody(body_id=body_id, confidence=0.9)
        m.header = cv.make_header(self.stamp(i), frame_id)
        m.smpl = cv.smpl_to_msg(seq, 0, m.header)
        return m

    def send_frame(self, i: int, image=True, pose=True, body=True) -> None:
        t = self.stamp(i)
        if pose:
            ps = PoseStamped(header=cv.make_header(t, "world"), pose=cv.pose_to_msg([0.01 * i, 0, 1.6], [0, 0, 0, 1]))
            self.pub_pose.publish(ps)
        if body:
            self.pub_body.publish(self.body_msg(i))
        if image:
            img = Image(header=cv.make_header(t, "headset_optical"), height=4, width=4, encoding="rgb8", step=12)
            img.data = bytes(48)
            self.pub_image.publish(img)

    def stream_frames(self, n: int, start: int | None = None, period: float = 1 / 30, **kw) -> list[int]:
        """Publish n frames at ``period``, spinning in between; returns their stamps."""
        start = self.frame if start is None else start
        stamps = []
        for i in range(start, start + n):
            self.send_frame(i, **kw)
            stamps.append(self.stamp(i))
            self.spin_for(period)
        self.frame = start + n
        return stamps

    def last_diag(self) -> dict[str, str]:
        mine = [s for d in self.diags for s in d.status if s.name.startswith(self.node.get_name())]
        return values_of(mine[-1]) if mine else {}

    def close(self) -> None:
        self.ex.shutdown()
        self.node.shutdown()
        self.node.destroy_node()
        self.drv.destroy_node()


@pytest.fixture()
def harness(ros, ckpt):
    h = Harness(SeemeNode(parameter_overrides=node_params(ckpt, stride=2, between_frames="latest")))
    yield h
    h.close()


def stamps_of(msgs) -> list[int]:
    return [cv.stamp_to_ns(m.header.stamp) for m in msgs]


def test_every_frame_gets_one_estimate(harness):
    h = harness
    assert h.node.core.configured and h.node.core.active
    h.wait_connected()
    h.send_scene()
    h.spin_for(0.3)
    sent = h.stream_frames(40)
    # stride 2, between_frames latest (opt-in): frames between windows come at arrival from the latest
    # window, trigger frames by their own window, so every frame comes, once, with its own stamp (not in stamp order)
    assert h.spin_until(lambda: len(h.estimates) >= 40 and len(h.joints) >= 40), h.node.core.stream.counters
    h.spin_for(0.2)  # nothing more may come
    got = stamps_of(h.estimates)
    assert sorted(got) == sent, (len(got), h.node.core.stream.counters)
    core = h.node.core
    assert core.published_latest >= 10 and core.published_window >= 16 and core.published == 40
    e = max(h.estimates, key=lambda m: cv.stamp_to_ns(m.header.stamp))
    assert e.header.frame_id == "world" and len(e.joints) == 24 and len(e.joint_orientations) == 24
    assert e.used_interactee and e.interactee_id == "a" and e.used_scene
    assert e.latency_ms > 0 and np.isfinite([p.z for p in e.joints]).all()
    assert sorted(stamps_of(h.joints)) == sent  # the joints of every estimate (the two threads may interleave)
    m = h.markers[-1].markers
    assert [mk.id for mk in m] == [0, 1] and m[0].lifetime.nanosec == 500_000_000 and len(m[1].points) == 46
    assert h.spin_until(lambda: "inference p95 (ms)" in h.last_diag(), 3.0)
    d = h.last_diag()
    for key in ("rate image (Hz)", "age pose (s)", "window fill", "latency p95 (ms)", "device", "checkpoint",
                "dropped steps (superseded windows)", "used interactee", "used scene", "clock",
                "latest-window publish p95 (ms)"):  # fmt: skip
        assert key in d, key
    assert d["between frames"] == "latest"
    n_latest = int(d["frames published from the latest window"])
    n_window = int(d["frames published by their own window"])
    assert n_latest > 0 and n_window > 0 and n_latest + n_window == int(d["frames published"])
    # trigger frames whose window missed frame_deadline (default 20 ms) left from the latest window: among those
    assert 0 <= int(d["frames overdue"]) <= min(n_latest, core.deadline.fired)  # the report may be older
    assert d["clock"] == "image" and d["headset pose"] == "tracked" and d["window fill"] == "1.00"
    assert float(d["rate image (Hz)"]) > 10


def test_without_images_steps_on_interactee_stamps(ros, ckpt):
    # between_frames window: every frame waits for a window that covers it, so they come in stamp order
    h = Harness(SeemeNode(parameter_overrides=node_params(ckpt, stride=4, clock_timeout=0.2, world_frame="world",
                                                          between_frames="window")))  # fmt: skip
    try:
        h.wait_connected()
        h.spin_for(0.3)
        sent = h.stream_frames(24, image=False, pose=False)  # the last window (frame 23) covers every frame
        assert h.spin_until(lambda: len(h.estimates) >= 24)
        assert stamps_of(h.estimates) == sent and h.node.core.published_latest == 0
        n = len(h.diags)
        assert h.spin_until(lambda: len(h.diags) > n, 3.0)  # a report after the last window
        status = [s for d in h.diags for s in d.status][-1]
        assert "interactee stamps" in status.message and "static camera" in status.message
        assert h.last_diag()["headset pose"] == "static" and h.last_diag()["clock"] == "interactee"
    finally:
        h.close()


def test_parameters_are_described_and_validated(harness):
    node = harness.node
    for name in settings.names():
        assert node.describe_parameter(name).description, name
    bad = [
        ("stride", 0), ("device", "tpu"), ("num_samples", 0), ("num_inference_steps", 5000), ("guidance_scale", -1.0),
        ("interactee_timeout", 0.0), ("world_frame", " "), ("world_frame", "/world"), ("use_scene", "yes"),
        ("checkpoint", "/nonexistent/ckpt"), ("between_frames", "sometimes"),
    ]  # fmt: skip
    for name, value in bad:
        res = node.set_parameters([Parameter(name, value=value)])[0]
        assert not res.successful and res.reason, (name, value)
    res = node.set_parameters([Parameter("stride", value=3)])[0]  # valid, but only read at start-up
    assert not res.successful and "restart" in res.reason
    res = node.set_parameters([Parameter("num_inference_steps", value=3)])[0]
    assert res.successful and node.core.stream.cfg.num_inference_steps == 3
    res = node.set_parameters([Parameter("use_scene", value=False)])[0]
    assert res.successful and node.core.stream.cfg.use_scene is False


def test_integer_for_a_float_parameter_is_accepted(ros, ckpt):
    node = SeemeNode(parameter_overrides=node_params(ckpt, interactee_timeout=1, guidance_scale=2))
    try:
        assert node.core.configured and node.core.stream.cfg.interactee_timeout == 1.0
        assert isinstance(node.core.stream.cfg.guidance_scale, float)
        res = node.set_parameters([Parameter("guidance_scale", value=3)])[0]
        assert res.successful and node.core.stream.cfg.guidance_scale == 3.0
    finally:
        node.shutdown()
        node.destroy_node()


@pytest.mark.parametrize("text, expect", [
    ("stride: two", "stride must be an integer"),
    ("num_samples: 1.5", "num_samples must be an integer"),
    ("use_scene: maybe", "use_scene must be a boolean"),  # (rcl's YAML parser reads yes/no as booleans)
    ("device: [cpu, cuda]", "device must be a string"),
    ("stride: 0", "stride must be in [1, 1000]"),
    (None, "cannot read the parameters"),
])  # fmt: skip
def test_bad_params_file_is_one_line_and_exit_2(tmp_path, text, expect):
    path = tmp_path / "params.yaml"
    if text is None:
        path.write_text("/**:\n  ros__parameters: {stride: [\n")  # not YAML
    else:
        path.write_text("/**:\n  ros__parameters:\n    " + text + "\n")
    proc = subprocess.run([sys.executable, "-m", "seeme_ros.ros.node", "--ros-args", "--params-file", str(path)],
                          capture_output=True, text=True, timeout=60, env=dict(os.environ))  # fmt: skip
    err = proc.stderr.strip()
    assert proc.returncode == 2, (proc.returncode, err)
    assert "Traceback" not in err and expect in err and str(path) in err, err


def test_bad_checkpoint_keeps_node_up(ros, tmp_path):
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "config.json").write_text("{not json")
    node = SeemeNode(parameter_overrides=[Parameter("checkpoint", value=str(broken))])
    try:
        assert not node.core.configured and "JSON" in node.core.config_error
        d = node.core.diagnostics().status[0]
        assert d.level == d.ERROR and "not configured" in d.message
    finally:
        node.shutdown()
        node.destroy_node()


# --- frames, TF in and out, stamps, flush -----------------------------------------------------------------------


def tf_msg(stamp_ns: int, parent: str, child: str, pos, quat=(0.0, 0.0, 0.0, 1.0)):
    from geometry_msgs.msg import Quaternion as Q
    from geometry_msgs.msg import Transform, TransformStamped, Vector3
    from tf2_msgs.msg import TFMessage

    t = Transform(translation=Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
                  rotation=Q(x=quat[0], y=quat[1], z=quat[2], w=quat[3]))  # fmt: skip
    return TFMessage(transforms=[TransformStamped(header=cv.make_header(stamp_ns, parent), child_frame_id=child,
                                                  transform=t)])  # fmt: skip


def send_in_frames(h, i, pose_frame="map", body_frame="map", pose=True, image=True):
    t = h.stamp(i)
    if pose:
        h.pub_pose.publish(PoseStamped(header=cv.make_header(t, pose_frame),
                                       pose=cv.pose_to_msg([0.01 * i, 0, 1.6], [0, 0, 0, 1])))  # fmt: skip
    if body_frame:
        h.pub_body.publish(h.body_msg(i, frame_id=body_frame))
    if image:
        img = Image(header=cv.make_header(t, "headset_optical"), height=4, width=4, encoding="rgb8", step=12)
        img.data = bytes(48)
        h.pub_image.publish(img)


def stream_in_frames(h, n, **kw) -> list[int]:
    sent = []
    for i in range(h.frame, h.frame + n):
        send_in_frames(h, i, **kw)
        sent.append(h.stamp(i))
        h.spin_for(1 / 30)
    h.frame += n
    return sent


def test_empty_world_frame_adopts_map_from_the_first_pose(ros, ckpt):
    from tf2_msgs.msg import TFMessage

    assert settings.default("world_frame") == ""
    h = Harness(SeemeNode(parameter_overrides=node_params(ckpt, stride=4, flush_timeout=0.3)))
    tfs: list = []
    h.drv.create_subscription(TFMessage, "/tf", tfs.append, 100)
    try:
        h.wait_connected()
        h.pub_scene.publish(cv.xyz_to_cloud(np.random.default_rng(0).uniform([-4, -4, 0], [4, 4, 2.5], (2000, 3)),
                                            cv.make_header(h.stamp(0), "map")))  # before any pose: kept
        h.spin_for(0.2)
        sent = stream_in_frames(h, 22)
        # 22 frames, windows at 15 and 19; 20 and 21 come from the flush after 0.3 s without frames
        assert h.spin_until(lambda: len(h.estimates) >= 22, 20), len(h.estimates)
        assert stamps_of(h.estimates) == sent and h.node.core.stream.counters.flushes == 1
        e = h.estimates[-1]
        assert e.header.frame_id == "map" and e.used_interactee and e.used_scene
        assert h.node.core.rejected == {}, h.node.core.rejected
        assert h.spin_until(lambda: "adopted" in h.last_diag().get("world frame", ""), 3)
        # /tf out: the 24 joint frames of the newest estimate, children of the world frame
        assert h.spin_until(lambda: bool(tfs), 3)
        last = tfs[-1].transforms
        assert len(last) == 24 and {t.header.frame_id for t in last} == {"map"}
        assert last[0].child_frame_id == "wearer/pelvis"
    finally:
        h.close()


def test_rejected_poses_withhold_estimates_and_diagnostics_say_why(ros, ckpt):
    h = Harness(SeemeNode(parameter_overrides=node_params(ckpt, stride=4, world_frame="world")))
    try:
        h.wait_connected()
        stream_in_frames(h, 30, pose_frame="map", body_frame="headset")  # a driver in map, world_frame world
        h.spin_for(0.5)
        core = h.node.core
        assert h.estimates == [] and core.withheld > 0 and core.rejected["pose_frame_id"] >= 25
        assert h.spin_until(lambda: any(s.level == s.ERROR and "headset poses arrive but are rejected" in s.message
                                        for d in h.diags for s in d.status), 3)  # fmt: skip
        status = [s for d in h.diags for s in d.status][-1]
        assert "world_frame" in status.message and "'map'" in status.message
        # the same driver with a TF world -> map: poses are moved through TF and estimates come
        from seeme_ros.ros.tf_listener import TF_STATIC_QOS

        pub = h.drv.create_publisher(type(tf_msg(0, "a", "b", [0, 0, 0])), "/tf_static", TF_STATIC_QOS)
        pub.publish(tf_msg(0, "world", "map", [10.0, 0.0, 0.0]))
        h.spin_for(0.3)
        sent = stream_in_frames(h, 20, pose_frame="map", body_frame="headset")
        assert h.spin_until(lambda: bool(h.estimates) and stamps_of(h.estimates)[-1] >= sent[-4], 20)
        assert h.estimates[-1].header.frame_id == "world" and h.estimates[-1].used_interactee
        joints_x = np.mean([p.x for p in h.estimates[-1].joints])
        assert 9.0 < joints_x < 13.0  # the wearer is near the headset, 10 m along world x
    finally:
        h.close()


def test_no_pose_at_all_keeps_the_static_camera(ros, ckpt):
    h = Harness(SeemeNode(parameter_overrides=node_params(ckpt, stride=4)))
    try:
        h.wait_connected()
        sent = stream_in_frames(h, 16, pose=False, body_frame="headset")
        assert h.spin_until(lambda: len(h.estimates) >= 16, 20)
        assert stamps_of(h.estimates) == sent and h.estimates[-1].header.frame_id == "headset"
        assert h.node.core.withheld == 0
    finally:
        h.close()


@pytest.mark.parametrize("source", ["tf", "odometry"])
def test_headset_pose_from_tf_or_odometry(ros, ckpt, source):
    from nav_msgs.msg import Odometry

    from seeme_ros.ros.tf_listener import TF_QOS

    h = Harness(SeemeNode(parameter_overrides=node_params(ckpt, stride=4, headset_pose_source=source)))
    pub_tf = h.drv.create_publisher(type(tf_msg(0, "a", "b", [0, 0, 0])), "/tf", TF_QOS)
    pub_odom = h.drv.create_publisher(Odometry, "/headset/odom", qos.POSE)
    try:
        pose_topic = "/tf" if source == "tf" else "/headset/odom"
        h.wait_connected(subs=("/headset/image", pose_topic, "/interactee/body"))
        sent = []
        for i in range(16):  # a client that publishes no PoseStamped: TF (map -> odom -> headset) or odometry
            t = h.stamp(i)
            if source == "tf":
                tm = tf_msg(t, "map", "odom", [1.0, 0.0, 0.0])
                tm.transforms += tf_msg(t, "odom", "headset", [0.01 * i, 0.0, 1.6]).transforms
                pub_tf.publish(tm)
            else:
                od = Odometry(header=cv.make_header(t, "odom"), child_frame_id="headset")
                od.pose.pose = cv.pose_to_msg([1.0 + 0.01 * i, 0.0, 1.6], [0, 0, 0, 1])
                pub_odom.publish(od)
            h.spin_for(0.005)
            send_in_frames(h, i, pose=False, body_frame="headset")
            sent.append(t)
            h.spin_for(1 / 30)
        assert h.spin_until(lambda: len(h.estimates) >= 16, 20)
        core = h.node.core
        assert stamps_of(h.estimates) == sent and core.rates["pose"].count >= 14, core.rejected
        assert core.last_result.pose_mode == "tracked"
        world = "map" if source == "tf" else "odom"  # tf: the root of headset's tree; odometry: its header frame
        assert core.frames.adopted == world and h.estimates[-1].header.frame_id == world
        pelvis = h.estimates[-1].joints[0]
        assert abs(pelvis.x - 1.15) < 1.5  # near the headset, 1 m along x
    finally:
        h.close()


def test_every_message_stamped_zero_publishes_nothing_and_diagnostics_say_so(ros, ckpt):
    h = Harness(SeemeNode(parameter_overrides=node_params(ckpt, stride=1)))
    try:
        h.wait_connected()
        for _ in range(40):
            img = Image(header=cv.make_header(0, "headset_optical"), height=4, width=4, encoding="rgb8", step=12)
            img.data = bytes(48)
            h.pub_image.publish(img)
            h.pub_pose.publish(PoseStamped(header=cv.make_header(0, "world"), pose=cv.pose_to_msg([0, 0, 1.6],
                                                                                                 [0, 0, 0, 1])))
            m = h.body_msg(0)
            m.header.stamp = cv.ns_to_stamp(0)
            h.pub_body.publish(m)
            h.spin_for(1 / 30)
        h.spin_for(0.5)
        assert h.estimates == []
        assert h.spin_until(lambda: any(s.level == s.ERROR and "header.stamp 0" in s.message
                                        for d in h.diags[-2:] for s in d.status), 3)  # fmt: skip
        d = h.last_diag()
        assert int(d["unstamped frames (stamp 0)"]) >= 30 and int(d["rejected interactee_stamp_zero"]) >= 30
    finally:
        h.close()
