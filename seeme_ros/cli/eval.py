"""seeme-eval: score the wearer estimate per condition setting on bags, the synthetic world, EgoBody or a BVH pair.

Metrics: MPJPE, PA-MPJPE, orientation, translation and acceleration errors, with the paper's distance and mutual-gaze
breakdowns.

Every input runs through the node's own streaming core (``stream.WindowStream``, see ``eval/runner.py``),
deterministically for a given --seed and as fast as the machine allows. Inputs:

  seeme-eval --bag run1 [--bag run2 ...]          rosbag2 folders with the node's inputs and /wearer/ground_truth
  seeme-eval --synthetic --split test --sequences 50 --seed 0
  seeme-eval --egobody ROOT --split test          EgoBody release folder (access is granted by its authors)
  seeme-eval --bvh A.bvh B.bvh --wearer B         a two-person BVH capture (e.g. CMU 18_01 / 19_01)
  seeme-eval --real-motion --split test           synthetic episodes played by held-out real mocap clips

Baselines: mean_pose = baseline (a), the training set's mean pose at the mean wearer-interactee offset facing the
interactee (fit on the synthetic train split, --mean-pose-episodes); uncond = baseline (b), the unconditional model.

Outputs: the settings table and the breakdowns on stdout, --json PATH (schema in the README), --out DIR (report.md,
results.json and PNG plots).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

from seeme_ros.eval.runner import MEAN_POSE_EPISODES, SETTINGS
from seeme_ros.live import settings

# seeme-eval's sampling options: the node's settings, with their defaults (a bare seeme-eval scores what the node
# publishes); the short spellings are kept for existing scripts
SAMPLING_OPTIONS = {
    "num_samples": ("--num-samples",),
    "num_inference_steps": ("--num-inference-steps", "--steps"),
    "guidance_scale": ("--guidance-scale", "--guidance"),
    "seed": ("--seed",),
    "warm_strength": ("--warm-strength",),
    "blend_frames": ("--blend-frames",),
}


def _bool(v: str) -> bool:
    if v.lower() in ("true", "1", "yes", "on"):
        return True
    if v.lower() in ("false", "0", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {v!r}")


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="seeme-eval", description=__doc__.splitlines()[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n".join(__doc__.splitlines()[5:14]))  # fmt: skip
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--bag", action="append", metavar="PATH", help="evaluation bag (repeatable)")
    src.add_argument("--synthetic", action="store_true", help="the synthetic social world (data.synthetic)")
    src.add_argument("--egobody", metavar="ROOT", help="EgoBody release folder")
    src.add_argument("--bvh", nargs=2, metavar=("A.bvh", "B.bvh"), help="two BVH files sharing one world frame")
    src.add_argument("--real-motion", action="store_true",
                     help="the real-motion world (data.real_world) played by the motion cache's held-out clips only; "
                          "scored on the wearer's real frames")  # fmt: skip
    p.add_argument("--real-datasets", default="reactidle,bandai",
                   help="--real-motion: comma-separated motion-cache datasets (default reactidle,bandai)")
    p.add_argument("--split", default="test", choices=("train", "val", "test"), help="synthetic / EgoBody split")
    p.add_argument("--sequences", type=int, help="synthetic: number of episodes (default 50); EgoBody: at most N")
    p.add_argument("--wearer", default="B", choices=("A", "B"), help="BVH: which file wears the headset")
    p.add_argument("--interactee", default="noisy", choices=("noisy", "clean"),
                   help="synthetic / BVH: feed an EgoHMR-style noisy interactee estimate (default) or the true one")
    p.add_argument("--checkpoint", default=settings.default("checkpoint"),
                   help=f"checkpoint directory or shipped name (default: the node's, {settings.default('checkpoint')})")
    p.add_argument("--future-checkpoint", help="checkpoint trained with window.interactee_offset > 0 ('future')")
    p.add_argument("--settings", default=",".join(SETTINGS),
                   help=f"comma-separated subset of {','.join(SETTINGS)} (default: all)")
    sampling = p.add_argument_group("sampling (defaults: the node's, config/seeme_node.yaml)")
    for name, flags in SAMPLING_OPTIONS.items():
        meta = settings.spec(name)
        sampling.add_argument(*flags, dest=name, type=settings.field_type(name), default=settings.default(name),
                              metavar="N", help=f"{meta['description']} (default {settings.default(name)})")
    sampling.add_argument("--head-anchor", dest="head_anchor", default=settings.default("head_anchor"),
                          type=_bool, metavar="true|false",
                          help=f"{settings.spec('head_anchor')['description']} (default "
                               f"{str(settings.default('head_anchor')).lower()})")  # fmt: skip
    p.add_argument("--stride", type=int, default=0,
                   help="frames between windows (default: the window length, non-overlapping windows, as the paper "
                        "scores; the node's stride gives overlapping windows joined by blending)")
    p.add_argument("--mean-pose-episodes", type=int, default=MEAN_POSE_EPISODES,
                   help=f"synthetic train episodes the mean_pose baseline is fit on (default {MEAN_POSE_EPISODES})")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"))
    p.add_argument("--engine", default=settings.default("engine"), choices=settings.ENGINES,
                   help=f"{settings.spec('engine')['description']} (default {settings.default('engine')})")
    p.add_argument("--engine-threads", type=int, default=settings.default("engine_threads"),
                   help="onnx engine intra-op threads (default: the node's)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads (default 1: per-window tensors are small, extra threads only contend)")
    p.add_argument("--clock", default="auto", choices=("auto", "image", "pose"),
                   help="bags: headset frames from /headset/image (auto: when present) or /headset/pose")
    p.add_argument("--salvage", action="store_true",
                   help="bags: read what is readable from a damaged bag (no metadata.yaml, truncated MCAP)")
    p.add_argument("--smpl-model", help="EgoBody: your SMPL model (.pkl or folder) for exact pelvis offsets")
    p.add_argument("--scene-points", type=int, default=20000, help="EgoBody: points sampled on the scene mesh")
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.add_argument("--out", metavar="DIR", help="write report.md, results.json and plots")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    args.settings = [s.strip() for s in args.settings.split(",") if s.strip()]
    bad = [s for s in args.settings if s not in SETTINGS]
    if bad or not args.settings:
        p.error(f"--settings: unknown {bad}; choose from {','.join(SETTINGS)}")
    for name, flags in SAMPLING_OPTIONS.items():
        if reason := settings.validate_value(name, getattr(args, name)):
            p.error(f"{flags[0]}: {reason}")
    if args.sequences is not None and args.sequences < 1:
        p.error("--sequences must be >= 1")
    if args.mean_pose_episodes < 1:
        p.error("--mean-pose-episodes must be >= 1")
    return args


def load_inputs(args, body_model=None) -> tuple[list, str, list[str]]:
    """(EvalInputs list, source description, notes)."""
    from seeme_ros.eval import inputs as ei

    notes: list[str] = []
    if args.bag:
        from seeme_ros.eval.bagio import read_eval_bag

        seqs = []
        for path in args.bag:
            inp, summary = read_eval_bag(path, clock=args.clock, body_model=body_model, salvage=args.salvage)
            seqs.append(inp)
            gap = summary.frames_without_ground_truth
            notes.append(f"bag {path}: {summary.frames} frames ({summary.clock}), {summary.poses} poses, "
                         f"{summary.interactee_samples} interactee samples, {summary.ground_truth} ground-truth "
                         f"messages, {gap} frames without ground truth"
                         + (f", rejected {summary.rejected}" if summary.rejected else "")
                         + (f"; salvaged {summary.salvaged}" if summary.salvaged else ""))  # fmt: skip
        return seqs, f"bag x{len(seqs)}", notes
    if args.synthetic:
        from seeme_ros.data import synthetic
        from seeme_ros.data.windows import load_episodes

        n = args.sequences or 50
        cfg = synthetic.default_config()
        eps = load_episodes(args.split, n, cfg)
        seqs = [ei.from_episode(e, f"synthetic-{args.split}-{e.seed}", args.interactee, args.seed, cfg) for e in eps]
        return seqs, f"synthetic {args.split} ({n} episodes, interactee {args.interactee})", notes
    if args.real_motion:
        from seeme_ros.data import synthetic
        from seeme_ros.data.real_world import real_motion_episode
        from seeme_ros.data.windows import RealMotionMix, real_motion_library

        n = args.sequences or 50
        cfg = synthetic.default_config()
        names = tuple(d for d in args.real_datasets.split(",") if d)
        library, ids = real_motion_library(RealMotionMix(1.0, names), split="held_out")
        seqs = []
        for seed in synthetic.split_seeds(args.split, n, cfg):
            ep = real_motion_episode(int(seed), library, cfg)
            inp = ei.from_real_episode(ep, f"real-motion-{args.split}-{int(seed)}", args.interactee, args.seed, cfg)
            if inp is not None:
                seqs.append(inp)
        if not seqs:
            raise ValueError(f"no {args.split} episode has a wearer frame played by a held-out clip")
        frames = sum(len(s.gt_stamps_ns) for s in seqs)
        notes.append(f"real motion: {len(ids)} held-out clips of {list(names)} ({library.count('idle')} idle, "
                     f"{library.count('gesture')} gesture); {len(seqs)} of {n} episodes have real wearer frames, "
                     f"{frames} scored frames")  # fmt: skip
        src = f"real-motion {args.split} (held-out clips, {len(seqs)} episodes, interactee {args.interactee})"
        return seqs, src, notes
    if args.egobody:
        from seeme_ros.data import egobody

        seqs = egobody.load_split(args.egobody, args.split, args.scene_points, body_model, limit=args.sequences)
        if not seqs:
            raise ValueError(f"{args.egobody}: no recording in the {args.split!r} split")
        return [ei.from_egobody(s) for s in seqs], f"EgoBody {args.split} ({len(seqs)} recordings)", notes
    from seeme_ros.data import bvh

    a, b = args.bvh
    pair = bvh.load_bvh_pair(a, b, wearer=args.wearer)
    notes.append(f"BVH wearer ({pair.wearer_fit.height_m:.2f} m): {pair.wearer_fit.summary()}")
    notes.append(f"BVH interactee ({pair.interactee_fit.height_m:.2f} m): {pair.interactee_fit.summary()}")
    inp = ei.from_episode(pair, f"{Path(a).stem}+{Path(b).stem}:wearer={args.wearer}", args.interactee, args.seed,
                          source="bvh")  # fmt: skip
    return [inp], f"BVH {Path(a).name} + {Path(b).name}, wearer {args.wearer}", notes


def load_estimators(args):
    """(estimator, future estimator or None, reason 'future' is unavailable)."""
    import torch

    from seeme_ros.model.estimator import Estimator

    device = args.device
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("--device cuda: torch sees no CUDA device")
    est = Estimator.from_checkpoint(args.checkpoint, device=device, engine=args.engine,
                                    engine_threads=args.engine_threads)  # fmt: skip
    if args.stride and args.stride > est.window_cfg.frames:
        raise ValueError(f"--stride {args.stride} exceeds the checkpoint's {est.window_cfg.frames}-frame window")
    fut, reason = None, ""
    if "future" in args.settings:
        if args.future_checkpoint:
            fut = Estimator.from_checkpoint(args.future_checkpoint, device=device, engine=args.engine,
                                            engine_threads=args.engine_threads)  # fmt: skip
            if fut.window_cfg.interactee_offset <= 0:
                reason = (f"--future-checkpoint {fut.checkpoint_id} has window.interactee_offset = 0 (it conditions on "
                          "the concurrent interactee frames)")  # fmt: skip
                fut = None
        elif est.window_cfg.interactee_offset > 0:
            fut = est
        else:
            reason = (f"checkpoint {est.checkpoint_id} was trained with window.interactee_offset = 0 (concurrent "
                      "interactee frames); pass --future-checkpoint with a model trained with an offset > 0")
    return est, fut, reason


def load_mean_pose(args, est):
    """Baseline (a) for the 'mean_pose' setting, fit on the synthetic train split in the checkpoint's window geometry
    (None when the setting is not asked for)."""
    if "mean_pose" not in args.settings:
        return None
    from seeme_ros.eval.runner import MeanPoseEstimator, fit_mean_pose

    n = args.mean_pose_episodes
    name = f"mean_pose:synthetic-train-{n}-episodes"
    return MeanPoseEstimator(fit_mean_pose(est.window_cfg, n), est.window_cfg, est.body_model, name)


def main(argv=None) -> int:
    args = parse_args(argv)
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    from seeme_ros.data.bvh import BvhError
    from seeme_ros.data.egobody import EgoBodyError
    from seeme_ros.eval.bagio import BagInputError
    from seeme_ros.eval.report import console_summary, write_report
    from seeme_ros.eval.runner import EvalOptions, evaluate
    from seeme_ros.model.checkpoint import CheckpointError

    t0 = time.perf_counter()
    try:
        est, fut, reason = load_estimators(args)
        body_model = None
        if args.smpl_model:
            from seeme_ros.body.fk import load_body_model

            body_model = load_body_model(args.smpl_model)
        seqs, source, notes = load_inputs(args, body_model)
        mean_pose = load_mean_pose(args, est)
    except (BagInputError, BvhError, EgoBodyError, CheckpointError, FileNotFoundError, ValueError, RuntimeError) as exc:
        print(f"seeme-eval: {exc}", file=sys.stderr)
        return 2
    opts = EvalOptions(num_samples=args.num_samples,
                       steps=args.num_inference_steps or est.cfg.diffusion.sample_steps,
                       guidance=args.guidance_scale, seed=args.seed, stride=args.stride,
                       warm_strength=args.warm_strength, blend_frames=args.blend_frames,
                       head_anchor=args.head_anchor)  # fmt: skip
    result = evaluate(est, seqs, args.settings, opts, future_estimator=fut, future_unavailable=reason, source=source,
                      progress=not args.no_progress, mean_pose=mean_pose)  # fmt: skip
    result.results["notes"] = notes + [n for s in seqs for n in s.notes][:20]
    result.results["elapsed_s"] = round(time.perf_counter() - t0, 1)
    print(console_summary(result.results))
    for n in notes:
        print(n)
    print(f"elapsed {result.results['elapsed_s']:.1f} s")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result.results, indent=2) + "\n")
    if args.out:
        cmd = "seeme-eval " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))
        path = write_report(result, args.out, command=cmd, extra_notes=notes)
        print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
