"""Few-step sampling: the numpy sampler (model/sampling.py) against diffusers' DDIM, and consistency distillation
(train/distill.py) from the shipped checkpoint into a student the estimator samples transparently."""

import numpy as np
import pytest
import torch

from seeme_ros.cli import train as train_cli
from seeme_ros.model.checkpoint import DEFAULT_CHECKPOINT, checkpoint_id, load_checkpoint
from seeme_ros.model.denoiser import ConditionInputs
from seeme_ros.model.diffusion import DiffusionConfig, LatentDiffusion
from seeme_ros.model.estimator import Estimator
from seeme_ros.model.sampling import NumpySampler, consistency_boundary, lcm_timesteps
from seeme_ros.train.distill import DistillConfig, student_from_teacher


@pytest.mark.parametrize("eta,strength", [(0.0, 1.0), (0.0, 0.4), (0.5, 1.0)])
def test_numpy_ddim_matches_diffusers(eta, strength):
    cfg = DiffusionConfig(eta=eta)
    diff, sampler = LatentDiffusion(cfg), NumpySampler(cfg)
    torch.manual_seed(0)
    x0 = torch.randn(3, 1, 8)
    oracle = lambda x, t: (x - diff.ddpm.alphas_cumprod[t].sqrt() * 0.7 * x0) / (1 - diff.ddpm.alphas_cumprod[t]).sqrt()  # noqa: E731
    noise = torch.randn(3, 1, 8)
    warm = x0 if strength < 1 else None
    ref = diff.sample(oracle, noise, 10, warm_start=warm, strength=strength, generator=torch.Generator().manual_seed(4))
    got = sampler.run(
        lambda x, t: oracle(torch.from_numpy(x), torch.tensor(t)).numpy(),
        noise.numpy(),
        10,
        warm_start=None if warm is None else warm.numpy(),
        strength=strength,
        generator=torch.Generator().manual_seed(4),
    )
    np.testing.assert_allclose(got, ref.numpy(), atol=2e-5)


def test_consistency_schedule():
    cfg = DiffusionConfig(sampler="lcm", lcm_origin_steps=50)
    assert list(lcm_timesteps(cfg, 1)) == [999]
    assert list(lcm_timesteps(cfg, 2)) == [999, 499]
    assert list(lcm_timesteps(cfg, 4)) == [999, 759, 499, 259]
    c_skip, c_out = consistency_boundary(0)
    assert c_skip == 1.0 and c_out == 0.0  # f(x, 0) = x
    assert consistency_boundary(999)[1] > 0.999
    with pytest.raises(ValueError, match="1..50 steps"):
        lcm_timesteps(cfg, 51)


def test_fresh_student_is_its_teacher_for_any_guidance():
    teacher, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    student = student_from_teacher(teacher, DistillConfig()).eval()
    assert student.cfg.denoiser.guidance_embedding and student.cfg.diffusion.sampler == "lcm"
    torch.manual_seed(0)
    z, t = torch.randn(4, 1, 128), torch.tensor([999, 500, 20, 0])
    with torch.no_grad():
        tok = teacher.denoiser.encode_conditions(ConditionInputs(), 4)
        ref = teacher.denoiser(z, t, tok)
        for w in (1.0, 3.0):
            torch.testing.assert_close(student.denoiser(z, t, tok, torch.full((4,), w)), ref)
    with pytest.raises(ValueError, match="guidance scale as an input"):
        student.denoiser(z, t, tok)


def test_distill_command_ships_a_student_the_estimator_samples(tmp_path, capsys):
    out = tmp_path / "lcm"
    rc = train_cli.main(["distill", "--out", str(out), "--steps", "8", "--episodes", "2", "--batch-size", "16",
                         "--threads", "1", "--no-progress"])  # fmt: skip
    assert rc == 0
    assert "done: 8 steps" in capsys.readouterr().out
    est = Estimator.from_checkpoint(out)
    assert est.consistency and est.cfg.diffusion.sample_steps == DistillConfig().sample_steps
    meta = est.metadata
    assert meta["teacher"]["checkpoint_id"] == checkpoint_id(DEFAULT_CHECKPOINT) and meta["step"] == 8
    assert (out / "log.csv").read_text().count("\n") >= 2
    teacher = Estimator.from_checkpoint()
    from test_engine import _window

    win = _window(est)
    one = est.estimate(win, num_samples=4, steps=1, guidance=3.0, seed=0)
    two = est.estimate(win, num_samples=4, steps=0, guidance=3.0, seed=0)  # the checkpoint's own steps (2)
    assert np.isfinite(one.joints).all() and np.isfinite(two.joints).all()
    assert np.abs(one.joints - two.joints).max() > 1e-4
    # the guidance scale is a network input now (one batch), and it changes the estimate
    g1 = est.estimate(win, num_samples=2, steps=2, guidance=1.0, seed=0)
    g4 = est.estimate(win, num_samples=2, steps=2, guidance=4.0, seed=0)
    assert np.abs(g1.latent - g4.latent).max() > 1e-5
    # the student started from the teacher: with one step it is close to the teacher's one-step DDIM estimate
    t1 = teacher.estimate(win, num_samples=4, steps=1, guidance=3.0, seed=0)
    assert np.abs(one.mean_joints - t1.mean_joints).mean() < 0.05
    onnx = Estimator.from_checkpoint(out, engine="onnx", onnx_cache=tmp_path / "onnx")
    assert onnx.engine == "onnx"
    np.testing.assert_allclose(onnx.estimate(win, num_samples=4, steps=2, guidance=3.0).joints,
                               est.estimate(win, num_samples=4, steps=2, guidance=3.0).joints, atol=1e-4)  # fmt: skip


def test_distill_rejects_a_bad_teacher(tmp_path, capsys):
    rc = train_cli.main(["distill", "--out", str(tmp_path / "o"), "--teacher", str(tmp_path / "missing")])
    assert rc == 2 and "checkpoint directory not found" in capsys.readouterr().err


@pytest.mark.parametrize("student,teacher", [("default_lcm", "default"), ("camera_lcm", "real_camera_commercial")])
def test_shipped_distilled_checkpoint(student, teacher):
    """checkpoints/default_lcm (of checkpoints/default) and camera_lcm (of real_camera_commercial, headset-trajectory
    conditioning): consistency students sampled in their own few steps, with their teacher's data licences."""
    d, t = DEFAULT_CHECKPOINT.parent / student, DEFAULT_CHECKPOINT.parent / teacher
    est = Estimator.from_checkpoint(d)
    assert est.consistency and est.cfg.denoiser.guidance_embedding
    assert est.metadata["teacher"]["checkpoint_id"] == checkpoint_id(t)
    teacher_model, teacher_meta = load_checkpoint(t)
    teacher_cfg = teacher_model.cfg
    assert est.cfg.vae == teacher_cfg.vae and est.cfg.window == teacher_cfg.window  # same VAE and windows
    if "data_licences" in teacher_meta:
        assert est.metadata["data_licences"] == teacher_meta["data_licences"]
    assert sum(p.stat().st_size for p in d.iterdir()) < 8_000_000
    from test_engine import _window

    out = est.estimate(_window(est), num_samples=4, guidance=3.0, seed=0)  # steps: the checkpoint's own
    assert np.isfinite(out.joints).all() and out.used_interactee and out.used_scene
    assert out.joint_std.shape == (est.window_cfg.frames, 24)
