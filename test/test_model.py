"""Model pieces: features, VAE / denoiser shapes from config, the diffusers schedule, checkpoints, the Estimator."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from seeme_ros.body.frames import sequence_to_frame
from seeme_ros.body.params import SmplSequence
from seeme_ros.body.rotations import np_aa_to_mat, np_mat_to_aa, np_mat_to_quat_xyzw, np_quat_xyzw_to_mat, yaw_matrix
from seeme_ros.model import ModelConfig, SeeMe, count_parameters
from seeme_ros.model.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from seeme_ros.model.denoiser import ConditionInputs, DenoiserConfig
from seeme_ros.model.diffusion import DiffusionConfig, LatentDiffusion
from seeme_ros.model.estimator import Estimator
from seeme_ros.model.features import FeatureCodec, FeatureConfig
from seeme_ros.model.scene_encoder import SceneEncoderConfig
from seeme_ros.model.vae import VAEConfig
from seeme_ros.window import WindowConfig, make_window, window_to_world

F = 8


def tiny_config(rotation="6d", camera=False) -> ModelConfig:
    return ModelConfig(
        window=WindowConfig(frames=F, scene_points=32, use_camera_trajectory=camera),
        features=FeatureConfig(rotation=rotation),
        vae=VAEConfig(latent_dim=16, latent_tokens=1, d_model=32, layers=1, heads=2, ff_dim=64, dropout=0.0),
        denoiser=DenoiserConfig(d_model=32, layers=2, heads=2, ff_dim=64, dropout=0.0),
        scene_encoder=SceneEncoderConfig(hidden=(16, 32)),
        diffusion=DiffusionConfig(),
    )


def random_params(rng, shape=(F,)):
    orient = np_mat_to_aa(yaw_matrix(rng.uniform(-3, 3, shape)) @ np_aa_to_mat(np.array([np.pi / 2, 0, 0])))
    return (
        torch.tensor(orient, dtype=torch.float32),
        torch.tensor(rng.normal(0, 0.4, shape + (23, 3)), dtype=torch.float32),
        torch.tensor(rng.normal(0, 1, shape + (3,)), dtype=torch.float32),
    )


@pytest.mark.parametrize("rotation,dim", [("axis_angle", 75), ("6d", 147)])
def test_feature_round_trip(rotation, dim):
    codec = FeatureCodec(FeatureConfig(rotation=rotation))
    go, bp, tr = random_params(np.random.default_rng(0), (3, F))
    feat = codec.encode(go, bp, tr)
    assert feat.shape == (3, F, dim) and codec.dim == dim
    go2, bp2, tr2 = codec.decode(feat)
    rm = lambda x: torch.as_tensor(np_aa_to_mat(x.double().numpy()))  # noqa: E731
    torch.testing.assert_close(rm(go2), rm(go), atol=1e-5, rtol=0)
    torch.testing.assert_close(rm(bp2), rm(bp), atol=1e-5, rtol=0)
    torch.testing.assert_close(tr2, tr)


def test_sizes_come_from_config():
    cfg = tiny_config()
    m = SeeMe(cfg)
    assert len(m.vae.encoder.blocks) == 1 and len(m.vae.decoder.blocks) == 1
    assert len(m.denoiser.blocks.blocks) == 2
    assert m.vae.in_proj.weight.shape == (32, 147)
    big = replace(cfg, vae=replace(cfg.vae, layers=3, d_model=64), denoiser=replace(cfg.denoiser, layers=4))
    m2 = SeeMe(big)
    assert len(m2.vae.encoder.blocks) == 3 and len(m2.denoiser.blocks.blocks) == 4
    assert count_parameters(m2.vae) > count_parameters(m.vae)
    with pytest.raises(ValueError, match="divisible"):
        VAEConfig(d_model=30, heads=4)
    patched = SeeMe(replace(cfg, vae=replace(cfg.vae, frame_patch=2)))
    assert patched.vae.tokens == F // 2 and patched.vae.in_proj.weight.shape == (32, 2 * 147)
    rec, mu, _ = patched.vae(torch.randn(3, F, 147))
    assert rec.shape == (3, F, 147) and mu.shape == (3, 1, 16)
    with pytest.raises(ValueError, match="multiple of vae.frame_patch"):
        SeeMe(replace(cfg, vae=replace(cfg.vae, frame_patch=3)))


def test_vae_and_denoiser_shapes_and_null_tokens():
    torch.manual_seed(0)
    cfg = tiny_config(camera=True)
    m = SeeMe(cfg).eval()
    x = torch.randn(5, F, m.codec.dim)
    rec, mu, logvar = m.vae(x)
    assert rec.shape == x.shape and mu.shape == (5, 1, 16) and logvar.shape == (5, 1, 16)
    cond = ConditionInputs(interactee=torch.randn(5, 1, 16), scene=torch.randn(5, 32, 3), camera=torch.randn(5, F, 9))
    tokens = m.denoiser.encode_conditions(cond, 5)
    assert tokens.shape == (5, 1 + 1 + 1, 32)
    null = m.denoiser.encode_conditions(ConditionInputs(), 5)
    keep = {k: torch.tensor([True, False, True, False, True]) for k in ("interactee", "scene", "camera")}
    mixed = m.denoiser.encode_conditions(replace(cond, keep=keep), 5)
    torch.testing.assert_close(mixed[1], null[1])  # dropped sample == null tokens
    torch.testing.assert_close(mixed[0], tokens[0])
    torch.nn.init.normal_(m.denoiser.out_proj.weight)  # zero-initialised head: make the output depend on its input
    eps = m.denoiser(torch.randn(5, 1, 16), torch.tensor([0, 10, 100, 500, 999]), tokens)
    assert eps.shape == (5, 1, 16)
    assert not torch.allclose(eps, m.denoiser(torch.randn(5, 1, 16), torch.tensor(3), null))


def test_denoiser_skip_is_the_gaussian_optimal_noise_estimate():
    cfg = tiny_config()
    m = SeeMe(cfg).eval()  # the output head starts at zero: only the skip path acts
    ab = LatentDiffusion(cfg.diffusion).ddpm.alphas_cumprod
    z = torch.randn(4, 1, 16)
    t = torch.tensor([0, 100, 500, 999])
    tokens = m.denoiser.encode_conditions(ConditionInputs(), 4)
    expected = (1 - ab[t]).sqrt().view(4, 1, 1) * z
    torch.testing.assert_close(m.denoiser(z, t, tokens), expected)


def test_ddim_schedule_matches_settings():
    diff = LatentDiffusion(DiffusionConfig())
    ab = diff.ddpm.alphas_cumprod.double()
    betas = torch.linspace(0.00085**0.5, 0.012**0.5, 1000, dtype=torch.float64) ** 2  # scaled_linear
    torch.testing.assert_close(ab, torch.cumprod(1 - betas, 0), rtol=1e-5, atol=1e-7, check_dtype=False)
    ts = diff.timesteps(20)
    assert ts.tolist() == list(range(951, 0, -50))  # "leading" spacing, steps_offset 1
    assert diff.timesteps(20, strength=0.5).tolist() == list(range(451, 0, -50))
    # with the exact noise prediction, deterministic DDIM recovers x0 from pure noise in 20 steps
    gen = torch.Generator().manual_seed(0)
    x0 = torch.randn(4, 1, 8, generator=gen)
    noise = torch.randn(4, 1, 8, generator=gen)
    abf = diff.ddim.alphas_cumprod

    def oracle(x, t):
        a = abf[t]
        return (x - a.sqrt() * x0) / (1 - a).sqrt()

    out = diff.sample(oracle, noise, 20)
    torch.testing.assert_close(out, x0, atol=1e-4, rtol=1e-4)
    warm = diff.sample(oracle, noise, 20, warm_start=x0, strength=0.3)
    torch.testing.assert_close(warm, x0, atol=1e-4, rtol=1e-4)
    t0 = diff.timesteps(20, 0.3)[0]
    manual = diff.add_noise(x0, noise, t0.expand(4))
    torch.testing.assert_close(manual, abf[t0].sqrt() * x0 + (1 - abf[t0]).sqrt() * noise)


def _fitted_model(cfg, seed=0):
    torch.manual_seed(seed)
    m = SeeMe(cfg)
    rng = np.random.default_rng(seed)
    go, bp, tr = random_params(rng, (16, F))
    m.feat_norm.fit(m.codec.encode(go, bp, tr))
    torch.nn.init.normal_(m.denoiser.out_proj.weight, std=0.05)
    return m.eval()


def test_checkpoint_round_trip_and_errors(tmp_path):
    cfg = tiny_config()
    m = _fitted_model(cfg)
    with torch.no_grad():
        m.latent_std.fill_(2.5)
    d = save_checkpoint(tmp_path / "ck", m, {"note": "test"})
    m2, meta = load_checkpoint(d)
    assert meta["stage"] == "full" and meta["note"] == "test"
    for k, v in m.state_dict().items():
        torch.testing.assert_close(m2.state_dict()[k], v)
    assert float(m2.latent_std) == 2.5
    assert m2.cfg == cfg

    vae_only = save_checkpoint(tmp_path / "vae", SeeMe(cfg, with_denoiser=False), {})
    with pytest.raises(CheckpointError, match="only a VAE"):
        load_checkpoint(vae_only)
    assert load_checkpoint(vae_only, require_denoiser=False)[0].denoiser is None

    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope")
    (tmp_path / "ck" / "stats.safetensors").rename(tmp_path / "stats.bak")
    with pytest.raises(CheckpointError, match="missing.*stats.safetensors"):
        load_checkpoint(d)
    (tmp_path / "stats.bak").rename(tmp_path / "ck" / "stats.safetensors")

    w = tmp_path / "ck" / "model.safetensors"
    data = w.read_bytes()
    w.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated or corrupt"):
        load_checkpoint(d)
    w.write_bytes(data)

    c = tmp_path / "ck" / "config.json"
    conf = json.loads(c.read_text())
    conf["vae"]["ff_dim"] = 128
    c.write_text(json.dumps(conf))
    with pytest.raises(CheckpointError, match="wrong shapes"):
        load_checkpoint(d)
    conf["vae"]["ff_dmi"] = 1
    c.write_text(json.dumps(conf))
    with pytest.raises(CheckpointError, match="unknown key"):
        load_checkpoint(d)
    c.write_text(json.dumps(conf)[:40])
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_checkpoint(d)


def _world_inputs(rng, frames=F):
    cam_pos = np.array([1.0, 2.0, 1.6]) + np.cumsum(rng.normal(0, 0.02, (frames, 3)), 0)
    cam_quat = np_mat_to_quat_xyzw(yaw_matrix(0.7 + np.linspace(0, 0.2, frames)))
    go, bp, tr = (x.numpy() for x in random_params(rng, (frames,)))
    inter = SmplSequence(go, bp, tr * 0.1 + [2.5, 2.0, 0.9], rng.normal(0, 1, 10))
    scene = rng.uniform(-4, 4, (400, 3)) + [1.0, 2.0, 0.0]
    return cam_pos, cam_quat, inter, scene


def test_estimator_outputs_and_determinism():
    cfg = tiny_config()
    est = Estimator(_fitted_model(cfg))
    rng = np.random.default_rng(1)
    cam_pos, cam_quat, inter, scene = _world_inputs(rng)
    win = make_window(cam_pos, cam_quat, inter, scene, cfg.window, np.random.default_rng(0))
    a = est.estimate(win, num_samples=3, steps=5, seed=7)
    b = est.estimate(win, num_samples=3, steps=5, seed=7)
    c = est.estimate(win, num_samples=3, steps=5, seed=8)
    assert a.samples.global_orient.shape == (3, F, 3) and a.samples.body_pose.shape == (3, F, 23, 3)
    assert a.joints.shape == (3, F, 24, 3) and a.mean_joints.shape == (F, 24, 3) and a.joint_std.shape == (F, 24)
    assert a.latent.shape == (3, 16) and len(a.mean) == F and a.used_interactee and a.used_scene
    np.testing.assert_array_equal(a.joints, b.joints)
    assert not np.allclose(a.joints, c.joints)
    np.testing.assert_allclose(a.mean.transl, a.samples.transl.mean(0), atol=1e-6)
    one = est.estimate(win, num_samples=1, steps=5, seed=7, use_scene=False, use_interactee=False)
    assert one.joint_std.shape == (0, 24) and not one.used_scene and not one.used_interactee
    one_root = np_aa_to_mat(one.samples.global_orient[0])
    np.testing.assert_allclose(np_aa_to_mat(one.mean.global_orient), one_root, atol=1e-5)
    guided = est.estimate(win, num_samples=2, steps=5, seed=7, guidance=2.0)
    assert guided.joints.shape == (2, F, 24, 3)
    warm_latent = est.encode_motion(one.mean)
    assert warm_latent.shape == (16,)
    warm = est.estimate(win, num_samples=2, steps=10, seed=3, warm_start=warm_latent, warm_strength=0.3)
    assert np.isfinite(warm.joints).all()


def test_full_pipeline_is_equivariant_to_world_yaw_and_translation():
    cfg = tiny_config()
    est = Estimator(_fitted_model(cfg, seed=2))
    rng = np.random.default_rng(3)
    cam_pos, cam_quat, inter, scene = _world_inputs(rng)

    def world_estimate(cp, cq, it, sc):
        win = make_window(cp, cq, it, sc, cfg.window, np.random.default_rng(11))
        e = est.estimate(win, num_samples=2, steps=6, seed=5)
        return window_to_world(e.mean, win)

    Rw, tw = yaw_matrix(-2.1), np.array([-4.0, 9.0, 0.3])
    base = world_estimate(cam_pos, cam_quat, inter, scene)
    moved = world_estimate(
        cam_pos @ Rw.T + tw,
        np_mat_to_quat_xyzw(Rw[None] @ np_quat_xyzw_to_mat(cam_quat)),
        sequence_to_frame(inter, Rw, tw),
        scene @ Rw.T + tw,
    )
    expected = sequence_to_frame(base, Rw, tw)
    np.testing.assert_allclose(moved.transl, expected.transl, atol=2e-4)
    np.testing.assert_allclose(np_aa_to_mat(moved.global_orient), np_aa_to_mat(expected.global_orient), atol=2e-4)
    np.testing.assert_allclose(np_aa_to_mat(moved.body_pose), np_aa_to_mat(base.body_pose), atol=2e-4)


def test_shipped_checkpoint_loads_and_matches_default_config():
    est = Estimator.from_checkpoint()  # the package ships it: a missing checkpoint must fail, not skip
    assert est.cfg == ModelConfig.load("default")  # the shipped weights were trained with config/model/default.yaml
    assert est.metadata["stage"] == "full"
    rng = np.random.default_rng(0)
    cam_pos, cam_quat, inter, scene = _world_inputs(rng, est.window_cfg.frames)
    win = make_window(cam_pos, cam_quat, inter, scene, est.window_cfg, rng)
    out = est.estimate(win, num_samples=2, steps=5, seed=0)
    assert out.joints.shape == (2, est.window_cfg.frames, 24, 3) and np.isfinite(out.joints).all()
    assert out.used_interactee and out.used_scene


def test_shipped_camera_checkpoint_uses_the_headset_trajectory():
    """checkpoints/camera: default_camera.yaml (the headset trajectory as a third condition); the trajectory given to
    the model changes the estimate."""
    from seeme_ros.model.checkpoint import DEFAULT_CHECKPOINT

    est = Estimator.from_checkpoint(DEFAULT_CHECKPOINT.parent / "camera")
    assert est.cfg == ModelConfig.load("model/default_camera") and est.window_cfg.use_camera_trajectory
    rng = np.random.default_rng(1)
    cam_pos, cam_quat, inter, scene = _world_inputs(rng, est.window_cfg.frames)
    win = make_window(cam_pos, cam_quat, inter, scene, est.window_cfg, rng)
    walked = cam_pos + np.linspace(0.0, 1.5, len(cam_pos))[:, None] * np.array([1.0, 0.0, 0.0])
    win_walk = make_window(walked, cam_quat, inter, scene, est.window_cfg, np.random.default_rng(1))
    still, moving = (est.estimate(w, num_samples=1, steps=5, seed=0) for w in (win, win_walk))
    assert np.isfinite(moving.joints).all()
    travel = lambda e: np.linalg.norm(e.mean.transl[-1, :2] - e.mean.transl[0, :2])  # noqa: E731
    assert travel(moving) > travel(still) + 0.5  # the estimate follows the walking headset
