"""Cache of real motion capture converted once to the built-in SMPL skeleton, and its train / held-out split.

``convert_dir`` (``seeme-convert bvh-dir DIR``) turns every BVH file under a dataset folder into one clip:
``data.bvh.load_bvh_person`` (skeleton family, units and rest reference detected, IK retargeting), resampled to the
cache frame rate (``RealMotionConfig.fps``; rotations by SO(3) SLERP, ``body.rotations.slerp_resample``), moved so
that its floor is z = 0. Clips whose mean IK residual exceeds ``residual_threshold_mm`` are reported and not cached.

Layout under the cache root (default ``$XDG_CACHE_HOME/seeme_ros/motion``, else ``~/.cache/seeme_ros/motion``;
never inside the repository):

  index.json                        {"version", "clips": {clip id: entry}}; an entry records the source path and its
                                    SHA-256, the conversion settings, the status ("ok", "rejected", "error"), the
                                    IK residual, frames, licence and labels (``clip_labels``)
  <dataset>/<relative path>.npz     one clip (status "ok"): global_orient (T, 3), body_pose (T, 23, 3), transl (T, 3),
                                    betas (10,), fps (), meta () = the entry as JSON text; read with allow_pickle=False

The conversion is resumable: a clip whose source hash and settings match its index entry is not converted again
(also when it was rejected or failed); the index is rewritten (atomically) every few seconds and when the run ends
or is interrupted.

The held-out slice is configured in ``config/data/real_motion.yaml`` (``held_out``: per dataset, a label field and
its values); ``split_clips`` returns the train and held-out clip ids of a cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seeme_ros.body.params import SmplSequence

CACHE_VERSION = 1
INDEX_NAME = "index.json"
# The dataset a skeleton family comes from when ``--dataset`` is not given.
DATASET_OF_FAMILY = {"bandai": "bandai", "rigify": "reactidle", "cmu": "cmu", "daz": "cmu", "smpl": "smpl"}


class CacheError(ValueError):
    """A cache file or index is damaged or does not match what the reader expects."""


@dataclass
class DatasetInfo:
    name: str
    licence: str  # an SPDX-style id recorded in every clip (e.g. CC-BY-NC-4.0)
    citation: str


@dataclass
class HeldOutRule:
    dataset: str
    field: str  # a label of ``clip_labels`` (content, style, subject, take) or "clip" (the clip id)
    values: list[str]


@dataclass
class RealMotionConfig:
    fps: float
    residual_threshold_mm: float
    ik_iterations: int
    workers: int
    datasets: list[DatasetInfo]
    held_out: list[HeldOutRule]

    def dataset(self, name: str) -> DatasetInfo:
        for d in self.datasets:
            if d.name == name:
                return d
        return DatasetInfo(name, "unknown", "")


def load_config(name: str = "data/real_motion") -> RealMotionConfig:
    from seeme_ros.config import load_dataclass, load_yaml

    return load_dataclass(RealMotionConfig, load_yaml(name), "real_motion")


def default_cache_root() -> Path:
    """``$XDG_CACHE_HOME/seeme_ros/motion`` (``~/.cache/seeme_ros/motion`` without XDG_CACHE_HOME)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "seeme_ros" / "motion"


# ---- labels ------------------------------------------------------------------------------------------------------

_BANDAI_NAME = re.compile(r"^dataset-(?P<part>\d+)_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<take>\d+)$")
_REACTIDLE_NAME = re.compile(r"^(?P<subject>\d+)_(?P<style>acted|genuine)$")
_CMU_NAME = re.compile(r"^(?P<subject>\d+)_(?P<take>\d+)$")


def clip_labels(dataset: str, path) -> dict:
    """Labels parsed from a clip's file name (and, for Bandai, the JSON label file next to it).

    bandai ``dataset-<part>_<content>_<style>_<take>.bvh`` -> part, content, style, take (+ content_id, style_id:
    the indices in the dataset's cfg/*_label.txt, from ``<name>.json``); reactidle ``<subject>_<acted|genuine>.bvh``
    -> subject, style, content "idle"; cmu ``<subject>_<take>.bvh`` -> subject, take. Unknown names give {}.
    """
    path = Path(path)
    stem = path.stem
    if dataset == "bandai":
        m = _BANDAI_NAME.match(stem)
        if not m:
            return {}
        out = {"part": f"ds{m['part']}", "content": m["content"], "style": m["style"], "take": m["take"]}
        label_file = path.with_suffix(".json")
        if label_file.is_file():
            try:
                ids = json.loads(label_file.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError):
                ids = {}
            for key in ("content", "style"):
                if isinstance(ids, dict) and isinstance(ids.get(key), int):
                    out[f"{key}_id"] = ids[key]
        return out
    if dataset == "reactidle":
        m = _REACTIDLE_NAME.match(stem)
        return {"subject": m["subject"], "style": m["style"], "content": "idle"} if m else {}
    if dataset == "cmu":
        m = _CMU_NAME.match(stem)
        return {"subject": m["subject"], "take": m["take"]} if m else {}
    return {}


# ---- one clip ----------------------------------------------------------------------------------------------------


def source_hash(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def convert_clip(path, cfg: RealMotionConfig, dataset: str | None = None, units: str | float | None = None):
    """(SmplSequence at ``cfg.fps`` with its floor at z = 0, metadata dict) of one BVH file."""
    from seeme_ros.body import frames
    from seeme_ros.data import bvh

    person = bvh.load_bvh_person(path, fps=cfg.fps, scale=units, iterations=cfg.ik_iterations)
    fit, m = person.fit, person.motion
    floor = bvh.floor_height(fit.joints, fit.height_m)
    seq = frames.sequence_to_frame(fit.seq, np.eye(3), np.array([0.0, 0.0, -floor]))
    name = dataset or DATASET_OF_FAMILY.get(m.family, m.family)
    info = cfg.dataset(name)
    meta = {
        "dataset": name, "licence": info.licence, "family": m.family, "units": m.units, "scale": m.scale,
        "reference": m.reference, "height_m": round(fit.height_m, 4), "height_source": m.height_source,
        "fps": float(cfg.fps), "frames": len(seq), "seconds": round((len(seq) - 1) / cfg.fps, 4),
        "residual_mm": round(fit.residual_mm, 2), "residual_p95_mm": round(fit.residual_p95_mm, 2),
        "residual_per_joint_mm": {k: round(v, 1) for k, v in fit.residual_per_joint_mm.items()},
        "masked_targets": fit.masked_targets, "floor_z_removed": round(floor, 4),
        "labels": clip_labels(name, path),
    }  # fmt: skip
    return seq, meta


def write_clip(path, seq: SmplSequence, meta: dict) -> None:
    """One clip as .npz (atomic: written to a temporary name, then renamed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, global_orient=seq.global_orient, body_pose=seq.body_pose, transl=seq.transl, betas=seq.betas,
             fps=np.float32(meta["fps"]), meta=np.array(json.dumps(meta, sort_keys=True)))  # fmt: skip
    os.replace(tmp, path)


def read_clip(path) -> tuple[SmplSequence, dict]:
    """(SmplSequence, metadata) of one cached clip; a damaged file raises ``CacheError``."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in ("global_orient", "body_pose", "transl", "betas", "fps", "meta")}
        meta = json.loads(str(arrays["meta"]))
        seq = SmplSequence(arrays["global_orient"], arrays["body_pose"], arrays["transl"], arrays["betas"]).validate()
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # JSONDecodeError is a ValueError
        raise CacheError(f"{path}: not a readable motion clip ({type(exc).__name__}: {exc})") from None
    if not isinstance(meta, dict) or abs(float(arrays["fps"]) - float(meta.get("fps", -1))) > 1e-3:
        raise CacheError(f"{path}: metadata does not match the arrays")
    return seq, meta


# ---- index -------------------------------------------------------------------------------------------------------


def load_index(root) -> dict:
    """The cache index (an empty one when the root has none); a damaged index raises ``CacheError``."""
    path = Path(root) / INDEX_NAME
    if not path.is_file():
        return {"version": CACHE_VERSION, "clips": {}}
    try:
        index = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CacheError(f"{path}: not a readable index ({exc})") from None
    if not isinstance(index, dict) or not isinstance(index.get("clips"), dict):
        raise CacheError(f"{path}: not a motion cache index")
    if index.get("version") != CACHE_VERSION:
        raise CacheError(f"{path}: cache version {index.get('version')}, this code reads {CACHE_VERSION}")
    return index


def save_index(root, index: dict) -> None:
    path = Path(root) / INDEX_NAME
    tmp = path.with_name(INDEX_NAME + ".tmp")
    tmp.write_text(json.dumps(index, indent=1, sort_keys=True), encoding="utf-8")
    os.replace(tmp, path)


def clip_id(dataset: str, src_root, path) -> str:
    """``<dataset>/<path relative to the dataset folder, without .bvh>``."""
    rel = Path(path).resolve().relative_to(Path(src_root).resolve()).with_suffix("")
    return f"{dataset}/{rel.as_posix()}"


def _settings(cfg: RealMotionConfig, units) -> dict:
    return {"fps": float(cfg.fps), "ik_iterations": int(cfg.ik_iterations), "units": str(units or "auto")}


def _job(args):
    """Worker: convert one file; returns (clip id, entry, arrays or None)."""
    path, cid, digest, cfg, dataset, units, out_root = args
    import torch

    torch.set_num_threads(1)
    from seeme_ros.data.bvh import BvhError

    entry = {"source": str(path), "sha256": digest, "settings": _settings(cfg, units)}
    try:
        seq, meta = convert_clip(path, cfg, dataset, units)
    except (BvhError, OSError, UnicodeDecodeError, ValueError) as exc:
        return cid, {**entry, "status": "error", "reason": str(exc).splitlines()[0]}
    entry.update(meta)
    if meta["residual_mm"] > cfg.residual_threshold_mm:
        entry.update(status="rejected", reason=f"IK residual {meta['residual_mm']:.1f} mm > "
                                               f"{cfg.residual_threshold_mm:g} mm")  # fmt: skip
        return cid, entry
    entry.update(status="ok", file=f"{cid}.npz")
    write_clip(Path(out_root) / entry["file"], seq, {**meta, "clip": cid, "source": str(path), "sha256": digest})
    return cid, entry


def convert_dir(src, out=None, cfg: RealMotionConfig | None = None, dataset: str | None = None,
                workers: int | None = None, units: str | float | None = None, progress: bool = True,
                limit: int | None = None, save_every_s: float = 5.0) -> dict:  # fmt: skip
    """Convert every ``*.bvh`` under ``src`` into the cache at ``out`` (see the module docstring).

    dataset: the dataset name of every clip (default: from the skeleton family, ``DATASET_OF_FAMILY``; it picks the
    licence). Returns a summary: counts per status, clips converted now / skipped as up to date, hours cached, the
    residual statistics of the cached clips and the rejected / failed clips with their reasons.
    """
    import multiprocessing as mp

    from tqdm import tqdm

    cfg = cfg or load_config()
    out = Path(out) if out else default_cache_root()
    src = Path(src)
    if not src.is_dir():
        raise FileNotFoundError(f"{src}: not a folder")
    out.mkdir(parents=True, exist_ok=True)
    index = load_index(out)
    files = sorted(p for p in src.rglob("*") if p.suffix.lower() == ".bvh" and p.is_file())[:limit]
    settings = _settings(cfg, units)
    jobs, up_to_date = [], 0
    for p in files:
        digest = source_hash(p)
        name = dataset or _dataset_guess(p)
        cid = clip_id(name, src, p)
        old = index["clips"].get(cid)
        if old and old.get("sha256") == digest and old.get("settings") == settings and _still_valid(old, out, cfg):
            up_to_date += 1
            continue
        jobs.append((p, cid, digest, cfg, dataset, units, out))
    n_workers = max(1, int(cfg.workers if workers is None else workers))
    done = 0
    bar = tqdm(total=len(jobs), desc="seeme-convert bvh-dir", unit="clip", disable=not progress, file=sys.stderr)
    try:
        if n_workers == 1 or len(jobs) <= 1:
            results = map(_job, jobs)
            pool = None
        else:
            pool = mp.get_context("spawn").Pool(n_workers)
            results = pool.imap_unordered(_job, jobs)
        last_save = time.monotonic()
        for cid, entry in results:
            index["clips"][cid] = entry
            done += 1
            bar.update(1)
            if time.monotonic() - last_save > save_every_s:
                save_index(out, index)
                last_save = time.monotonic()
    finally:
        save_index(out, index)  # also when interrupted: what was converted stays converted
        bar.close()
        if pool is not None:
            pool.terminate()
    return summarize(out, index, converted=done, up_to_date=up_to_date)


def _still_valid(entry: dict, out: Path, cfg: RealMotionConfig) -> bool:
    """Whether an index entry for an unchanged source still stands: its clip file exists (ok), it is still above the
    residual threshold (rejected), or it failed (error: the same file fails again)."""
    status = entry.get("status")
    if status == "ok":
        return (out / entry["file"]).is_file() and entry["residual_mm"] <= cfg.residual_threshold_mm
    if status == "rejected":
        return entry.get("residual_mm", float("inf")) > cfg.residual_threshold_mm
    return status == "error"


def _dataset_guess(path) -> str:
    """Dataset name for the clip id before the file is converted: from the skeleton family of its hierarchy."""
    from seeme_ros.data import bvh

    try:
        text = Path(path).read_text(encoding="utf-8", errors="replace")
        cut = re.search(r"^\s*MOTION\b", text, flags=re.MULTILINE)
        header = text[: cut.start()] if cut else text
        names = bvh.parse_bvh(header + "MOTION\nFrames: 0\nFrame Time: 1\n", str(path)).names
        return DATASET_OF_FAMILY.get(bvh.detect_family(names).name, "unknown")
    except (OSError, bvh.BvhError):
        return "unknown"


def summarize(root, index: dict | None = None, converted: int = 0, up_to_date: int = 0) -> dict:
    index = load_index(root) if index is None else index
    clips = index["clips"]
    ok = [e for e in clips.values() if e.get("status") == "ok"]
    res = np.array([e["residual_mm"] for e in ok]) if ok else np.zeros(0)
    out = {
        "root": str(root), "clips": len(clips), "converted_now": converted, "up_to_date": up_to_date,
        "status": {s: sum(e.get("status") == s for e in clips.values()) for s in ("ok", "rejected", "error")},
        "hours": round(sum(e["seconds"] for e in ok) / 3600.0, 3),
        "frames": int(sum(e["frames"] for e in ok)),
        "per_dataset": {},
        "residual_mm": {} if not ok else {
            "mean": round(float(res.mean()), 1), "median": round(float(np.median(res)), 1),
            "p95": round(float(np.percentile(res, 95)), 1), "max": round(float(res.max()), 1)},
        "rejected": {c: e.get("reason", "") for c, e in clips.items() if e.get("status") != "ok"},
    }  # fmt: skip
    for e in ok:
        d = out["per_dataset"].setdefault(e["dataset"], {"clips": 0, "hours": 0.0, "licence": e["licence"]})
        d["clips"] += 1
        d["hours"] = round(d["hours"] + e["seconds"] / 3600.0, 3)
    return out


# ---- split -------------------------------------------------------------------------------------------------------


def is_held_out(clip: str, entry: dict, rules: list[HeldOutRule]) -> bool:
    labels = entry.get("labels", {})
    for r in rules:
        if entry.get("dataset") != r.dataset:
            continue
        value = clip if r.field == "clip" else labels.get(r.field)
        if value is not None and str(value) in r.values:
            return True
    return False


def split_clips(root=None, cfg: RealMotionConfig | None = None) -> tuple[list[str], list[str]]:
    """(train clip ids, held-out clip ids) of the cached clips (status "ok"), by ``cfg.held_out``; sorted."""
    cfg = cfg or load_config()
    index = load_index(Path(root) if root else default_cache_root())
    train, held = [], []
    for cid, e in sorted(index["clips"].items()):
        if e.get("status") == "ok":
            (held if is_held_out(cid, e, cfg.held_out) else train).append(cid)
    return train, held


def load_clips(clip_ids, root=None) -> list[tuple[SmplSequence, dict]]:
    """Read cached clips by id (``split_clips`` output)."""
    root = Path(root) if root else default_cache_root()
    index = load_index(root)
    out = []
    for cid in clip_ids:
        e = index["clips"].get(cid)
        if e is None or e.get("status") != "ok":
            raise CacheError(f"{root}: no cached clip {cid!r}")
        out.append(read_clip(root / e["file"]))
    return out
