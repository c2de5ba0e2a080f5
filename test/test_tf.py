"""The ROS-free TF buffer (seeme_ros.live.tf) and the frame policy (seeme_ros.ros.world): numpy only."""

from __future__ import annotations

import numpy as np
import pytest

from seeme_ros.body.rotations import np_mat_to_quat_xyzw, np_quat_xyzw_to_mat
from seeme_ros.live.tf import TfBuffer, apply_to_pose
from seeme_ros.ros.world import FrameRejected, WorldFrames

S = 1_000_000_000


def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def test_lookup_composes_and_interpolates_in_time():
    b = TfBuffer(cache_s=10.0, tolerance_s=0.05)
    b.set_transform("map", "odom", 0, [1.0, 0.0, 0.0], yaw_quat(np.pi / 2), static=True)
    b.set_transform("odom", "headset", 10 * S, [0.0, 0.0, 1.6], yaw_quat(0.0), static=False)
    b.set_transform("odom", "headset", 11 * S, [2.0, 0.0, 1.6], yaw_quat(0.4), static=False)
    R, t = b.lookup("map", "headset", 10 * S + S // 2)  # halfway: odom (1, 0, 1.6), yaw 0.2, then map's 90 deg
    np.testing.assert_allclose(t, [1.0, 1.0, 1.6], atol=1e-9)
    np.testing.assert_allclose(R, np_quat_xyzw_to_mat(yaw_quat(np.pi / 2 + 0.2)), atol=1e-9)
    # the inverse direction, and a point through apply_to_pose
    Ri, ti = b.lookup("headset", "map", 10 * S + S // 2)
    np.testing.assert_allclose(Ri @ t + ti, 0.0, atol=1e-9)
    p, q = apply_to_pose((R, t), [1.0, 0.0, 0.0], [0, 0, 0, 1])
    np.testing.assert_allclose(p, t + R[:, 0], atol=1e-9)
    np.testing.assert_allclose(np.abs(q), np.abs(np_mat_to_quat_xyzw(R)), atol=1e-9)
    assert b.root("headset") == "map" and b.lookup("map", "map", 0)[1].tolist() == [0, 0, 0]


def test_extrapolation_unknown_frames_and_loops_are_refused():
    b = TfBuffer(tolerance_s=0.05)
    b.set_transform("map", "headset", 10 * S, [0, 0, 0], [0, 0, 0, 1], static=False)
    b.set_transform("map", "headset", 11 * S, [1, 0, 0], [0, 0, 0, 1], static=False)
    b.lookup("map", "headset", 11 * S + S // 50)  # within the tolerance: clamped
    with pytest.raises(LookupError, match="extrapolation"):
        b.lookup("map", "headset", 12 * S)
    with pytest.raises(LookupError, match="no TF path"):
        b.lookup("map", "camera", 10 * S)
    with pytest.raises(ValueError, match="loop"):
        b.set_transform("headset", "map", 10 * S, [0, 0, 0], [0, 0, 0, 1], static=True)
    with pytest.raises(ValueError, match="non-finite"):
        b.set_transform("map", "x", 10 * S, [np.nan, 0, 0], [0, 0, 0, 1], static=True)
    with pytest.raises(ValueError, match="differ"):
        b.set_transform("map", "map", 10 * S, [0, 0, 0], [0, 0, 0, 1], static=True)
    # stamp 0 = the newest common time; old samples fall out of the cache
    np.testing.assert_allclose(b.lookup("map", "headset", 0)[1], [1, 0, 0])
    b.set_transform("map", "headset", 30 * S, [3, 0, 0], [0, 0, 0, 1], static=False)
    with pytest.raises(LookupError):
        b.lookup("map", "headset", 10 * S)


def test_world_frame_adopted_from_the_first_pose_and_other_frames_through_tf():
    b = TfBuffer()
    w = WorldFrames("", "headset", b)
    assert w.world == "" and w.output_frame == "headset"
    assert w.input_frame("headset_optical", S, "interactee") == ("optical", None)
    with pytest.raises(FrameRejected, match="not known yet"):
        w.input_frame("map", S, "interactee")
    p, _ = w.pose_to_world("map", S, [1, 2, 3], [0, 0, 0, 1])
    assert w.adopted == "map" and w.world == "map" and p.tolist() == [1, 2, 3]
    assert not w.adopt("odom")  # once
    with pytest.raises(FrameRejected, match="publish TF map -> odom"):
        w.input_frame("odom", S, "interactee")
    b.set_transform("map", "odom", 0, [5.0, 0, 0], [0, 0, 0, 1], static=True)
    kind, (R, t) = w.input_frame("odom", S, "interactee")
    assert kind == "world" and t.tolist() == [5, 0, 0]
    explicit = WorldFrames("world", "headset", b)
    with pytest.raises(FrameRejected, match="set world_frame:=map"):
        explicit.pose_to_world("map", S, [0, 0, 0], [0, 0, 0, 1])


def test_rejected_poses_block_estimates_until_a_pose_is_accepted():
    w = WorldFrames("world", "headset")
    assert w.pose_blocked(100.0, 0.5) == ""
    w.note_pose(False, 100.0, "frame_id 'map' is not the world frame 'world'")
    assert "frame_id 'map'" in w.pose_blocked(100.5, 0.5) and "world_frame" in w.pose_blocked(100.5, 0.5)
    assert w.pose_blocked(103.0, 0.5) == ""  # no pose at all any more: the static camera again
    w.note_pose(False, 104.0, "x")
    w.note_pose(True, 104.1)
    assert w.pose_blocked(104.2, 0.5) == ""
