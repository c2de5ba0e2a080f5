"""seeme-convert: write evaluation bags (node inputs + /wearer/ground_truth) from EgoBody, a BVH pair or synthetic data;
convert a BVH motion dataset into the real-motion cache.

``seeme-eval --bag`` on them gives the numbers ``seeme-eval`` gives on the source itself.

  seeme-convert egobody ROOT --split test --out DIR [--images]   one bag per recording (EgoBody access: its authors)
  seeme-convert bvh A.bvh B.bvh --wearer B --out DIR             one bag, flat-floor scene
  seeme-convert synthetic --split test --sequences N --seed S --out DIR
  seeme-convert bvh-dir DIR [--out CACHE] [--workers 2]          every BVH under DIR -> the motion cache (once)

Topics and conventions: ``seeme_ros/eval/bagio.py`` (and the README). Bags are MCAP by default (--storage sqlite3).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="seeme-convert", description=" ".join(__doc__.splitlines()[:2]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    sub = p.add_subparsers(dest="source", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--out", required=True, help="output folder (one bag folder per sequence inside)")
    common.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    common.add_argument("--overwrite", action="store_true", help="replace existing bags of the same name")
    e = sub.add_parser("egobody", parents=[common], help="EgoBody release -> one bag per recording")
    e.add_argument("root")
    e.add_argument("--split", default="test", choices=("train", "val", "test"))
    e.add_argument("--limit", type=int, help="at most N recordings")
    e.add_argument("--images", action="store_true", help="also write the PV images on /headset/image (rgb8)")
    e.add_argument("--scene-points", type=int, default=20000)
    e.add_argument("--smpl-model", help="your SMPL model (.pkl or folder) for exact pelvis offsets")
    e.add_argument("--all-interactee-frames", action="store_true",
                   help="send the interactee also where valid_frame.npz marks it not visible")
    b = sub.add_parser("bvh", parents=[common], help="two-person BVH -> one bag")
    b.add_argument("a")
    b.add_argument("b")
    b.add_argument("--wearer", default="B", choices=("A", "B"))
    b.add_argument("--interactee", default="noisy", choices=("noisy", "clean"))
    b.add_argument("--seed", type=int, default=0, help="seed of the interactee noise (as seeme-eval --seed)")
    s = sub.add_parser("synthetic", parents=[common], help="synthetic episodes -> one bag each")
    s.add_argument("--split", default="test", choices=("train", "val", "test"))
    s.add_argument("--sequences", type=int, default=2)
    s.add_argument("--interactee", default="noisy", choices=("noisy", "clean"))
    s.add_argument("--seed", type=int, default=0, help="seed of the interactee noise (as seeme-eval --seed)")
    d = sub.add_parser("bvh-dir", help="BVH dataset folder -> real-motion cache (data/motion_cache.py)")
    d.add_argument("dir", help="dataset folder; every *.bvh below it is converted")
    d.add_argument("--out", help="cache root (default: $XDG_CACHE_HOME/seeme_ros/motion or ~/.cache/seeme_ros/motion)")
    d.add_argument("--dataset", help="dataset name of every clip (default: from the skeleton family); picks the "
                                     "licence recorded in the clips (config/data/real_motion.yaml)")  # fmt: skip
    d.add_argument("--config", default="data/real_motion", help="real-motion config (fps, residual threshold, ...)")
    d.add_argument("--workers", type=int, help="conversion processes (default: the config's)")
    d.add_argument("--units", default="auto", help="file units: auto (from the body height), m, cm, mm, inch, cmu, "
                                                   "or metres per unit")  # fmt: skip
    d.add_argument("--threshold-mm", type=float, help="reject clips with a larger mean IK residual (default: config)")
    d.add_argument("--limit", type=int, help="only the first N files (sorted by path)")
    d.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p.parse_args(argv)


def _units(text: str):
    try:
        return float(text)
    except ValueError:
        return None if text == "auto" else text


def bvh_dir(args) -> int:
    import dataclasses
    import json

    from seeme_ros.config import ConfigError
    from seeme_ros.data import motion_cache as mc
    from seeme_ros.data.bvh import UNITS

    units = _units(args.units)
    if isinstance(units, str) and units not in UNITS:
        print(f"seeme-convert: unknown --units {args.units!r} (auto, {', '.join(UNITS)} or a number)", file=sys.stderr)
        return 2
    try:
        cfg = mc.load_config(args.config)
        if args.threshold_mm is not None:
            cfg = dataclasses.replace(cfg, residual_threshold_mm=float(args.threshold_mm))
        summary = mc.convert_dir(args.dir, args.out, cfg, dataset=args.dataset, workers=args.workers, units=units,
                                 progress=not args.no_progress, limit=args.limit)  # fmt: skip
    except (ConfigError, mc.CacheError, FileNotFoundError, NotADirectoryError) as exc:
        print(f"seeme-convert: {exc}", file=sys.stderr)
        return 2
    for cid, reason in sorted(summary["rejected"].items()):
        print(f"seeme-convert: skipped {cid}: {reason}")
    print("seeme-convert: " + json.dumps({k: v for k, v in summary.items() if k != "rejected"}))
    return 0


def _target(out: Path, name: str, overwrite: bool) -> Path:
    path = out / name.replace("/", "_").replace(":", "_").replace("+", "_")
    if path.exists():
        if not overwrite:
            raise FileExistsError(f"{path} exists (use --overwrite)")
        import shutil

        shutil.rmtree(path)
    return path


def _read_rgb(path: Path):
    import numpy as np
    import open3d as o3d

    img = np.asarray(o3d.io.read_image(str(path)))
    if img.ndim != 3 or img.shape[2] < 3 or img.size == 0:
        raise ValueError(f"{path}: not an RGB image")
    return img[:, :, :3]


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.source == "bvh-dir":
        return bvh_dir(args)
    from seeme_ros.data.bvh import BvhError
    from seeme_ros.data.egobody import EgoBodyError
    from seeme_ros.eval import inputs as ei
    from seeme_ros.eval.bagio import write_eval_bag

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = []  # (EvalInputs, images callable or None)
    try:
        if args.source == "egobody":
            from seeme_ros.data import egobody

            body_model = None
            if args.smpl_model:
                from seeme_ros.body.fk import load_body_model

                body_model = load_body_model(args.smpl_model)
            recs = egobody.split_recordings(args.root, args.split)[: args.limit]
            for rec in recs:
                seq = egobody.load_sequence(args.root, rec, args.split, args.scene_points, body_model,
                                            visible_only=not args.all_interactee_frames)  # fmt: skip
                imgs = (lambda i, paths=seq.image_paths: _read_rgb(paths[i])) if args.images else None
                jobs.append((ei.from_egobody(seq), imgs))
        elif args.source == "bvh":
            from seeme_ros.data import bvh

            pair = bvh.load_bvh_pair(args.a, args.b, wearer=args.wearer)
            name = f"{Path(args.a).stem}+{Path(args.b).stem}:wearer={args.wearer}"
            jobs.append((ei.from_episode(pair, name, args.interactee, args.seed, source="bvh"), None))
            print(f"seeme-convert: wearer {pair.wearer_fit.summary()}; interactee {pair.interactee_fit.summary()}")
        else:
            from seeme_ros.data import synthetic
            from seeme_ros.data.windows import load_episodes

            cfg = synthetic.default_config()
            for ep in load_episodes(args.split, args.sequences, cfg):
                jobs.append((ei.from_episode(ep, f"synthetic-{args.split}-{ep.seed}", args.interactee, args.seed,
                                             cfg), None))  # fmt: skip
        for inputs, imgs in jobs:
            path = _target(out, inputs.name, args.overwrite)
            n = write_eval_bag(inputs, path, args.storage, images=imgs)
            print(f"seeme-convert: {path} ({n} messages, {inputs.num_frames} frames, {len(inputs.gt_stamps_ns)} "
                  f"ground truth, {len(inputs.inter_stamps_ns)} interactee samples)")  # fmt: skip
    except (BvhError, EgoBodyError, FileExistsError, FileNotFoundError, ValueError) as exc:
        print(f"seeme-convert: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
