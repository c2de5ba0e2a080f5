"""Real-motion cache: seeme-convert bvh-dir on real BVH files (parallel, resumable, residual threshold), clip files,
labels and the held-out split."""

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from seeme_ros.body import fk
from seeme_ros.cli import convert
from seeme_ros.data import bvh
from seeme_ros.data import motion_cache as mc

REAL = Path("/work/shared/data/real-motion")
pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason="real-motion samples live in /work/shared/data/real-motion")


def _trimmed(src: Path, dst: Path, frames: int) -> None:
    """A real BVH cut to its first ``frames`` motion lines (the hierarchy unchanged)."""
    lines = src.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.strip().startswith("Frames:"))
    lines[k] = f"Frames: {frames}"
    dst.write_text("\n".join(lines[: k + 2 + frames]) + "\n")


@pytest.fixture()
def dataset(tmp_path):
    """Two real Bandai clips (one with its JSON label file), a real ReActIdle clip cut to 10 s, one damaged file."""
    src = tmp_path / "src"
    (src / "bandai").mkdir(parents=True)
    (src / "reactidle").mkdir()
    for name in ("respond", "bow"):
        shutil.copy(REAL / "bandai" / f"dataset-1_{name}_normal_001.bvh", src / "bandai")
    (src / "bandai" / "dataset-1_bow_normal_001.json").write_text('{"content": 0, "style": 7}')
    _trimmed(REAL / "reactidle" / "003_genuine.bvh", src / "reactidle" / "003_genuine.bvh", 240)
    text = (REAL / "bandai" / "dataset-1_respond_normal_001.bvh").read_text()
    (src / "bandai" / "dataset-1_broken_normal_001.bvh").write_text(text[: len(text) // 2])
    return src


def _fast_config():
    """The shipped config with fewer IK iterations (the residual is still well under the threshold)."""
    return dataclasses.replace(mc.load_config(), ik_iterations=40)


def test_bvh_dir_converts_resumes_and_reports(dataset, tmp_path, capsys):
    out = tmp_path / "cache"
    cfg = _fast_config()
    s = mc.convert_dir(dataset, out, cfg, workers=1, progress=False)
    assert s["status"] == {"ok": 3, "rejected": 0, "error": 1} and s["converted_now"] == 4
    assert set(s["per_dataset"]) == {"bandai", "reactidle"}
    assert s["per_dataset"]["bandai"]["licence"] == "CC-BY-NC-4.0" and s["per_dataset"]["reactidle"]["licence"] == "MIT"
    assert "motion line" in s["rejected"]["bandai/bandai/dataset-1_broken_normal_001"]  # one line, the reason
    index = mc.load_index(out)
    e = index["clips"]["bandai/bandai/dataset-1_bow_normal_001"]
    assert e["labels"] == {"part": "ds1", "content": "bow", "style": "normal", "take": "001", "content_id": 0,
                           "style_id": 7}  # fmt: skip
    assert e["family"] == "bandai" and e["units"] == "cm" and 0 < e["residual_mm"] < cfg.residual_threshold_mm
    r = index["clips"]["reactidle/reactidle/003_genuine"]
    assert r["labels"] == {"subject": "003", "style": "genuine", "content": "idle"}
    assert r["frames"] == len(bvh.resample_times(240, 24.0, 30.0)) == 299  # 24 fps resampled to 30 fps

    seq, meta = mc.read_clip(out / e["file"])
    assert meta["fps"] == 30.0 and len(seq) == e["frames"] == 137 and meta["licence"] == "CC-BY-NC-4.0"
    joints, _ = fk.sequence_joints(seq)
    assert bvh.floor_height(joints, meta["height_m"]) == pytest.approx(0.0, abs=0.01)  # floor at z = 0
    with np.load(out / e["file"], allow_pickle=False) as z:  # plain arrays only
        assert sorted(z.files) == ["betas", "body_pose", "fps", "global_orient", "meta", "transl"]

    again = mc.convert_dir(dataset, out, cfg, workers=1, progress=False)  # resumable: nothing to do
    assert again["converted_now"] == 0 and again["up_to_date"] == 4
    p = dataset / "bandai" / "dataset-1_respond_normal_001.bvh"
    p.write_text(p.read_text().replace("Frame Time:\t0.0333333", "Frame Time: 0.0333333"))  # new hash
    third = mc.convert_dir(dataset, out, cfg, workers=1, progress=False)
    assert third["converted_now"] == 1 and third["up_to_date"] == 3

    strict = dataclasses.replace(cfg, residual_threshold_mm=5.0)  # every clip is above it: reported, not cached
    (out2 := tmp_path / "strict").mkdir()
    s2 = mc.convert_dir(dataset / "bandai", out2, strict, workers=1, progress=False)
    assert s2["status"] == {"ok": 0, "rejected": 2, "error": 1}
    assert all("IK residual" in v for k, v in s2["rejected"].items() if "broken" not in k)
    assert not list(out2.rglob("*.npz"))
    s3 = mc.convert_dir(dataset / "bandai", out2, cfg, workers=1, progress=False)  # a looser threshold redoes them
    assert s3["status"]["ok"] == 2 and s3["converted_now"] == 2


def test_held_out_split_follows_the_config(dataset, tmp_path):
    out = tmp_path / "cache"
    cfg = _fast_config()
    mc.convert_dir(dataset, out, cfg, workers=1, progress=False)
    train, held = mc.split_clips(out, cfg)
    assert held == ["reactidle/reactidle/003_genuine"]  # ReActIdle participant 003 is held out
    assert train == ["bandai/bandai/dataset-1_bow_normal_001", "bandai/bandai/dataset-1_respond_normal_001"]
    rules = [mc.HeldOutRule("bandai", "content", ["bow"])]
    train, held = mc.split_clips(out, dataclasses.replace(cfg, held_out=rules))
    assert held == ["bandai/bandai/dataset-1_bow_normal_001"] and len(train) == 2
    (seq, meta), = mc.load_clips(held, out)
    assert meta["labels"]["content"] == "bow" and len(seq) == 137


def test_cli_parallel_and_damaged_cache(dataset, tmp_path, capsys):
    out = tmp_path / "cache"
    cfg = tmp_path / "real_motion.yaml"  # the shipped config with fewer IK iterations, to keep the test fast
    cfg.write_text((Path(convert.__file__).parents[2] / "config/data/real_motion.yaml").read_text()
                   .replace("ik_iterations: 150", "ik_iterations: 40"))
    rc = convert.main(["bvh-dir", str(dataset / "bandai"), "--out", str(out), "--workers", "2", "--no-progress",
                       "--config", str(cfg)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "skipped bandai/dataset-1_broken_normal_001" in text
    summary = json.loads(text.strip().splitlines()[-1].removeprefix("seeme-convert: "))
    assert summary["status"] == {"ok": 2, "rejected": 0, "error": 1}
    npz = next(out.rglob("*.npz"))
    npz.write_bytes(npz.read_bytes()[:100])
    with pytest.raises(mc.CacheError, match="not a readable motion clip"):
        mc.read_clip(npz)
    (out / "index.json").write_text("{not json")
    assert convert.main(["bvh-dir", str(dataset / "bandai"), "--out", str(out), "--no-progress"]) == 2
    assert "not a readable index" in capsys.readouterr().err
    assert convert.main(["bvh-dir", str(dataset), "--out", str(out), "--units", "furlong"]) == 2


def test_default_cache_root_is_outside_the_repo(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert mc.default_cache_root() == tmp_path / "seeme_ros" / "motion"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert mc.default_cache_root() == Path.home() / ".cache" / "seeme_ros" / "motion"
