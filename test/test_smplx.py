"""smplx-backed SMPL model, on small generated SMPL-format model files (plain numpy and chumpy, like official ones)."""

import pickle

import chumpy as ch
import numpy as np
import pytest
import scipy.sparse
import torch
from scipy.spatial.transform import Rotation

from seeme_ros.body import fk, frames
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.skeleton import PARENTS, rest_joints
from seeme_ros.body.smpl_model import SmplxBody

V = 150


def make_model_dict(seed: int = 0, use_chumpy: bool = False) -> dict:
    """A small but complete SMPL-format model: vertices scattered around the built-in rest joints."""
    rng = np.random.default_rng(seed)
    centres = rest_joints(1.7) + [0.0, -0.2, 0.0]  # like SMPL, the template's pelvis is not at the origin
    owner = np.arange(V) % 24
    v_template = centres[owner] + rng.normal(0, 0.03, (V, 3))
    j_reg = np.zeros((24, V))
    for j in range(24):
        idx = np.flatnonzero(owner == j)
        w = rng.uniform(0.5, 1.0, idx.size)
        j_reg[j, idx] = w / w.sum()
    weights = np.full((V, 24), 0.02)
    weights[np.arange(V), owner] = 1.0
    weights /= weights.sum(1, keepdims=True)
    shapedirs = rng.normal(0, 0.01, (V, 3, 10))
    posedirs = rng.normal(0, 0.005, (V, 3, 207))
    kintree = np.array([[4294967295] + list(PARENTS[1:]), list(range(24))], dtype=np.int64)
    wrap = ch.array if use_chumpy else np.asarray
    return {
        "v_template": wrap(v_template),
        "shapedirs": wrap(shapedirs),
        "posedirs": wrap(posedirs),
        "J_regressor": scipy.sparse.csc_matrix(j_reg),
        "J_regressor_prior": scipy.sparse.csc_matrix(j_reg),
        "weights": weights,
        "kintree_table": kintree,
        "f": rng.integers(0, V, (200, 3)).astype(np.uint32),
        "J": j_reg @ v_template,
        "bs_style": "lbs",
        "bs_type": "lrotmin",
        "vert_sym_idxs": np.arange(V),
    }


def write_model(path, **kwargs):
    with open(path, "wb") as f:
        pickle.dump(make_model_dict(**kwargs), f, protocol=2)
    return path


@pytest.fixture(params=[False, True], ids=["numpy", "chumpy"])
def model_file(request, tmp_path):
    return write_model(tmp_path / "basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl", use_chumpy=request.param)


def shaped_rest_joints(d: dict, betas: np.ndarray) -> np.ndarray:
    """Independent: the J regressor applied to the shaped template."""
    vt = np.asarray(d["v_template"]) + np.asarray(d["shapedirs"]) @ betas
    return d["J_regressor"].toarray() @ vt


def chain(local_rots: np.ndarray, rest: np.ndarray):
    """Independent numpy kinematic chain: root at rest[0]."""
    rots, joints = [local_rots[0]], [rest[0]]
    for j in range(1, 24):
        p = PARENTS[j]
        rots.append(rots[p] @ local_rots[j])
        joints.append(joints[p] + rots[p] @ (rest[j] - rest[p]))
    return np.stack(joints), np.stack(rots)


def test_rest_pose_joints_are_the_regressed_joints(model_file):
    model = fk.load_body_model(model_file)
    assert isinstance(model, SmplxBody)
    d = make_model_dict()
    transl = np.array([0.5, -0.1, 2.0])
    joints, rots = model.forward(torch.zeros(3), torch.zeros(23, 3), torch.tensor(transl, dtype=torch.float32),
                                 torch.zeros(10))
    assert joints.shape == (24, 3) and rots.shape == (24, 3, 3)
    np.testing.assert_allclose(joints.numpy(), d["J_regressor"].toarray() @ d["v_template"] + transl, atol=1e-5)
    np.testing.assert_allclose(model.pelvis_offset(np.zeros(10)), (d["J_regressor"].toarray() @ d["v_template"])[0],
                               atol=1e-6)


def test_posed_joints_match_an_independent_chain(model_file):
    model = fk.load_body_model(model_file)
    d = make_model_dict()
    rng = np.random.default_rng(1)
    betas = rng.normal(0, 1.0, 10)
    go, bp, tr = rng.normal(0, 0.8, 3), rng.normal(0, 0.4, (23, 3)), rng.normal(0, 1.0, 3)
    joints, rots = model.forward(*(torch.tensor(x, dtype=torch.float64) for x in (go, bp, tr, betas)))
    local = Rotation.from_rotvec(np.concatenate([go[None], bp])).as_matrix()
    ref_joints, ref_rots = chain(local, shaped_rest_joints(d, betas))
    np.testing.assert_allclose(joints.numpy(), ref_joints + tr, atol=1e-9)
    np.testing.assert_allclose(rots.numpy(), ref_rots, atol=1e-12)
    # pelvis = J0(betas) + transl, numpy and torch offsets agree
    j0 = model.pelvis_offset(betas)
    np.testing.assert_allclose(joints[0].numpy(), j0 + tr, atol=1e-9)
    np.testing.assert_allclose(model.pelvis_offset(torch.tensor(betas)).numpy(), j0, atol=1e-12)


def test_batched_gradients_and_rigid_map(tmp_path):
    model = fk.load_body_model(write_model(tmp_path / "SMPL_NEUTRAL.pkl"))
    rng = np.random.default_rng(2)
    go = torch.tensor(rng.normal(0, 0.5, (2, 3, 3)), dtype=torch.float32, requires_grad=True)
    bp = torch.tensor(rng.normal(0, 0.3, (2, 3, 23, 3)), dtype=torch.float32, requires_grad=True)
    tr = torch.zeros(2, 3, 3)
    betas = torch.tensor(rng.normal(0, 1, 10), dtype=torch.float32)
    joints, rots = model.forward(go, bp, tr, betas)
    assert joints.shape == (2, 3, 24, 3) and rots.shape == (2, 3, 24, 3, 3)
    j11, _ = model.forward(go[1, 1], bp[1, 1], tr[1, 1], betas)
    torch.testing.assert_close(joints[1, 1], j11)
    joints.sum().backward()
    assert go.grad.abs().sum() > 0 and bp.grad.abs().sum() > 0
    # sequence_to_frame moves the joints of the real model exactly by the rigid map (pelvis offset is nonzero)
    seq = SmplSequence(rng.normal(0, 1, (4, 3)), rng.normal(0, 0.3, (4, 23, 3)), rng.normal(0, 1, (4, 3)),
                       betas.numpy())
    assert np.linalg.norm(model.pelvis_offset(seq.betas)) > 0.1
    R, t = Rotation.from_rotvec([0.2, 0.4, -1.0]).as_matrix(), np.array([1.0, 2.0, -0.5])
    j, _ = fk.sequence_joints(seq, model)
    j2, _ = fk.sequence_joints(frames.sequence_to_frame(seq, R, t, model), model)
    np.testing.assert_allclose(j2, j @ R.T + t, atol=1e-4)


def test_folder_lookup_by_gender(tmp_path):
    write_model(tmp_path / "basicModel_f_lbs_10_207_0_v1.0.0.pkl", seed=3)
    model = fk.load_body_model(tmp_path, gender="female")
    assert model.path.name.startswith("basicModel_f")
    with pytest.raises(FileNotFoundError, match="male"):
        fk.load_body_model(tmp_path, gender="male")


def test_missing_and_malformed_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pkl"):
        SmplxBody(tmp_path / "nope.pkl")
    junk = tmp_path / "junk.pkl"
    junk.write_bytes(b"this is not a pickle")
    with pytest.raises(ValueError, match="junk.pkl"):
        SmplxBody(junk)
    d = make_model_dict()
    del d["J_regressor"]
    incomplete = tmp_path / "incomplete.pkl"
    incomplete.write_bytes(pickle.dumps(d))
    with pytest.raises(ValueError, match="incomplete.pkl.*J_regressor"):
        SmplxBody(incomplete)
    d = make_model_dict()
    d["posedirs"] = np.asarray(d["posedirs"])[:, :, :100]
    wrong = tmp_path / "wrong.pkl"
    wrong.write_bytes(pickle.dumps(d))
    with pytest.raises(ValueError, match="posedirs"):
        SmplxBody(wrong)
    not_dict = tmp_path / "list.pkl"
    not_dict.write_bytes(pickle.dumps([1, 2, 3]))
    with pytest.raises(ValueError, match="dict"):
        SmplxBody(not_dict)
