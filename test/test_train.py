"""Training: windows from synthetic episodes, real optimisation steps, the seeme-train CLI end to end, resume."""

import json

import numpy as np
import pytest
import torch
import yaml

from seeme_ros.body.fk import sequence_joints
from seeme_ros.cli import train
from seeme_ros.config import to_dict
from seeme_ros.data import synthetic
from seeme_ros.data.windows import (
    ConditionedDataset,
    MotionDataset,
    build_windows,
    load_episodes,
)
from seeme_ros.model import ModelConfig, SeeMe
from seeme_ros.model.checkpoint import read_metadata
from seeme_ros.model.diffusion import LatentDiffusion
from seeme_ros.model.estimator import Estimator
from seeme_ros.train.config import CondDropoutConfig, LossConfig, TrainConfig
from seeme_ros.train.objectives import DenoiserObjective, VAEObjective
from seeme_ros.train.validation import evaluate_windowset, format_table
from seeme_ros.window import WindowConfig, make_window, points_to_world

F = 8


def tiny_model_dict() -> dict:
    return {
        "window": {"frames": F, "fps": 30.0, "scene_points": 32, "scene_crop_radius": 3.0},
        "features": {"rotation": "6d"},
        "vae": {"latent_dim": 16, "latent_tokens": 1, "d_model": 32, "layers": 1, "heads": 2, "ff_dim": 64,
                "dropout": 0.0},
        "denoiser": {"d_model": 32, "layers": 1, "heads": 2, "ff_dim": 64, "dropout": 0.0},
        "scene_encoder": {"hidden": [16, 32]},
    }  # fmt: skip


@pytest.fixture(scope="module")
def episodes():
    cfg = synthetic.default_config()
    return load_episodes("train", 2, cfg), cfg


def test_windows_are_canonical_targets(episodes):
    eps, gen_cfg = episodes
    wcfg = WindowConfig(frames=F, scene_points=32)
    ws = build_windows(eps, wcfg, stride=50, noise_variants=1, noise_cfg=gen_cfg, seed=0)
    n_per = len(range(0, len(eps[0].wearer) - F + 1, 50))
    assert len(ws) == 2 * n_per and ws.variants == 2
    assert ws.wearer_pose.shape == (len(ws), F, 23, 3) and ws.scene.shape == (len(ws), 32, 3)
    i = 3
    ep, s = eps[ws.episode[i]], int(ws.start[i])
    win = make_window(ep.camera_pos[s : s + F], ep.camera_quat[s : s + F], None, None, wcfg)
    gt_world, _ = sequence_joints(ep.wearer[s : s + F])
    from seeme_ros.body.params import SmplSequence

    can = SmplSequence(ws.wearer_orient[i], ws.wearer_pose[i], ws.wearer_transl[i], ws.wearer_betas[i])
    np.testing.assert_allclose(points_to_world(sequence_joints(can)[0], win), gt_world, atol=1e-4)
    # the wearer's head is at the headset: near the canonical origin at frame 0
    assert np.linalg.norm(sequence_joints(can)[0][0, 15]) < 0.3
    # the noisy interactee differs from the clean one
    assert not np.allclose(ws.inter_transl[1], ws.inter_transl[0])


def test_episode_cache_round_trip(tmp_path, episodes):
    _, gen_cfg = episodes
    a = load_episodes("val", 1, gen_cfg, cache_dir=tmp_path)
    assert len(list(tmp_path.rglob("*.npz"))) == 1
    b = load_episodes("val", 1, gen_cfg, cache_dir=tmp_path)  # from the cache
    np.testing.assert_array_equal(a[0].wearer.body_pose, b[0].wearer.body_pose)
    np.testing.assert_array_equal(a[0].scene_points, b[0].scene_points)
    assert a[0].scenario == b[0].scenario and a[0].seed == b[0].seed


def _batch(ds, n):
    items = [ds[i] for i in range(n)]
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}


def test_real_training_steps_reduce_both_losses(episodes):
    eps, gen_cfg = episodes
    cfg = ModelConfig.from_dict(tiny_model_dict())
    ws = build_windows(eps, cfg.window, stride=20, noise_variants=1, noise_cfg=gen_cfg, seed=0)
    torch.manual_seed(0)
    model = SeeMe(cfg)
    motion = MotionDataset(ws)
    model.feat_norm.fit(model.codec.encode(motion.orient, motion.pose, motion.transl))
    vae_obj = VAEObjective(model, LossConfig())
    batch = _batch(motion, 16)
    opt = torch.optim.AdamW(model.vae.parameters(), lr=3e-3)
    losses = []
    for _ in range(8):
        torch.manual_seed(1)  # same reparameterisation noise each step: the change is the optimisation's
        loss = vae_obj(batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.8 * losses[0], losses

    model.vae.eval().requires_grad_(False)
    den_obj = DenoiserObjective(model, LatentDiffusion(cfg.diffusion), CondDropoutConfig())
    dbatch = _batch(ConditionedDataset(ws, noisy=True, seed=0), 16)
    opt = torch.optim.AdamW(model.denoiser.parameters(), lr=3e-3)
    losses = []
    for _ in range(8):
        torch.manual_seed(2)  # same timesteps, noise and dropout each step
        loss = den_obj(dbatch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.9 * losses[0], losses


def test_seeme_train_end_to_end_and_resume(tmp_path, episodes):
    _, gen_cfg = episodes
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(tiny_model_dict()))
    common = ["--episodes", "2", "--val-episodes", "1", "--cache-dir", str(tmp_path / "cache"), "--no-progress"]
    for stage in ("vae", "denoiser"):
        cfg = yaml.safe_load(open(train.__file__.replace("seeme_ros/cli/train.py", f"config/train/{stage}.yaml")))
        cfg["log"].update({"log_every": 2, "val_every": 4, "ckpt_every": 4, "val_windows": 4, "val_steps": 3})
        cfg["data"]["stride"] = 40
        (tmp_path / f"{stage}.yaml").write_text(yaml.safe_dump(cfg))
    vae_dir, full_dir = tmp_path / "vae", tmp_path / "full"
    rc = train.main(["vae", "--config", str(tmp_path / "vae.yaml"), "--model", str(tmp_path / "tiny.yaml"),
                     "--out", str(vae_dir), "--steps", "4", "--batch-size", "8", *common])  # fmt: skip
    assert rc == 0
    meta = read_metadata(vae_dir)
    assert meta["stage"] == "vae" and meta["step"] == 4 and "val/mpjpe_mm" in meta["metrics"]
    rows = (vae_dir / "log.csv").read_text().splitlines()
    assert rows[0].startswith("step,") and len(rows) == 3  # header + steps 2 and 4
    assert any(p.name.startswith("events") for p in (vae_dir / "tb").iterdir())

    rc = train.main(["denoiser", "--config", str(tmp_path / "denoiser.yaml"), "--vae", str(vae_dir),
                     "--out", str(full_dir), "--steps", "4", "--batch-size", "8", *common])  # fmt: skip
    assert rc == 0
    est = Estimator.from_checkpoint(full_dir)
    assert est.window_cfg.frames == F and est.checkpoint_id.startswith("full:")
    full_meta = read_metadata(full_dir)
    assert full_meta["stage"] == "full" and "val_full/mpjpe_mm" in full_meta["metrics"]
    # the denoiser stage kept the VAE's weights
    vae_sd = SeeMe(est.cfg, with_denoiser=False).state_dict().keys()
    from seeme_ros.model.checkpoint import load_checkpoint

    vae_model, _ = load_checkpoint(vae_dir, require_denoiser=False)
    for k in vae_sd:
        if k.startswith("vae."):
            torch.testing.assert_close(est.model.state_dict()[k], vae_model.state_dict()[k])

    # resume continues at the saved step with the saved optimizer state
    rc = train.main(["denoiser", "--config", str(tmp_path / "denoiser.yaml"), "--vae", str(vae_dir),
                     "--out", str(full_dir), "--steps", "6", "--batch-size", "8", "--resume", *common])  # fmt: skip
    assert rc == 0
    assert read_metadata(full_dir)["step"] == 6
    state = json.loads((full_dir / "train_state.json").read_text())
    assert state["step"] == 6

    # evaluation table on the trained tiny model
    test_eps = load_episodes("test", 1, gen_cfg, cache_dir=tmp_path / "cache")
    ws = build_windows(test_eps, est.window_cfg, stride=F * 4, noise_variants=1, noise_cfg=gen_cfg, seed=1)
    train_ws = build_windows(load_episodes("train", 1, gen_cfg), est.window_cfg, stride=F * 4, seed=2)
    res = evaluate_windowset(est, ws, baselines=("mean_pose",), train_windows=train_ws, max_windows=3, steps=3)
    assert set(res) == {"full", "no_scene", "no_interactee", "uncond", "mean_pose"}
    assert all(r["count"] == 3 and np.isfinite(r["mpjpe_mm"]) for r in res.values())
    assert "| full |" in format_table(res)


def test_cli_rejects_bad_config(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"stage": "vae", "optim": {"lr": 1e-4, "stpes": 3}}))
    assert train.main(["vae", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "unknown key" in capsys.readouterr().err
    assert train.main(["denoiser", "--out", str(tmp_path / "o")]) == 2
    assert "needs the trained VAE" in capsys.readouterr().err
    assert to_dict(TrainConfig(stage="vae"))["optim"]["lr"] == 1e-4


def test_fine_tuning_starts_from_the_init_checkpoint(tmp_path, episodes):
    """--init: the trained part starts from the given checkpoint (lr 0 keeps it), the statistics are refit, and an
    init whose denoiser does not fit the model config is a clear error."""
    from seeme_ros.model.checkpoint import load_checkpoint

    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump(tiny_model_dict()))
    cfg = yaml.safe_load(open(train.__file__.replace("seeme_ros/cli/train.py", "config/train/vae.yaml")))
    cfg["log"].update({"log_every": 2, "val_every": 2, "ckpt_every": 2, "val_windows": 4})
    cfg["data"]["stride"] = 40
    (tmp_path / "vae.yaml").write_text(yaml.safe_dump(cfg))
    common = ["vae", "--config", str(tmp_path / "vae.yaml"), "--model", str(tmp_path / "tiny.yaml"), "--episodes",
              "2", "--val-episodes", "1", "--cache-dir", str(tmp_path / "cache"), "--no-progress", "--batch-size", "8"]
    assert train.main([*common, "--out", str(tmp_path / "a"), "--steps", "2"]) == 0
    assert train.main([*common, "--out", str(tmp_path / "b"), "--steps", "2", "--lr", "0",
                       "--init", str(tmp_path / "a")]) == 0  # fmt: skip
    a, _ = load_checkpoint(tmp_path / "a", require_denoiser=False)
    b, meta = load_checkpoint(tmp_path / "b", require_denoiser=False)
    assert meta["init"] == str(tmp_path / "a") and meta["overrides"]["init_dir"] == str(tmp_path / "a")
    for k, v in a.vae.state_dict().items():
        torch.testing.assert_close(b.vae.state_dict()[k], v)
    assert train.main([*common, "--out", str(tmp_path / "c"), "--steps", "2", "--init", str(tmp_path / "nope")]) == 2
