"""Reliability: malformed input of every kind, input gaps, and a feeding client killed and restarted never stop
seeme_node, and good input keeps being estimated, every frame once. Seeded fuzzing (reproducible); CI-sized (each test
a few seconds on 2 cores). The long soak is ``seeme-bench soak`` (not in CI)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import Image, PointCloud2, PointField
from test_node import Harness, ckpt, node_params, ros, stamps_of  # noqa: F401 - fixtures

from seeme_ros.ros import conversions as cv
from seeme_ros.ros.node import SeemeNode

N_FUZZ = 30  # messages per class


@pytest.fixture()
def h(ros, ckpt):  # noqa: F811
    harness = Harness(SeemeNode(parameter_overrides=node_params(ckpt, stride=4, scene_min_interval=0.0,
                                                                flush_timeout=0.3)))  # fmt: skip
    harness.wait_connected()
    yield harness
    harness.close()


def fuzz_clouds(rng, stamp):
    dts = [PointField.INT8, PointField.UINT8, PointField.INT16, PointField.FLOAT32, PointField.FLOAT64, 0, 9, 255]
    for k in range(N_FUZZ):
        n = int(rng.integers(0, 300))
        m = PointCloud2(header=cv.make_header(stamp, "world"), height=int(rng.integers(0, 3)), width=n)
        m.fields = [PointField(name=str(rng.choice(["x", "y", "z", "rgb", ""])), offset=int(rng.integers(0, 40)),
                               datatype=int(rng.choice(dts)), count=int(rng.integers(0, 3)))
                    for _ in range(int(rng.integers(0, 5)))]  # fmt: skip
        m.point_step = int(rng.integers(0, 40))
        m.row_step = int(rng.integers(0, 40 * max(n, 1)))
        m.is_bigendian = bool(rng.integers(0, 2))
        m.data = rng.bytes(int(rng.integers(0, 4000)))
        if k % 5 == 0:  # a valid layout over random bytes, or a huge claimed size
            m = cv.xyz_to_cloud(np.zeros((max(n, 1), 3)), cv.make_header(stamp, "world"))
            m.data = rng.bytes(len(m.data))
            m.is_bigendian = bool(k % 2)
        if k % 7 == 0:
            m.width, m.height = 2**31, 2**31
        yield m


def fuzz_images(rng, stamp):
    for _ in range(N_FUZZ):
        m = Image(header=cv.make_header(stamp + int(rng.integers(-(10**10), 10**10)), str(rng.choice(["", "x"]))))
        m.height, m.width = int(rng.integers(0, 2**32)), int(rng.integers(0, 2**32))
        m.encoding = str(rng.choice(["", "rgb8", "bogus", "16UC1"]))
        m.step = int(rng.integers(0, 2**32))
        m.data = rng.bytes(int(rng.integers(0, 100)))
        yield m


def fuzz_poses(rng, stamp):
    specials = [np.nan, np.inf, -np.inf, 0.0, 1e308, -1e308, 1e-320]
    for _ in range(N_FUZZ):
        v = rng.normal(size=7) * 10.0 ** rng.integers(-3, 30)
        v[rng.integers(0, 7)] = rng.choice(specials)
        frame = str(rng.choice(["world", "map", "", "headset"]))
        yield PoseStamped(header=cv.make_header(stamp, frame), pose=cv.pose_to_msg(v[:3], v[3:]))


def fuzz_bodies(h, rng):
    for k in range(N_FUZZ):
        m = h.body_msg(h.frame, body_id=str(rng.choice(["", "f", "g" * 500])))
        s = m.smpl
        s.model = str(rng.choice(["smpl", "smplh", "smplx", "", "x"]))
        s.gender = str(rng.choice(["", "male", "?"]))
        s.body_pose = (rng.normal(size=int(rng.choice([0, 1, 63, 69, 70, 1000]))) * 10.0 ** rng.integers(-2, 38)
                       ).astype(np.float32).tolist()  # fmt: skip
        s.betas = (rng.normal(size=int(rng.integers(0, 400))) * 10.0 ** rng.integers(0, 38)).astype(np.float32).tolist()
        s.global_orient = (rng.normal(size=3) * 10.0 ** rng.integers(0, 38)).astype(np.float32)
        s.transl = (rng.normal(size=3) * 10.0 ** rng.integers(0, 38)).astype(np.float32)
        if k % 3 == 0:
            m.header.stamp = cv.ns_to_stamp(int(rng.choice([0, 1, 2**62])))
        yield m


def test_fuzzed_inputs_of_every_class_leave_good_input_estimated(h):
    rng = np.random.default_rng(11)
    core = h.node.core
    sent = h.stream_frames(16)
    h.send_scene()
    assert h.spin_until(lambda: core.stream.has_scene, 5)  # (a newer cloud would replace it while it waits)
    t = h.stamp(h.frame)
    for m in fuzz_clouds(rng, t):
        h.pub_scene.publish(m)
        h.spin_for(0.01)
    for pub, msgs in ((h.pub_image, fuzz_images(rng, t)), (h.pub_pose, fuzz_poses(rng, t)),
                      (h.pub_body, fuzz_bodies(h, rng))):  # fmt: skip
        for m in msgs:  # images are the clock: outliers are rejected, the rest are frames
            pub.publish(m)
            h.spin_for(0.005)  # (the topics keep 10: a burst would lose messages before the node sees them)
    for k in range(200):  # many body ids, each seen once
        h.pub_body.publish(h.body_msg(h.frame, body_id=f"id{k}", x=3.0 + k))
        h.spin_for(0.002)
    h.spin_for(0.3)
    assert len(core.stream._bodies) >= 150  # (the node took them: ids are kept until they age out)
    h.frame += 400  # fuzzed image stamps were within +-10 s (some moved the clock on): continue 13 s later
    more = h.stream_frames(24)
    assert h.spin_until(lambda: bool(h.estimates) and stamps_of(h.estimates)[-1] == more[-1], 20), core.rejected
    got = stamps_of(h.estimates)
    assert set(sent + more) <= set(got) and len(got) == len(set(got))  # every good frame, once
    assert h.estimates[-1].used_interactee and h.estimates[-1].interactee_id == "a"
    assert core.worker.errors == 0 and not core.errors
    assert h.spin_until(lambda: core.scene_feed.idle(), 5) and core.stream.has_scene  # the good scene stayed
    # every cloud received (a depth-1 latched topic may lose some in a burst) is accounted for: rejected, skipped
    # (a newer one came while it waited), unchanged, or prepared
    feed = core.scene_feed
    received = core.rates["scene"].count
    assert received >= N_FUZZ * 2 // 3 and core.rejected["scene"] + feed.skipped + feed.unchanged + feed.prepared \
        == received  # fmt: skip
    assert core.rejected["scene"] >= N_FUZZ // 2, (core.rejected, feed.skipped, feed.prepared)
    assert core.rejected["interactee"] + core.rejected["interactee_stamp_zero"] >= N_FUZZ // 2
    assert core.rejected["pose"] + core.rejected["pose_frame_id"] >= N_FUZZ // 2


def test_input_gaps_are_bridged_and_the_last_frames_flushed(h):
    core = h.node.core
    sent = h.stream_frames(18)
    h.spin_for(1.0)  # a 1 s gap: the frames after the last window (16, 17) are flushed
    assert h.spin_until(lambda: len(h.estimates) >= 18, 10)
    sent += h.stream_frames(18, start=h.frame + 30)  # the input resumes 1 s later (stamps and wall time agree)
    h.spin_for(1.0)
    assert h.spin_until(lambda: len(h.estimates) >= 36, 10), len(h.estimates)
    assert stamps_of(h.estimates) == sent
    c = core.stream.counters
    assert c.resets == 0 and c.outlier_frames == 0 and c.frames_dropped == 0 and c.flushes == 2


CLIENT = r"""
import sys, time
import numpy as np
import rclpy
from sensor_msgs.msg import Image
from seeme_ros.ros import qos
from seeme_ros.ros import conversions as cv
rclpy.init()
n = rclpy.create_node("fuzz_client")
pub = n.create_publisher(Image, "/headset/image", qos.IMAGE)
while n.count_subscribers("/headset/image") == 0:
    time.sleep(0.05)
print("ready", flush=True)
while True:
    img = Image(header=cv.make_header(time.time_ns(), "headset_optical"), height=4, width=4, encoding="rgb8", step=12)
    img.data = bytes(48)
    pub.publish(img)
    time.sleep(1 / 30)
"""


def start_client() -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", CLIENT], env=dict(os.environ), stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    return proc


def test_a_feeding_client_killed_and_restarted(h):
    core = h.node.core
    first = start_client()
    try:
        assert h.spin_until(lambda: len(h.estimates) >= 20, 20)
    finally:
        first.send_signal(signal.SIGKILL)  # no goodbye: the node just stops getting frames
        first.wait(10)
    h.spin_for(0.8)  # the flush publishes what the killed client's last frames left
    n_before = len(h.estimates)
    assert n_before == core.stream.counters.frames
    second = start_client()
    try:
        assert h.spin_until(lambda: len(h.estimates) >= n_before + 20, 20)
    finally:
        second.send_signal(signal.SIGKILL)
        second.wait(10)
    h.spin_for(0.8)
    got = stamps_of(h.estimates)
    assert got == sorted(got) and len(got) == len(set(got)) == core.stream.counters.frames
    assert core.stream.counters.resets == 0 and core.worker.errors == 0
