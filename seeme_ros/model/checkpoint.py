"""Checkpoint directory I/O. Nothing here unpickles: tensors are safetensors, everything else JSON.

A checkpoint is a directory:
  model.safetensors   network weights (`vae.*`, and `denoiser.*` once the denoiser stage has run)
  stats.safetensors   feature_mean / feature_std (z-normalisation), latent_mean / latent_std (diffusion latents)
  config.json         the ModelConfig (config/model/*.yaml schema)
  metadata.json       stage ("vae" or "full"), data description, git commit, metrics, training steps, ...
Training state for `--resume` (optimizer moments, step, RNG) is kept next to it in `train_state.safetensors` +
`train_state.json`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from seeme_ros.config import ConfigError, to_dict
from seeme_ros.model import ModelConfig, SeeMe

WEIGHTS = "model.safetensors"
STATS = "stats.safetensors"
CONFIG = "config.json"
METADATA = "metadata.json"
TRAIN_STATE = "train_state.safetensors"
TRAIN_STATE_JSON = "train_state.json"
FORMAT_VERSION = 1

SHIPPED = Path(__file__).resolve().parent.parent / "checkpoints"  # the checkpoints shipped in the package
DEFAULT_CHECKPOINT = SHIPPED / "default"  # the library's default (the DDIM model of the model card)


def resolve(name_or_path) -> Path:
    """A checkpoint directory from a path, or from the name of a shipped checkpoint ("default_lcm", "camera", ...);
    None or "" is ``DEFAULT_CHECKPOINT``."""
    if name_or_path is None or str(name_or_path) == "":
        return DEFAULT_CHECKPOINT
    text = str(name_or_path)
    if "/" not in text and (SHIPPED / text).is_dir():
        return SHIPPED / text
    return Path(text)


def shipped() -> list[str]:
    """Names of the checkpoints shipped in the package."""
    return sorted(p.name for p in SHIPPED.iterdir() if (p / CONFIG).is_file())


class CheckpointError(RuntimeError):
    """A checkpoint is missing, truncated, corrupt or does not match its config."""


def _atomic_json(path: Path, obj) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _atomic_safetensors(path: Path, tensors: dict[str, torch.Tensor], metadata: dict | None = None) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(tmp), metadata=metadata)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def save_checkpoint(directory, model: SeeMe, metadata: dict) -> Path:
    """Write weights, statistics, config and metadata (stage "full" when the model has a denoiser)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    meta = dict(metadata)
    meta["format_version"] = FORMAT_VERSION
    meta["stage"] = "full" if model.denoiser is not None else "vae"
    _atomic_safetensors(d / WEIGHTS, model.weights(), {"format": "pt"})
    _atomic_safetensors(d / STATS, model.stats(), {"format": "pt"})
    _atomic_json(d / CONFIG, to_dict(model.cfg))
    _atomic_json(d / METADATA, meta)
    return d


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise CheckpointError(f"checkpoint file missing: {path}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"checkpoint file {path} is not valid JSON (truncated or corrupt?): {e}") from e
    if not isinstance(data, dict):
        raise CheckpointError(f"checkpoint file {path}: expected a JSON object")
    return data


def _read_tensors(path: Path) -> dict[str, torch.Tensor]:
    if not path.is_file():
        raise CheckpointError(f"checkpoint file missing: {path}")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as e:
        raise CheckpointError(f"checkpoint file {path} cannot be read (truncated or corrupt?): {e}") from e


def read_config(directory) -> ModelConfig:
    d = Path(directory)
    try:
        return ModelConfig.from_dict(_read_json(d / CONFIG))
    except (ConfigError, ValueError) as e:
        if isinstance(e, CheckpointError):
            raise
        raise CheckpointError(f"{d / CONFIG}: {e}") from e


def read_metadata(directory) -> dict:
    return _read_json(Path(directory) / METADATA)


def load_checkpoint(directory, require_denoiser: bool = True, device="cpu") -> tuple[SeeMe, dict]:
    """Load a checkpoint directory -> (model in eval mode, metadata). Raises CheckpointError with the reason."""
    d = Path(directory)
    if not d.is_dir():
        raise CheckpointError(f"checkpoint directory not found: {d}")
    cfg = read_config(d)
    meta = read_metadata(d)
    stage = meta.get("stage")
    if stage not in ("vae", "full"):
        raise CheckpointError(f"{d / METADATA}: unknown stage {stage!r}")
    if require_denoiser and stage != "full":
        raise CheckpointError(f"checkpoint {d} holds only a VAE (stage {stage!r}); train the denoiser stage first")
    weights = _read_tensors(d / WEIGHTS)
    stats = _read_tensors(d / STATS)
    model = SeeMe(cfg, with_denoiser=stage == "full")
    expected = model.weights()
    missing = sorted(set(expected) - set(weights))
    unexpected = sorted(set(weights) - set(expected))
    wrong = [
        f"{k}: file {tuple(weights[k].shape)} vs config {tuple(v.shape)}"
        for k, v in expected.items()
        if k in weights and tuple(weights[k].shape) != tuple(v.shape)
    ]
    if missing or unexpected or wrong:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing (e.g. {missing[:3]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected (e.g. {unexpected[:3]})")
        if wrong:
            parts.append(f"{len(wrong)} with wrong shapes (e.g. {wrong[:3]})")
        raise CheckpointError(f"{d / WEIGHTS} does not match {d / CONFIG}: " + "; ".join(parts))
    model.load_state_dict(weights, strict=False)
    try:
        model.load_stats(stats)
    except (KeyError, ValueError) as e:
        raise CheckpointError(f"{d / STATS}: {e}") from e
    return model.to(device).eval(), meta


def checkpoint_id(directory) -> str:
    """A short identifier: directory name + the first 12 hex digits of the weights' SHA-256."""
    import hashlib

    d = Path(directory)
    h = hashlib.sha256()
    with open(d / WEIGHTS, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return f"{d.name}:{h.hexdigest()[:12]}"


# ---- training state (resume) -------------------------------------------------------------------------------------


def save_train_state(directory, optimizer: torch.optim.Optimizer, step: int, extra: dict) -> None:
    """Optimizer moments + step + RNG as safetensors/JSON (no pickle)."""
    d = Path(directory)
    tensors: dict[str, torch.Tensor] = {"rng.torch": torch.get_rng_state()}
    state = optimizer.state_dict()
    scalars: dict[str, dict] = {}
    for idx, st in state["state"].items():
        for k, v in st.items():
            if isinstance(v, torch.Tensor):
                tensors[f"opt.{idx}.{k}"] = v
            else:
                scalars.setdefault(str(idx), {})[k] = v
    info = {"step": step, "param_groups": state["param_groups"], "scalars": scalars, "extra": extra}
    _atomic_safetensors(d / TRAIN_STATE, tensors)
    _atomic_json(d / TRAIN_STATE_JSON, info)


def load_train_state(directory, optimizer: torch.optim.Optimizer) -> tuple[int, dict]:
    """Restore optimizer state and torch RNG; returns (step, extra)."""
    d = Path(directory)
    info = _read_json(d / TRAIN_STATE_JSON)
    tensors = _read_tensors(d / TRAIN_STATE)
    state: dict[int, dict] = {}
    for key, v in tensors.items():
        if key.startswith("opt."):
            _, idx, name = key.split(".", 2)
            state.setdefault(int(idx), {})[name] = v
    for idx, sc in info.get("scalars", {}).items():
        state.setdefault(int(idx), {}).update(sc)
    try:
        optimizer.load_state_dict({"state": state, "param_groups": info["param_groups"]})
    except (ValueError, KeyError) as e:
        raise CheckpointError(f"{d / TRAIN_STATE_JSON}: optimizer state does not match the model: {e}") from e
    if "rng.torch" in tensors:
        torch.set_rng_state(tensors["rng.torch"])
    return int(info["step"]), info.get("extra", {})
