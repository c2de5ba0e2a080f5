"""Social world of real motion: synthetic episodes whose standing stretches are real clips (real samples)."""

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from seeme_ros.body import fk, frames, rotations
from seeme_ros.data import bvh, real_world, synthetic
from seeme_ros.data import motion_cache as mc

REAL = Path("/work/shared/data/real-motion")
pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason="real-motion samples live in /work/shared/data/real-motion")
SEED = 3  # approach + conversation: both people stand and talk for most of the episode


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A motion cache of real samples: ReActIdle 003 (cut to 13 s) and two Bandai gestures (respond, call)."""
    torch.set_num_threads(1)
    tmp = tmp_path_factory.mktemp("rw")
    src = tmp / "src"
    src.mkdir()
    lines = (REAL / "reactidle" / "003_genuine.bvh").read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().startswith("Frames:"))
    lines[k] = "Frames: 320"
    (src / "003_genuine.bvh").write_text("\n".join(lines[: k + 2 + 320]) + "\n")
    for name in ("respond", "call"):
        shutil.copy(REAL / "bandai" / f"dataset-1_{name}_normal_001.bvh", src)
    cfg = dataclasses.replace(mc.load_config(), ik_iterations=25, held_out=[])
    mc.convert_dir(src, tmp / "cache", cfg, workers=1, progress=False)
    return tmp / "cache", cfg


def test_library_reads_the_cache_by_kind(cache):
    root, cfg = cache
    lib = real_world.ClipLibrary.from_cache(root, "train", cfg)
    assert lib.count("idle") == 1 and lib.count("gesture") == 2
    assert real_world.ClipLibrary.from_cache(root, "held_out", cfg).clips == []


def test_standing_people_move_with_real_clips_and_keep_the_coupling(cache):
    root, cfg = cache
    lib = real_world.ClipLibrary.from_cache(root, "train", cfg)
    ep0 = synthetic.generate_episode(SEED)
    ep = real_world.real_motion_episode(SEED, lib)
    real = ep.frame_labels["real_motion"]
    assert real.shape == (ep.num_frames, 2) and real[:, 0].sum() > 60 and real[:, 1].sum() > 60
    clips = {c.clip: c for c in lib.clips}
    people = {"wearer": ep.wearer, "interactee": ep.interactee}
    n_checked = 0
    for seg in (s for s in ep.segments if s.label.startswith("real:")):
        cid, start = seg.label[5:].rsplit("@", 1)
        k = 0 if seg.actor == "wearer" else 1
        t = np.arange(seg.start, seg.stop)[real[seg.start:seg.stop, k]]
        want = clips[cid].seq.body_pose[int(start) + t - seg.start]
        np.testing.assert_array_equal(people[seg.actor].body_pose[t], want)  # the body motion is the real one
        n_checked += t.size
    assert n_checked == real.sum()
    # procedural where no real clip plays (walking in the approach): unchanged
    walk = ep.frame_labels["walking"][:, 0]
    np.testing.assert_array_equal(ep.wearer.body_pose[walk], ep0.wearer.body_pose[walk])
    # coupling from the synthetic plan: distance and facing kept, feet on the room's floor
    j0, r0 = fk.sequence_joints(ep0.wearer)
    i0, q0 = fk.sequence_joints(ep0.interactee)
    j1, r1 = fk.sequence_joints(ep.wearer)
    i1, q1 = fk.sequence_joints(ep.interactee)
    both = real.all(1)
    d0 = np.linalg.norm(j0[:, 0, :2] - i0[:, 0, :2], axis=1)
    d1 = np.linalg.norm(j1[:, 0, :2] - i1[:, 0, :2], axis=1)
    assert both.sum() > 30 and np.abs(d1 - d0)[both].max() < 0.12
    for a, b in ((r0, r1), (q0, q1)):
        cos = np.sum(a[both, 0, :2, 2] * b[both, 0, :2, 2], 1) / np.linalg.norm(a[both, 0, :2, 2], axis=1) / \
            np.linalg.norm(b[both, 0, :2, 2], axis=1)
        assert np.median(cos) > np.cos(np.radians(20))
    assert bvh.floor_height(j1[real[:, 0]], 1.7) == pytest.approx(ep.room.floor_z, abs=0.04)
    # the headset rides on the new head, with the synthetic tracking jitter
    p, q = frames.headset_pose_from_head(j1[:, 15], r1[:, 15])
    assert np.abs(ep.camera_pos - p).max() < 0.02
    rel = np.swapaxes(rotations.np_quat_xyzw_to_mat(q), -1, -2) @ rotations.np_quat_xyzw_to_mat(
        ep.camera_quat.astype(np.float64))
    assert np.degrees(np.linalg.norm(rotations.np_mat_to_aa(rel), axis=-1)).max() < 3.0
    again = real_world.real_motion_episode(SEED, lib)  # deterministic
    np.testing.assert_array_equal(again.wearer.body_pose, ep.wearer.body_pose)
    np.testing.assert_array_equal(again.camera_quat, ep.camera_quat)


def test_without_clips_the_episode_stays_procedural():
    ep0 = synthetic.generate_episode(SEED)
    ep = real_world.real_motion_episode(SEED, real_world.ClipLibrary([]))
    assert not ep.frame_labels["real_motion"].any()
    np.testing.assert_array_equal(ep.wearer.body_pose, ep0.wearer.body_pose)
    np.testing.assert_allclose(ep.camera_pos, ep0.camera_pos, atol=1e-5)


def test_training_mix_interleaves_real_episodes_and_never_uses_the_held_out_slice(cache, tmp_path):
    from seeme_ros.data.windows import RealMotionMix, is_real_index, load_episodes, real_motion_library

    root, _ = cache
    assert [k for k in range(6) if is_real_index(k, 0.5)] == [0, 2, 4]
    assert sum(is_real_index(k, 0.25) for k in range(400)) == 100 and not any(is_real_index(k, 0.0) for k in range(9))
    # config/data/real_motion.yaml holds out ReActIdle 003: the train library has the two Bandai gestures only
    mix = RealMotionMix(0.5, ("reactidle", "bandai"), str(root))
    lib, ids = real_motion_library(mix)
    assert sorted(ids) == ["bandai/dataset-1_call_normal_001", "bandai/dataset-1_respond_normal_001"]
    assert lib.count("idle") == 0 and lib.count("gesture") == 2
    held, held_ids = real_motion_library(mix, "held_out")
    assert held_ids == ["reactidle/003_genuine"] and held.count("idle") == 1
    with pytest.raises(ValueError, match="no usable train clip"):
        real_motion_library(RealMotionMix(0.5, ("reactidle",), str(root)))
    eps = load_episodes("train", 2, cache_dir=tmp_path, real=mix, library=lib)
    assert eps[0].scenario.endswith("+real") and not eps[1].scenario.endswith("+real")
    assert eps[0].frame_labels["real_motion"].any()  # real frames in the real episode
    again = load_episodes("train", 2, cache_dir=tmp_path, real=mix, library=lib)  # from the cache
    assert sorted(p.parent.name.split("-")[0] for p in tmp_path.rglob("*.npz")) == ["real", "synthetic"]
    np.testing.assert_array_equal(again[0].wearer.body_pose, eps[0].wearer.body_pose)
    np.testing.assert_array_equal(again[0].camera_pos, eps[0].camera_pos)
    assert again[0].scenario == eps[0].scenario


def test_seeme_eval_real_motion_scores_only_the_held_out_real_frames(cache, tmp_path, monkeypatch):
    """`seeme-eval --real-motion`: the real-motion world of the held-out clips (here ReActIdle 003), the wearer's
    ground truth on its real frames only."""
    import json

    from test_eval import tiny_checkpoint

    from seeme_ros.cli import eval as eval_cli
    from seeme_ros.data.windows import RealMotionMix, real_motion_library
    from seeme_ros.eval import inputs as ei

    root, _ = cache
    xdg = tmp_path / "xdg"
    (xdg / "seeme_ros").mkdir(parents=True)
    (xdg / "seeme_ros" / "motion").symlink_to(root)
    monkeypatch.setenv("XDG_CACHE_HOME", str(xdg))
    lib, _ = real_motion_library(RealMotionMix(1.0, ("reactidle",)), "held_out")
    ep = real_world.real_motion_episode(SEED, lib)
    inp = ei.from_real_episode(ep, "x")
    real = ep.frame_labels["real_motion"][:, 0]
    assert 0 < len(inp.gt_stamps_ns) == int(real.sum()) < len(ep.wearer)
    np.testing.assert_array_equal(inp.gt.body_pose, ep.wearer.body_pose[real])
    ckpt = tiny_checkpoint(tmp_path / "ckpt")
    out = tmp_path / "rm.json"
    argv = ["--real-motion", "--real-datasets", "reactidle", "--split", "test", "--sequences", "2",
            "--checkpoint", str(ckpt), "--settings", "full", "--steps", "2", "--no-progress", "--json", str(out)]
    assert eval_cli.main(argv) == 0
    doc = json.loads(out.read_text())
    full = doc["settings"]["full"]
    assert full["windows"] > 0 and full["frames_without_ground_truth"] > 0  # procedural frames are not scored
    assert any("held-out clips" in n and "2 of 2 episodes" in n for n in doc["notes"])
    assert eval_cli.main([*argv[:2], "bandai", *argv[3:]]) == 2  # no held-out Bandai clip in this cache


def test_distill_a_real_motion_teacher_on_its_mix(cache, tmp_path, monkeypatch, capsys):
    """`seeme-train distill --real-fraction --real-datasets`: a real distillation of the shipped real-motion camera
    teacher on a mix with real-motion episodes; the student keeps the camera conditioning and its metadata carries
    the teacher's data licences and those of the motion it was distilled on."""
    import json

    from seeme_ros.cli import train as train_cli
    from seeme_ros.model.checkpoint import SHIPPED, checkpoint_id, load_checkpoint

    root, _ = cache
    xdg = tmp_path / "xdg"
    (xdg / "seeme_ros").mkdir(parents=True)
    (xdg / "seeme_ros" / "motion").symlink_to(root)
    monkeypatch.setenv("XDG_CACHE_HOME", str(xdg))
    teacher = SHIPPED / "real_camera_commercial"
    out = tmp_path / "lcm"
    argv = ["distill", "--teacher", str(teacher), "--out", str(out), "--steps", "3", "--episodes", "2",
            "--batch-size", "16", "--real-fraction", "0.5", "--real-datasets", "bandai", "--threads", "1",
            "--no-progress"]  # fmt: skip
    assert train_cli.main(argv) == 0
    text = capsys.readouterr().out
    assert "real motion: fraction 0.5, 2 train clips of ['bandai']" in text and "done: 3 steps" in text
    assert "note: the teacher was trained on real-motion fraction 0.5 of ['reactidle']" in text
    student, meta = load_checkpoint(out)
    assert student.cfg.window.use_camera_trajectory and student.cfg.denoiser.guidance_embedding
    assert meta["teacher"]["checkpoint_id"] == checkpoint_id(teacher)
    rm = meta["data"]["real_motion"]
    assert rm["datasets"] == ["bandai"] and rm["train_clips"] == 2 and rm["real_episodes"] == 1
    assert rm["licences"]["bandai"]["licence"] == "CC-BY-NC-4.0"
    lic = meta["data_licences"]
    assert lic["datasets"]["reactidle"]["licence"] == "MIT"  # inherited from the teacher
    assert set(lic["datasets"]) == {"synthetic", "reactidle", "bandai"} and lic["non_commercial"] is True
    assert json.loads((out / "metadata.json").read_text())["overrides"]["data.real_motion.datasets"] == ["bandai"]
    # the fixture cache has no ReActIdle train clip (003 is held out); a bad guidance range is a user error too
    assert train_cli.main([*argv[:-7], "--real-fraction", "0.5", "--real-datasets", "reactidle"]) == 2
    assert "no usable train clip" in capsys.readouterr().err
    assert train_cli.main([*argv, "--w-min", "3", "--w-max", "2"]) == 2
    assert "1 <= w_min <= w_max" in capsys.readouterr().err
