"""EgoBody adapter on a tiny release-layout fixture that the test writes from a known two-person motion."""

import json
import os
import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from seeme_ros.body import fk, frames, rotations, skeleton
from seeme_ros.body.params import SmplSequence
from seeme_ros.data import egobody
from seeme_ros.window import WindowConfig

REC = "recording_20210907_S02_S01_01"
SCENE = "seminar_g110"
START, END = 100, 171  # 72 frames
M = egobody.Y_UP_TO_Z_UP


def person(n, seed, xy, heading, height) -> SmplSequence:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 30.0
    freq, phase = rng.uniform(0.3, 1.0, (1, 23, 3)), rng.uniform(0, 6, (1, 23, 3))
    body = 0.2 * np.sin(2 * np.pi * freq * t[:, None, None] + phase)
    base = Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix()
    h = heading + 0.2 * np.sin(t)
    orient = np.stack([Rotation.from_matrix(rotations.yaw_matrix(a + np.pi / 2) @ base).as_rotvec() for a in h])
    transl = np.stack([xy[0] + 0.2 * t, xy[1] + 0.05 * t, np.full(n, float(skeleton.pelvis_height(height)))], -1)
    return SmplSequence(orient, body, transl, skeleton.betas_for_height(height), "male" if seed % 2 else "female")


def take(seq: SmplSequence, mask) -> SmplSequence:
    return SmplSequence(seq.global_orient[mask], seq.body_pose[mask], seq.transl[mask], seq.betas, seq.gender)


def rigid(rng) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    T[:3, 3] = rng.uniform(-2, 2, 3)
    return T


def dump(path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        pickle.dump(obj, f, protocol=2)


def write_obj(path, verts, faces):
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def release(tmp_path_factory):
    """Write the release layout; return (root, truth) with the truth in a z-up world frame W."""
    import open3d as o3d

    root = tmp_path_factory.mktemp("egobody")
    rng = np.random.default_rng(7)
    n = END - START + 1
    wearer = person(n, 1, (0.0, 0.0), 0.3, 1.75)  # body_idx_0 = camera wearer (male)
    inter = person(n, 2, (1.4, 0.5), 0.3 + np.pi, 1.62)  # body_idx_1 = interactee (female)
    wj, wr = fk.sequence_joints(wearer)
    cam_pos, cam_quat = frames.headset_pose_from_head(wj[:, 15], wr[:, 15])
    # scene mesh (frame S, y up): a floor quad and a box, built in W (z up) and rotated into S
    floor = np.array([[-4, -4, 0], [4, -4, 0], [4, 4, 0], [-4, 4, 0]], float)
    box = np.array([[x, y, z] for x in (2.0, 2.6) for y in (-1.0, -0.4) for z in (0.0, 0.75)], float)
    verts_w = np.concatenate([floor, box])
    faces = [(0, 1, 2), (0, 2, 3)] + [(4 + a, 4 + b, 4 + c) for a, b, c in
                                      [(1, 3, 7), (1, 7, 5), (0, 4, 6), (0, 6, 2), (2, 6, 7), (2, 7, 3),
                                       (0, 1, 5), (0, 5, 4), (4, 5, 7), (4, 7, 6), (0, 2, 3), (0, 3, 1)]]  # fmt: skip
    write_obj(root / "scene_mesh" / SCENE / f"{SCENE}.obj", verts_w @ M, faces)  # p_S = M^T p_W
    T_SK = rigid(rng)  # master Kinect -> scene mesh
    K2H = rigid(rng)  # master Kinect -> HoloLens world
    T_WS = np.eye(4)
    T_WS[:3, :3] = M
    T_KW = np.linalg.inv(T_SK) @ np.linalg.inv(T_WS)  # W -> Kinect
    cal = root / "calibrations" / REC / "cal_trans"
    (cal / "kinect12_to_world").mkdir(parents=True)
    (cal / "kinect12_to_world" / f"{SCENE}.json").write_text(json.dumps({"trans": T_SK.tolist()}))
    (cal / "holo_to_kinect12.json").write_text(json.dumps({"trans": np.linalg.inv(K2H).tolist()}))
    # PV frames: frames 130..133 have no image (a gap in the headset stream); timestamps are HoloLens ticks
    date = "2021-09-07-155421"
    pv = root / "egocentric_color" / REC / date
    (pv / "PV").mkdir(parents=True)
    w2pv, names, visible = {}, [], []
    pv_lines = ["640.0,360.0,1280,720"]
    for i in range(n):
        fid = START + i
        ts = str(132754965775760726 + 333333 * i)
        if 130 <= fid <= 133:
            continue
        img = np.full((6, 8, 3), (40 + i) % 256, np.uint8)
        o3d.io.write_image(str(pv / "PV" / f"{ts}_frame_{fid:05d}.jpg"), o3d.geometry.Image(img))
        R_w_gl = rotations.np_quat_xyzw_to_mat(cam_quat[i]) @ egobody.HEADSET_IN_PV.T
        T_w_gl = np.eye(4)
        T_w_gl[:3, :3], T_w_gl[:3, 3] = R_w_gl, cam_pos[i]
        T_h_gl = K2H @ T_KW @ T_w_gl
        w2pv[ts] = np.linalg.inv(T_h_gl).astype(np.float32)
        pv_lines.append(",".join([ts, "600.0", "600.0"] + [f"{v:.9f}" for v in T_h_gl.ravel()]))
        names.append(f"egocentric_color/{REC}/{date}/PV/{ts}_frame_{fid:05d}.jpg")
        visible.append(not 150 <= fid <= 155)  # the interactee leaves the view for a moment
    (pv / f"{date}_pv.txt").write_text("\n".join(pv_lines) + "\n")
    np.savez(pv / "valid_frame.npz", imgname=np.array(names), valid=np.array(visible))
    dump(root / "transf_matrices_all_seqs.pkl",
         {REC: {"trans_kinect2holo": K2H.astype(np.float32), "trans_world2pv": w2pv}})  # fmt: skip
    # SMPL parameters in the Kinect frame, SMPL convention (pelvis = J0 + transl); wearer lacks frames 160..161
    for role, idx, seq in (("camera_wearer", 0, wearer), ("interactee", 1, inter)):
        seq_k = frames.sequence_to_frame(seq, T_KW[:3, :3], T_KW[:3, 3])
        for i in range(n):
            fid = START + i
            if role == "camera_wearer" and fid in (160, 161):
                continue
            dump(root / f"smpl_{role}_test" / REC / f"body_idx_{idx}" / "results" / f"frame_{fid:05d}" / "000.pkl", {
                "transl": (seq_k.transl[i] - egobody.SMPL_NEUTRAL_J0)[None].astype(np.float32),
                "global_orient": seq_k.global_orient[i][None].astype(np.float32),
                "body_pose": seq_k.body_pose[i].reshape(1, 69).astype(np.float32),
                "betas": seq.betas[None].astype(np.float32),
            })  # fmt: skip
    (root / "data_info_release.csv").write_text(
        "recording_name,start_frame,end_frame,body_idx_0,body_idx_1,body_idx_fpv,scene_name\n"
        f"{REC},{START},{END},0 male,1 female,1 female,{SCENE}\n"
        f"recording_20210911_S03_S08_01,0,10,0 female,1 male,0 female,{SCENE}\n"
    )
    (root / "data_splits.csv").write_text(f"train,val,test\nrecording_20210911_S03_S08_01,,{REC}\n")
    truth = {"wearer": wearer, "interactee": inter, "cam_pos": cam_pos, "cam_quat": cam_quat, "verts_w": verts_w}
    return root, truth


def test_release_index_and_splits(release):
    root, _ = release
    info = egobody.read_release_info(root)
    ri = info[REC]
    assert (ri.scene, ri.start_frame, ri.end_frame, ri.genders, ri.interactee_index, ri.split) == (
        SCENE, START, END, ("male", "female"), 1, "test")
    assert info["recording_20210911_S03_S08_01"].wearer_index == 1
    assert egobody.split_recordings(root, "test") == [REC]
    assert egobody.split_recordings(root, "val") == []
    with pytest.raises(ValueError, match="split"):
        egobody.split_recordings(root, "dev")


def test_sequence_matches_the_truth_in_the_first_camera_frame(release):
    root, truth = release
    seq = egobody.load_sequence(root, REC, num_scene_points=4000)
    n = END - START + 1
    keep = np.array([not 130 <= START + i <= 133 for i in range(n)])  # frames with a PV image
    assert len(seq) == keep.sum() == n - 4
    np.testing.assert_array_equal(seq.frame_ids, np.arange(START, END + 1)[keep])
    assert seq.fps == 30.0 and seq.stamps_ns[1] - seq.stamps_ns[0] == pytest.approx(1e9 / 30, abs=1)
    # the evaluation frame: origin at the first headset, x along its heading, z up
    Rc, oc = frames.canonical_frame(truth["cam_pos"][0], truth["cam_quat"][0])
    np.testing.assert_allclose(seq.camera_pos[0], 0.0, atol=1e-5)
    np.testing.assert_allclose(seq.camera_pos, frames.points_to_canonical(truth["cam_pos"][keep], Rc, oc), atol=1e-4)
    want_rot = Rc.T[None] @ rotations.np_quat_xyzw_to_mat(truth["cam_quat"][keep])
    got_rot = rotations.np_quat_xyzw_to_mat(seq.camera_quat.astype(np.float64))
    np.testing.assert_allclose(got_rot, want_rot, atol=1e-4)
    for name in ("wearer", "interactee"):
        want = frames.sequence_to_frame(take(truth[name], keep), Rc.T, -Rc.T @ oc)
        got = getattr(seq, name)
        wj, _ = fk.sequence_joints(want)
        gj, gr = fk.sequence_joints(got)
        valid = seq.wearer_valid if name == "wearer" else np.ones(len(seq), bool)
        np.testing.assert_allclose(gj[valid], wj[valid], atol=2e-4)
        np.testing.assert_allclose(got.betas, truth[name].betas, atol=1e-6)
    assert seq.wearer.gender == "male" and seq.interactee.gender == "female"
    # masks: the wearer lacks 160-161 (filled from the nearest frame), the interactee is out of view at 150-155
    np.testing.assert_array_equal(~seq.wearer_valid, np.isin(seq.frame_ids, [160, 161]))
    np.testing.assert_array_equal(~seq.interactee_valid, (seq.frame_ids >= 150) & (seq.frame_ids <= 155))
    k = int(np.flatnonzero(seq.frame_ids == 160)[0])
    np.testing.assert_allclose(seq.wearer.transl[k], seq.wearer.transl[k - 1])
    # the wearer's head sits behind the headset (the headset pose came from the head joint)
    head = fk.sequence_joints(seq.wearer)[0][:, 15]
    assert np.linalg.norm(head[seq.wearer_valid] - seq.camera_pos[seq.wearer_valid], axis=1).max() < 0.15
    # scene: on the mesh (floor z = 0 in W, box top at 0.75 m), moved into the same frame
    pts_w = frames.points_to_world(seq.scene_points, Rc.T.T, oc)  # back to W
    assert seq.scene_points.shape == (4000, 3) and seq.scene_points.dtype == np.float32
    assert np.abs(pts_w[:, 2]).min() < 1e-4 and pts_w[:, 2].max() == pytest.approx(0.75, abs=1e-3)
    assert np.all(pts_w[:, :2] >= -4 - 1e-4) and np.all(pts_w[:, :2] <= 4 + 1e-4)
    np.testing.assert_array_equal(egobody.load_sequence(root, REC, num_scene_points=4000).scene_points,
                                  seq.scene_points)  # seeded  # fmt: skip


def test_pv_txt_fallback_and_visible_only(release, tmp_path):
    root, _ = release
    seq = egobody.load_sequence(root, REC, num_scene_points=500, visible_only=False)
    assert seq.interactee_valid.all() and seq.interactee_has_params.all() and not seq.interactee_visible.all()
    # without transf_matrices_all_seqs.pkl the PV text file and holo_to_kinect12.json give the same camera
    alt = tmp_path / "release"
    alt.mkdir()
    for p in root.iterdir():
        if p.name != "transf_matrices_all_seqs.pkl":
            os.symlink(p, alt / p.name)
    seq2 = egobody.load_sequence(alt, REC, num_scene_points=500, visible_only=False)
    np.testing.assert_allclose(seq2.camera_pos, seq.camera_pos, atol=1e-4)
    np.testing.assert_allclose(seq2.wearer.transl, seq.wearer.transl, atol=1e-4)


def test_restricted_unpickler_refuses_code(tmp_path):
    ok = tmp_path / "ok.pkl"
    data = {"a": np.arange(3, dtype=np.float32), "b": [np.eye(2)], "c": np.float64(2.5)}
    for protocol in (2, 4, 5):
        with ok.open("wb") as f:
            pickle.dump(data, f, protocol=protocol)
        got = egobody.load_restricted_pickle(ok)
        np.testing.assert_array_equal(got["a"], data["a"]) and np.testing.assert_array_equal(got["b"][0], np.eye(2))
        assert got["c"] == 2.5

    class Evil:
        def __reduce__(self):
            return (os.system, ("touch " + str(tmp_path / "pwned"),))

    bad = tmp_path / "bad.pkl"
    with bad.open("wb") as f:
        pickle.dump({"transl": Evil()}, f)
    with pytest.raises(egobody.EgoBodyError, match="refusing to unpickle global"):
        egobody.load_restricted_pickle(bad)
    assert not (tmp_path / "pwned").exists()


def test_training_windows_like_the_synthetic_data(release):
    root, _ = release
    seqs = egobody.load_split(root, "test", num_scene_points=2000)
    cfg = WindowConfig(frames=12, fps=30.0, scene_points=256)
    ws = egobody.egobody_windows(seqs, cfg, stride=6)
    # gap-free runs of camera + both bodies: 100-129 (30), 134-149 (16), 156-159 (4, too short), 162-171 (10, too
    # short for 12): windows start every 6 frames -> 4 + 1
    runs = egobody.contiguous_segments(seqs[0], cfg.span)
    assert [len(r.wearer) for r in runs] == [30, 16]
    assert len(ws) == 5 and ws.wearer_orient.shape == (5, 12, 3) and ws.scene.shape == (5, 256, 3)
    assert ws.inter_present.all() and ws.has_scene.all()
    from seeme_ros.data.windows import ConditionedDataset, MotionDataset

    item = ConditionedDataset(ws, noisy=False)[0]
    assert item["orient"].shape == (12, 3) and item["scene"].shape == (256, 3)
    assert len(MotionDataset(ws)) == 10


def test_convert_and_eval_cli(release, tmp_path, capsys):
    """seeme-convert egobody writes one bag per recording; seeme-eval on it equals seeme-eval --egobody."""
    import torch

    from seeme_ros.cli import convert as convert_cli
    from seeme_ros.cli import eval as eval_cli
    from seeme_ros.eval import bagio
    from seeme_ros.model import ModelConfig, SeeMe
    from seeme_ros.model.checkpoint import save_checkpoint
    from seeme_ros.model.denoiser import DenoiserConfig
    from seeme_ros.model.scene_encoder import SceneEncoderConfig
    from seeme_ros.model.vae import VAEConfig

    root, _ = release
    torch.manual_seed(0)
    cfg = ModelConfig(
        window=WindowConfig(frames=12, fps=30.0, scene_points=64),
        vae=VAEConfig(latent_dim=32, d_model=32, layers=1, heads=2, ff_dim=64, dropout=0.0),
        denoiser=DenoiserConfig(d_model=32, layers=1, heads=2, ff_dim=64, dropout=0.0),
        scene_encoder=SceneEncoderConfig(hidden=(16, 32)),
    )
    ckpt = save_checkpoint(tmp_path / "ckpt", SeeMe(cfg), {"note": "untrained, for tests"})
    assert convert_cli.main(["egobody", str(root), "--split", "test", "--out", str(tmp_path / "bags"), "--images",
                             "--scene-points", "3000"]) == 0  # fmt: skip
    bag = tmp_path / "bags" / REC
    inputs, summary = bagio.read_eval_bag(bag)
    assert summary.clock == "/headset/image" and summary.frames == END - START + 1 - 4
    assert summary.frames_without_ground_truth == 2 and summary.interactee_samples == summary.frames - 6
    common = ["--checkpoint", str(ckpt), "--settings", "full,no_scene", "--steps", "3", "--no-progress"]
    assert eval_cli.main(["--egobody", str(root), "--split", "test", "--scene-points", "3000",
                          "--json", str(tmp_path / "ego.json"), *common]) == 0  # fmt: skip
    assert eval_cli.main(["--bag", str(bag), "--json", str(tmp_path / "bag.json"), *common]) == 0
    ego = json.loads((tmp_path / "ego.json").read_text())
    via_bag = json.loads((tmp_path / "bag.json").read_text())
    assert ego["settings"] == via_bag["settings"]
    full = ego["settings"]["full"]
    # 68 headset frames -> 5 windows of 12 (8 frames without an estimate); frames 160-161 have no wearer ground truth
    assert (full["frames"], full["frames_without_estimate"], full["frames_without_ground_truth"]) == (68, 8, 2)
    assert full["windows"] == 5 and full["interactee_used_fraction"] > 0.0  # the 6-frame gap is bridged (0.5 s)
    assert "2 estimated frames without ground truth" in capsys.readouterr().out
