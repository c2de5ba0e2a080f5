"""seeme-convert: write evaluation bags (node inputs + /wearer/ground_truth) from EgoBody, a BVH pair or synthetic data.

``seeme-eval --bag`` on them gives the numbers ``seeme-eval`` gives on the source itself.

  seeme-convert egobody ROOT --split test --out DIR [--images]   one bag per recording (EgoBody access: its authors)
  seeme-convert bvh A.bvh B.bvh --wearer B --out DIR             one bag, flat-floor scene
  seeme-convert synthetic --split test --sequences N --seed S --out DIR

Topics and conventions: ``seeme_ros/eval/bagio.py`` (and the README). Bags are MCAP by default (--storage sqlite3).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="seeme-convert", description=__doc__.splitlines()[0],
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
    return p.parse_args(argv)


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
