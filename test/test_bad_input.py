"""Bad input never stops seeme_node: each kind is rejected with a counter, and good input keeps being processed."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from sensor_msgs.msg import PointField
from test_node import Harness, ckpt, node_params, ros, stamps_of  # noqa: F401 - fixtures

from seeme_ros.ros import conversions as cv
from seeme_ros.ros.node import SeemeNode


def _nan_transl(m):
    m.smpl.transl = np.array([np.nan, 0, 0], np.float32)


def _inf_pose(m):
    m.smpl.body_pose = [float("inf")] + [0.0] * 68


def _short_pose(m):
    m.smpl.body_pose = [0.0] * 50


def _model(m):
    m.smpl.model = "star"


def _gender(m):
    m.smpl.gender = "unknown"


def _frame(m):
    m.header.frame_id = "map"


BAD_BODIES = {"interactee": (_nan_transl, _inf_pose, _short_pose, _model, _gender), "interactee_frame_id": (_frame,)}


@pytest.fixture()
def h(ros, ckpt):  # noqa: F811
    # scene_min_interval 0: every cloud is parsed (the rate limit would skip all but the newest waiting one)
    harness = Harness(SeemeNode(parameter_overrides=node_params(ckpt, stride=4, scene_min_interval=0.0)))
    harness.wait_connected()
    yield harness
    harness.close()


def test_bad_bodies_poses_and_clouds_are_rejected_and_counted(h):
    core = h.node.core
    h.stream_frames(16)
    for edits in BAD_BODIES.values():
        for edit in edits:
            m = h.body_msg(h.frame, body_id="bad")
            edit(m)
            h.pub_body.publish(m)
    pose = PoseStamped(header=cv.make_header(h.stamp(h.frame), "world"), pose=cv.pose_to_msg([0, 0, 0], [0, 0, 0, 1]))
    pose.pose.orientation.w = float("nan")
    h.pub_pose.publish(pose)
    odom = cv.make_header(h.stamp(h.frame), "odom")
    h.pub_pose.publish(PoseStamped(header=odom, pose=cv.pose_to_msg([0, 0, 0], [0, 0, 0, 1])))
    empty = cv.xyz_to_cloud(np.zeros((0, 3)), cv.make_header(0, "world"))
    fieldless = cv.xyz_to_cloud(np.zeros((5, 3)), cv.make_header(0, "world"))
    fieldless.fields = [PointField(name="intensity", offset=0, datatype=PointField.FLOAT32, count=1)]
    wrong_frame = cv.xyz_to_cloud(np.zeros((5, 3)), cv.make_header(0, "camera"))
    for cloud in (empty, fieldless, wrong_frame):
        h.pub_scene.publish(cloud)
        h.spin_for(0.1)
    h.node.set_parameters([Parameter("max_scene_points", value=100)])
    h.send_scene(n=1000)  # "huge" for this limit
    sent = h.stream_frames(16)
    assert h.spin_until(lambda: stamps_of(h.estimates)[-1:] == sent[-1:] if h.estimates else False)
    assert core.rejected["interactee"] == 5 and core.rejected["interactee_frame_id"] == 1
    assert core.rejected["pose"] == 1 and core.rejected["pose_frame_id"] == 1
    assert h.spin_until(lambda: core.rejected["scene"] == 3, 5.0), core.rejected
    assert core.rejected["scene_frame_id"] == 1
    assert not core.stream.has_scene
    got = stamps_of(h.estimates)
    assert got == sorted(set(got)) and sent[-1] in got and h.estimates[-1].interactee_id == "a"
    assert h.spin_until(lambda: h.last_diag().get("rejected scene") == "3", 3.0), h.last_diag()
    assert h.last_diag()["rejected interactee"] == "5" and h.last_diag()["rejected pose_frame_id"] == "1"


def test_time_going_backwards_resets_the_window(h):
    core = h.node.core
    first = h.stream_frames(20)
    assert h.spin_until(lambda: len(h.estimates) >= 20)
    n = len(h.estimates)
    again = h.stream_frames(20, start=0)  # the bag looped
    assert h.spin_until(lambda: len(h.estimates) >= n + 20)
    assert core.rejected["time_backwards"] == 1 and core.stream.counters.resets == 1
    assert stamps_of(h.estimates) == first + again


def test_a_failing_window_is_counted_and_the_node_recovers(h):
    core = h.node.core
    real = core.worker.estimator
    calls = {"n": 0}

    class Flaky:
        """The real estimator, except that its second call raises."""

        def __getattr__(self, name):
            return getattr(real, name)

        def estimate(self, *a, **kw):
            calls["n"] += 1
            if calls["n"] == 2:
                raise RuntimeError("injected failure")
            return real.estimate(*a, **kw)

    core.worker.estimator = Flaky()
    sent = h.stream_frames(32)
    assert h.spin_until(lambda: bool(h.estimates) and stamps_of(h.estimates)[-1] == sent[-1])
    assert core.errors["RuntimeError"] == 1 and core.worker.errors == 1


def test_a_mis_flagged_cloud_keeps_the_good_scene(h):
    core = h.node.core
    h.send_scene()  # before any pose: kept until the world frame is adopted from the first one
    h.stream_frames(16)
    assert h.spin_until(lambda: core.stream.has_scene, 5)
    assert h.spin_until(lambda: bool(h.estimates) and h.estimates[-1].used_scene, 10)
    pts = np.random.default_rng(1).uniform([-4, -4, 0], [4, 4, 2.5], (64_000, 3))
    bad = cv.xyz_to_cloud(pts, cv.make_header(h.stamp(h.frame), "world"))
    bad.is_bigendian = True  # over little-endian data
    h.pub_scene.publish(bad)
    assert h.spin_until(lambda: core.rejected["scene"] == 1, 5)
    n = len(h.estimates)
    sent = h.stream_frames(8)
    assert h.spin_until(lambda: stamps_of(h.estimates)[-1:] == sent[-1:], 10)
    assert all(e.used_scene for e in h.estimates[n:]) and core.scene_feed.prepared == 1
