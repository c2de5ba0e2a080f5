"""seeme-replay -> seeme_node -> seeme-record, three processes: every headset frame in the input bag gets exactly
one estimate with its stamp and the world frame; the latched scene is replayed latched; SIGINT closes the bag."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from seeme_msgs.msg import InteracteeBody, WearerEstimate
from sensor_msgs.msg import Image
from test_node import ckpt  # noqa: F401 - fixture
from test_node_process import start_node, stop, wait_for_line
from test_stream import DT_NS, T0, UPRIGHT

from seeme_ros.body.params import SmplSequence
from seeme_ros.data.bags import BagReader, BagWriter
from seeme_ros.ros import conversions as cv
from seeme_ros.ros import qos

N = 45


def wait_for_graph(condition, timeout: float = 30.0) -> None:
    """Spin a probe node in this process until `condition(node)` holds on the ROS graph, then let matching settle."""
    import time

    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        probe = rclpy.create_node("replay_record_probe", context=context)
        end = time.monotonic() + timeout
        while not condition(probe):
            assert time.monotonic() < end, "the ROS graph never reached the expected state"
            time.sleep(0.1)
        time.sleep(1.0)
        probe.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def write_input_bag(path, storage):
    with BagWriter(path, storage) as w:
        w.add_topic("/headset/image", "sensor_msgs/msg/Image", [qos.qos_to_bag(qos.IMAGE)])
        w.add_topic("/headset/pose", "geometry_msgs/msg/PoseStamped", [qos.qos_to_bag(qos.POSE)])
        w.add_topic("/interactee/body", "seeme_msgs/msg/InteracteeBody", [qos.qos_to_bag(qos.INTERACTEE)])
        w.add_topic("/scene/points", "sensor_msgs/msg/PointCloud2", [qos.qos_to_bag(qos.SCENE_LATCHED)])
        pts = np.random.default_rng(0).uniform([-4, -4, 0], [4, 4, 2.5], (3000, 3))
        w.write("/scene/points", T0 - 10**8, serialize_message(cv.xyz_to_cloud(pts, cv.make_header(T0, "world"))))
        for i in range(N):
            t = T0 + i * DT_NS
            pose = PoseStamped(header=cv.make_header(t, "world"), pose=cv.pose_to_msg([0.01 * i, 0, 1.6], [0, 0, 0, 1]))
            w.write("/headset/pose", t, serialize_message(pose))
            b = InteracteeBody(body_id="a", header=cv.make_header(t, "world"))
            b.smpl = cv.smpl_to_msg(SmplSequence(UPRIGHT[None], np.zeros((1, 23, 3)), [[2.0, 0, 1.0]]), 0, b.header)
            w.write("/interactee/body", t + 1000, serialize_message(b))
            img = Image(header=cv.make_header(t, "headset_optical"), height=2, width=2, encoding="mono8", step=2)
            img.data = bytes(4)
            w.write("/headset/image", t + 2000, serialize_message(img))
    return [T0 + i * DT_NS for i in range(N)]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_replay_node_record(tmp_path, ckpt, storage):  # noqa: F811
    stamps = write_input_bag(tmp_path / "in", storage)
    env = dict(os.environ)
    node = start_node(ckpt, "-p", "stride:=1")
    rec = None
    try:
        wait_for_line(node, "configured")
        rec = subprocess.Popen([sys.executable, "-m", "seeme_ros.cli.record", str(tmp_path / "out"), "--storage",
                                storage, "--topics", "/wearer/estimate", "/scene/points"], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
        wait_for_line(rec, "recording to")
        # the recorder matched with the node's estimate publisher before anything is played: the first window's
        # frames are published in one burst, and a late match on a busy machine would miss them
        wait_for_graph(lambda n: n.count_subscribers("/wearer/estimate") >= 1
                       and n.count_publishers("/wearer/estimate") >= 1)  # fmt: skip
        # every input topic matched by the node first (a fixed delay alone loses the first frames on a busy machine)
        # --linger: the bag ends with a best-effort image; a replay that exits right after publishing it can take it
        # along (measured: the node saw 44 of 45 frames in 2 of 8 runs without it)
        play = subprocess.run([sys.executable, "-m", "seeme_ros.cli.replay", str(tmp_path / "in"),
                               "--wait-subscribers", "30", "--delay", "1", "--linger", "1"],
                              env=env, capture_output=True, text=True, timeout=120)  # fmt: skip
        assert play.returncode == 0, play.stdout + play.stderr
        assert f"published {3 * N + 1} messages" in play.stdout
        import time

        time.sleep(2.0)  # the last windows
    finally:
        rc_rec = stop(rec) if rec is not None else None
        rc_node = stop(node)
    logs = f"recorder:\n{rec.stdout.read()}\nnode:\n{node.stdout.read()}"
    assert rc_rec == 0 and rc_node == 0, logs
    with BagReader(tmp_path / "out") as r:
        topics = r.topics()
        est = [deserialize_message(m.rawdata, WearerEstimate) for m in r.messages(["/wearer/estimate"])]
        assert topics["/scene/points"].count == 1
        assert topics["/scene/points"].qos[0].durability.name == "TRANSIENT_LOCAL"
    got = [cv.stamp_to_ns(e.header.stamp) for e in est]
    # in order: the recorder writes in arrival order, the node publishes in frame order
    assert got == stamps, f"frames recorded, in order: {[round((t - T0) / DT_NS) for t in got]}\n{logs}"
    assert all(e.header.frame_id == "world" for e in est)
    assert est[-1].used_scene and est[-1].used_interactee and est[-1].interactee_id == "a"
