"""Latent consistency distillation (LCM, Luo et al. 2023; MotionLCM, Dai et al. ECCV 2024) of a trained denoiser.

    seeme-train distill --config train/distill --out runs/lcm [--teacher DIR] [--steps N] [--threads 1]

The student is the teacher's denoiser (same architecture, initialised from its weights) plus a guidance-scale
embedding (`DenoiserConfig.guidance_embedding`), so classifier-free guidance costs no second batch at inference. It
learns the consistency function f(x_t, t, w, c) = c_skip(t) x_t + c_out(t) x0(x_t, eps_student) on the teacher's
`lcm_origin_steps`-step DDIM grid: for a training latent z0 (normalised wearer latent from the frozen VAE), a grid
timestep t and its predecessor s = t - T / N,

    x_t   = add_noise(z0, noise, t)
    x_s   = DDIM(t -> s) with the teacher's guided noise  e_u + w (e_c - e_u)     (w ~ U[w_min, w_max])
    loss  = Huber(f_student(x_t, t, w, c), f_target(x_s, s, w, c))                 (target: EMA of the student)

Conditions (interactee posterior sample, scene, headset trajectory) and their per-sample dropout are those of the
denoiser stage, so one student serves full / no_interactee / no_scene / unconditional estimation. The VAE and the
statistics are copied from the teacher; the checkpoint's config says `diffusion.sampler: lcm`, which the estimator
follows (multistep consistency sampling, model/sampling.py) without its callers knowing. Data: windows of the
synthetic world's train split (data/windows.py), as in the denoiser stage, mixed with real-motion-world episodes
when `data.real_motion.fraction` > 0 (`--real-fraction` / `--real-datasets`, the denoiser stage's code): distil a
teacher on its own mix (its metadata's `data.real_motion`). The student's metadata carries the data licences of the
teacher and of the motion it was distilled on.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch

from seeme_ros.config import ConfigError, load_dataclass, load_yaml, to_dict
from seeme_ros.data.windows import ConditionedDataset, DataConfig, build_windows, load_episodes, synthetic_config
from seeme_ros.model import SeeMe
from seeme_ros.model.checkpoint import (
    DEFAULT_CHECKPOINT,
    CheckpointError,
    checkpoint_id,
    load_checkpoint,
    save_checkpoint,
)
from seeme_ros.model.denoiser import ConditionInputs
from seeme_ros.model.diffusion import LatentDiffusion
from seeme_ros.model.sampling import consistency_boundary, lcm_origin_timesteps
from seeme_ros.train.config import CondDropoutConfig, add_real_motion_arguments, real_motion_flags
from seeme_ros.train.loop import TrainError, data_licences, load_real_motion, real_motion_metadata


@dataclass(frozen=True)
class DistillConfig:
    """config/train/distill.yaml."""

    teacher: str = ""  # teacher checkpoint directory ("" = the shipped default)
    data: DataConfig = field(default_factory=DataConfig)
    steps: int = 4000
    batch_size: int = 128
    lr: float = 1e-4
    warmup_steps: int = 100
    grad_clip: float = 1.0
    ema_decay: float = 0.95  # target network (LCM)
    origin_steps: int = 50  # the teacher's DDIM grid (N) the student learns to jump along
    w_min: float = 1.0  # guidance scales sampled per training latent
    w_max: float = 5.0
    huber_c: float = 0.001
    sample_steps: int = 2  # the student checkpoint's default sampling steps (diffusion.sample_steps)
    cond_dropout: CondDropoutConfig = field(default_factory=CondDropoutConfig)  # the values: distill.yaml
    log_every: int = 50
    ckpt_every: int = 500


def _huber(a: torch.Tensor, b: torch.Tensor, c: float) -> torch.Tensor:
    return (torch.sqrt((a.float() - b.float()) ** 2 + c**2) - c).mean()


def student_from_teacher(teacher: SeeMe, cfg: DistillConfig) -> SeeMe:
    """The student model: the teacher's config with the guidance embedding and the lcm sampler, its weights copied."""
    tc = teacher.cfg
    scfg = replace(
        tc,
        denoiser=replace(tc.denoiser, guidance_embedding=True),
        diffusion=replace(tc.diffusion, sampler="lcm", lcm_origin_steps=cfg.origin_steps,
                          sample_steps=cfg.sample_steps),
    )  # fmt: skip
    student = SeeMe(scfg, with_denoiser=True)
    missing, unexpected = student.load_state_dict(teacher.state_dict(), strict=False)
    if unexpected or any(not k.startswith("denoiser.guidance_mlp") for k in missing):
        raise RuntimeError(f"student does not match the teacher: missing {missing}, unexpected {unexpected}")
    return student


@torch.no_grad()
def _encode(model: SeeMe, orient, pose, transl, chunk: int = 256):
    mus, lvs = [], []
    for i in range(0, orient.shape[0], chunk):
        sl = slice(i, i + chunk)
        mu, lv = model.vae.encode(model.features(*(torch.as_tensor(a[sl]) for a in (orient, pose, transl))))
        mus.append(mu.float())
        lvs.append(lv.float())
    return torch.cat(mus), torch.cat(lvs)


class ConsistencyObjective:
    """One consistency-distillation loss evaluation on a batch (ConditionedDataset keys with precomputed latents)."""

    def __init__(self, teacher: SeeMe, student: SeeMe, target: SeeMe, cfg: DistillConfig):
        self.teacher, self.student, self.target, self.cfg = teacher, student, target, cfg
        dc = teacher.cfg.diffusion
        self.alphas = LatentDiffusion(dc).ddpm.alphas_cumprod.float()
        self.grid = torch.as_tensor(lcm_origin_timesteps(replace(dc, lcm_origin_steps=cfg.origin_steps)))
        self.jump = dc.train_steps // cfg.origin_steps

    def _x0(self, x, eps, t):
        a = self.alphas[t].view(-1, 1, 1)
        return (x - (1 - a).sqrt() * eps) / a.sqrt()

    def _f(self, x, eps, t):
        c_skip, c_out = (torch.as_tensor(c, dtype=torch.float32).view(-1, 1, 1) for c in consistency_boundary(t))
        return c_skip * x + c_out * self._x0(x, eps, t)

    def __call__(self, batch: dict, gen: torch.Generator) -> torch.Tensor:
        cfg, m = self.cfg, self.teacher
        B = batch["z_mu"].shape[0]
        rnd = lambda: torch.rand(B, generator=gen)  # noqa: E731
        d = cfg.cond_dropout
        z0 = m.normalise_latent(batch["z_mu"].float())
        z_i = batch["i_mu"] + torch.randn(batch["i_mu"].shape, generator=gen) * torch.exp(0.5 * batch["i_logvar"])
        z_i = m.normalise_latent(z_i)
        keep_all = rnd() >= d.all
        keep = {
            "interactee": batch["i_present"].bool() & (rnd() >= d.interactee) & keep_all,
            "scene": batch["has_scene"].bool() & (rnd() >= d.scene) & keep_all,
            "camera": (rnd() >= d.camera) & keep_all,
        }
        cond = ConditionInputs(interactee=z_i, scene=batch["scene"], camera=batch["camera"], keep=keep)
        t = self.grid[torch.randint(0, len(self.grid), (B,), generator=gen)]
        s = (t - self.jump).clamp_min(0)
        w = m.denoiser.null["scene"].new_empty(B).uniform_(cfg.w_min, cfg.w_max, generator=gen)
        noise = torch.randn(z0.shape, generator=gen)
        a_t = self.alphas[t].view(-1, 1, 1)
        x_t = a_t.sqrt() * z0 + (1 - a_t).sqrt() * noise
        with torch.no_grad():
            tok = m.denoiser.encode_conditions(cond, B)
            unc = m.denoiser.encode_conditions(ConditionInputs(), B)
            e_c, e_u = m.denoiser(torch.cat([x_t, x_t]), torch.cat([t, t]), torch.cat([tok, unc])).chunk(2)
            eps = e_u + w.view(-1, 1, 1) * (e_c - e_u)
            x0 = self._x0(x_t, eps, t)
            a_s = self.alphas[s].view(-1, 1, 1)
            x_s = a_s.sqrt() * x0 + (1 - a_s).sqrt() * eps  # DDIM (eta 0) from t to s
            tgt_tok = self.target.denoiser.encode_conditions(cond, B)
            f_target = self._f(x_s, self.target.denoiser(x_s, s, tgt_tok, w), s)
        stok = self.student.denoiser.encode_conditions(cond, B)
        f_student = self._f(x_t, self.student.denoiser(x_t, t, stok, w), t)
        return _huber(f_student, f_target, cfg.huber_c)


def git_commit() -> str | None:
    """HEAD of the source tree, "-dirty" with uncommitted changes; None outside a git checkout."""
    import subprocess

    def git(*a):
        r = subprocess.run(["git", *a], cwd=Path(__file__).resolve().parent, capture_output=True, text=True, timeout=5)
        return r.stdout.strip() if r.returncode == 0 else None

    try:
        head = git("rev-parse", "HEAD")
        return head and head + ("-dirty" if git("status", "--porcelain", "--untracked-files=no") else "")
    except (OSError, subprocess.SubprocessError):
        return None


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default="train/distill", help="distillation config name or YAML (train/distill)")
    p.add_argument("--teacher", help="teacher checkpoint directory (default: the config's, else the shipped one)")
    p.add_argument("--out", required=True, help="output checkpoint directory")
    p.add_argument("--steps", type=int, help="optimizer steps")
    p.add_argument("--episodes", type=int, help="training episodes")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--cache-dir", help="episode cache directory")
    add_real_motion_arguments(p)
    p.add_argument("--w-min", type=float, help="smallest guidance scale trained on (w_min)")
    p.add_argument("--w-max", type=float, help="largest guidance scale trained on (w_max)")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true")


def build_config(args) -> tuple[DistillConfig, dict]:
    cfg = load_dataclass(DistillConfig, load_yaml(args.config), "distill")
    overrides = {}
    for flag, key in (("teacher", "teacher"), ("steps", "steps"), ("batch_size", "batch_size"), ("lr", "lr"),
                      ("w_min", "w_min"), ("w_max", "w_max")):  # fmt: skip
        v = getattr(args, flag)
        if v is not None:
            overrides[key] = v
            cfg = replace(cfg, **{key: v})
    for flag, key in (("episodes", "episodes"), ("cache_dir", "cache_dir")):
        v = getattr(args, flag)
        if v is not None:
            overrides[f"data.{key}"] = v
            cfg = replace(cfg, data=replace(cfg.data, **{key: v}))
    cfg = replace(cfg, data=replace(cfg.data, real_motion=real_motion_flags(cfg.data.real_motion, args, overrides)))
    if not 1.0 <= cfg.w_min <= cfg.w_max:
        raise ConfigError(f"guidance range must satisfy 1 <= w_min <= w_max, got [{cfg.w_min}, {cfg.w_max}]")
    return cfg, overrides


def run(args) -> int:
    try:
        cfg, overrides = build_config(args)
    except ConfigError as e:
        print(f"seeme-train distill: {e}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    teacher_dir = Path(cfg.teacher) if cfg.teacher else DEFAULT_CHECKPOINT
    try:
        teacher, tmeta = load_checkpoint(teacher_dir, require_denoiser=True)
    except CheckpointError as e:
        print(f"seeme-train distill: {e}", file=sys.stderr)
        return 2
    if teacher.cfg.diffusion.sampler != "ddim":
        print(f"seeme-train distill: teacher {teacher_dir} is not a DDIM model", file=sys.stderr)
        return 2
    teacher.requires_grad_(False).eval()
    student = student_from_teacher(teacher, cfg).eval()  # dropout off: the student regresses deterministic targets
    student.vae.requires_grad_(False)
    target = copy.deepcopy(student).requires_grad_(False).eval()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    say = print
    tid = checkpoint_id(teacher_dir)
    say(f"seeme-train distill: teacher {tid} ({teacher_dir}), out {out}, {cfg.steps} steps, batch {cfg.batch_size}")
    if overrides:
        say("command-line overrides: " + json.dumps(overrides))

    # ---- data (the denoiser stage's windows; latents from the frozen VAE) --------------------------------------
    t0 = time.time()
    gen_cfg = synthetic_config(cfg.data.synthetic_config)
    mix = cfg.data.real_motion
    taught = (tmeta.get("data") or {}).get("real_motion") or {}
    same_sets = list(taught.get("datasets") or []) == list(mix.datasets)
    if taught.get("fraction", 0.0) != mix.fraction or (mix.fraction > 0 and not same_sets):
        say(f"note: the teacher was trained on real-motion fraction {taught.get('fraction', 0.0)} of "
            f"{taught.get('datasets', [])}, this run uses {mix.fraction} of {list(mix.datasets)}")  # fmt: skip
    try:
        library = load_real_motion(mix, say)
    except TrainError as e:
        print(f"seeme-train distill: {e}", file=sys.stderr)
        return 2
    eps = load_episodes("train", cfg.data.episodes, gen_cfg, cfg.data.cache_dir, progress=not args.no_progress,
                        real=mix, library=library)  # fmt: skip
    ws = build_windows(eps, teacher.cfg.window, cfg.data.stride, cfg.data.noise_variants, gen_cfg, seed=args.seed)
    wearer_mu, _ = _encode(teacher, ws.wearer_orient, ws.wearer_pose, ws.wearer_transl)
    inter = [_encode(teacher, ws.inter_orient[v], ws.inter_pose[v], ws.inter_transl[v]) for v in range(ws.variants)]
    latents = {"wearer_mu": wearer_mu, "inter_mu": torch.stack([a for a, _ in inter]),
               "inter_logvar": torch.stack([b for _, b in inter])}  # fmt: skip
    dataset = ConditionedDataset(ws, noisy=True, seed=args.seed, latents=latents)
    say(f"data: {len(ws)} windows from {len(eps)} episodes, encoded in {time.time() - t0:.0f} s")
    gen = torch.Generator().manual_seed(args.seed)
    loader = torch.utils.data.DataLoader(dataset, batch_size=cfg.batch_size, shuffle=True, drop_last=True,
                                         generator=torch.Generator().manual_seed(args.seed + 1))  # fmt: skip
    objective = ConsistencyObjective(teacher, student, target, cfg)
    params = [p for p in student.denoiser.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=0.0)

    commit = git_commit()  # the source this run started from (HEAD may move while it trains)
    licences = data_licences(mix, library, tmeta)  # the teacher's and this run's data

    def metadata(step: int, loss: float) -> dict:
        return {
            "teacher": {
                "checkpoint_id": tid,
                "dir": str(teacher_dir),
                "step": tmeta.get("step"),
                "git_commit": tmeta.get("git_commit"),
            },  # fmt: skip
            "method": "latent consistency distillation (LCM / MotionLCM) from the teacher's guided DDIM, guidance "
            "scale as a network input",
            "distill_config": to_dict(cfg),
            "overrides": overrides,
            "data": {
                "source": cfg.data.source,
                "train_episodes": cfg.data.episodes,
                "train_windows": len(ws),
                "stride": cfg.data.stride,
                "noise_variants": cfg.data.noise_variants,
                "real_motion": real_motion_metadata(mix, library, cfg.data.episodes),
            },  # fmt: skip
            "data_licences": licences,
            "seed": args.seed,
            "step": step,
            "metrics": {"train/consistency_loss": loss},
            "git_commit": commit,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }

    log_path = out / "log.csv"
    log_f = open(log_path, "w", newline="")  # noqa: SIM115 - kept open for the whole run
    log = csv.writer(log_f)
    log.writerow(["step", "time_s", "lr", "loss"])
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.steps, desc="distill", unit="step", dynamic_ncols=True)
    step, running, n_run, last = 0, 0.0, 0, float("nan")
    t_start = time.time()
    it = iter(loader)
    while step < cfg.steps:
        try:
            batch = next(it)
        except StopIteration:
            it = iter(loader)
            batch = next(it)
        lr = cfg.lr * min(1.0, (step + 1) / max(1, cfg.warmup_steps))
        lr *= 0.5 * (1 + math.cos(math.pi * min(1.0, step / cfg.steps))) * 0.9 + 0.1
        for g in opt.param_groups:
            g["lr"] = lr
        loss = objective(batch, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        opt.step()
        with torch.no_grad():  # EMA target network
            for pt, ps in zip(target.denoiser.parameters(), student.denoiser.parameters(), strict=True):
                pt.lerp_(ps, 1.0 - cfg.ema_decay)
        step += 1
        running += float(loss.detach())
        n_run += 1
        if bar is not None:
            bar.update(1)
        if step % cfg.log_every == 0 or step == cfg.steps:
            last = running / n_run
            log.writerow([step, round(time.time() - t_start, 1), f"{lr:.3g}", f"{last:.6f}"])
            log_f.flush()
            if bar is None:
                say(f"step {step}: loss {last:.5f} ({time.time() - t_start:.0f} s)", flush=True)
            running, n_run = 0.0, 0
        if step % cfg.ckpt_every == 0 or step == cfg.steps:
            save_checkpoint(out, student, metadata(step, last))
    if bar is not None:
        bar.close()
    log_f.close()
    say(f"done: {step} steps in {time.time() - t_start:.0f} s; checkpoint {out} ({checkpoint_id(out)})")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="seeme-train distill", description=__doc__.splitlines()[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
