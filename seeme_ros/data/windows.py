"""Training / evaluation windows cut from synthetic episodes, canonicalised with `window.make_window`.

`load_episodes(split, n, ...)` generates (or reads from an .npz cache) the episodes of a split; `build_windows` cuts
every `stride` frames an F-frame window (honouring the interactee offset), maps the wearer (target), the interactee
(clean, plus `noise_variants` realisations of `data.synthetic.noisy_interactee`), the scene crop and the headset
trajectory into the window frame, and stacks them into numpy arrays (`WindowSet`). `MotionDataset` (VAE stage: wearer
and clean interactee motions) and `ConditionedDataset` (denoiser stage) are the torch Datasets over a WindowSet.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch.utils.data import Dataset

from seeme_ros.body.params import SmplSequence
from seeme_ros.window import WindowConfig, interactee_slice, make_window, sequence_to_canonical


@dataclass(frozen=True)
class RealMotionMix:
    """`data.real_motion`: the share of episodes taken from the real-motion social world (`data.real_world`), whose
    standing stretches are played by real clips of `datasets` (the train split of the motion cache,
    config/data/real_motion.yaml; the held-out slice is never used). fraction 0 = synthetic episodes only."""

    fraction: float = 0.0
    datasets: tuple[str, ...] = ("reactidle", "bandai")
    cache_root: str = ""  # "" = the default motion cache (data.motion_cache.default_cache_root)


@dataclass(frozen=True)
class DataConfig:
    """`data:` section of config/train/*.yaml."""

    source: Literal["synthetic"] = "synthetic"
    episodes: int = 200  # training episodes (train split seeds)
    val_episodes: int = 12  # validation episodes (val split seeds)
    stride: int = 10  # frames between window starts
    noise_variants: int = 2  # noisy interactee realisations per window (0 = train on the clean interactee)
    cache_dir: str = ""  # "" = no cache; else generated episodes are kept there as .npz
    synthetic_config: str = ""  # "" = the generator's defaults; else a config name/path for data.synthetic
    real_motion: RealMotionMix = field(default_factory=RealMotionMix)


# ---- episodes ----------------------------------------------------------------------------------------------------


def synthetic_config(name: str = ""):
    """The generator's config object (its defaults, or loaded from config/<name>.yaml)."""
    from seeme_ros.data import synthetic

    return synthetic.default_config() if not name else synthetic.SyntheticConfig.from_yaml(name)


def _seq_arrays(prefix: str, seq: SmplSequence) -> dict[str, np.ndarray]:
    return {
        f"{prefix}.global_orient": seq.global_orient,
        f"{prefix}.body_pose": seq.body_pose,
        f"{prefix}.transl": seq.transl,
        f"{prefix}.betas": seq.betas,
        f"{prefix}.gender": np.array(seq.gender),
    }


def _seq_from(prefix: str, z) -> SmplSequence:
    return SmplSequence(
        z[f"{prefix}.global_orient"],
        z[f"{prefix}.body_pose"],
        z[f"{prefix}.transl"],
        z[f"{prefix}.betas"],
        str(z[f"{prefix}.gender"]),
    )


def _cfg_key(cfg) -> str:
    try:
        from dataclasses import asdict

        text = json.dumps(asdict(cfg), sort_keys=True, default=str)
    except TypeError:
        text = repr(cfg)
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def save_episode(path: Path, ep) -> None:
    arrays = {
        "fps": np.array(ep.fps, np.float64),
        "camera_pos": ep.camera_pos,
        "camera_quat": ep.camera_quat,
        "scene_points": ep.scene_points,
        "scenario": np.array(ep.scenario),
        "seed": np.array(ep.seed),
        **_seq_arrays("wearer", ep.wearer),
        **_seq_arrays("interactee", ep.interactee),
    }
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp.npz")  # per process: runs may share a cache
    np.savez(tmp, **arrays)
    tmp.replace(path)


@dataclass
class EpisodeArrays:
    """The arrays of a synthetic `Episode` that windows need (what the .npz cache keeps; same attribute names)."""

    fps: float
    wearer: SmplSequence
    interactee: SmplSequence
    camera_pos: np.ndarray
    camera_quat: np.ndarray
    scene_points: np.ndarray
    scenario: str
    seed: int


def load_episode(path: Path) -> EpisodeArrays:
    """Read an episode .npz (allow_pickle=False: plain arrays only)."""
    with np.load(path, allow_pickle=False) as z:
        return EpisodeArrays(
            fps=float(z["fps"]),
            wearer=_seq_from("wearer", z),
            interactee=_seq_from("interactee", z),
            camera_pos=z["camera_pos"],
            camera_quat=z["camera_quat"],
            scene_points=z["scene_points"],
            scenario=str(z["scenario"]),
            seed=int(z["seed"]),
        )


def real_motion_library(mix: RealMotionMix, split: str = "train"):
    """The ``data.real_world.ClipLibrary`` of the cache's `split` clips ("train" or "held_out") of `mix.datasets`."""
    from seeme_ros.data import motion_cache as mc
    from seeme_ros.data.real_world import ClipLibrary, clip_kind

    cfg = mc.load_config()
    root = Path(mix.cache_root).expanduser() if mix.cache_root else mc.default_cache_root()
    train, held = mc.split_clips(root, cfg)
    entries = mc.load_index(root)["clips"]
    ids = [c for c in {"train": train, "held_out": held}[split]
           if entries[c].get("dataset") in mix.datasets and clip_kind(entries[c])]  # fmt: skip
    if not ids:
        raise ValueError(f"{root}: no usable {split} clip of {list(mix.datasets)} in the motion cache "
                         "(seeme-convert bvh-dir DATASET first)")  # fmt: skip
    return ClipLibrary(mc.load_clips(ids, root), cfg.fps), ids


def is_real_index(k: int, fraction: float) -> bool:
    """Episode k of a split is a real-motion one: evenly spread, round(n * fraction) of the first n (any n)."""
    return fraction > 0 and math.floor((k + 1) * fraction + 0.5) > math.floor(k * fraction + 0.5)


def load_episodes(split: str, n: int, gen_cfg=None, cache_dir: str | Path = "", progress: bool = False,
                  real: RealMotionMix | None = None, library=None) -> list:  # fmt: skip
    """The first `n` episodes of a split ("train", "val", "test"), generated (`synthetic.Episode`) or read from the
    cache (`EpisodeArrays`). With `real` (fraction > 0), episodes `is_real_index` are the real-motion world's
    (`data.real_world.real_motion_episode` of the same seed; `library`: a ClipLibrary, else `real_motion_library`)."""
    from seeme_ros.data import synthetic

    gen_cfg = synthetic_config() if gen_cfg is None else gen_cfg
    seeds = synthetic.split_seeds(split, n, gen_cfg)
    frac = real.fraction if real is not None else 0.0
    cache = Path(cache_dir).expanduser() / f"synthetic-{_cfg_key(gen_cfg)}" if cache_dir else None
    real_cache = None
    if frac > 0 and any(is_real_index(k, frac) for k in range(len(seeds))):
        if library is None:
            library, ids = real_motion_library(real)
        else:
            ids = sorted(c.clip for c in library.clips)
        if cache_dir:  # keyed by the generator config and the exact clip set
            key = hashlib.sha256((_cfg_key(gen_cfg) + json.dumps(sorted(ids))).encode()).hexdigest()[:10]
            real_cache = Path(cache_dir).expanduser() / f"real-{key}"
    for c in (cache, real_cache):
        if c is not None:
            c.mkdir(parents=True, exist_ok=True)
    it = list(enumerate(seeds))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"episodes ({split})", unit="ep")
    out = []
    for k, seed in it:
        is_real = is_real_index(k, frac)
        folder = real_cache if is_real else cache
        path = folder / f"{int(seed)}.npz" if folder is not None else None
        if path is not None and path.is_file():
            try:
                out.append(load_episode(path))
                continue
            except (OSError, ValueError, KeyError):
                path.unlink(missing_ok=True)  # a broken cache entry is regenerated
        if is_real:
            from seeme_ros.data.real_world import real_motion_episode

            ep = real_motion_episode(int(seed), library, gen_cfg)
        else:
            ep = synthetic.generate_episode(int(seed), gen_cfg)
        if path is not None:
            save_episode(path, ep)
        out.append(ep)
    return out


# ---- windows -----------------------------------------------------------------------------------------------------


@dataclass
class WindowSet:
    """W canonical windows as stacked arrays. Interactee arrays have a leading variant axis: 0 = clean, 1.. = noisy."""

    wearer_orient: np.ndarray  # (W, F, 3)
    wearer_pose: np.ndarray  # (W, F, 23, 3)
    wearer_transl: np.ndarray  # (W, F, 3)
    wearer_betas: np.ndarray  # (W, 10)
    inter_orient: np.ndarray  # (V, W, F, 3)
    inter_pose: np.ndarray  # (V, W, F, 23, 3)
    inter_transl: np.ndarray  # (V, W, F, 3)
    inter_present: np.ndarray  # (V, W) bool
    inter_betas: np.ndarray  # (W, 10)
    scene: np.ndarray  # (W, N, 3)
    has_scene: np.ndarray  # (W,) bool
    camera: np.ndarray  # (W, F, 9)
    episode: np.ndarray  # (W,) episode index
    start: np.ndarray  # (W,) first frame
    R: np.ndarray  # (W, 3, 3)
    origin: np.ndarray  # (W, 3)

    def __len__(self) -> int:
        return int(self.wearer_orient.shape[0])

    @property
    def variants(self) -> int:
        return int(self.inter_orient.shape[0])


def window_starts(num_frames: int, cfg: WindowConfig, stride: int) -> list[int]:
    return list(range(0, num_frames - cfg.span + 1, stride))


def build_windows(
    episodes: list,
    cfg: WindowConfig,
    stride: int,
    noise_variants: int = 0,
    noise_cfg=None,
    seed: int = 0,
    progress: bool = False,
) -> WindowSet:
    """Cut and canonicalise windows. Noisy interactees come from `synthetic.noisy_interactee` (seen from the
    wearer's headset: distance-dependent noise, dropouts, field of view) with `noise_cfg` (a SyntheticConfig or its
    InteracteeNoise; None: the generator's default), a fresh realisation per episode and variant."""
    rng = np.random.default_rng(seed)
    noisy_fn = None
    if noise_variants > 0:
        from seeme_ros.data import synthetic

        noisy_fn = synthetic.noisy_interactee
        if noise_cfg is None:
            noise_cfg = synthetic_config()
    cols: dict[str, list] = {f.name: [] for f in fields(WindowSet)}
    it = enumerate(episodes)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(episodes), desc="windows", unit="ep")
    V = 1 + noise_variants
    for ei, ep in it:
        variants = [(ep.interactee, None)]
        for _ in range(noise_variants):
            variants.append(
                noisy_fn(
                    ep.interactee, rng, noise_cfg, camera_pos=ep.camera_pos, camera_quat=ep.camera_quat, fps=ep.fps
                )
            )
        T = len(ep.wearer)
        for s in window_starts(T, cfg, stride):
            sl, isl = slice(s, s + cfg.frames), interactee_slice(s, cfg)
            # the clean window (camera, clean interactee); the scene is cropped around the headset path and the
            # interactee as the model would see it: the first noisy variant when there is one
            cam, quat = ep.camera_pos[sl], ep.camera_quat[sl]
            win0 = make_window(cam, quat, ep.interactee[isl], None if len(variants) > 1 else ep.scene_points, cfg, rng)
            wearer = sequence_to_canonical(ep.wearer[sl], win0)
            inter = [win0.interactee]
            scene = win0.scene
            for k, (seq, valid) in enumerate(variants[1:]):
                pts = ep.scene_points if k == 0 else None
                w = make_window(cam, quat, seq[isl], pts, cfg, rng, interactee_valid=valid[isl])
                inter.append(w.interactee)
                if k == 0:
                    scene = w.scene
            present = [q is not None for q in inter]
            inter = [q if q is not None else SmplSequence.zeros(cfg.frames) for q in inter]
            cols["wearer_orient"].append(wearer.global_orient)
            cols["wearer_pose"].append(wearer.body_pose)
            cols["wearer_transl"].append(wearer.transl)
            cols["wearer_betas"].append(wearer.betas)
            cols["inter_orient"].append([q.global_orient for q in inter])
            cols["inter_pose"].append([q.body_pose for q in inter])
            cols["inter_transl"].append([q.transl for q in inter])
            cols["inter_present"].append(present)
            cols["inter_betas"].append(ep.interactee.betas)
            has = scene is not None
            cols["scene"].append(scene if has else np.zeros((cfg.scene_points, 3), np.float32))
            cols["has_scene"].append(has)
            cols["camera"].append(win0.camera)
            cols["episode"].append(ei)
            cols["start"].append(s)
            cols["R"].append(win0.R)
            cols["origin"].append(win0.origin)
    if not cols["episode"]:
        raise ValueError(f"no window of {cfg.span} frames fits in the given episodes")
    arrays = {k: np.asarray(v) for k, v in cols.items()}
    for k in ("inter_orient", "inter_pose", "inter_transl", "inter_present"):
        arrays[k] = np.swapaxes(arrays[k], 0, 1)  # (W, V, ...) -> (V, W, ...)
    for k, v in arrays.items():
        if v.dtype == np.float64:
            arrays[k] = v.astype(np.float32)
    assert arrays["inter_orient"].shape[0] == V
    return WindowSet(**arrays)


# ---- torch datasets ----------------------------------------------------------------------------------------------


class MotionDataset(Dataset):
    """VAE stage: every wearer window and every clean interactee window, as SMPL parameter tensors."""

    def __init__(self, ws: WindowSet):
        present = ws.inter_present[0]
        self.orient = torch.from_numpy(np.concatenate([ws.wearer_orient, ws.inter_orient[0][present]]))
        self.pose = torch.from_numpy(np.concatenate([ws.wearer_pose, ws.inter_pose[0][present]]))
        self.transl = torch.from_numpy(np.concatenate([ws.wearer_transl, ws.inter_transl[0][present]]))
        self.betas = torch.from_numpy(np.concatenate([ws.wearer_betas, ws.inter_betas[present]]))

    def __len__(self) -> int:
        return int(self.orient.shape[0])

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {"orient": self.orient[i], "pose": self.pose[i], "transl": self.transl[i], "betas": self.betas[i]}


class ConditionedDataset(Dataset):
    """Denoiser stage: wearer target + conditions. The interactee is a random noisy variant (the clean one when
    `noisy` is False or the set has no noisy variant). `latents` (optional, from the frozen VAE): "wearer_mu"
    (W, L, Dz), "inter_mu" and "inter_logvar" (V, W, L, Dz), returned as "z_mu", "i_mu", "i_logvar"."""

    def __init__(self, ws: WindowSet, noisy: bool = True, seed: int = 0, latents: dict | None = None):
        self.ws = ws
        self.latents = latents
        self.noisy = noisy and ws.variants > 1
        self.rng = np.random.default_rng(seed)
        t = torch.from_numpy
        self.t = {
            "orient": t(ws.wearer_orient),
            "pose": t(ws.wearer_pose),
            "transl": t(ws.wearer_transl),
            "betas": t(ws.wearer_betas),
            "i_orient": t(ws.inter_orient),
            "i_pose": t(ws.inter_pose),
            "i_transl": t(ws.inter_transl),
            "i_present": t(ws.inter_present),
            "scene": t(ws.scene),
            "has_scene": t(ws.has_scene),
            "camera": t(ws.camera),
        }

    def __len__(self) -> int:
        return len(self.ws)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        v = int(self.rng.integers(1, self.ws.variants)) if self.noisy else 0
        t = self.t
        lat = {}
        if self.latents is not None:
            la = self.latents
            lat = {"z_mu": la["wearer_mu"][i], "i_mu": la["inter_mu"][v, i], "i_logvar": la["inter_logvar"][v, i]}
        return {
            **lat,
            "orient": t["orient"][i],
            "pose": t["pose"][i],
            "transl": t["transl"][i],
            "betas": t["betas"][i],
            "i_orient": t["i_orient"][v, i],
            "i_pose": t["i_pose"][v, i],
            "i_transl": t["i_transl"][v, i],
            "i_present": t["i_present"][v, i],
            "scene": t["scene"][i],
            "has_scene": t["has_scene"][i],
            "camera": t["camera"][i],
        }
