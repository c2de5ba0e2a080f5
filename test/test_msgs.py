"""seeme_msgs: import, CDR round trip, publish/subscribe between two nodes, rosbag2 (sqlite3 and MCAP) round trip."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Point, Quaternion
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2 import StoragePlugin, Writer
from seeme_msgs.msg import InteracteeBody, SmplParams, WearerEstimate

from seeme_ros.data.bags import typestore


def make_smpl(seed: int = 0) -> SmplParams:
    rng = np.random.default_rng(seed)
    m = SmplParams()
    m.header.stamp.sec = 12
    m.header.stamp.nanosec = 345_000_000
    m.header.frame_id = "world"
    m.model = "smpl"
    m.gender = "neutral"
    m.betas = rng.normal(size=10).astype(np.float32).tolist()
    m.global_orient = rng.normal(size=3).astype(np.float32)
    m.body_pose = rng.normal(scale=0.3, size=69).astype(np.float32).tolist()
    m.transl = np.array([1.0, -0.5, 0.9], dtype=np.float32)
    return m


def make_estimate() -> WearerEstimate:
    m = WearerEstimate()
    m.header.frame_id = "world"
    m.header.stamp.sec = 3
    m.smpl = make_smpl(1)
    m.joint_names = ["pelvis", "left_hip"]
    m.joints = [Point(x=0.1, y=0.2, z=0.9), Point(x=0.15, y=0.25, z=0.85)]
    m.joint_orientations = [Quaternion(w=1.0), Quaternion(x=0.0, y=0.0, z=math.sqrt(0.5), w=math.sqrt(0.5))]
    m.joint_std = [0.01, 0.02]
    m.samples = [make_smpl(2), make_smpl(3)]
    m.interactee_id = "body_7"
    m.used_interactee = True
    m.used_scene = False
    m.latency_ms = 42.5
    return m


def make_interactee() -> InteracteeBody:
    m = InteracteeBody()
    m.header.frame_id = "headset_camera"
    m.body_id = "body_7"
    m.smpl = make_smpl(4)
    m.confidence = float("nan")
    m.vertices = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    return m


def same_message(a, b) -> bool:
    """Field-wise equality (CDR bytes are not comparable: rclpy leaves alignment padding uninitialised)."""
    if isinstance(a, InteracteeBody):
        # NaN confidence means "unknown" and never compares equal to itself.
        if not (a.confidence == b.confidence or (math.isnan(a.confidence) and math.isnan(b.confidence))):
            return False
        a, b = deserialize_message(serialize_message(a), InteracteeBody), deserialize_message(serialize_message(b),
                                                                                              InteracteeBody)
        a.confidence = b.confidence = 0.0
    return a == b


def assert_smpl_equal(a, b) -> None:
    assert a.header.frame_id == b.header.frame_id
    assert (a.header.stamp.sec, a.header.stamp.nanosec) == (b.header.stamp.sec, b.header.stamp.nanosec)
    assert a.model == b.model and a.gender == b.gender
    for field in ("betas", "global_orient", "body_pose", "transl"):
        np.testing.assert_array_equal(np.asarray(getattr(a, field), np.float32),
                                      np.asarray(getattr(b, field), np.float32))


def test_messages_have_the_specified_fields_in_order():
    assert list(SmplParams.get_fields_and_field_types()) == [
        "header", "model", "gender", "betas", "global_orient", "body_pose", "transl"]
    assert list(InteracteeBody.get_fields_and_field_types()) == ["header", "body_id", "smpl", "confidence", "vertices"]
    assert list(WearerEstimate.get_fields_and_field_types()) == [
        "header", "smpl", "joint_names", "joints", "joint_orientations", "joint_std", "samples", "interactee_id",
        "used_interactee", "used_scene", "latency_ms"]
    types = SmplParams.get_fields_and_field_types()
    assert types["global_orient"] == "float[3]" and types["transl"] == "float[3]"
    assert types["betas"] == "sequence<float>" and types["body_pose"] == "sequence<float>"


@pytest.mark.parametrize("factory", [make_smpl, make_interactee, make_estimate])
def test_cdr_round_trip(factory):
    msg = factory()
    back = deserialize_message(serialize_message(msg), type(msg))
    assert same_message(back, msg)


def test_publish_and_receive_between_two_nodes():
    rclpy.init()
    try:
        pub_node = rclpy.create_node("seeme_msgs_test_pub")
        sub_node = rclpy.create_node("seeme_msgs_test_sub")
        received: dict[str, object] = {}
        pubs = {}
        for topic, msg_type in (("est", WearerEstimate), ("body", InteracteeBody), ("smpl", SmplParams)):
            pubs[topic] = pub_node.create_publisher(msg_type, f"/seeme_test/{topic}", 10)
            sub_node.create_subscription(msg_type, f"/seeme_test/{topic}",
                                         lambda m, t=topic: received.__setitem__(t, m), 10)
        executor = SingleThreadedExecutor()
        executor.add_node(pub_node)
        executor.add_node(sub_node)
        sent = {"est": make_estimate(), "body": make_interactee(), "smpl": make_smpl()}
        deadline = time.monotonic() + 10.0
        while len(received) < 3 and time.monotonic() < deadline:
            for topic, msg in sent.items():
                if topic not in received:
                    pubs[topic].publish(msg)
            executor.spin_once(timeout_sec=0.05)
        assert set(received) == {"est", "body", "smpl"}
        est = received["est"]
        assert est.interactee_id == "body_7" and est.used_interactee and not est.used_scene
        assert len(est.samples) == 2 and est.joints[1].z == pytest.approx(0.85)
        assert_smpl_equal(est.smpl, sent["est"].smpl)
        assert math.isnan(received["body"].confidence)
        assert_smpl_equal(received["smpl"], sent["smpl"])
        executor.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()
    finally:
        rclpy.try_shutdown()


@pytest.mark.parametrize("storage", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_rosbag2_round_trip_with_real_definitions(tmp_path, storage):
    store = typestore()  # the package's typestore: seeme_msgs registered from their .msg text
    bag = tmp_path / "bag"
    msgs = {"/wearer/estimate": make_estimate(), "/interactee/body": make_interactee()}
    with Writer(bag, version=9, storage_plugin=storage) as writer:
        conns = {}
        for topic, msg in msgs.items():
            msgtype = f"seeme_msgs/msg/{type(msg).__name__}"
            conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
        for i in range(3):
            for topic, msg in msgs.items():
                # CDR from rclpy's own serializer goes into the bag, so the bag holds what a node publishes.
                writer.write(conns[topic], 1_000_000_000 + i * 33_000_000, serialize_message(msg))
    with AnyReader([bag]) as reader:
        connections = list(reader.connections)
        assert {c.topic for c in connections} == set(msgs)
        # The bag carries the .msg definitions from msg_schemas/, not a guess.
        for c in connections:
            assert isinstance(c.ext, ConnectionExtRosbag2)
            assert "float32[3] global_orient" in c.msgdef.data
        stamps = []
        for connection, timestamp, raw in reader.messages():
            stamps.append(timestamp)
            decoded = reader.deserialize(raw, connection.msgtype)
            msg_type = WearerEstimate if connection.topic == "/wearer/estimate" else InteracteeBody
            back = deserialize_message(bytes(raw), msg_type)
            assert same_message(back, msgs[connection.topic])
            if connection.topic == "/wearer/estimate":
                assert decoded.interactee_id == "body_7" and len(decoded.samples) == 2
                np.testing.assert_allclose(decoded.smpl.transl, [1.0, -0.5, 0.9])
        assert sorted(stamps) == sorted(1_000_000_000 + i * 33_000_000 for i in range(3) for _ in msgs)
