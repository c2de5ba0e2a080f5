"""Inference engines (model/engine.py, model/onnx_engine.py) on the shipped checkpoint: the onnxruntime engine gives
the torch engine's estimate, its graphs are cached by fingerprint, and any export / load failure falls back to torch."""

import json
import os
import time
import warnings
from dataclasses import replace

import numpy as np
import pytest
import torch

from seeme_ros.body.fk import fk_numpy, sequence_joints
from seeme_ros.body.rotations import nearest_rotation, np_aa_to_mat
from seeme_ros.model.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
from seeme_ros.model.engine import polar, unconverged
from seeme_ros.model.estimator import Estimator
from seeme_ros.sim.world import random_window

pytest.importorskip("onnxruntime")


def _window(est, seed=0):
    return random_window(est.window_cfg, seed)


@pytest.fixture(scope="module")
def engines(tmp_path_factory):
    torch.set_num_threads(1)
    cache = tmp_path_factory.mktemp("onnx")
    eager = Estimator.from_checkpoint()
    onnx = Estimator.from_checkpoint(engine="onnx", onnx_cache=cache)
    assert onnx.engine == "onnx", onnx.engine_error
    return eager, onnx, cache


@pytest.mark.parametrize("K,steps,guidance,warm", [(1, 20, 1.0, False), (4, 4, 3.0, False), (3, 6, 2.0, True)])
def test_onnx_engine_gives_the_torch_estimate(engines, K, steps, guidance, warm):
    eager, onnx, _ = engines
    win = _window(eager)
    ws = eager.encode_motion(eager.estimate(win, steps=2).mean) if warm else None
    if warm:
        np.testing.assert_allclose(onnx.encode_motion(eager.estimate(win, steps=2).mean), ws, atol=1e-4)
    kw = dict(num_samples=K, steps=steps, guidance=guidance, seed=5, warm_start=ws, warm_strength=0.4)
    a, b = eager.estimate(win, **kw), onnx.estimate(win, **kw)
    assert a.engine == "torch" and b.engine == "onnx"
    np.testing.assert_allclose(b.latent, a.latent, atol=1e-4)
    np.testing.assert_allclose(b.joints, a.joints, atol=1e-4)
    np.testing.assert_allclose(b.mean_joints, a.mean_joints, atol=1e-4)
    np.testing.assert_allclose(b.mean.transl, a.mean.transl, atol=1e-5)
    np.testing.assert_allclose(np_aa_to_mat(b.mean.body_pose), np_aa_to_mat(a.mean.body_pose), atol=1e-4)
    # another seed is another estimate (the comparison is not vacuous)
    c = onnx.estimate(win, **{**kw, "seed": 6})
    assert np.abs(c.joints - b.joints).max() > 1e-3


def test_estimate_carries_fk_of_the_mean_and_reuses_condition_tokens(engines):
    _, onnx, _ = engines
    win = _window(onnx, seed=1)
    est = onnx.estimate(win, num_samples=4, steps=2, guidance=3.0, seed=0)
    # mean_joints / mean_rotations are FK of the published mean sequence (as the stream would compute them)
    j, r = sequence_joints(est.mean)
    np.testing.assert_allclose(est.mean_joints, j, atol=1e-4)
    np.testing.assert_allclose(est.mean_rotations, r, atol=1e-4)
    jk, _ = sequence_joints(est.samples.sequence(2))
    np.testing.assert_allclose(est.joints[2], jk, atol=1e-4)
    spread = np.sqrt(((est.joints - est.joints.mean(0)) ** 2).sum(-1).mean(0))
    np.testing.assert_allclose(est.joint_std, spread, atol=1e-5)
    # the same scene and interactee again: their tokens come from the cache, the estimate is unchanged
    hits, misses = onnx.tokens.hits, onnx.tokens.misses
    again = onnx.estimate(win, num_samples=4, steps=2, guidance=3.0, seed=0)
    assert onnx.tokens.hits == hits + 3 and onnx.tokens.misses == misses  # interactee motion, its tokens, scene
    np.testing.assert_array_equal(again.joints, est.joints)
    moved = onnx.estimate(replace(win, scene=win.scene + np.float32(0.01)), num_samples=4, steps=2, guidance=3.0)
    assert onnx.tokens.misses == misses + 1 and np.abs(moved.joints - est.joints).max() > 0


def test_mean_of_widely_spread_samples_is_the_svd_projection(engines):
    """Where the decoder graph's polar iteration does not converge (a mean of samples far apart), the published mean
    is the exact chordal mean (SVD projection), and the mean's FK follows it."""
    import roma

    eager, _, _ = engines
    torch.manual_seed(1)
    rot = roma.random_rotmat((3, 60, 24)).float().numpy()  # 3 unrelated samples
    tr = np.random.default_rng(0).normal(size=(3, 60, 3)).astype(np.float32)
    graph_mean = polar(torch.from_numpy(rot.mean(0))).numpy()
    assert unconverged(graph_mean).any()
    est = eager._package(rot, tr, graph_mean, np.zeros((3, 128), np.float32), {"interactee": 0, "scene": 0,
                         "camera": 0}, None)  # fmt: skip
    want = roma.special_procrustes(torch.from_numpy(rot.mean(0)).double()).numpy()
    got = np_aa_to_mat(np.concatenate([est.mean.global_orient[:, None], est.mean.body_pose], 1))
    np.testing.assert_allclose(got, want, atol=1e-4)
    j, r = sequence_joints(est.mean)
    np.testing.assert_allclose(est.mean_joints, j, atol=1e-4)
    np.testing.assert_allclose(est.mean_rotations, r, atol=1e-4)
    np.testing.assert_allclose(est.samples.body_pose, roma.rotmat_to_rotvec(torch.from_numpy(rot[:, :, 1:])).numpy(),
                               atol=1e-4)  # fmt: skip


def test_steps_zero_means_the_checkpoints_own(engines):
    eager, _, _ = engines
    win = _window(eager)
    S = eager.cfg.diffusion.sample_steps
    a = eager.estimate(win, num_samples=2, steps=0, seed=1)
    b = eager.estimate(win, num_samples=2, steps=None, seed=1)
    c = eager.estimate(win, num_samples=2, steps=S, seed=1)
    np.testing.assert_array_equal(a.joints, c.joints)
    np.testing.assert_array_equal(b.joints, c.joints)


def test_onnx_cache_is_reused_and_invalidated(engines, tmp_path):
    _, onnx, cache = engines
    manifest = json.loads((cache / "manifest.json").read_text())
    assert manifest["checkpoint_id"] == onnx.checkpoint_id and set(manifest["graphs"]) >= {"denoise", "decode"}
    stamps = {p.name: p.stat().st_mtime_ns for p in cache.glob("*.onnx")}
    t = time.perf_counter()
    again = Estimator.from_checkpoint(engine="onnx", onnx_cache=cache)
    assert again.engine == "onnx" and time.perf_counter() - t < 5
    assert {p.name: p.stat().st_mtime_ns for p in cache.glob("*.onnx")} == stamps  # loaded, not exported again
    # a damaged graph file is exported again; the estimate is still right
    (cache / "decode.onnx").write_bytes(b"\x00garbage")
    repaired = Estimator.from_checkpoint(engine="onnx", onnx_cache=cache)
    assert repaired.engine == "onnx" and (cache / "decode.onnx").stat().st_size > 1000
    # other weights under the same cache folder: the fingerprint differs, so everything is exported again
    model, meta = load_checkpoint(DEFAULT_CHECKPOINT)
    with torch.no_grad():
        model.denoiser.out_proj.bias.add_(0.1)
    changed = Estimator(model, meta, ckpt_id=onnx.checkpoint_id, engine="onnx", onnx_cache=cache)
    ref = Estimator(model, meta)
    win = _window(ref)
    np.testing.assert_allclose(changed.estimate(win, steps=3).joints, ref.estimate(win, steps=3).joints, atol=1e-4)
    assert json.loads((cache / "manifest.json").read_text())["fingerprint"] != manifest["fingerprint"]


def test_export_failure_falls_back_to_torch(tmp_path):
    blocker = tmp_path / "not_a_dir"
    blocker.write_text("a file where the cache folder should be")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est = Estimator.from_checkpoint(engine="onnx", onnx_cache=blocker / "sub")
    assert est.engine == "torch" and "ONNX export or load failed" in est.engine_error
    assert any("using the torch engine" in str(w.message) for w in caught)
    out = est.estimate(_window(est), num_samples=2, steps=2)
    assert np.isfinite(out.joints).all() and out.engine == "torch"
    with pytest.raises(ValueError, match="engine must be one of"):
        Estimator.from_checkpoint(engine="tensorrt")


def test_default_cache_folder_follows_xdg(monkeypatch, tmp_path):
    from seeme_ros.model import onnx_engine

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert onnx_engine.cache_root() == tmp_path / "seeme_ros" / "onnx"
    est = Estimator.from_checkpoint(engine="onnx")
    assert est.engine == "onnx"
    (folder,) = (tmp_path / "seeme_ros" / "onnx").iterdir()
    assert folder.name.startswith("default_") and folder.name.endswith(f"-e{onnx_engine.EXPORT_VERSION}")
    assert not any(p.suffix in (".pkl", ".pt", ".pth") for p in folder.iterdir())
    assert os.access(folder / "denoise.onnx", os.R_OK)


def test_numpy_rotation_helpers():
    import roma

    torch.manual_seed(0)
    base = roma.random_rotmat((60, 24))
    noisy = roma.special_procrustes(base[None] + 0.2 * torch.randn(5, 60, 24, 3, 3)).double().numpy()
    want = roma.special_procrustes(torch.from_numpy(noisy.mean(0))).numpy()
    got = polar(torch.from_numpy(noisy.mean(0)).float()).numpy()  # the decoder graph's (float32) projection
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert not unconverged(got).any()
    spread = roma.random_rotmat((4, 200)).double().numpy()  # means of random rotations: some do not converge
    bad = unconverged(polar(torch.from_numpy(spread.mean(0)).float()).numpy())
    assert bad.any() and not bad.all()
    exact = roma.special_procrustes(torch.from_numpy(spread.mean(0))).numpy()
    np.testing.assert_allclose(nearest_rotation(spread.mean(0)), exact, atol=1e-6)
    from seeme_ros.body.fk import BuiltinSkeleton

    sk = BuiltinSkeleton()
    aa = roma.rotmat_to_rotvec(torch.from_numpy(noisy[:2]))
    tr = torch.randn(2, 60, 3, dtype=torch.float64)
    betas = torch.randn(10, dtype=torch.float64)
    j, r = sk.forward(aa[..., 0, :], aa[..., 1:, :], tr, betas)
    jn, rn = fk_numpy(noisy[:2], tr.numpy(), sk.rest_joints(betas).numpy())
    np.testing.assert_allclose(jn, j.numpy(), atol=1e-6)  # j went through axis-angle and back
    np.testing.assert_allclose(rn, r.numpy(), atol=1e-6)
