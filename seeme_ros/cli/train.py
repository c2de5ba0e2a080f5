"""seeme-train: train the motion VAE (`seeme-train vae`), then the latent denoiser (`seeme-train denoiser`).

    seeme-train vae --config train/vae --episodes 200 --out runs/vae
    seeme-train denoiser --config train/denoiser --vae runs/vae --out runs/full
    seeme-train distill --config train/distill --out runs/lcm     (few-step student, train/distill.py)

Data: windows cut from synthetic episodes of the train split (`data/windows.py`), validation on the val split with
`seeme_ros.metrics.window_metrics`. Logs: tqdm progress, `log.csv` and TensorBoard events in the output directory.
Checkpoints (`model/checkpoint.py`: safetensors + JSON) every `log.ckpt_every` steps and at the end; `--resume`
continues from the output directory. Multi-GPU: run under `torchrun` (DistributedDataParallel when WORLD_SIZE > 1);
CUDA autocast (bf16) when `amp` is on and the device is CUDA. Command-line flags override the train config and are
printed and recorded in the checkpoint metadata.

This module only parses the command line; the loop, objectives and validation are ``seeme_ros.train``. A new stage is
a ``train.loop.Stage`` in ``train.loop.STAGES``: it becomes a subcommand here.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import torch

from seeme_ros.config import ConfigError, load_dataclass, load_yaml
from seeme_ros.train.config import TrainConfig, add_real_motion_arguments, real_motion_flags
from seeme_ros.train.loop import STAGES, RunOptions, TrainError, train


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="seeme-train", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("stage", choices=tuple(STAGES))
    p.add_argument("--config", help="train config name or YAML path (default: train/<stage>)")
    p.add_argument("--model", help="model config name or path (VAE stage; overrides the train config's `model`)")
    p.add_argument("--vae", help="denoiser stage: the trained VAE's output directory")
    p.add_argument("--data", choices=("synthetic",), default=None, help="training data source")
    p.add_argument("--episodes", type=int, help="number of training episodes")
    p.add_argument("--val-episodes", type=int, help="number of validation episodes")
    p.add_argument("--cache-dir", help="episode cache directory ('' = none)")
    add_real_motion_arguments(p)
    p.add_argument("--init", help="fine-tune: start the trained part from this checkpoint directory (init_dir)")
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
    real = real_motion_flags(data.real_motion, args, overrides)
    cfg = replace(cfg, data=replace(data, real_motion=real), optim=optim)
    if args.init:
        overrides["init_dir"] = args.init
        cfg = replace(cfg, init_dir=args.init)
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
    if rest[:1] == ["distill"]:  # latent consistency distillation lives in train/distill.py
        from seeme_ros.train.distill import main as distill_main

        return distill_main(rest[1:])
    args = parse_args(argv)
    try:
        cfg, overrides = build_config(args)
    except ConfigError as e:
        print(f"seeme-train: {e}", file=sys.stderr)
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    run = RunOptions(out=args.out, device=args.device, seed=args.seed, resume=args.resume, epochs=args.epochs,
                     progress=not args.no_progress)  # fmt: skip
    try:
        return train(cfg, run, overrides)
    except TrainError as e:
        print(f"seeme-train: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
