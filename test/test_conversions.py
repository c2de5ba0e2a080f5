"""Message <-> numpy conversions, QoS mapping and the rosbags helpers (no DDS traffic)."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from seeme_msgs.msg import InteracteeBody, SmplParams, WearerEstimate
from sensor_msgs.msg import PointCloud2, PointField

from seeme_ros.body import fk
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.skeleton import JOINT_NAMES
from seeme_ros.data import bags
from seeme_ros.live.ledger import FrameEstimate
from seeme_ros.ros import conversions as cv
from seeme_ros.ros import qos


def smpl_msg(rng, model="smpl", n_pose=69, gender="female", n_betas=10) -> SmplParams:
    m = SmplParams()
    m.header = cv.make_header(1_500_000_000, "world")
    m.model = model
    m.gender = gender
    m.betas = rng.normal(size=n_betas).astype(np.float32).tolist()
    m.global_orient = rng.normal(size=3).astype(np.float32)
    m.body_pose = rng.normal(scale=0.3, size=n_pose).astype(np.float32).tolist()
    m.transl = np.array([1.0, -0.5, 0.9], np.float32)
    return m


def test_stamp_round_trip():
    for ns in (0, 1, 999_999_999, 1_000_000_000, 1_723_456_789_123_456_789):
        assert cv.stamp_to_ns(cv.ns_to_stamp(ns)) == ns
    h = cv.make_header(2_000_000_001, "map")
    assert (h.stamp.sec, h.stamp.nanosec, h.frame_id) == (2, 1, "map")


def test_smpl_round_trip_through_cdr():
    rng = np.random.default_rng(0)
    msg = deserialize_message(serialize_message(smpl_msg(rng)), SmplParams)  # arrays arrive as array.array
    seq = cv.smpl_from_msg(msg)
    assert len(seq) == 1 and seq.gender == "female" and seq.model == "smpl"
    np.testing.assert_allclose(seq.body_pose.reshape(-1), np.asarray(msg.body_pose), atol=0)
    np.testing.assert_allclose(seq.transl[0], [1.0, -0.5, 0.9])
    back = cv.smpl_to_msg(seq, 0, cv.make_header(5, "world"))
    np.testing.assert_array_equal(np.asarray(back.body_pose, np.float32), np.asarray(msg.body_pose, np.float32))
    np.testing.assert_array_equal(back.global_orient, msg.global_orient)
    assert list(back.betas) == list(msg.betas) and back.gender == "female"


def test_smplx_body_pose_is_padded_and_betas_truncated():
    rng = np.random.default_rng(1)
    m = smpl_msg(rng, model="smplx", n_pose=63, n_betas=16)
    seq = cv.smpl_from_msg(m)
    assert seq.body_pose.shape == (1, 23, 3)
    np.testing.assert_array_equal(seq.body_pose[0, 21:], 0.0)
    np.testing.assert_allclose(seq.body_pose[0, :21].reshape(-1), np.asarray(m.body_pose))
    np.testing.assert_allclose(seq.betas, np.asarray(m.betas)[:10])
    empty_gender = smpl_msg(rng, gender="")
    assert cv.smpl_from_msg(empty_gender).gender == "neutral"


@pytest.mark.parametrize(
    "edit, reason",
    [
        (lambda m: setattr(m, "body_pose", [0.0] * 68), "body_pose has 68"),
        (lambda m: setattr(m, "body_pose", []), "body_pose has 0"),
        (lambda m: setattr(m, "model", "mano"), "unknown body model"),
        (lambda m: setattr(m, "gender", "robot"), "unknown gender"),
        (lambda m: setattr(m, "transl", np.array([np.nan, 0, 0], np.float32)), "transl has non-finite"),
        (lambda m: setattr(m, "global_orient", np.array([np.inf, 0, 0], np.float32)), "global_orient has non-finite"),
        (lambda m: setattr(m, "betas", [float("nan")] * 10), "betas has non-finite"),
        (lambda m: setattr(m, "betas", [0.0] * 400), "betas has 400"),
        (lambda m: setattr(m, "transl", np.array([1e6, 0, 0], np.float32)), "more than 10000 m"),
        (lambda m: setattr(m, "body_pose", [1e30] * 69), "body_pose has an axis-angle component of 1e.30"),
        (lambda m: setattr(m, "global_orient", np.array([1e30, 0, 0], np.float32)), "global_orient has an axis"),
        (lambda m: setattr(m, "global_orient", np.array([0, 0, 26.0], np.float32)), "4 turns"),
        (lambda m: setattr(m, "betas", [0.0] * 9 + [1e30]), "betas has a value of 1e.30"),
    ],
)
def test_smpl_rejects_bad_values(edit, reason):
    m = smpl_msg(np.random.default_rng(2))
    edit(m)
    with pytest.raises(ValueError, match=reason):
        cv.smpl_from_msg(m)


def test_unwrapped_rotations_within_four_turns_are_kept():
    m = smpl_msg(np.random.default_rng(2))
    m.global_orient = np.array([0.0, 0.0, 3 * 2 * np.pi + 0.3], np.float32)  # a heading integrated over 3 turns
    seq = cv.smpl_from_msg(m)
    assert seq.global_orient[0, 2] == pytest.approx(6 * np.pi + 0.3, rel=1e-6)


def test_pose_parse_and_reject():
    pose = cv.pose_to_msg([1, 2, 3], [0, 0, np.sin(0.3), np.cos(0.3)])
    p, q = cv.pose_from_msg(pose)
    np.testing.assert_allclose(p, [1, 2, 3])
    np.testing.assert_allclose(q, [0, 0, np.sin(0.3), np.cos(0.3)])
    pose.orientation.w = 0.0
    pose.orientation.z = 0.0
    with pytest.raises(ValueError, match="norm"):
        cv.pose_from_msg(pose)
    pose = cv.pose_to_msg([np.nan, 0, 0], [0, 0, 0, 1])
    with pytest.raises(ValueError, match="non-finite"):
        cv.pose_from_msg(pose)
    with pytest.raises(ValueError, match="more than 10000 m"):
        cv.pose_from_msg(cv.pose_to_msg([0, 3e38, 0], [0, 0, 0, 1]))


def test_cloud_round_trip_and_nan_points_dropped():
    pts = np.random.default_rng(3).normal(size=(500, 3)).astype(np.float32)
    pts[7] = np.nan
    msg = deserialize_message(serialize_message(cv.xyz_to_cloud(pts, cv.make_header(0, "world"))), PointCloud2)
    out = cv.cloud_to_xyz(msg)
    np.testing.assert_array_equal(out, np.delete(pts, 7, axis=0))


def test_cloud_with_other_layouts():
    """float64 big-endian fields in a different order, extra fields, padded rows (height 2)."""
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(2, 3, 3))
    dtype = np.dtype({"names": ["intensity", "z", "x", "y"], "formats": [">f4", ">f8", ">f8", ">f8"],
                      "offsets": [0, 4, 12, 20], "itemsize": 32})  # fmt: skip
    rows = np.zeros((2, 3), dtype)
    rows["x"], rows["y"], rows["z"] = pts[..., 0], pts[..., 1], pts[..., 2]
    row_bytes = [r.tobytes() + b"\x00" * 8 for r in rows]  # 8 bytes of row padding
    msg = PointCloud2(height=2, width=3, is_bigendian=True, point_step=32, row_step=3 * 32 + 8)
    msg.fields = [
        PointField(name="intensity", offset=0, datatype=PointField.FLOAT32, count=1),
        PointField(name="z", offset=4, datatype=PointField.FLOAT64, count=1),
        PointField(name="x", offset=12, datatype=PointField.FLOAT64, count=1),
        PointField(name="y", offset=20, datatype=PointField.FLOAT64, count=1),
    ]
    msg.data = b"".join(row_bytes)
    np.testing.assert_allclose(cv.cloud_to_xyz(msg), pts.reshape(-1, 3).astype(np.float32))


def test_cloud_rejects():
    good = cv.xyz_to_cloud(np.zeros((10, 3), np.float32), cv.make_header(0, "world"))
    with pytest.raises(ValueError, match="empty"):
        cv.cloud_to_xyz(cv.xyz_to_cloud(np.zeros((0, 3)), cv.make_header(0, "world")))
    with pytest.raises(ValueError, match="more than 5"):
        cv.cloud_to_xyz(good, max_points=5)
    fieldless = cv.xyz_to_cloud(np.zeros((10, 3)), cv.make_header(0, "world"))
    fieldless.fields = []
    with pytest.raises(ValueError, match="lacks field"):
        cv.cloud_to_xyz(fieldless)
    short = cv.xyz_to_cloud(np.zeros((10, 3)), cv.make_header(0, "world"))
    short.data = bytes(12 * 9)
    with pytest.raises(ValueError, match="bytes"):
        cv.cloud_to_xyz(short)
    nan = cv.xyz_to_cloud(np.full((4, 3), np.nan), cv.make_header(0, "world"))
    with pytest.raises(ValueError, match="no finite"):
        cv.cloud_to_xyz(nan)


def frame_estimate(rng, k=0) -> FrameEstimate:
    seq = SmplSequence(rng.normal(size=(1, 3)), rng.normal(scale=0.2, size=(1, 23, 3)), [[0.5, 0.1, 0.9]])
    joints, rots = fk.sequence_joints(seq)
    samples = None
    if k:
        samples = SmplSequence(rng.normal(size=(k, 3)), rng.normal(scale=0.2, size=(k, 23, 3)), rng.normal(size=(k, 3)))
    return FrameEstimate(3, 123, 0.0, seq, joints[0], rots[0], np.full(24, 0.05, np.float32), samples, "b1", True,
                         False, 1)  # fmt: skip


def test_wearer_estimate_message():
    rng = np.random.default_rng(5)
    fe = frame_estimate(rng, k=3)
    msg = cv.wearer_estimate_msg(fe, cv.make_header(123, "world"))
    msg = deserialize_message(serialize_message(msg), WearerEstimate)
    assert list(msg.joint_names) == list(JOINT_NAMES) and len(msg.joints) == 24 and len(msg.joint_orientations) == 24
    np.testing.assert_allclose([[p.x, p.y, p.z] for p in msg.joints], fe.joints, atol=1e-6)
    # orientations are the FK global rotations
    from seeme_ros.body.rotations import np_quat_xyzw_to_mat

    q = np.array([[o.x, o.y, o.z, o.w] for o in msg.joint_orientations])
    np.testing.assert_allclose(np_quat_xyzw_to_mat(q), fe.joint_rots, atol=1e-5)
    assert len(msg.samples) == 3 and msg.interactee_id == "b1" and msg.used_interactee and not msg.used_scene
    np.testing.assert_allclose(np.asarray(msg.samples[2].body_pose), fe.samples.body_pose[2].reshape(-1), atol=1e-7)
    assert msg.header.stamp.nanosec == 123 and msg.smpl.header.frame_id == "world"
    pa = cv.joints_pose_array(fe, cv.make_header(123, "world"))
    assert len(pa.poses) == 24 and abs(pa.poses[0].position.z - fe.joints[0, 2]) < 1e-6


def test_qos_bag_round_trip():
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    back = qos.qos_from_bag([qos.qos_to_bag(latched)])
    assert back.durability == DurabilityPolicy.TRANSIENT_LOCAL and back.reliability == ReliabilityPolicy.RELIABLE
    sensor = qos.qos_from_bag([qos.qos_to_bag(qos.IMAGE)])
    assert sensor.reliability == ReliabilityPolicy.BEST_EFFORT and sensor.durability == DurabilityPolicy.VOLATILE
    mixed = qos.subscription_qos_for([latched, qos.POSE])
    assert mixed.durability == DurabilityPolicy.VOLATILE and mixed.reliability == ReliabilityPolicy.RELIABLE
    assert qos.subscription_qos_for([latched]).durability == DurabilityPolicy.TRANSIENT_LOCAL


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_bag_writer_reader_with_seeme_types(tmp_path, storage):
    """rclpy-serialised seeme_msgs and sensor_msgs go into a bag and come back, with QoS and definitions."""
    rng = np.random.default_rng(6)
    body = InteracteeBody(body_id="b7", confidence=0.8)
    body.header = cv.make_header(10, "world")
    body.smpl = smpl_msg(rng)
    cloud = cv.xyz_to_cloud(rng.normal(size=(20, 3)), cv.make_header(11, "world"))
    path = tmp_path / "bag"
    latched = qos.qos_to_bag(qos.SCENE_LATCHED)
    with bags.BagWriter(path, storage) as w:
        w.add_topic("/interactee/body", "seeme_msgs/msg/InteracteeBody", [qos.qos_to_bag(qos.INTERACTEE)])
        w.add_topic("/scene/points", "sensor_msgs/msg/PointCloud2", [latched])
        for i in range(3):
            w.write("/interactee/body", 100 + i, serialize_message(body))
        w.write("/scene/points", 50, serialize_message(cloud))
    assert bags.storage_of(path) == storage
    with bags.BagReader(path) as r:
        topics = r.topics()
        assert topics["/interactee/body"].count == 3 and topics["/scene/points"].qos == [latched]
        msgs = list(r.messages())
        assert [m.timestamp_ns for m in msgs] == [50, 100, 101, 102]
        back = deserialize_message(msgs[1].rawdata, InteracteeBody)
        assert back.body_id == "b7" and list(back.smpl.body_pose) == list(body.smpl.body_pose)
        ros = r.deserialize(msgs[1])  # rosbags' own decoder agrees with rclpy's encoder
        assert ros.body_id == "b7" and abs(ros.confidence - 0.8) < 1e-6
        assert list(r.messages(["/nope"])) == []
        np.testing.assert_allclose(cv.cloud_to_xyz(deserialize_message(msgs[0].rawdata, PointCloud2)),
                                   cv.cloud_to_xyz(cloud))  # fmt: skip


def test_msg_texts_found():
    texts = bags.seeme_msg_texts()
    assert set(texts) == {f"seeme_msgs/msg/{n}" for n in bags.SEEME_MSG_NAMES}
    assert "SmplParams smpl" in texts["seeme_msgs/msg/WearerEstimate"]


def test_big_endian_flag_over_little_endian_data_is_rejected():
    pts = np.random.default_rng(5).uniform([-4, -4, 0], [4, 4, 2.5], (64_000, 3)).astype(np.float32)
    msg = cv.xyz_to_cloud(pts, cv.make_header(0, "world"))
    np.testing.assert_array_equal(cv.cloud_to_xyz(msg), pts)
    msg.is_bigendian = True
    with pytest.raises(ValueError, match="is_bigendian says big-endian but the data read as the other byte order"):
        cv.cloud_to_xyz(msg)
    far = pts.copy()
    far[:1000] = 1e6  # 1.6 % of the points 1000 km away: rejected, but no byte-order claim
    with pytest.raises(ValueError, match="1000 of 64000 points") as err:
        cv.cloud_to_xyz(cv.xyz_to_cloud(far, cv.make_header(0, "world")))
    assert "is_bigendian" not in str(err.value)
