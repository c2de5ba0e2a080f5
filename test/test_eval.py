"""seeme-eval: the stream-driven runner, evaluation bags, the CLI (synthetic, bags, BVH) and the report."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from seeme_ros.body.fk import sequence_joints
from seeme_ros.body.params import SmplSequence
from seeme_ros.cli import convert as convert_cli
from seeme_ros.cli import eval as eval_cli
from seeme_ros.data import bvh, synthetic
from seeme_ros.data.windows import EpisodeArrays
from seeme_ros.eval import bagio, runner
from seeme_ros.eval import inputs as ei
from seeme_ros.live.settings import LiveSettings
from seeme_ros.metrics import window_metrics

F = 16
CMU = Path("/work/shared/data/cmu-interaction")



def StreamConfig(**kw) -> LiveSettings:  # noqa: N802 - reads like the settings class it builds
    """Stream settings as the offline evaluation uses them: every frame published by a window that saw it."""
    kw.setdefault("between_frames", "window")
    return LiveSettings(**kw)

def tiny_checkpoint(directory: Path, frames: int = F, interactee_offset: int = 0, seed: int = 0,
                    camera: bool = False) -> Path:
    """A real checkpoint (seeme_ros.model) with small layers and untrained weights."""
    from seeme_ros.model import ModelConfig, SeeMe
    from seeme_ros.model.checkpoint import save_checkpoint
    from seeme_ros.model.denoiser import DenoiserConfig
    from seeme_ros.model.scene_encoder import SceneEncoderConfig
    from seeme_ros.model.vae import VAEConfig
    from seeme_ros.window import WindowConfig

    torch.manual_seed(seed)
    cfg = ModelConfig(
        window=WindowConfig(frames=frames, fps=30.0, scene_points=64, interactee_offset=interactee_offset,
                            use_camera_trajectory=camera),
        vae=VAEConfig(latent_dim=32, d_model=32, layers=1, heads=2, ff_dim=64, dropout=0.0),
        denoiser=DenoiserConfig(d_model=32, layers=1, heads=2, ff_dim=64, dropout=0.0),
        scene_encoder=SceneEncoderConfig(hidden=(16, 32)),
    )
    return save_checkpoint(directory, SeeMe(cfg), {"note": "untrained, for tests"})


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory) -> Path:
    torch.set_num_threads(1)
    return tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny")


@pytest.fixture(scope="module")
def estimator(ckpt):
    from seeme_ros.model.estimator import Estimator

    return Estimator.from_checkpoint(ckpt)


def short_episode(i: int = 0, frames: int = 100) -> EpisodeArrays:
    ep = synthetic.generate_episode(synthetic.split_seeds("test", i + 1)[-1])
    return EpisodeArrays(ep.fps, ep.wearer[:frames], ep.interactee[:frames], ep.camera_pos[:frames],
                         ep.camera_quat[:frames], ep.scene_points, ep.scenario, ep.seed)  # fmt: skip


def take(seq: SmplSequence, idx) -> SmplSequence:
    return SmplSequence(seq.global_orient[idx], seq.body_pose[idx], seq.transl[idx], seq.betas, seq.gender)


def test_windows_are_scored_against_the_ground_truth(estimator):
    inp = ei.from_episode(short_episode(0), interactee="clean")
    opts = runner.EvalOptions(steps=4)
    recs, st = runner.score_sequence(estimator, inp, "full", opts)
    # 100 frames, windows of 16 every 16 frames: 6 windows, the last 4 frames get no estimate
    assert (st.frames, st.model_windows, st.windows, st.frames_without_estimate) == (100, 6, 6, 4)
    assert st.frames_without_ground_truth == 0 and st.windows_skipped == 0
    # recompute window 1 by hand from the stream's published frames
    est, _ = runner.replay(estimator, inp, StreamConfig(stride=F, num_inference_steps=4))
    assert [f.stamp_ns for f in est] == list(inp.frame_stamps_ns[:96])
    block = est[F : 2 * F]
    gj, gr = sequence_joints(inp.gt)
    want = window_metrics(np.stack([f.joints for f in block]), gj[F : 2 * F],
                          np.stack([f.joint_rots[0] for f in block]), gr[F : 2 * F, 0], 30.0)  # fmt: skip
    assert recs[1].metrics == pytest.approx(want, rel=1e-6)
    assert recs[1].metrics["accel_mm_per_s2"] == pytest.approx(recs[1].metrics["accel_mm_per_frame2"] * 900.0)
    # the ground-truth shape drives forward kinematics (paper protocol), and is restored afterwards
    assert np.allclose(estimator.wearer_betas, 0.0)
    assert recs[0].breakdown["distance"] in ("<1", "1-2", ">2") and recs[0].breakdown["gaze30"] in ("yes", "no")
    assert recs[0].per_joint_mm.shape == (24,) and recs[0].per_frame_mpjpe_mm.shape == (F,)


def test_settings_switch_the_conditions_and_future_needs_an_offset_model(estimator, tmp_path):
    from seeme_ros.model.estimator import Estimator

    seqs = [ei.from_episode(short_episode(0), interactee="clean")]
    opts = runner.EvalOptions(steps=3)
    res = runner.evaluate(estimator, seqs, ("full", "no_interactee", "uncond", "future"), opts,
                          future_unavailable="no offset model")  # fmt: skip
    s = res.results["settings"]
    assert s["full"]["interactee_used_fraction"] == 1.0
    assert s["no_interactee"]["interactee_used_fraction"] == 0.0 and s["uncond"]["interactee_used_fraction"] == 0.0
    assert s["full"]["scene_used_fraction"] == 1.0 and s["no_interactee"]["scene_used_fraction"] == 1.0
    assert s["uncond"]["scene_used_fraction"] == 0.0
    assert s["full"]["conditions"] == {"interactee": True, "scene": True, "camera_trajectory": False}
    assert s["uncond"]["conditions"]["scene"] is False
    assert s["future"] == {"available": False, "reason": "no offset model"}
    assert res.results["breakdowns_setting"] == "full" and res.results["breakdowns"] == s["full"]["breakdowns"]
    fut = Estimator.from_checkpoint(tiny_checkpoint(tmp_path / "future", interactee_offset=6))
    res = runner.evaluate(estimator, seqs, ("full", "future"), opts, future_estimator=fut)
    f = res.results["settings"]["future"]
    assert f["available"] and f["windows"] == 6 and f["checkpoint"] == fut.checkpoint_id
    assert f["interactee_used_fraction"] == 1.0  # the replay looks ahead by the offset, so the future frames exist


def test_uncond_drops_the_headset_trajectory_as_in_training_validation():
    """One conditions table (conditions.py) for seeme-eval and training validation: 'uncond' nulls the interactee, the
    scene and, for a checkpoint trained with it (the shipped camera checkpoint), the headset trajectory; the switch
    reaches the model (an untrained model's zero-initialised output ignores every condition, so a trained one)."""
    from seeme_ros.conditions import CONDITIONS
    from seeme_ros.model.checkpoint import DEFAULT_CHECKPOINT
    from seeme_ros.model.estimator import Estimator

    cam = Estimator.from_checkpoint(DEFAULT_CHECKPOINT.parent / "camera")
    n = cam.window_cfg.frames
    inp = ei.from_episode(short_episode(0, frames=n), interactee="clean")
    opts = runner.EvalOptions(steps=2)
    s = runner.evaluate(cam, [inp], ("full", "uncond"), opts).results["settings"]
    assert s["full"]["conditions"] == {"interactee": True, "scene": True, "camera_trajectory": True}
    assert s["uncond"]["conditions"] == {"interactee": False, "scene": False, "camera_trajectory": False}
    assert CONDITIONS["uncond"].estimate_kwargs() == {"use_interactee": False, "use_scene": False, "use_camera": False}
    recs, _ = runner.score_sequence(cam, inp, "uncond", opts)
    gj, gr = sequence_joints(inp.gt)
    by_camera = {}
    for use_camera in (True, False):
        cfg = StreamConfig(stride=n, num_inference_steps=2, use_interactee=False, use_scene=False,
                           use_camera=use_camera)  # fmt: skip
        est, _ = runner.replay(cam, inp, cfg)
        by_camera[use_camera] = window_metrics(np.stack([f.joints for f in est]), gj[:n],
                                               np.stack([f.joint_rots[0] for f in est]), gr[:n, 0], 30.0)
    assert by_camera[True]["mpjpe_mm"] != pytest.approx(by_camera[False]["mpjpe_mm"], rel=1e-3)
    assert recs[0].metrics == pytest.approx(by_camera[False], rel=1e-6)


def test_best_of_k_is_the_per_window_oracle(estimator):
    inp = ei.from_episode(short_episode(1, frames=40), interactee="clean")
    recs, _ = runner.score_sequence(estimator, inp, "full", runner.EvalOptions(num_samples=3, steps=3))
    est, _ = runner.replay(estimator, inp, StreamConfig(stride=F, num_samples=3, num_inference_steps=3,
                                                        publish_samples=True))  # fmt: skip
    gj, gr = sequence_joints(inp.gt)
    per_sample = []
    for k in range(3):
        s = [f.samples for f in est[:F]]
        seq = SmplSequence(np.stack([x.global_orient[k] for x in s]), np.stack([x.body_pose[k] for x in s]),
                           np.stack([x.transl[k] for x in s]), inp.gt.betas)  # fmt: skip
        j, r = sequence_joints(seq)
        per_sample.append(window_metrics(j, gj[:F], r[:, 0], gr[:F, 0], 30.0)["mpjpe_mm"])
    assert recs[0].best_of_k["mpjpe_mm"] == pytest.approx(min(per_sample), rel=1e-6)
    assert recs[0].best_of_k["sample"] == int(np.argmin(per_sample))
    res = runner.evaluate(estimator, [inp], ("full",), runner.EvalOptions(num_samples=3, steps=3))
    b = res.results["settings"]["full"]["best_of_k"]
    assert b["oracle"] is True and b["k"] == 3 and b["selected_by"] == "mpjpe_mm" and b["windows"] == 2


def test_bag_round_trip_is_bit_identical_and_gaps_are_counted(estimator, tmp_path):
    inp = ei.from_episode(short_episode(2), interactee="noisy", noise_seed=3)
    opts = runner.EvalOptions(steps=3)
    direct = runner.evaluate(estimator, [inp], ("full", "uncond"), opts).results
    for storage in ("mcap", "sqlite3"):
        bagio.write_eval_bag(inp, tmp_path / storage, storage)
        back, summary = bagio.read_eval_bag(tmp_path / storage)
        assert summary.frames == 100 and summary.frames_without_ground_truth == 0 and not summary.rejected
        again = runner.evaluate(estimator, [back], ("full", "uncond"), opts).results
        assert again["settings"] == direct["settings"] and again["breakdowns"] == direct["breakdowns"]
    # gaps: no headset pose for frames 50-59 (the clock skips them), no ground truth for 20-29 and 32-46
    keep_pose = np.r_[0:50, 60:100]
    keep_gt = np.setdiff1d(np.arange(100), np.r_[20:30, 32:47])
    inp.pose_stamps_ns, inp.pose_pos, inp.pose_quat = (inp.pose_stamps_ns[keep_pose], inp.pose_pos[keep_pose],
                                                       inp.pose_quat[keep_pose])  # fmt: skip
    inp.gt_stamps_ns, inp.gt = inp.gt_stamps_ns[keep_gt], take(inp.gt, keep_gt)
    bagio.write_eval_bag(inp, tmp_path / "gaps")
    back, summary = bagio.read_eval_bag(tmp_path / "gaps")
    assert summary.frames == 90 and summary.frames_without_ground_truth == 25
    s = runner.evaluate(estimator, [back], ("full",), opts).results["settings"]["full"]
    # 90 frames -> 5 windows (80 frames) + 10 without an estimate; the window over frames 32-47 has 1 ground-truth
    # frame and cannot be scored; 25 estimated frames lack ground truth
    assert (s["frames"], s["frames_without_estimate"], s["frames_without_ground_truth"]) == (90, 10, 25)
    assert (s["model_windows"], s["windows"], s["windows_skipped"]) == (5, 4, 1)


def test_cli_synthetic_equals_cli_on_converted_bags(ckpt, tmp_path, capsys):
    common = ["--checkpoint", str(ckpt), "--settings", "full,no_scene,future", "--steps", "3", "--no-progress"]
    assert eval_cli.main(["--synthetic", "--split", "test", "--sequences", "2", "--seed", "5",
                          "--json", str(tmp_path / "syn.json"), "--out", str(tmp_path / "report"), *common]) == 0
    printed = capsys.readouterr().out
    assert "MPJPE mm" in printed and "mutual gaze within 30 deg" in printed and "future: unavailable" in printed
    assert convert_cli.main(["synthetic", "--split", "test", "--sequences", "2", "--seed", "5",
                             "--out", str(tmp_path / "bags")]) == 0  # fmt: skip
    bags = sorted(p for p in (tmp_path / "bags").iterdir() if p.is_dir())
    assert len(bags) == 2
    argv = [x for b in bags for x in ("--bag", str(b))]
    assert eval_cli.main([*argv, "--seed", "5", "--json", str(tmp_path / "bag.json"), *common]) == 0
    syn = json.loads((tmp_path / "syn.json").read_text())
    bag = json.loads((tmp_path / "bag.json").read_text())
    assert syn["settings"] == bag["settings"] and syn["breakdowns"] == bag["breakdowns"]
    full = syn["settings"]["full"]
    assert full["windows"] == 36 and set(full) >= {"mpjpe_mm", "pa_mpjpe_mm", "orientation_error", "translation_mm",
                                                  "accel_mm_per_frame2", "accel_mm_per_s2", "windows", "best_of_k"}
    assert set(syn["breakdowns"]) == {"distance", "gaze30", "gaze60"}
    assert set(syn["breakdowns"]["distance"]) == {"<1", "1-2", ">2"} and set(syn["breakdowns"]["gaze60"]) == {
        "yes", "no"}  # fmt: skip
    assert sum(v["windows"] for v in syn["breakdowns"]["distance"].values()) == full["windows"]
    assert syn["seed"] == 5 and syn["checkpoint"].startswith("tiny:")
    # the Markdown report and its plots
    rep = (tmp_path / "report" / "report.md").read_text()
    assert "## Breakdowns: full" in rep and "future: unavailable" in rep
    for png in ("error_vs_distance.png", "per_joint_error.png", "error_over_time.png"):
        data = (tmp_path / "report" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_bag_without_ground_truth_is_a_clear_error(ckpt, tmp_path, capsys):
    inp = ei.from_episode(short_episode(0, frames=20), interactee="clean")
    inp.gt_stamps_ns, inp.gt = inp.gt_stamps_ns[:0], take(inp.gt, slice(0, 0))
    bagio.write_eval_bag(inp, tmp_path / "nogt")
    assert eval_cli.main(["--bag", str(tmp_path / "nogt"), "--checkpoint", str(ckpt), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "no /wearer/ground_truth topic" in err and "/headset/pose" in err
    with pytest.raises(bagio.BagInputError, match="ground_truth"):
        bagio.read_eval_bag(tmp_path / "nogt")


def _bvh_pair(tmp_path: Path) -> tuple[Path, Path]:
    """Two people walking towards each other, as SMPL-skeleton BVH files in CMU units."""
    from scipy.spatial.transform import Rotation

    from seeme_ros.body import rotations, skeleton

    paths = []
    for name, x0, yaw, h in (("a", 0.0, 0.0, 1.80), ("b", 2.5, np.pi, 1.62)):
        n = 70
        t = np.arange(n) / 30.0
        base = Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix()
        orient = np.stack([Rotation.from_matrix(rotations.yaw_matrix(yaw + 0.2 + np.pi / 2) @ base).as_rotvec()] * n)
        body = np.zeros((n, 23, 3))
        body[:, 0, 0] = 0.3 * np.sin(2 * np.pi * t)  # left hip swings
        body[:, 1, 0] = -0.3 * np.sin(2 * np.pi * t)
        direction = 1.0 if yaw == 0.0 else -1.0
        transl = np.stack([x0 + direction * 0.3 * t, np.zeros(n), np.full(n, float(skeleton.pelvis_height(h)))], -1)
        seq = SmplSequence(orient, body, transl, skeleton.betas_for_height(h))
        p = tmp_path / f"{name}.bvh"
        p.write_text(bvh.smpl_to_bvh(seq, 30.0, scale=bvh.CMU_SCALE))
        paths.append(p)
    return paths[0], paths[1]


def test_bvh_pair_cli_and_bag_agree(ckpt, tmp_path, capsys):
    a, b = _bvh_pair(tmp_path)
    common = ["--checkpoint", str(ckpt), "--settings", "full,uncond", "--steps", "3", "--no-progress"]
    assert eval_cli.main(["--bvh", str(a), str(b), "--wearer", "B", "--json", str(tmp_path / "bvh.json"),
                          *common]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "BVH wearer (1.62 m)" in out and "IK residual" in out
    assert convert_cli.main(["bvh", str(a), str(b), "--wearer", "B", "--out", str(tmp_path / "bags")]) == 0
    bag = next(p for p in (tmp_path / "bags").iterdir() if p.is_dir())
    assert eval_cli.main(["--bag", str(bag), "--json", str(tmp_path / "bag.json"), *common]) == 0
    x = json.loads((tmp_path / "bvh.json").read_text())
    y = json.loads((tmp_path / "bag.json").read_text())
    assert x["settings"] == y["settings"]
    assert x["settings"]["full"]["windows"] == 4  # 69 motion frames (T-pose dropped) -> 4 windows of 16
    # the flat floor is in the bag and the headset rides on the wearer's head
    inputs, _ = bagio.read_eval_bag(bag)
    assert np.allclose(inputs.scene_points[:, 2], 0.0)
    head = sequence_joints(inputs.gt)[0][:, 15]
    assert np.linalg.norm(head - inputs.pose_pos, axis=1).max() < 0.15


@pytest.mark.skipif(not CMU.is_dir(), reason="CMU clips live in /work/shared/data/cmu-interaction (not in the repo)")
def test_cmu_pair_evaluates(ckpt, tmp_path, capsys):
    argv = ["--bvh", str(CMU / "18_01.bvh"), str(CMU / "19_01.bvh"), "--wearer", "B", "--checkpoint", str(ckpt),
            "--settings", "full", "--steps", "3", "--no-progress", "--json", str(tmp_path / "cmu.json")]
    assert eval_cli.main(argv) == 0
    doc = json.loads((tmp_path / "cmu.json").read_text())
    assert doc["settings"]["full"]["windows"] == 4 and doc["settings"]["full"]["frames"] == 76
    assert doc["breakdowns"]["distance"]["<1"]["windows"] + doc["breakdowns"]["distance"]["1-2"]["windows"] == 4


def test_mean_pose_baseline_a_runs_through_the_stream(estimator, capsys, ckpt, tmp_path):
    from seeme_ros.body.rotations import np_aa_to_mat
    from seeme_ros.eval.baselines import MeanPoseBaseline, _heading

    base = runner.fit_mean_pose(estimator.window_cfg, episodes=2)
    again = runner.fit_mean_pose(estimator.window_cfg, episodes=2)
    assert np.array_equal(base.body_pose, again.body_pose) and np.array_equal(base.offset, again.offset)
    assert isinstance(base, MeanPoseBaseline) and np.linalg.norm(base.offset) > 0.3  # people stand apart
    mp = runner.MeanPoseEstimator(base, estimator.window_cfg, estimator.body_model)
    inp = ei.from_episode(short_episode(0), interactee="clean")
    est, windows = runner.replay(mp, inp, StreamConfig(stride=F, warm_strength=0.0, head_anchor=False))  # its own
    assert windows == 6 and len(est) == 96
    # every frame: the mean body pose, the pelvis at the mean offset from the true interactee, facing it
    pose = np.stack([f.smpl.body_pose[0] for f in est])
    assert np.allclose(pose, base.body_pose[None].astype(np.float32), atol=1e-5)
    wearer = np.stack([f.smpl.transl[0] for f in est])
    inter = inp.inter_gt.transl[: len(est)]
    assert np.allclose(np.linalg.norm(wearer[:, :2] - inter[:, :2], axis=1), np.linalg.norm(base.offset), atol=1e-4)
    toward = inter[:, :2] - wearer[:, :2]
    heading = _heading(np.stack([np_aa_to_mat(f.smpl.global_orient[0].astype(np.float64)) for f in est]))
    resid = _heading(base.root_residual)
    err = np.angle(np.exp(1j * (heading - resid - np.arctan2(toward[:, 1], toward[:, 0]))))
    assert np.abs(err).max() < 1e-3
    # the runner scores it like a model setting and labels the baselines; without one it is unavailable
    res = runner.evaluate(estimator, [inp], ("uncond", "mean_pose"), runner.EvalOptions(steps=2, num_samples=2),
                          mean_pose=mp).results  # fmt: skip
    m = res["settings"]["mean_pose"]
    assert m["available"] and m["windows"] == 6 and m["best_of_k"] is None and m["baseline"] == "a"
    assert m["interactee_used_fraction"] == 1.0 and m["scene_used_fraction"] == 0.0
    assert res["settings"]["uncond"]["baseline"] == "b" and res["baselines"]["a"]["setting"] == "mean_pose"
    off = runner.evaluate(estimator, [inp], ("mean_pose",), runner.EvalOptions(steps=2)).results
    assert off["settings"]["mean_pose"] == {"available": False, "reason": "no mean_pose baseline given"}
    # the CLI's default settings hold both baselines
    assert eval_cli.main(["--synthetic", "--sequences", "1", "--checkpoint", str(ckpt), "--steps", "2",
                          "--mean-pose-episodes", "2", "--no-progress", "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    assert "mean_pose (baseline a)" in out and "uncond (baseline b)" in out and "future (baseline" not in out
    doc = json.loads((tmp_path / "r.json").read_text())
    assert list(doc["settings"]) == list(runner.SETTINGS) and not doc["settings"]["future"]["available"]
    assert doc["settings"]["mean_pose"]["checkpoint"] == "mean_pose:synthetic-train-2-episodes"


def test_continuity_options_act_on_overlapping_windows_only(ckpt, tmp_path):
    def run(name, *extra):
        argv = ["--synthetic", "--sequences", "1", "--checkpoint", str(ckpt), "--settings", "full", "--steps", "2",
                "--no-progress", "--json", str(tmp_path / f"{name}.json"), *extra]  # fmt: skip
        assert eval_cli.main(argv) == 0
        return json.loads((tmp_path / f"{name}.json").read_text())

    off = ["--warm-strength", "0", "--blend-frames", "0"]
    a, b = run("a"), run("b", *off)
    assert (a["warm_strength"], a["blend_frames"], b["warm_strength"], b["blend_frames"]) == (0.0, 4, 0.0, 0)
    assert a["settings"] == b["settings"]  # stride F: no overlap, nothing to warm-start or blend
    c, d = run("c", "--stride", "4"), run("d", "--stride", "4", *off)
    assert c["stride"] == 4 and c["settings"]["full"]["windows"] == d["settings"]["full"]["windows"]
    assert c["settings"]["full"]["accel_mm_per_frame2"] != d["settings"]["full"]["accel_mm_per_frame2"]
    with pytest.raises(SystemExit):
        eval_cli.parse_args(["--synthetic", "--warm-strength", "1.5"])
    # head anchoring moves the body, not its pose: translation changes, pelvis-aligned MPJPE does not
    e = run("e", "--head-anchor", "false")
    assert a["head_anchor"] is True and e["head_anchor"] is False
    fa, fe = a["settings"]["full"], e["settings"]["full"]
    assert fa["mpjpe_mm"] == pytest.approx(fe["mpjpe_mm"], abs=1e-3) and fa["translation_mm"] != fe["translation_mm"]
    with pytest.raises(SystemExit):
        eval_cli.parse_args(["--synthetic", "--head-anchor", "maybe"])
