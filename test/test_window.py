"""Canonical window: world -> canonical -> world, the frame's definition, scene crop, interactee gaps."""

import numpy as np
import pytest

from seeme_ros.body.fk import sequence_joints
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_aa_to_mat, np_mat_to_aa, np_mat_to_quat_xyzw, yaw_matrix
from seeme_ros.config import ConfigError
from seeme_ros.window import (
    WindowConfig,
    interactee_slice,
    make_window,
    points_to_world,
    sequence_to_canonical,
    window_to_world,
)

F = 12
UPRIGHT = np.array([np.pi / 2, 0.0, 0.0])  # SMPL y-up body -> z-up world


def random_person(rng, frames=F, offset=(2.0, 0.5, 0.0)) -> SmplSequence:
    yaw = rng.uniform(-np.pi, np.pi) + np.linspace(0, 0.5, frames)
    orient = np_mat_to_aa(yaw_matrix(yaw) @ np_aa_to_mat(UPRIGHT))
    transl = np.asarray(offset) + np.cumsum(rng.normal(0, 0.02, (frames, 3)), 0) + [0, 0, 0.9]
    return SmplSequence(orient, rng.normal(0, 0.2, (frames, 23, 3)), transl, rng.normal(0, 1, 10))


def random_camera(rng, frames=F):
    pos = np.array([0.3, -0.2, 1.6]) + np.cumsum(rng.normal(0, 0.01, (frames, 3)), 0)
    yaw = rng.uniform(-np.pi, np.pi) + np.linspace(0, 0.3, frames)
    pitch = rng.uniform(-0.4, 0.4)
    pitch_m = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    return pos, np_mat_to_quat_xyzw(yaw_matrix(yaw) @ pitch_m)


def world_motion(yaw, t):
    """A rigid world motion p -> Rz(yaw) p + t as (R, t)."""
    return yaw_matrix(yaw), np.asarray(t, np.float64)


def test_canonical_frame_definition():
    rng = np.random.default_rng(0)
    cfg = WindowConfig(frames=F, scene_points=64)
    pos, quat = random_camera(rng)
    win = make_window(pos, quat, random_person(rng), None, cfg)
    np.testing.assert_allclose(win.origin, pos[0], atol=1e-9)
    np.testing.assert_allclose(win.R[2], [0, 0, 1], atol=1e-12)  # yaw only: z stays up
    assert win.camera.shape == (F, 9)
    np.testing.assert_allclose(win.camera[0, :3], 0.0, atol=1e-6)  # headset at the origin at frame 0
    x_axis = win.camera[0, 3:6]  # 6D = first column then second column: the headset's x axis
    assert abs(x_axis[1]) < 1e-6 and x_axis[0] > 0  # heading along +x
    assert win.scene is None


def test_round_trip_and_joints_move_rigidly():
    rng = np.random.default_rng(1)
    cfg = WindowConfig(frames=F)
    pos, quat = random_camera(rng)
    person = random_person(rng)
    win = make_window(pos, quat, person, None, cfg)
    back = window_to_world(win.interactee, win)
    np.testing.assert_allclose(back.transl, person.transl, atol=1e-5)
    np.testing.assert_allclose(np_aa_to_mat(back.global_orient), np_aa_to_mat(person.global_orient), atol=1e-5)
    np.testing.assert_array_equal(back.body_pose, person.body_pose)
    j_world, _ = sequence_joints(person)
    j_can, _ = sequence_joints(win.interactee)
    np.testing.assert_allclose(points_to_world(j_can, win), j_world, atol=1e-5)
    wearer_can = sequence_to_canonical(person, win)
    np.testing.assert_allclose(wearer_can.transl, win.interactee.transl, atol=1e-6)


def test_window_is_invariant_to_world_yaw_and_translation():
    rng = np.random.default_rng(2)
    cfg = WindowConfig(frames=F, scene_points=50, scene_crop_radius=2.5)
    pos, quat = random_camera(rng)
    person = random_person(rng)
    scene = rng.uniform(-5, 5, (2000, 3))
    win = make_window(pos, quat, person, scene, cfg, np.random.default_rng(7))

    from seeme_ros.body.frames import sequence_to_frame
    from seeme_ros.body.rotations import np_quat_xyzw_to_mat

    Rw, tw = world_motion(1.234, [3.0, -7.0, 0.5])
    pos2 = pos @ Rw.T + tw
    quat2 = np_mat_to_quat_xyzw(Rw[None] @ np_quat_xyzw_to_mat(quat))
    win2 = make_window(pos2, quat2, sequence_to_frame(person, Rw, tw), scene @ Rw.T + tw, cfg, np.random.default_rng(7))
    np.testing.assert_allclose(win2.camera, win.camera, atol=1e-5)
    np.testing.assert_allclose(win2.interactee.transl, win.interactee.transl, atol=1e-5)
    np.testing.assert_allclose(
        np_aa_to_mat(win2.interactee.global_orient), np_aa_to_mat(win.interactee.global_orient), atol=1e-5
    )
    np.testing.assert_allclose(win2.scene, win.scene, atol=1e-5)
    np.testing.assert_allclose(win2.R, Rw @ win.R, atol=1e-9)
    np.testing.assert_allclose(win2.origin, Rw @ win.origin + tw, atol=1e-9)


def test_scene_crop_keeps_points_near_people_and_draws_n():
    rng = np.random.default_rng(3)
    cfg = WindowConfig(frames=F, scene_points=100, scene_crop_radius=1.0)
    pos, quat = random_camera(rng)
    person = random_person(rng, offset=(1.5, 0.0, 0.0))
    near = pos[0] + rng.uniform(-0.5, 0.5, (30, 3))  # 30 points around the wearer: fewer than N, drawn with repeats
    far = pos[0] + np.array([20.0, 20.0, 0.0]) + rng.normal(0, 1, (500, 3))
    win = make_window(pos, quat, person, np.concatenate([near, far]), cfg, rng)
    assert win.scene.shape == (100, 3) and win.scene.dtype == np.float32
    world = points_to_world(win.scene, win)
    assert np.all(np.linalg.norm(world[:, :2] - pos[0, :2], axis=1) < 2.0)
    assert len(np.unique(win.scene, axis=0)) <= 30
    none = make_window(pos, quat, person, far, cfg, rng)
    assert none.scene is None


def test_interactee_gaps_are_filled_and_all_missing_drops_it():
    rng = np.random.default_rng(4)
    cfg = WindowConfig(frames=F)
    pos, quat = random_camera(rng)
    person = random_person(rng)
    valid = np.ones(F, bool)
    valid[3:6] = False
    win = make_window(pos, quat, person, None, cfg, interactee_valid=valid)
    full = make_window(pos, quat, person, None, cfg)
    np.testing.assert_allclose(win.interactee.transl[3], full.interactee.transl[2], atol=1e-6)  # nearest: frame 2
    np.testing.assert_allclose(win.interactee.transl[5], full.interactee.transl[6], atol=1e-6)  # nearest: frame 6
    np.testing.assert_array_equal(win.interactee_valid, valid)
    gone = make_window(pos, quat, person, None, cfg, interactee_valid=np.zeros(F, bool))
    assert gone.interactee is None


def test_wrong_lengths_and_config_errors():
    rng = np.random.default_rng(5)
    cfg = WindowConfig(frames=F)
    pos, quat = random_camera(rng)
    with pytest.raises(ValueError, match="interactee has"):
        make_window(pos, quat, random_person(rng, frames=F - 1), None, cfg)
    with pytest.raises(ValueError, match="camera_pos"):
        make_window(pos[:-1], quat[:-1], None, None, cfg)
    with pytest.raises(ConfigError, match="unknown key"):
        WindowConfig.from_dict({"frames": 60, "fpz": 30})
    assert WindowConfig.from_dict({"frames": 30, "interactee_offset": 5}).span == 35
    assert interactee_slice(10, WindowConfig(frames=30, interactee_offset=5)) == slice(15, 45)
