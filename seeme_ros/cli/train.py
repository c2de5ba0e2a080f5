"""seeme-train: train the motion VAE (`seeme-train vae`), then the latent denoiser (`seeme-train denoiser`).

    seeme-train vae --config train/vae --episodes 200 --out runs/vae
    seeme-train denoiser --config train/denoiser --vae runs/vae --out runs/full
    seeme-train distill --config train/distill --out runs/lcm     (few-step student, model/distill.py)

Data: windows cut from synthetic episodes of the train split (`data/windows.py`), validation on the val split with
`seeme_ros.metrics.window_metrics`. Logs: tqdm progress, `log.csv` and TensorBoard events in the output directory.
Checkpoints (`model/checkpoint.py`: safetensors + JSON) every `log.ckpt_every` steps and at the end; `--resume`
continues from the output directory. Multi-GPU: run under `torchrun` (DistributedDataParallel when WORLD_SIZE > 1);
CUDA autocast (bf16) when `amp` is on and the device is CUDA. Command-line flags override the train config and are
printed and recorded in the checkpoint metadata.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from seeme_ros.body.fk import BuiltinSkeleton, kinematic_chain
from seeme_ros.config import ConfigError, load_dataclass, load_yaml, to_dict
from seeme_ros.data.windows import (
    ConditionedDataset,
    DataConfig,
    MotionDataset,
    WindowSet,
    build_windows,
    load_episodes,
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
from seeme_ros.model.denoiser import ConditionInputs
from seeme_ros.model.diffusion import LatentDiffusion
from seeme_ros.model.vae import kl_divergence


@dataclass(frozen=True)
class OptimConfig:
    lr: float = 1e-4
    weight_decay: float = 0.0
    batch_size: int = 64
    steps: int = 2000
    warmup_steps: int = 100
    min_lr_ratio: float = 0.1  # cosine decay to lr * min_lr_ratio
    grad_clip: float = 1.0


@dataclass(frozen=True)
class LossConfig:
    """VAE losses (SmoothL1 with `smooth_beta`, metres for joints / translation) and the KL weight."""

    feature: float = 1.0
    joints: float = 1.0
    transl: float = 1.0
    kl: float = 1e-4
    smooth_beta: float = 0.01


@dataclass(frozen=True)
class CondDropoutConfig:
    """Per-sample condition dropout in denoiser training (learned null tokens); `all` drops every condition."""

    interactee: float = 0.1
    scene: float = 0.1
    camera: float = 0.1
    all: float = 0.1


@dataclass(frozen=True)
class LogConfig:
    log_every: int = 50
    val_every: int = 500
    ckpt_every: int = 500
    val_windows: int = 128
    val_steps: int = 20  # DDIM steps of the denoiser validation


@dataclass(frozen=True)
class TrainConfig:
    stage: Literal["vae", "denoiser"]
    model: str = "default"  # model config; denoiser stage: "" = the VAE checkpoint's (`denoiser_model_config`)
    vae_dir: str = ""  # denoiser stage: directory of the trained VAE
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    cond_dropout: CondDropoutConfig = field(default_factory=CondDropoutConfig)
    log: LogConfig = field(default_factory=LogConfig)
    amp: bool = True  # CUDA autocast (bf16); ignored on CPU
    num_workers: int = 0


def denoiser_model_config(vae_cfg: ModelConfig, name: str) -> ModelConfig:
    """The model config of the denoiser stage: the VAE checkpoint's, or `name` (e.g. a variant with the headset
    trajectory or another scene encoder) when its VAE-relevant parts (window frames / fps, features, vae) match."""
    if not name:
        return vae_cfg
    cfg = ModelConfig.load(name)
    mism = [
        k
        for k, a, b in (
            ("window.frames", cfg.window.frames, vae_cfg.window.frames),
            ("window.fps", cfg.window.fps, vae_cfg.window.fps),
            ("features", cfg.features, vae_cfg.features),
            ("vae", cfg.vae, vae_cfg.vae),
        )
        if a != b
    ]
    if mism:
        raise ConfigError(f"model config {name!r} does not match the VAE checkpoint in: {', '.join(mism)}")
    return cfg


# ---- helpers -----------------------------------------------------------------------------------------------------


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


def fk_from_rotmats(local_rots: torch.Tensor, transl: torch.Tensor, betas: torch.Tensor) -> torch.Tensor:
    """Built-in skeleton FK on local rotation matrices (B, F, 24, 3, 3), transl (B, F, 3), betas (B, 10)."""
    rest = BuiltinSkeleton().rest_joints(betas)[:, None].expand(-1, local_rots.shape[1], -1, -1)
    joints, _ = kinematic_chain(local_rots, rest)
    return joints + transl.unsqueeze(-2)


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


# ---- losses ------------------------------------------------------------------------------------------------------


class VAEObjective(nn.Module):
    """Feature reconstruction + FK joints (pelvis-aligned) + pelvis translation + KL."""

    def __init__(self, model: SeeMe, loss: LossConfig):
        super().__init__()
        self.model = model
        self.loss = loss

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        m, lc = self.model, self.loss
        feat = m.features(batch["orient"], batch["pose"], batch["transl"])
        rec, mu, logvar = m.vae(feat, sample=True)
        rec = rec.float()
        raw = m.feat_norm.inverse(rec)
        joints = fk_from_rotmats(m.codec.rotmats(raw), raw[..., -3:], batch["betas"])
        with torch.no_grad():
            gt_rot = m.codec.rotmats(m.codec.encode(batch["orient"], batch["pose"], batch["transl"]))
            gt = fk_from_rotmats(gt_rot, batch["transl"], batch["betas"])
        beta = lc.smooth_beta
        l_feat = F.smooth_l1_loss(rec, feat, beta=1.0)
        l_joints = F.smooth_l1_loss(joints - joints[..., :1, :], gt - gt[..., :1, :], beta=beta)
        l_transl = F.smooth_l1_loss(joints[..., 0, :], gt[..., 0, :], beta=beta)
        l_kl = kl_divergence(mu.float(), logvar.float())
        total = lc.feature * l_feat + lc.joints * l_joints + lc.transl * l_transl + lc.kl * l_kl
        return {"loss": total, "feature": l_feat, "joints": l_joints, "transl": l_transl, "kl": l_kl}


class DenoiserObjective(nn.Module):
    """Epsilon-prediction MSE on normalised latents, with per-sample condition dropout."""

    def __init__(self, model: SeeMe, diffusion: LatentDiffusion, drop: CondDropoutConfig):
        super().__init__()
        self.model = model
        self.diffusion = diffusion
        self.drop = drop

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        m, d = self.model, self.drop
        B = batch["orient"].shape[0]
        dev = batch["orient"].device
        with torch.no_grad():
            if "z_mu" in batch:  # precomputed by the frozen VAE
                mu, mu_i, logvar_i = batch["z_mu"], batch["i_mu"], batch["i_logvar"]
            else:
                mu, _ = m.vae.encode(m.features(batch["orient"], batch["pose"], batch["transl"]))
                mu_i, logvar_i = m.vae.encode(m.features(batch["i_orient"], batch["i_pose"], batch["i_transl"]))
            z0 = m.normalise_latent(mu.float())
            z_i = mu_i.float() + torch.randn_like(mu_i.float()) * torch.exp(0.5 * logvar_i.float())
            z_i = m.normalise_latent(z_i)  # the public code conditions on a posterior sample
        keep_all = torch.rand(B, device=dev) >= d.all
        keep = {
            "interactee": batch["i_present"].bool() & (torch.rand(B, device=dev) >= d.interactee) & keep_all,
            "scene": batch["has_scene"].bool() & (torch.rand(B, device=dev) >= d.scene) & keep_all,
            "camera": (torch.rand(B, device=dev) >= d.camera) & keep_all,
        }
        cond = ConditionInputs(interactee=z_i, scene=batch["scene"], camera=batch["camera"], keep=keep)
        tokens = m.denoiser.encode_conditions(cond, B)
        noise = torch.randn_like(z0)
        t = torch.randint(0, self.diffusion.cfg.train_steps, (B,), device=dev)
        zt = self.diffusion.add_noise(z0, noise, t)
        eps = m.denoiser(zt, t, tokens).float()
        loss = F.mse_loss(eps, noise)
        return {"loss": loss}


@torch.no_grad()
def encode_windowset(model: SeeMe, ws: WindowSet, device, chunk: int = 256) -> dict[str, torch.Tensor]:
    """Posterior mean / log-variance of every wearer and interactee (all variants) window (CPU tensors)."""

    def enc(orient, pose, transl):
        mus, lvs = [], []
        for i in range(0, orient.shape[0], chunk):
            sl = slice(i, i + chunk)
            f = model.features(*(torch.as_tensor(a[sl], device=device) for a in (orient, pose, transl)))
            mu, lv = model.vae.encode(f)
            mus.append(mu.float().cpu())
            lvs.append(lv.float().cpu())
        return torch.cat(mus), torch.cat(lvs)

    wearer_mu, _ = enc(ws.wearer_orient, ws.wearer_pose, ws.wearer_transl)
    inter = [enc(ws.inter_orient[v], ws.inter_pose[v], ws.inter_transl[v]) for v in range(ws.variants)]
    return {
        "wearer_mu": wearer_mu,
        "inter_mu": torch.stack([m for m, _ in inter]),
        "inter_logvar": torch.stack([lv for _, lv in inter]),
    }


# ---- validation --------------------------------------------------------------------------------------------------


@torch.no_grad()
def validate_vae(model: SeeMe, ws: WindowSet, max_windows: int, device, fps: float) -> dict[str, float]:
    """Reconstruction metrics (posterior mean) of the wearer windows."""
    from seeme_ros.metrics import MetricAccumulator, window_metrics

    model.eval()
    n = min(len(ws), max_windows)
    idx = np.linspace(0, len(ws) - 1, n).astype(int)
    acc = MetricAccumulator()
    feat_err = []
    for chunk in np.array_split(idx, max(1, n // 64)):
        orient, pose, transl, betas = (
            torch.as_tensor(a[chunk], device=device)
            for a in (ws.wearer_orient, ws.wearer_pose, ws.wearer_transl, ws.wearer_betas)
        )
        feat = model.features(orient, pose, transl)
        mu, _ = model.vae.encode(feat)
        rec = model.vae.decode(mu)
        feat_err.append(float((rec - feat).abs().mean()))
        raw = model.feat_norm.inverse(rec)
        rot = model.codec.rotmats(raw)
        pred = fk_from_rotmats(rot, raw[..., -3:], betas).cpu().numpy()
        gt_rot = model.codec.rotmats(model.codec.encode(orient, pose, transl))
        gt = fk_from_rotmats(gt_rot, transl, betas).cpu().numpy()
        rot, gt_rot = rot[:, :, 0].cpu().numpy(), gt_rot[:, :, 0].cpu().numpy()
        for k in range(len(chunk)):
            acc.add(window_metrics(pred[k], gt[k], rot[k], gt_rot[k], fps))
    out = {f"val/{k}": v for k, v in acc.means().items() if k != "count"}
    out["val/feature_l1"] = float(np.mean(feat_err))
    return out


@torch.no_grad()
def validate_denoiser(model: SeeMe, ws: WindowSet, max_windows: int, device, steps: int) -> dict[str, float]:
    from seeme_ros.model.estimator import Estimator
    from seeme_ros.model.evaluate import evaluate_windowset

    model.eval()
    est = Estimator(model, device=device)
    res = evaluate_windowset(est, ws, settings=("full", "uncond"), max_windows=max_windows, steps=steps)
    out = {}
    for setting, metrics in res.items():
        for k, v in metrics.items():
            if k != "count":
                out[f"val_{setting}/{k}"] = v
    return out


# ---- main loop ---------------------------------------------------------------------------------------------------


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="seeme-train", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("stage", choices=("vae", "denoiser"))
    p.add_argument("--config", help="train config name or YAML path (default: train/<stage>)")
    p.add_argument("--model", help="model config name or path (VAE stage; overrides the train config's `model`)")
    p.add_argument("--vae", help="denoiser stage: the trained VAE's output directory")
    p.add_argument("--data", choices=("synthetic",), default=None, help="training data source")
    p.add_argument("--episodes", type=int, help="number of training episodes")
    p.add_argument("--val-episodes", type=int, help="number of validation episodes")
    p.add_argument("--cache-dir", help="episode cache directory ('' = none)")
    p.add_argument("--out", required=True, help="output directory (checkpoint, log.csv, TensorBoard events)")
    p.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--steps", type=int, help="optimizer steps")
    g.add_argument("--epochs", type=float, help="epochs over the training windows (sets the step count)")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--threads", type=int, help="torch CPU threads")
    p.add_argument("--no-progress", action="store_true", help="no tqdm progress bars")
    return p.parse_args(argv)


def build_config(args) -> tuple[TrainConfig, dict]:
    name = args.config or f"train/{args.stage}"
    raw = load_yaml(name)
    cfg = load_dataclass(TrainConfig, raw, "train")
    if cfg.stage != args.stage:
        raise ConfigError(f"{name}: stage is {cfg.stage!r} but the command is {args.stage!r}")
    overrides = {}
    data, optim = cfg.data, cfg.optim
    for flag, obj, key in (
        ("data", "data", "source"),
        ("episodes", "data", "episodes"),
        ("val_episodes", "data", "val_episodes"),
        ("cache_dir", "data", "cache_dir"),
        ("steps", "optim", "steps"),
        ("batch_size", "optim", "batch_size"),
        ("lr", "optim", "lr"),
    ):
        v = getattr(args, flag)
        if v is not None:
            overrides[f"{obj}.{key}"] = v
            if obj == "data":
                data = replace(data, **{key: v})
            else:
                optim = replace(optim, **{key: v})
    cfg = replace(cfg, data=data, optim=optim)
    if args.model:
        overrides["model"] = args.model
        cfg = replace(cfg, model=args.model)
    if args.vae:
        overrides["vae_dir"] = args.vae
        cfg = replace(cfg, vae_dir=args.vae)
    if cfg.stage == "denoiser" and not cfg.vae_dir:
        raise ConfigError("the denoiser stage needs the trained VAE: --vae DIR (or vae_dir in the train config)")
    return cfg, overrides


def main(argv=None) -> int:
    rest = sys.argv[1:] if argv is None else list(argv)
    if rest[:1] == ["distill"]:  # latent consistency distillation lives in model/distill.py
        from seeme_ros.model.distill import main as distill_main

        return distill_main(rest[1:])
    args = parse_args(argv)
    try:
        cfg, overrides = build_config(args)
    except ConfigError as e:
        print(f"seeme-train: {e}", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)

    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    device = pick_device(args.device, local_rank)
    if world > 1:
        import torch.distributed as dist

        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        if device.type == "cuda":
            torch.cuda.set_device(device)
    main_proc = rank == 0
    out = Path(args.out)
    if main_proc:
        out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(args.seed + rank)
    np.random.seed(args.seed + rank)
    say = print if main_proc else (lambda *a, **k: None)
    say(f"seeme-train {cfg.stage}: device {device}, world size {world}, out {out}")
    if overrides:
        say("command-line overrides: " + json.dumps(overrides))

    # ---- model -------------------------------------------------------------------------------------------------
    resume = args.resume and (out / TRAIN_STATE_JSON).is_file()
    if args.resume and not resume:
        say(f"--resume: no training state in {out}, starting from scratch")
    vae_meta: dict = {}
    if cfg.stage == "vae":
        mcfg = ModelConfig.load(cfg.model)
        model = SeeMe(mcfg, with_denoiser=False)
    else:
        try:
            vae_model, vae_meta = load_checkpoint(cfg.vae_dir, require_denoiser=False)
        except CheckpointError as e:
            print(f"seeme-train: {e}", file=sys.stderr)
            return 2
        try:
            mcfg = denoiser_model_config(vae_model.cfg, cfg.model)
        except ConfigError as e:
            print(f"seeme-train: {e}", file=sys.stderr)
            return 2
        model = SeeMe(mcfg, with_denoiser=True)
        model.vae.load_state_dict(vae_model.vae.state_dict())
        model.load_stats(vae_model.stats())
        model.vae.requires_grad_(False)
    if resume:
        try:
            loaded, _ = load_checkpoint(out, require_denoiser=cfg.stage == "denoiser")
        except CheckpointError as e:
            print(f"seeme-train: cannot resume: {e}", file=sys.stderr)
            return 2
        model.load_state_dict(loaded.state_dict(), strict=False)
        model.load_stats(loaded.stats())
    model.to(device)
    trainable = model.vae if cfg.stage == "vae" else model.denoiser
    say(
        f"parameters: VAE {count_parameters(model.vae):,}"
        + (f", denoiser {count_parameters(model.denoiser):,}" if model.denoiser is not None else "")
    )

    # ---- data --------------------------------------------------------------------------------------------------
    wcfg = mcfg.window
    gen_cfg = synthetic_config(cfg.data.synthetic_config)
    t0 = time.time()
    train_eps = load_episodes("train", cfg.data.episodes, gen_cfg, cfg.data.cache_dir, progress=main_proc)
    val_eps = load_episodes("val", cfg.data.val_episodes, gen_cfg, cfg.data.cache_dir, progress=main_proc)
    variants = cfg.data.noise_variants if cfg.stage == "denoiser" else 0
    train_ws = build_windows(train_eps, wcfg, cfg.data.stride, variants, gen_cfg, seed=args.seed)
    val_ws = build_windows(val_eps, wcfg, wcfg.frames, 1, gen_cfg, seed=args.seed + 1)
    say(f"data: {len(train_ws)} train windows ({len(train_eps)} episodes), {len(val_ws)} val windows, "
        f"{time.time() - t0:.1f} s")  # fmt: skip

    if cfg.stage == "vae":
        dataset = MotionDataset(train_ws)
        if not resume:
            with torch.no_grad():
                feats = model.codec.encode(dataset.orient, dataset.pose, dataset.transl)
                model.feat_norm.fit(feats.to(device))
        objective: nn.Module = VAEObjective(model, cfg.loss)
    else:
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
        dataset = ConditionedDataset(train_ws, noisy=True, seed=args.seed + rank, latents=latents)
        objective = DenoiserObjective(model, LatentDiffusion(mcfg.diffusion), cfg.cond_dropout)

    steps = cfg.optim.steps
    if args.epochs is not None:
        steps = max(1, int(round(args.epochs * len(dataset) / (cfg.optim.batch_size * world))))
        cfg = replace(cfg, optim=replace(cfg.optim, steps=steps))
        say(f"--epochs {args.epochs}: {steps} steps")
    sampler = None
    if world > 1:
        from torch.utils.data.distributed import DistributedSampler

        sampler = DistributedSampler(dataset, shuffle=True, seed=args.seed, drop_last=True)
    gen = torch.Generator().manual_seed(args.seed + rank)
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

    def metadata(metrics: dict) -> dict:
        return {
            "data": {
                "source": cfg.data.source,
                "train_episodes": cfg.data.episodes,
                "val_episodes": cfg.data.val_episodes,
                "train_windows": len(train_ws),
                "stride": cfg.data.stride,
                "generator_config": to_dict(gen_cfg) if hasattr(gen_cfg, "__dataclass_fields__") else repr(gen_cfg),
            },
            "git_commit": git_commit(),
            "train_config": to_dict(cfg),
            "overrides": overrides,
            "seed": args.seed,
            "step": step,
            "metrics": metrics,
            "vae": {"dir": str(cfg.vae_dir), "metadata_step": vae_meta.get("step")} if vae_meta else None,
            "parameters": {
                "vae": count_parameters(model.vae),
                "denoiser": count_parameters(model.denoiser) if model.denoiser is not None else 0,
            },
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }

    def run_validation() -> dict:
        if cfg.stage == "vae":
            res = validate_vae(model, val_ws, cfg.log.val_windows, device, wcfg.fps)
        else:
            res = validate_denoiser(model, val_ws, cfg.log.val_windows, device, cfg.log.val_steps)
        if cfg.stage == "vae":
            model.vae.train()
        else:
            model.denoiser.train()
        return res

    def save(metrics: dict) -> None:
        save_checkpoint(out, model, metadata(metrics))
        save_train_state(out, opt, step, {"stage": cfg.stage})

    last_val: dict = {}
    trainable.train()
    if cfg.stage == "denoiser":
        model.vae.eval()
    bar = None
    if main_proc and not args.no_progress:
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


if __name__ == "__main__":
    sys.exit(main())
