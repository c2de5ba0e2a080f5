"""Body package: rest skeleton, SMPL parameters, FK, rotations, slerp and rigid frames."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from seeme_ros.body import fk, frames, rotations, skeleton
from seeme_ros.body.params import SmplSequence

H = skeleton.JOINT_INDEX


def upright_orient(yaw: float) -> np.ndarray:
    """global_orient of a person standing upright in a z-up world, facing world heading ``yaw``."""
    # canonical body faces +z with y up; Rx(+90) puts y up along world z and the face along -y; Rz(yaw + 90) turns -y
    # into heading yaw.
    mat = rotations.yaw_matrix(yaw + np.pi / 2) @ Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix()
    return Rotation.from_matrix(mat).as_rotvec()


def random_sequence(rng, t=5, scale=0.4) -> SmplSequence:
    return SmplSequence(
        rng.normal(0, 1.0, (t, 3)),
        rng.normal(0, scale, (t, 23, 3)),
        rng.normal(0, 1.0, (t, 3)),
        np.concatenate([[rng.normal(0, 1.0)], np.zeros(9)]),
    )


class OffsetSkeleton(fk.BuiltinSkeleton):
    """Built-in skeleton whose rest pelvis sits at J0 (as in a real SMPL model): pelvis = J0 + transl."""

    J0 = np.array([0.01, -0.25, 0.03])

    def forward(self, global_orient, body_pose, transl, betas):
        tr = torch.as_tensor(transl, dtype=torch.as_tensor(global_orient).dtype)
        return super().forward(global_orient, body_pose, tr + torch.as_tensor(self.J0, dtype=tr.dtype), betas)

    def pelvis_offset(self, betas):
        return np.broadcast_to(self.J0, np.shape(betas)[:-1] + (3,)).copy()


# ---- skeleton ----------------------------------------------------------------------------------------------------


def test_rest_skeleton_is_plausible():
    assert len(skeleton.JOINT_NAMES) == 24 and skeleton.JOINT_NAMES[15] == "head"
    assert skeleton.PARENTS[0] == -1 and all(skeleton.PARENTS[j] < j for j in range(1, 24))
    assert len(skeleton.BONES) == 23
    r = skeleton.rest_joints(1.70)
    assert r.shape == (24, 3)
    np.testing.assert_allclose(r[0], 0.0)
    assert 0.5 <= r[H["head"], 1] <= 0.6
    assert -0.9 <= r[H["left_ankle"], 1] <= -0.8 and r[H["left_ankle"], 1] == r[H["right_ankle"], 1]
    assert 0.06 <= r[H["left_hip"], 0] <= 0.09 and r[H["right_hip"], 0] == -r[H["left_hip"], 0]
    # left at +x, arms along +-x in the T-pose, toes ahead (+z) of the ankles
    assert r[H["left_wrist"], 0] > r[H["left_elbow"], 0] > r[H["left_shoulder"], 0] > 0.1
    assert abs(r[H["left_wrist"], 1] - r[H["left_shoulder"], 1]) < 1e-9
    assert r[H["left_foot"], 2] > r[H["left_ankle"], 2] + 0.05
    # total height: sole to the top of the head is the body height
    top = r[H["head"], 1] + skeleton.head_top_above_head(1.70)
    sole = r[H["left_ankle"], 1] - skeleton.sole_below_ankle(1.70)
    assert top - sole == pytest.approx(1.70)
    assert -sole == pytest.approx(skeleton.pelvis_height(1.70))
    # linear in height, batched
    np.testing.assert_allclose(skeleton.rest_joints(np.array([1.5, 1.9])), [r * 1.5 / 1.7, r * 1.9 / 1.7])


def test_height_betas_round_trip():
    betas = skeleton.betas_for_height(1.86)
    assert betas.shape == (10,) and betas.dtype == np.float32
    assert skeleton.height_from_betas(betas) == pytest.approx(1.86, abs=1e-6)
    assert float(skeleton.height_from_betas(torch.zeros(10))) == pytest.approx(1.70)


def test_smpl_sequence_slicing_copy_and_validation():
    seq = random_sequence(np.random.default_rng(0), t=6)
    assert len(seq) == 6 and seq.transl.dtype == np.float32
    part = seq.slice(2, 5)
    assert len(part) == 3
    np.testing.assert_array_equal(part.body_pose, seq.body_pose[2:5])
    assert len(seq[-1]) == 1
    np.testing.assert_array_equal(seq[-1].transl[0], seq.transl[5])
    with pytest.raises(IndexError):
        seq[6]
    dup = seq.copy()
    dup.transl[0] = 99.0
    assert seq.transl[0, 0] != 99.0
    assert seq.validate() is seq
    bad = seq.copy()
    bad.body_pose = bad.body_pose[:, :22]
    with pytest.raises(ValueError, match="body_pose"):
        bad.validate()
    bad = seq.copy()
    bad.transl[3, 1] = np.nan
    with pytest.raises(ValueError, match="transl.*non-finite"):
        bad.validate()
    bad = seq.copy()
    bad.betas = np.zeros(16)
    with pytest.raises(ValueError, match="betas"):
        bad.validate()


# ---- forward kinematics ------------------------------------------------------------------------------------------


def test_identity_pose_gives_rest_joints_plus_transl():
    model = fk.BuiltinSkeleton()
    transl = torch.tensor([0.3, -1.0, 2.0], dtype=torch.float64)
    betas = torch.tensor(skeleton.betas_for_height(1.80), dtype=torch.float64)
    joints, rots = model.forward(torch.zeros(3, dtype=torch.float64), torch.zeros(23, 3, dtype=torch.float64),
                                 transl, betas)
    np.testing.assert_allclose(joints.numpy(), skeleton.rest_joints(1.80) + transl.numpy(), atol=1e-6)
    np.testing.assert_allclose(rots.numpy(), np.broadcast_to(np.eye(3), (24, 3, 3)), atol=1e-12)


def test_elbow_rotation_moves_the_wrist():
    model = fk.BuiltinSkeleton()
    body_pose = torch.zeros(23, 3, dtype=torch.float64)
    body_pose[H["left_elbow"] - 1] = torch.tensor([0.0, 0.0, np.pi / 2], dtype=torch.float64)  # +90 deg about +z
    joints, rots = model.forward(torch.zeros(3, dtype=torch.float64), body_pose, torch.zeros(3, dtype=torch.float64),
                                 torch.zeros(10, dtype=torch.float64))
    rest = skeleton.rest_joints(1.70)
    fx, _, fz = rest[H["left_wrist"]] - rest[H["left_elbow"]]
    # the forearm (along +x) now points up (+y); the rest of the arm and the other wrist do not move
    np.testing.assert_allclose(joints[H["left_wrist"]].numpy(), rest[H["left_elbow"]] + [0.0, fx, fz], atol=1e-9)
    np.testing.assert_allclose(joints[H["left_elbow"]].numpy(), rest[H["left_elbow"]], atol=1e-12)
    np.testing.assert_allclose(joints[H["right_wrist"]].numpy(), rest[H["right_wrist"]], atol=1e-12)
    np.testing.assert_allclose(rots[H["left_hand"]].numpy(), Rotation.from_rotvec([0, 0, np.pi / 2]).as_matrix(),
                               atol=1e-12)


def test_global_orient_rotates_about_the_pelvis():
    seq = SmplSequence.zeros(1)
    seq.global_orient[0] = upright_orient(0.0)  # facing world +x, z up
    seq.transl[0] = [1.0, 2.0, 0.9]
    joints, rots = fk.sequence_joints(seq)
    np.testing.assert_allclose(joints[0, 0], [1.0, 2.0, 0.9], atol=1e-6)
    rest = skeleton.rest_joints(1.70)
    head = joints[0, H["head"]] - joints[0, 0]
    np.testing.assert_allclose(head, [rest[H["head"], 2], rest[H["head"], 0], rest[H["head"], 1]], atol=1e-6)
    assert joints[0, H["left_hip"], 1] > joints[0, 0, 1]  # the body's left is world +y when facing +x
    np.testing.assert_allclose(frames.head_forward(rots[0]), [1.0, 0.0, 0.0], atol=1e-6)


def test_batched_equals_per_item_and_any_batch_shape():
    rng = np.random.default_rng(1)
    model = fk.BuiltinSkeleton()
    go, bp, tr = (torch.tensor(rng.normal(0, 0.5, s)) for s in [(2, 3, 3), (2, 3, 23, 3), (2, 3, 3)])
    betas = torch.tensor(rng.normal(0, 1, (10,)))  # broadcast across the batch
    joints, rots = model.forward(go, bp, tr, betas)
    assert joints.shape == (2, 3, 24, 3) and rots.shape == (2, 3, 24, 3, 3)
    for a in range(2):
        for b in range(3):
            j1, r1 = model.forward(go[a, b], bp[a, b], tr[a, b], betas)
            torch.testing.assert_close(joints[a, b], j1)
            torch.testing.assert_close(rots[a, b], r1)


def test_gradients_flow_to_all_inputs():
    model = fk.BuiltinSkeleton()
    go = torch.full((4, 3), 0.1, requires_grad=True)
    bp = torch.full((4, 23, 3), 0.1, requires_grad=True)
    tr = torch.zeros(4, 3, requires_grad=True)
    betas = torch.zeros(4, 10, requires_grad=True)
    joints, rots = model.forward(go, bp, tr, betas)
    (joints.square().sum() + rots[..., 0, 1].sum()).backward()
    for x in (go, bp, tr, betas):
        assert x.grad is not None and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    assert bp.grad[:, H["left_hand"] - 1].abs().sum() > 0  # hand rotation changes global_rots, not joints
    assert float(fk.BuiltinSkeleton().pelvis_offset(torch.zeros(2, 10)).abs().sum()) == 0.0


def test_load_body_model_default_is_builtin():
    assert isinstance(fk.load_body_model(None), fk.BuiltinSkeleton)
    with pytest.raises(FileNotFoundError, match="nowhere.pkl"):
        fk.load_body_model("/nonexistent/nowhere.pkl")


def test_bad_input_shapes_raise():
    with pytest.raises(ValueError, match="body_pose"):
        fk.BuiltinSkeleton().forward(torch.zeros(3), torch.zeros(24, 3), torch.zeros(3), torch.zeros(10))


# ---- rotations ---------------------------------------------------------------------------------------------------


def test_rotation_round_trips():
    rng = np.random.default_rng(2)
    aa = torch.tensor(Rotation.random(20, random_state=3).as_rotvec()).reshape(4, 5, 3)
    mat = rotations.aa_to_mat(aa)
    np.testing.assert_allclose(mat.numpy(), Rotation.from_rotvec(aa.reshape(-1, 3).numpy()).as_matrix().reshape(
        4, 5, 3, 3), atol=1e-12)
    torch.testing.assert_close(rotations.mat_to_aa(mat), aa)
    six = rotations.mat_to_6d(mat)
    assert six.shape == (4, 5, 6)
    torch.testing.assert_close(six[..., :3], mat[..., :, 0])  # documented layout: first column, then second
    torch.testing.assert_close(rotations.sixd_to_mat(six), mat)
    # Gram-Schmidt projects a perturbed 6D vector to a rotation
    noisy = rotations.sixd_to_mat(six + 0.05 * torch.tensor(rng.normal(size=six.shape)))
    torch.testing.assert_close(noisy @ noisy.transpose(-1, -2), torch.eye(3, dtype=noisy.dtype).expand_as(noisy))
    quat = rotations.mat_to_quat_xyzw(mat)
    assert (quat[..., 3] >= 0).all()
    q_scipy = Rotation.from_matrix(mat.reshape(-1, 3, 3).numpy()).as_quat()  # scipy is xyzw too
    q_scipy *= np.sign(q_scipy[:, 3:])
    np.testing.assert_allclose(quat.reshape(-1, 4).numpy(), q_scipy, atol=1e-9)
    torch.testing.assert_close(rotations.quat_xyzw_to_mat(quat * 3.0), mat)
    # numpy helpers keep float32
    m32 = rotations.np_aa_to_mat(aa.numpy().astype(np.float32))
    assert m32.dtype == np.float32
    np.testing.assert_allclose(rotations.np_mat_to_aa(m32), aa.numpy(), atol=1e-5)


def test_yaw_matrix_and_yaw_of():
    yaws = np.array([-3.0, -1.0, 0.0, 0.5, 2.5])
    mats = rotations.yaw_matrix(yaws)
    np.testing.assert_allclose(mats, Rotation.from_euler("z", yaws[:, None]).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(rotations.yaw_of(mats), yaws, atol=1e-12)
    tilted = mats @ Rotation.from_euler("y", 0.4).as_matrix()  # pitch does not change the heading
    np.testing.assert_allclose(rotations.yaw_of(tilted), yaws, atol=1e-12)
    torch.testing.assert_close(rotations.yaw_of(rotations.yaw_matrix(torch.tensor(yaws))), torch.tensor(yaws))


def test_slerp_resample_is_geodesic_not_axis_angle_average():
    times = np.array([0.0, 1.0, 3.0])
    r = np.array([[np.pi / 2, 0.0, 0.0], [0.0, np.pi / 2, 0.0], [0.0, 0.0, 0.3]])
    new_times = np.array([-1.0, 0.5, 1.0, 2.0, 5.0])
    out = slerp_out = rotations.slerp_resample(times, r, new_times)
    ref = Slerp(times, Rotation.from_rotvec(r))(np.clip(new_times, 0.0, 3.0))
    np.testing.assert_allclose(Rotation.from_rotvec(out).as_matrix(), ref.as_matrix(), atol=1e-10)
    np.testing.assert_allclose(out[0], r[0], atol=1e-12)  # clamped at the ends
    np.testing.assert_allclose(out[-1], r[-1], atol=1e-12)
    # the geodesic midpoint is equidistant (half the angle) from both ends, unlike the axis-angle average
    mid = Rotation.from_rotvec(slerp_out[1])
    d0 = (mid * Rotation.from_rotvec(r[0]).inv()).magnitude()
    d1 = (mid * Rotation.from_rotvec(r[1]).inv()).magnitude()
    total = (Rotation.from_rotvec(r[1]) * Rotation.from_rotvec(r[0]).inv()).magnitude()
    assert d0 == pytest.approx(total / 2) and d1 == pytest.approx(total / 2)
    average = Rotation.from_rotvec((r[0] + r[1]) / 2)
    assert (average * mid.inv()).magnitude() > 0.05
    # extra trailing dims, e.g. (T, 23, 3)
    many = np.stack([r, r[::-1]], axis=1)
    out2 = rotations.slerp_resample(times, many, new_times)
    assert out2.shape == (5, 2, 3)
    np.testing.assert_allclose(out2[:, 0], out, atol=1e-12)


def test_slerp_takes_the_short_way_round():
    r = np.array([[0.0, 0.0, np.pi - 0.1], [0.0, 0.0, -(np.pi - 0.1)]])  # 0.2 rad apart across +-pi
    out = rotations.slerp_resample([0.0, 1.0], r, [0.5])
    assert abs(abs(out[0, 2]) - np.pi) < 1e-9


# ---- frames ------------------------------------------------------------------------------------------------------


def test_canonical_frame_heading_and_origin():
    pos = np.array([1.0, 2.0, 1.6])
    q = Rotation.from_euler("ZY", [0.7, 0.4]).as_quat()  # yaw 0.7, pitched down 0.4 (positive about y)
    R, origin = frames.canonical_frame(pos, q)
    np.testing.assert_allclose(R, rotations.yaw_matrix(0.7), atol=1e-12)
    np.testing.assert_array_equal(origin, pos)
    floor = frames.points_to_canonical(np.array([1.0, 2.0, 0.0]), R, origin)
    np.testing.assert_allclose(floor, [0.0, 0.0, -1.6], atol=1e-12)
    pts = np.random.default_rng(4).normal(size=(7, 3))
    np.testing.assert_allclose(frames.points_to_world(frames.points_to_canonical(pts, R, origin), R, origin), pts)
    ahead = frames.points_to_canonical(pos + [np.cos(0.7), np.sin(0.7), 0.0], R, origin)
    np.testing.assert_allclose(ahead, [1.0, 0.0, 0.0], atol=1e-12)


def test_head_from_headset_inverts_headset_pose_from_head():
    rng = np.random.default_rng(2)
    head = rng.normal(size=(5, 3))
    rot = Rotation.random(5, random_state=3).as_matrix()
    cam_pos, cam_quat = frames.headset_pose_from_head(head, rot)
    np.testing.assert_allclose(frames.head_from_headset(cam_pos, cam_quat), head, atol=1e-9)
    assert np.linalg.norm(cam_pos - head, axis=-1).min() > 0.1  # the offset is not zero


def test_canonical_frame_looking_straight_down_or_up():
    down = Rotation.from_euler("ZY", [0.7, np.pi / 2]).as_quat()  # x axis = -z; the top of the head points forward
    R, _ = frames.canonical_frame(np.zeros(3), down)
    np.testing.assert_allclose(R, rotations.yaw_matrix(0.7), atol=1e-9)
    up = Rotation.from_euler("ZY", [0.7, -np.pi / 2]).as_quat()
    R, _ = frames.canonical_frame(np.zeros(3), up)
    np.testing.assert_allclose(R, rotations.yaw_matrix(0.7), atol=1e-9)


@pytest.mark.parametrize("model", [fk.BuiltinSkeleton(), OffsetSkeleton()], ids=["builtin", "pelvis_offset"])
def test_sequence_to_frame_is_a_rigid_map_of_the_joints(model):
    rng = np.random.default_rng(5)
    seq = random_sequence(rng)
    R = Rotation.from_rotvec([0.3, -0.5, 1.1]).as_matrix()
    t = np.array([0.5, -2.0, 1.0])
    moved = frames.sequence_to_frame(seq, R, t, body_model=model)
    j, _ = fk.sequence_joints(seq, model)
    j2, rots2 = fk.sequence_joints(moved, model)
    np.testing.assert_allclose(j2, j @ R.T + t, atol=2e-5)
    _, rots = fk.sequence_joints(seq, model)
    np.testing.assert_allclose(rots2, R @ rots, atol=2e-5)
    np.testing.assert_array_equal(moved.body_pose, seq.body_pose)
    back = frames.sequence_to_frame(moved, *frames.invert_rigid(R, t), body_model=model)
    np.testing.assert_allclose(back.transl, seq.transl, atol=2e-5)
    np.testing.assert_allclose(rotations.np_aa_to_mat(back.global_orient), rotations.np_aa_to_mat(seq.global_orient),
                               atol=2e-5)


def test_pelvis_offset_matters():
    seq = random_sequence(np.random.default_rng(6))
    R, t = rotations.yaw_matrix(1.0), np.zeros(3)
    model = OffsetSkeleton()
    wrong = frames.sequence_to_frame(seq, R, t)  # ignores J0
    j_wrong, _ = fk.sequence_joints(wrong, model)
    j, _ = fk.sequence_joints(seq, model)
    assert np.abs(j_wrong - j @ R.T).max() > 0.1


def test_headset_pose_for_an_upright_person_facing_x():
    seq = SmplSequence.zeros(1)
    seq.global_orient[0] = upright_orient(0.0)
    seq.transl[0] = [0.0, 0.0, 0.93]
    joints, rots = fk.sequence_joints(seq)
    pos, quat = frames.headset_pose_from_head(joints[0, H["head"]], rots[0, H["head"]])
    cam = Rotation.from_quat(quat).as_matrix()
    np.testing.assert_allclose(cam[:, 0], [1, 0, 0], atol=1e-6)  # looking along +x
    np.testing.assert_allclose(cam[:, 1], [0, 1, 0], atol=1e-6)  # left = +y
    np.testing.assert_allclose(cam[:, 2], [0, 0, 1], atol=1e-6)  # up
    np.testing.assert_allclose(pos, joints[0, H["head"]] + [0.09, 0.0, 0.07], atol=1e-6)
    # batched, and a person facing world -y (yaw -90 deg) looks along -y
    seq.global_orient[0] = upright_orient(-np.pi / 2)
    joints, rots = fk.sequence_joints(seq)
    pos2, quat2 = frames.headset_pose_from_head(np.stack([joints[0, 15]] * 2), np.stack([rots[0, 15]] * 2))
    assert pos2.shape == (2, 3) and quat2.shape == (2, 4)
    np.testing.assert_allclose(Rotation.from_quat(quat2[1]).as_matrix()[:, 0], [0, -1, 0], atol=1e-6)
    R, _ = frames.canonical_frame(pos2[0], quat2[0])
    np.testing.assert_allclose(R, rotations.yaw_matrix(-np.pi / 2), atol=1e-6)


def test_sequence_index_arrays_masks_and_concat():
    rng = np.random.default_rng(3)
    seq = SmplSequence(rng.normal(size=(5, 3)), rng.normal(size=(5, 23, 3)), rng.normal(size=(5, 3)),
                       betas=np.arange(10), gender="female")  # fmt: skip
    picked = seq[np.array([4, 0, 2])]
    np.testing.assert_array_equal(picked.transl, seq.transl[[4, 0, 2]])
    assert picked.gender == "female" and len(seq[np.array([True, False, True, False, False])]) == 2
    with pytest.raises(IndexError):
        seq[np.ones(4, bool)]
    with pytest.raises(TypeError):
        seq[np.array([0.5])]
    back = SmplSequence.concat([seq[0:2], seq[2:5]])
    np.testing.assert_array_equal(back.body_pose, seq.body_pose)
    np.testing.assert_array_equal(back.betas, seq.betas)
    with pytest.raises(ValueError):
        SmplSequence.concat([])
