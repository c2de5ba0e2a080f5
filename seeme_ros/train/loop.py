"""The training loop shared by every stage: device and DistributedDataParallel set-up, seeds, the model a stage
starts from, training and validation windows (``data/windows.py``), the optimiser with warm-up and cosine decay, CUDA
autocast, the CSV / TensorBoard log, checkpoints (``model/checkpoint.py``) with the run's metadata, and resume. What
differs between stages is a ``Stage`` in ``STAGES``; ``train(cfg, run)`` runs one.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from seeme_ros.config import ConfigError, to_dict
from seeme_ros.data.windows import (
    ConditionedDataset,
    MotionDataset,
    WindowSet,
    build_windows,
    is_real_index,
    load_episodes,
    real_motion_library,
    synthetic_config,
)
from seeme_ros.model import ModelConfig, SeeMe, count_parameters
from seeme_ros.model.checkpoint import (
    TRAIN_STATE_JSON,
    CheckpointError,
    load_checkpoint,
    load_train_state,
    save_checkpoint,
    save_train_state,
)
from seeme_ros.model.diffusion import LatentDiffusion
from seeme_ros.train.config import OptimConfig, TrainConfig, denoiser_model_config
from seeme_ros.train.objectives import DenoiserObjective, VAEObjective, encode_windowset
from seeme_ros.train.validation import validate_denoiser, validate_vae


def git_commit() -> str | None:
    """HEAD of the source tree, with "-dirty" when it has uncommitted changes; None outside a git checkout."""

    def git(*args):
        out = subprocess.run(["git", *args], cwd=Path(__file__).resolve().parent, capture_output=True, text=True,
                             timeout=5)  # fmt: skip
        return out.stdout.strip() if out.returncode == 0 else None

    try:
        head = git("rev-parse", "HEAD")
        if not head:
            return None
        return head + ("-dirty" if git("status", "--porcelain", "--untracked-files=no") else "")
    except (OSError, subprocess.SubprocessError):
        return None


def pick_device(name: str, local_rank: int) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda":
        if not torch.cuda.is_available():
            raise SystemExit("seeme-train: --device cuda but CUDA is not available")
        return torch.device("cuda", local_rank)
    return torch.device("cpu")


def lr_at(step: int, cfg: OptimConfig) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    p = min(1.0, (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps))
    return cfg.lr * (cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * p)))


def infinite(loader, sampler=None):
    epoch = 0
    while True:
        if sampler is not None:
            sampler.set_epoch(epoch)
        yield from loader
        epoch += 1


class CsvLog:
    def __init__(self, path: Path):
        self.path = path
        self.fields: list[str] | None = None
        if path.is_file():
            with open(path, newline="") as f:
                header = next(csv.reader(f), None)
            self.fields = header

    def write(self, row: dict) -> None:
        if self.fields is None:
            self.fields = list(row)
            with open(self.path, "w", newline="") as f:
                csv.writer(f).writerow(self.fields)
        new = [k for k in row if k not in self.fields]
        if new:  # rewrite with the extended header
            with open(self.path, newline="") as f:
                rows = list(csv.DictReader(f))
            self.fields += new
            with open(self.path, "w", newline="") as f:
                w = csv.DictWriter(f, self.fields)
                w.writeheader()
                w.writerows(rows)
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, self.fields).writerow(row)


# ---- stages ------------------------------------------------------------------------------------------------------


class TrainError(RuntimeError):
    """A user error (bad config, unreadable checkpoint): ``seeme-train`` prints it and exits with status 2."""


class Stage:
    """What differs between training stages: the model it starts from, what it trains, its data and objective, and
    its validation. Register a new stage in ``STAGES`` (and add its name to ``TrainConfig.stage``)."""

    name = ""
    noise_variants = False  # the training windows carry noisy interactee variants (data.noise_variants)

    def build_model(self, cfg: TrainConfig) -> tuple[SeeMe, ModelConfig, dict]:
        """(model, its config, metadata of the checkpoint it starts from or {})."""
        raise NotImplementedError

    def trainable(self, model: SeeMe) -> nn.Module:
        raise NotImplementedError

    def objective(self, model: SeeMe, cfg: TrainConfig, train_ws: WindowSet, device, resume: bool, seed: int,
                  say) -> tuple[torch.utils.data.Dataset, nn.Module]:  # fmt: skip
        """(training dataset, objective); fits the model's normalisation statistics unless resuming."""
        raise NotImplementedError

    def validate(self, model: SeeMe, cfg: TrainConfig, val_ws: WindowSet, device) -> dict[str, float]:
        raise NotImplementedError

    def train_mode(self, model: SeeMe) -> None:
        """Back to training mode (after validation): the trained part trains, frozen parts stay in eval mode."""
        self.trainable(model).train()


def _load_init(path: str, require_denoiser: bool):
    try:
        return load_checkpoint(path, require_denoiser=require_denoiser)
    except CheckpointError as e:
        raise TrainError(f"init checkpoint: {e}") from e


class VAEStage(Stage):
    name = "vae"

    def build_model(self, cfg):
        mcfg = ModelConfig.load(cfg.model)
        model = SeeMe(mcfg, with_denoiser=False)
        meta = {}
        if cfg.init_dir:  # fine-tune: its VAE weights (the feature statistics are refit on the new data: the synthetic
            # world leaves 75 of 147 features constant, std floored at 1e-4, which real motion moves)
            init, meta = _load_init(cfg.init_dir, require_denoiser=False)
            if init.cfg.vae != mcfg.vae or init.cfg.features != mcfg.features:
                raise TrainError(f"{cfg.init_dir}: its VAE config differs from model {cfg.model!r}")
            model.vae.load_state_dict(init.vae.state_dict())
        return model, mcfg, meta

    def trainable(self, model):
        return model.vae

    def objective(self, model, cfg, train_ws, device, resume, seed, say):
        dataset = MotionDataset(train_ws)
        if not resume:
            with torch.no_grad():
                feats = model.codec.encode(dataset.orient, dataset.pose, dataset.transl)
                model.feat_norm.fit(feats.to(device))
        return dataset, VAEObjective(model, cfg.loss)

    def validate(self, model, cfg, val_ws, device):
        return validate_vae(model, val_ws, cfg.log.val_windows, device, model.cfg.window.fps)


class DenoiserStage(Stage):
    name = "denoiser"
    noise_variants = True

    def build_model(self, cfg):
        try:
            vae_model, vae_meta = load_checkpoint(cfg.vae_dir, require_denoiser=False)
        except CheckpointError as e:
            raise TrainError(str(e)) from e
        try:
            mcfg = denoiser_model_config(vae_model.cfg, cfg.model)
        except ConfigError as e:
            raise TrainError(str(e)) from e
        model = SeeMe(mcfg, with_denoiser=True)
        model.vae.load_state_dict(vae_model.vae.state_dict())
        model.load_stats(vae_model.stats())
        model.vae.requires_grad_(False)
        if cfg.init_dir:  # fine-tune: its denoiser weights (the latent statistics are refit on the new VAE's latents)
            init, _ = _load_init(cfg.init_dir, require_denoiser=True)
            try:
                model.denoiser.load_state_dict(init.denoiser.state_dict())
            except RuntimeError as e:
                raise TrainError(f"{cfg.init_dir}: its denoiser does not fit model config: {e}") from e
        return model, mcfg, vae_meta

    def trainable(self, model):
        return model.denoiser

    def objective(self, model, cfg, train_ws, device, resume, seed, say):
        model.vae.eval()
        t1 = time.time()
        latents = encode_windowset(model, train_ws, device)
        say(f"encoded {len(train_ws)} windows (wearer + {train_ws.variants} interactee variants) with the frozen VAE, "
            f"{time.time() - t1:.1f} s")  # fmt: skip
        if not resume:
            with torch.no_grad():
                mu = latents["wearer_mu"].to(device)
                model.latent_mean.copy_(mu.mean(0))
                model.latent_std.copy_((mu - mu.mean(0)).std().clamp_min(1e-6))
            say(f"latent stats: |mean| {float(model.latent_mean.abs().mean()):.3f}, std {float(model.latent_std):.3f}")
        dataset = ConditionedDataset(train_ws, noisy=True, seed=seed, latents=latents)
        return dataset, DenoiserObjective(model, LatentDiffusion(model.cfg.diffusion), cfg.cond_dropout)

    def validate(self, model, cfg, val_ws, device):
        return validate_denoiser(model, val_ws, cfg.log.val_windows, device, cfg.log.val_steps)

    def train_mode(self, model):
        model.denoiser.train()
        model.vae.eval()


STAGES: dict[str, Stage] = {s.name: s for s in (VAEStage(), DenoiserStage())}


def _licences(mix) -> dict:
    """{dataset: {"licence", "citation"}} of the real-motion datasets trained on (config/data/real_motion.yaml)."""
    from seeme_ros.data import motion_cache as mc

    rm = mc.load_config()
    return {d: {"licence": rm.dataset(d).licence, "citation": rm.dataset(d).citation} for d in mix.datasets}


def load_real_motion(mix, say=print):
    """The ClipLibrary of `mix`'s train clips, or None when `mix.fraction` is 0 (``TrainError`` when unusable)."""
    if mix.fraction <= 0:
        return None
    try:
        library, clip_ids = real_motion_library(mix)
    except (ValueError, OSError) as e:
        raise TrainError(f"data.real_motion: {e}") from e
    say(f"real motion: fraction {mix.fraction}, {len(clip_ids)} train clips of {list(mix.datasets)} "
        f"({library.count('idle')} idle, {library.count('gesture')} gesture)")  # fmt: skip
    return library


def real_motion_metadata(mix, library, episodes: int) -> dict:
    """`data.real_motion` of a checkpoint's metadata: the mix, its clips and episodes and their licences."""
    return {
        "fraction": mix.fraction,
        "datasets": list(mix.datasets),
        "train_clips": len(library.clips) if library is not None else 0,
        "real_episodes": sum(is_real_index(k, mix.fraction) for k in range(episodes)),
        "licences": _licences(mix) if library is not None else {},
    }


def data_licences(mix, library, start_meta: dict | None) -> dict:
    """`data_licences` of a checkpoint's metadata: the synthetic data, the real-motion datasets trained on here and
    those inherited from the checkpoint the weights start from (`start_meta`: its metadata, or None)."""
    own = _licences(mix) if library is not None else {}
    inherited = {}
    if start_meta:
        inherited = dict(((start_meta.get("data") or {}).get("real_motion") or {}).get("licences") or {})
        inherited.update((start_meta.get("data_licences") or {}).get("datasets") or {})
    datasets = {"synthetic": {"licence": "this package's", "citation": "seeme_ros.data.synthetic"}, **inherited, **own}
    return {"datasets": datasets, "non_commercial": any("-NC" in d["licence"] for d in datasets.values())}


# ---- the loop ----------------------------------------------------------------------------------------------------


@dataclass
class RunOptions:
    """How to run (not what to train: that is the ``TrainConfig``)."""

    out: Path
    device: str = "auto"  # "auto" | "cpu" | "cuda"
    seed: int = 0
    resume: bool = False
    epochs: float | None = None  # sets the step count from the dataset size
    progress: bool = True


def train(cfg: TrainConfig, run: RunOptions, overrides: dict | None = None) -> int:
    """Train ``cfg.stage`` into ``run.out``; 0 on success. Raises ``TrainError`` for user errors. Multi-process
    (DistributedDataParallel) when launched by torchrun (WORLD_SIZE > 1)."""
    stage = STAGES[cfg.stage]
    overrides = overrides or {}
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = pick_device(run.device, local_rank)
    if world > 1:
        import torch.distributed as dist

        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cuda":
            torch.cuda.set_device(device)
    main_proc = rank == 0
    out = Path(run.out)
    if main_proc:
        out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(run.seed + rank)
    np.random.seed(run.seed + rank)
    say = print if main_proc else (lambda *a, **k: None)
    say(f"seeme-train {cfg.stage}: device {device}, world size {world}, out {out}")
    if overrides:
        say("command-line overrides: " + json.dumps(overrides))

    # ---- model -------------------------------------------------------------------------------------------------
    resume = run.resume and (out / TRAIN_STATE_JSON).is_file()
    if run.resume and not resume:
        say(f"--resume: no training state in {out}, starting from scratch")
    model, mcfg, start_meta = stage.build_model(cfg)
    if resume:
        try:
            loaded, _ = load_checkpoint(out, require_denoiser=model.denoiser is not None)
        except CheckpointError as e:
            raise TrainError(f"cannot resume: {e}") from e
        model.load_state_dict(loaded.state_dict(), strict=False)
        model.load_stats(loaded.stats())
    model.to(device)
    trainable = stage.trainable(model)
    say(
        f"parameters: VAE {count_parameters(model.vae):,}"
        + (f", denoiser {count_parameters(model.denoiser):,}" if model.denoiser is not None else "")
    )

    # ---- data --------------------------------------------------------------------------------------------------
    wcfg = mcfg.window
    gen_cfg = synthetic_config(cfg.data.synthetic_config)
    t0 = time.time()
    mix = cfg.data.real_motion
    library = load_real_motion(mix, say)
    train_eps = load_episodes("train", cfg.data.episodes, gen_cfg, cfg.data.cache_dir, progress=main_proc,
                              real=mix, library=library)  # fmt: skip
    val_eps = load_episodes("val", cfg.data.val_episodes, gen_cfg, cfg.data.cache_dir, progress=main_proc,
                            real=mix, library=library)  # fmt: skip
    variants = cfg.data.noise_variants if stage.noise_variants else 0
    train_ws = build_windows(train_eps, wcfg, cfg.data.stride, variants, gen_cfg, seed=run.seed)
    val_ws = build_windows(val_eps, wcfg, wcfg.frames, 1, gen_cfg, seed=run.seed + 1)
    say(f"data: {len(train_ws)} train windows ({len(train_eps)} episodes), {len(val_ws)} val windows, "
        f"{time.time() - t0:.1f} s")  # fmt: skip
    dataset, objective = stage.objective(model, cfg, train_ws, device, resume, run.seed + rank, say)

    steps = cfg.optim.steps
    if run.epochs is not None:
        steps = max(1, int(round(run.epochs * len(dataset) / (cfg.optim.batch_size * world))))
        cfg = replace(cfg, optim=replace(cfg.optim, steps=steps))
        say(f"--epochs {run.epochs}: {steps} steps")
    sampler = None
    if world > 1:
        from torch.utils.data.distributed import DistributedSampler

        sampler = DistributedSampler(dataset, shuffle=True, seed=run.seed, drop_last=True)
    gen = torch.Generator().manual_seed(run.seed + rank)
    loader = torch.utils.data.DataLoader(
        dataset,
        batch_size=min(cfg.optim.batch_size, len(dataset)),
        shuffle=sampler is None,
        sampler=sampler,
        drop_last=True,
        num_workers=cfg.num_workers,
        generator=gen,
        pin_memory=device.type == "cuda",
    )
    params = [p for p in trainable.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    step = 0
    if resume:
        step, _ = load_train_state(out, opt)
        say(f"resumed at step {step}")
    train_obj = objective
    if world > 1:
        train_obj = nn.parallel.DistributedDataParallel(
            objective, device_ids=[local_rank] if device.type == "cuda" else None
        )
    use_amp = cfg.amp and device.type == "cuda"

    log = CsvLog(out / "log.csv") if main_proc else None
    tb = None
    if main_proc:
        try:
            from torch.utils.tensorboard import SummaryWriter

            tb = SummaryWriter(str(out / "tb"))
        except ImportError:
            say("tensorboard not installed: CSV log only")

    # licences of the motion data these weights (and, for the denoiser, its VAE) were trained on
    licences = data_licences(mix, library, start_meta)

    def metadata(metrics: dict) -> dict:
        return {
            "data": {
                "source": cfg.data.source,
                "train_episodes": cfg.data.episodes,
                "val_episodes": cfg.data.val_episodes,
                "train_windows": len(train_ws),
                "stride": cfg.data.stride,
                "real_motion": real_motion_metadata(mix, library, cfg.data.episodes),
                "generator_config": to_dict(gen_cfg) if hasattr(gen_cfg, "__dataclass_fields__") else repr(gen_cfg),
            },
            "git_commit": git_commit(),
            "train_config": to_dict(cfg),
            "overrides": overrides,
            "seed": run.seed,
            "step": step,
            "metrics": metrics,
            "vae": {"dir": str(cfg.vae_dir), "metadata_step": start_meta.get("step")} if start_meta else None,
            "init": str(cfg.init_dir) or None,
            "data_licences": licences,
            "parameters": {
                "vae": count_parameters(model.vae),
                "denoiser": count_parameters(model.denoiser) if model.denoiser is not None else 0,
            },
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }

    def run_validation() -> dict:
        res = stage.validate(model, cfg, val_ws, device)
        stage.train_mode(model)
        return res

    def save(metrics: dict) -> None:
        save_checkpoint(out, model, metadata(metrics))
        save_train_state(out, opt, step, {"stage": cfg.stage})

    last_val: dict = {}
    stage.train_mode(model)
    bar = None
    if main_proc and run.progress:
        from tqdm import tqdm

        bar = tqdm(total=steps, initial=step, desc=f"train {cfg.stage}", unit="step", dynamic_ncols=True)
    it = infinite(loader, sampler)
    running: dict[str, float] = {}
    n_running = 0
    t_start = time.time()
    while step < steps:
        batch = {k: v.to(device, non_blocking=True) for k, v in next(it).items()}
        for g in opt.param_groups:
            g["lr"] = lr_at(step, cfg.optim)
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=use_amp):
            losses = train_obj(batch)
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        gnorm = torch.nn.utils.clip_grad_norm_(params, cfg.optim.grad_clip) if cfg.optim.grad_clip > 0 else None
        opt.step()
        step += 1
        for k, v in losses.items():
            running[k] = running.get(k, 0.0) + float(v.detach())
        n_running += 1
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{float(losses['loss']):.4f}")
        if main_proc and (step % cfg.log.log_every == 0 or step == steps):
            row = {"step": step, "time_s": round(time.time() - t_start, 1), "lr": lr_at(step - 1, cfg.optim)}
            row.update({f"train/{k}": v / n_running for k, v in running.items()})
            if gnorm is not None:
                row["train/grad_norm"] = float(gnorm)
            running, n_running = {}, 0
            if step % cfg.log.val_every == 0 or step == steps:
                last_val = run_validation()
                row.update(last_val)
                say(f"step {step}: " + ", ".join(f"{k} {v:.4g}" for k, v in row.items() if k != "step"))
            log.write(row)
            if tb is not None:
                for k, v in row.items():
                    if k != "step":
                        tb.add_scalar(k, v, step)
        if main_proc and (step % cfg.log.ckpt_every == 0 or step == steps):
            save(last_val)
    if bar is not None:
        bar.close()
    if main_proc:
        if not last_val:
            last_val = run_validation()
            save(last_val)
        if tb is not None:
            tb.close()
        say(f"done: {step} steps in {time.time() - t_start:.0f} s; checkpoint {out}")
    if world > 1:
        import torch.distributed as dist

        dist.barrier()
        dist.destroy_process_group()
    return 0
