"""BVH importer: parsing, forward kinematics, world frame, resampling, IK retargeting, two-person pairs."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from seeme_ros.body import fk, frames, rotations, skeleton
from seeme_ros.body.params import SmplSequence
from seeme_ros.data import bvh

CMU = Path("/work/shared/data/cmu-interaction")
IDENTITY_MAP = bvh.SMPL_IDENTITY_MAP
M = bvh.Y_UP_TO_Z_UP


def smpl_bvh_text(seq: SmplSequence, fps: float, scale: float, crlf=False) -> str:
    return bvh.smpl_to_bvh(seq, fps, scale, newline="\r\n" if crlf else "\n")


def smooth_motion(n: int, fps: float, seed: int, start_xy=(0.0, 0.0), yaw=0.5, height=1.72) -> SmplSequence:
    """Upright, walking-like built-in-skeleton motion in a z-up world (pelvis at standing height)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fps
    freq = rng.uniform(0.5, 1.5, (1, 23, 3))
    phase = rng.uniform(0, 2 * np.pi, (1, 23, 3))
    body = 0.25 * np.sin(2 * np.pi * freq * t[:, None, None] + phase)
    heading = yaw + 0.3 * np.sin(0.7 * t)
    base = Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix()
    orient = np.stack([Rotation.from_matrix(rotations.yaw_matrix(h + np.pi / 2) @ base).as_rotvec() for h in heading])
    z = float(skeleton.pelvis_height(height)) + 0.02 * np.sin(3 * t)
    transl = np.stack([start_xy[0] + 0.4 * t, start_xy[1] + 0.1 * np.sin(t), z], -1)
    return SmplSequence(orient, body, transl, skeleton.betas_for_height(height))


def test_channel_order_composes_as_listed():
    text = (
        "HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
        " JOINT B\n {\n  OFFSET 1 2 3\n  CHANNELS 3 Xrotation Yrotation Zrotation\n  End Site\n  {\n   OFFSET 0 1 0\n"
        "  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.01\n5 6 7 30 -40 50 10 20 30\n"
    )
    b = bvh.parse_bvh(text)
    assert b.names == ["A", "B", "B_End"] and b.parents == [-1, 0, 1]
    pos, rot = b.forward()
    ra = Rotation.from_euler("ZYX", [30, -40, 50], degrees=True).as_matrix()  # Rz Ry Rx
    rb = Rotation.from_euler("XYZ", [10, 20, 30], degrees=True).as_matrix()  # Rx Ry Rz
    np.testing.assert_allclose(pos[0, 0], [5, 6, 7])
    np.testing.assert_allclose(pos[0, 1], [5, 6, 7] + ra @ [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(pos[0, 2], pos[0, 1] + ra @ rb @ [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(rot[0, 1], ra @ rb, atol=1e-12)


@pytest.mark.parametrize(
    "motion_lines, message",
    [("1 2 3 4 5\n", "6 channels"), ("1 2 3 4 5 6\n1 2 3\n", "'Frames: 1' but 2"), ("1 2 3 4 5 x\n", "line 0")],
)
def test_malformed_bvh_is_rejected_with_a_reason(motion_lines, message):
    text = "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\n"
    text += "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
    text += "}\nMOTION\nFrames: 1\nFrame Time: 0.01\n" + motion_lines
    with pytest.raises(bvh.BvhError, match=message):
        bvh.parse_bvh(text)
    with pytest.raises(bvh.BvhError, match="HIERARCHY"):
        bvh.parse_bvh("ROOT A\n")


def test_world_frame_is_z_up_and_scaled():
    seq = smooth_motion(10, 30.0, 0, yaw=0.5)
    b = bvh.parse_bvh(smpl_bvh_text(seq, 30.0, 0.01, crlf=True))
    m = bvh.bvh_to_world(b, scale=0.01, fps=30.0, tpose_frame=0)
    assert m.positions.shape == (10, len(b.names), 3)  # T-pose dropped
    np.testing.assert_allclose(m.positions[:, 0], seq.transl, atol=1e-5)
    head = m.positions[:, b.index("head")]
    assert np.all(head[:, 2] > m.positions[:, 0, 2] + 0.4)  # z is up
    h = float(skeleton.height_from_betas(seq.betas))
    assert m.rest_height_m == pytest.approx(h, abs=1e-5)


def test_retarget_recovers_a_matching_skeleton_exactly():
    seq = smooth_motion(40, 30.0, 1)
    b = bvh.parse_bvh(smpl_bvh_text(seq, 30.0, 0.01))
    m = bvh.bvh_to_world(b, scale=0.01, fps=30.0)
    fit = bvh.retarget(m, position_map=IDENTITY_MAP, rotation_map=IDENTITY_MAP)
    want_j, want_r = fk.sequence_joints(seq)
    got_j, got_r = fk.sequence_joints(fit.seq)
    assert fit.height_m == pytest.approx(float(skeleton.height_from_betas(seq.betas)), abs=1e-5)
    assert fit.residual_mm < 1.0 and fit.residual_p95_mm < 2.0
    np.testing.assert_allclose(got_j, want_j, atol=2e-3)
    # the head's orientation (which positions alone do not fix) comes out right, so does the headset
    rel = np.swapaxes(got_r[:, 15], -1, -2) @ want_r[:, 15]
    err_deg = np.degrees(np.linalg.norm(Rotation.from_matrix(rel).as_rotvec(), axis=-1))
    assert err_deg.mean() < 0.5 and err_deg.max() < 2.0


def test_resampling_to_30_fps():
    seq = smooth_motion(61, 60.0, 2)
    b = bvh.parse_bvh(smpl_bvh_text(seq, 60.0, 0.01))
    m = bvh.bvh_to_world(b, scale=0.01, fps=30.0)
    assert m.fps == 30.0 and m.positions.shape[0] == 31  # 1 s of motion at 60 fps -> 31 frames at 30 fps
    np.testing.assert_allclose(m.positions[:, 0], seq.transl[::2], atol=1e-5)
    m45 = bvh.bvh_to_world(b, scale=0.01, fps=45.0)  # non-integer ratio: linear / SLERP interpolation
    assert m45.positions.shape[0] == 46
    # frame 1 at 45 fps is t = 1/45 s = 60 fps frame 1 + 1/3
    np.testing.assert_allclose(m45.positions[1, 0], seq.transl[1] * 2 / 3 + seq.transl[2] / 3, atol=1e-5)


def test_pair_episode_floor_headset_and_scene(tmp_path):
    a = smooth_motion(45, 30.0, 3, start_xy=(0.0, 0.0), yaw=0.4, height=1.80)
    b = smooth_motion(45, 30.0, 4, start_xy=(2.0, 0.3), yaw=np.pi - 0.5, height=1.60)
    pa, pb = tmp_path / "a.bvh", tmp_path / "b.bvh"
    pa.write_text(smpl_bvh_text(a, 30.0, 0.01))
    pb.write_text(smpl_bvh_text(b, 30.0, 0.01))
    pair = bvh.load_bvh_pair(pa, pb, wearer="B", scale=0.01)
    assert len(pair) == 45 and pair.camera_pos.shape == (45, 3) and pair.camera_quat.shape == (45, 4)
    jw, rw = fk.sequence_joints(pair.wearer)
    ji, _ = fk.sequence_joints(pair.interactee)
    # B is the wearer; its height comes from its BVH
    assert pair.wearer_fit.height_m == pytest.approx(1.60, abs=1e-4)
    assert pair.interactee_fit.height_m == pytest.approx(1.80, abs=1e-4)
    # both bodies moved by the same vertical offset: the horizontal layout is kept, the floor is z = 0
    ja, _ = fk.sequence_joints(a)
    assert np.abs(ji[:, 0, :2] - ja[:, 0, :2]).max() < 0.03
    for joints, h in ((jw, 1.60), (ji, 1.80)):  # the floor under both (consistent) bodies
        assert bvh.floor_height(joints, h) == pytest.approx(0.0, abs=0.05)
    assert min(bvh.floor_height(jw, 1.60), bvh.floor_height(ji, 1.80)) == pytest.approx(0.0, abs=1e-4)
    cam_pos, cam_quat = frames.headset_pose_from_head(jw[:, 15], rw[:, 15])
    np.testing.assert_allclose(pair.camera_pos, cam_pos, atol=1e-4)
    np.testing.assert_allclose(np.abs(np.sum(pair.camera_quat * cam_quat, -1)), 1.0, atol=1e-4)
    pts = pair.scene_points
    assert pts.dtype == np.float32 and pts.shape[0] > 1000 and np.all(pts[:, 2] == 0.0)
    assert pts[:, 0].min() < -3.0 and pts[:, 0].max() > 5.0  # the floor reaches well beyond both paths
    with pytest.raises(ValueError, match="wearer"):
        bvh.load_bvh_pair(pa, pb, wearer="C")


@pytest.mark.skipif(not CMU.is_dir(), reason="CMU clips live in /work/shared/data/cmu-interaction (not in the repo)")
def test_cmu_handshake_pair_converts():
    torch.set_num_threads(1)
    pair = bvh.load_bvh_pair(CMU / "18_01.bvh", CMU / "19_01.bvh", wearer="B")
    assert len(pair) == 76  # 303 motion frames at 120 fps -> 2.52 s at 30 fps
    for fit in (pair.wearer_fit, pair.interactee_fit):
        assert 1.40 < fit.height_m < 1.60  # README: the bodies come out about 1.5 m tall
        assert fit.residual_mm < 80.0  # proportions differ from the built-in skeleton's; see the summary
    tw, ti = pair.wearer_fit.target, pair.interactee_fit.target
    d = np.linalg.norm(tw[:, 0, :2] - ti[:, 0, :2], axis=-1)  # BVH Hips, horizontal
    assert d[0] == pytest.approx(1.98, abs=0.03) and d.min() == pytest.approx(0.74, abs=0.03)
    assert d[-1] == pytest.approx(1.80, abs=0.04)
    jw, _ = fk.sequence_joints(pair.wearer)
    ji, _ = fk.sequence_joints(pair.interactee)
    k = int(np.argmin(np.linalg.norm(jw[:, 0, :2] - ji[:, 0, :2], axis=-1)))
    view = rotations.np_quat_xyzw_to_mat(pair.camera_quat[k].astype(np.float64))[:, 0]
    to_other = ji[k, 15] - pair.camera_pos[k]
    cos = float(view[:2] @ to_other[:2] / np.linalg.norm(view[:2]) / np.linalg.norm(to_other[:2]))
    assert cos > np.cos(np.radians(45))  # shaking hands: the wearer's headset looks at the interactee
    assert 1.2 < float(np.median(pair.camera_pos[:, 2])) < 1.7


def test_capture_glitch_is_dropped_not_followed():
    seq = smooth_motion(30, 30.0, 5)
    b = bvh.parse_bvh(smpl_bvh_text(seq, 30.0, 0.01))
    ankle = b.index("left_ankle")
    col = sum(len(c) for c in b.channels[:ankle]) + 2  # its Xrotation (channels: Z Y X)
    k = 16  # motion row k + 1 (row 0 is the T-pose): one frame with the foot flicked by 120 degrees
    b.motion[k + 1, col] += 120.0
    m = bvh.bvh_to_world(b, scale=0.01, fps=30.0)
    fit = bvh.retarget(m, position_map=IDENTITY_MAP, rotation_map=IDENTITY_MAP)
    foot = skeleton.JOINT_INDEX["left_foot"]
    want, _ = fk.sequence_joints(seq)
    assert np.linalg.norm(m.positions[k, b.index("left_foot")] - want[k, foot]) > 0.08  # the target jumped
    assert fit.masked_targets >= 1
    assert np.linalg.norm(fit.joints[k, foot] - want[k, foot]) < 0.03  # the fit did not
    assert fit.residual_mm < 2.0


def _facing_and_bearing(m: bvh.BvhMotion, other: bvh.BvhMotion):
    """Per frame, from the BVH joint positions alone (no IK): the body's facing (hip line x up, horizontal unit) and
    the horizontal unit direction to the other person's Hips."""
    hips = m.positions[:, m.index("LeftUpLeg")] - m.positions[:, m.index("RightUpLeg")]
    fwd = np.cross(hips, [0.0, 0.0, 1.0])
    fwd /= np.linalg.norm(fwd, axis=1, keepdims=True)
    d = other.positions[:, 0] - m.positions[:, 0]
    d[:, 2] = 0.0
    return fwd, d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.skipif(not CMU.is_dir(), reason="CMU clips live in /work/shared/data/cmu-interaction (not in the repo)")
def test_cmu_squat_pair_stands_side_by_side_so_the_interactee_is_mostly_out_of_view():
    """Issue 10 item 7: on 22_14 + 23_14 the simulated EgoHMR feed drops most interactee frames. Not a bug: the two
    stand side by side facing the same way (1.2 m apart), so the other person is ~80-90 deg off each one's facing,
    far outside a 64 deg headset view; the drops follow the geometry of the headset pose, which follows the BVH."""
    torch.set_num_threads(1)
    a = bvh.bvh_to_world(bvh.read_bvh(CMU / "22_14.bvh"))
    b = bvh.bvh_to_world(bvh.read_bvh(CMU / "23_14.bvh"))
    fa, da = _facing_and_bearing(a, b)
    fb, db = _facing_and_bearing(b, a)
    assert np.median(np.sum(fa * fb, 1)) > 0.9  # same direction, not face to face
    for f, d in ((fa, da), (fb, db)):
        assert np.median(np.degrees(np.arccos(np.clip(np.sum(f * d, 1), -1, 1)))) > 70.0  # the other is to the side

    from seeme_ros.data import synthetic

    pair = bvh.load_bvh_pair(CMU / "22_14.bvh", CMU / "23_14.bvh", wearer="B")
    # the headset's heading is the BVH head's: its forward (SMPL head local +z) against the BVH Head joint's forward
    _, rw = fk.sequence_joints(pair.wearer)
    h = b.index("Head")
    bvh_head_fwd = (b.rotations[:, h] @ b.reference_rotations[h].T)[:, :, 2]
    cos = np.sum(rw[:, 15, :2, 2] * bvh_head_fwd[:, :2], 1) / np.linalg.norm(rw[:, 15, :2, 2], axis=1) / np.linalg.norm(
        bvh_head_fwd[:, :2], axis=1)
    assert np.median(cos) > np.cos(np.radians(10))
    cfg = synthetic.default_config().noise
    _, valid = synthetic.noisy_interactee(pair.interactee, np.random.default_rng(0), dataclasses.replace(
        cfg, dropout_rate_hz=0.0), camera_pos=pair.camera_pos, camera_quat=pair.camera_quat)
    rc = rotations.np_quat_xyzw_to_mat(pair.camera_quat.astype(np.float64))
    local = np.einsum("tji,tj->ti", rc, pair.interactee.transl - pair.camera_pos)
    in_view = (local[:, 0] > 0) & (np.abs(np.degrees(np.arctan2(local[:, 1], local[:, 0]))) < cfg.fov_deg / 2)
    np.testing.assert_array_equal(valid, in_view)  # drops are exactly the frames the pelvis is outside the view
    assert 140 <= int((~valid).sum()) <= 170 and len(valid) == 177  # B glances at A now and then
