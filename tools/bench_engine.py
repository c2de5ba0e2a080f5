"""Per-window cost of the torch (eager) and onnx engines side by side, and how much of a window each leaves the GIL.

    PYTHONPATH=$PWD python tools/bench_engine.py [--checkpoint DIR] [--repeats 30] [--threads 1]

For every (K, steps) the same window runs on both engines in alternation (so a load change hits both alike); the
median and p90 per window are printed with their ratio, then a GIL test: a Python thread counts while the main thread
runs windows; its progress relative to an idle second is the share of the window the GIL was free. The CPU model and
load are printed with the numbers.
"""

from __future__ import annotations

import argparse
import os
import platform
import threading
import time
from pathlib import Path

import numpy as np
import torch


def cpu_line() -> str:
    model = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = " ".join(Path("/proc/loadavg").read_text().split()[:3]) if Path("/proc/loadavg").exists() else "?"
    return f"CPU {model}, {os.cpu_count()} cores, load {load}"


def window(est, seed=0):
    from seeme_ros.body.params import SmplSequence
    from seeme_ros.body.rotations import np_mat_to_quat_xyzw, yaw_matrix
    from seeme_ros.window import make_window

    rng = np.random.default_rng(seed)
    F = est.window_cfg.frames
    cam_pos = np.array([1.0, 2.0, 1.6]) + np.cumsum(rng.normal(0, 0.02, (F, 3)), 0)
    cam_quat = np_mat_to_quat_xyzw(yaw_matrix(0.7 + np.linspace(0, 0.2, F)))
    f32 = np.float32
    inter = SmplSequence(rng.normal(0, 0.3, (F, 3)).astype(f32), rng.normal(0, 0.2, (F, 23, 3)).astype(f32),
                         (rng.normal(0, 0.05, (F, 3)) + [2.5, 2.0, 0.9]).astype(f32), np.zeros(10, f32))  # fmt: skip
    scene = rng.uniform(-4, 4, (2000, 3)) + [1.0, 2.0, 0.0]
    return make_window(cam_pos, cam_quat, inter, scene, est.window_cfg, rng)


def time_windows(ests, win, K, steps, guidance, repeats, fresh_scene):
    """Median / p90 ms per window for each estimator, interleaved. fresh_scene: perturb the scene every call (no
    token-cache hit, as in a stream whose window frame moves)."""
    out = {e.engine: [] for e in ests}
    for e in ests:  # warm-up
        e.estimate(win, num_samples=K, steps=steps, guidance=guidance, seed=0)
    for r in range(repeats):
        w = win
        if fresh_scene:
            from dataclasses import replace

            w = replace(win, scene=win.scene + np.float32(1e-4 * (r + 1)))
        for e in ests:
            t = time.perf_counter()
            e.estimate(w, num_samples=K, steps=steps, guidance=guidance, seed=r)
            out[e.engine].append((time.perf_counter() - t) * 1e3)
    return {k: (float(np.median(v)), float(np.percentile(v, 90))) for k, v in out.items()}


def gil_share(est, win, K, steps, guidance, seconds=1.5) -> float:
    """Progress of a counting Python thread while `est` runs windows back to back, relative to the same thread alone."""

    def count(stop, box):
        n = 0
        while not stop.is_set():
            n += 1
        box.append(n)

    def run(busy: bool) -> float:
        stop, box = threading.Event(), []
        th = threading.Thread(target=count, args=(stop, box))
        t0 = time.perf_counter()
        th.start()
        while time.perf_counter() - t0 < seconds:
            if busy:
                est.estimate(win, num_samples=K, steps=steps, guidance=guidance, seed=0)
            else:
                time.sleep(0.01)
        stop.set()
        th.join()
        return box[0] / (time.perf_counter() - t0)

    idle = run(False)
    return run(True) / idle


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--threads", type=int, default=1, help="torch threads and onnxruntime intra-op threads")
    p.add_argument("--guidance", type=float, default=3.0)
    p.add_argument("--ks", default="1,4")
    p.add_argument("--steps", default="1,2,4,20")
    p.add_argument("--no-gil", action="store_true")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    from seeme_ros.model.estimator import Estimator

    t0 = time.perf_counter()
    eager = Estimator.from_checkpoint(args.checkpoint)
    onnx = Estimator.from_checkpoint(args.checkpoint, engine="onnx", engine_threads=args.threads)
    err = f" {onnx.engine_error}" if onnx.engine_error else ""
    print(f"checkpoint {onnx.checkpoint_id}, sampler {onnx.cfg.diffusion.sampler}, engines loaded in "
          f"{time.perf_counter() - t0:.1f} s (onnx: {onnx.engine}{err})")  # fmt: skip
    print(cpu_line())
    win = window(eager)
    g = args.guidance
    print(f"guidance {g}; ms per window, median / p90 over {args.repeats} interleaved runs; new scene each run")
    print(f"{'K':>3} {'steps':>5} | {'torch':>15} | {'onnx':>15} | speed-up")
    for K in (int(k) for k in args.ks.split(",")):
        for S in (int(s) for s in args.steps.split(",")):
            r = time_windows([eager, onnx], win, K, S, g, args.repeats, fresh_scene=True)
            (tm, tp), (om, op) = r["torch"], r[onnx.engine]
            print(f"{K:>3} {S:>5} | {tm:7.2f} / {tp:6.2f} | {om:7.2f} / {op:6.2f} | {tm / om:5.2f}x", flush=True)
    print(cpu_line())
    if not args.no_gil:
        for K, S in ((4, 4), (4, 20)):
            share = {e.engine: gil_share(e, win, K, S, g) for e in (eager, onnx)}
            print(
                f"GIL free while windows run (K={K}, steps={S}): a Python thread progresses at "
                + ", ".join(f"{k} {v * 100:.0f} %" for k, v in share.items())
                + " of its idle rate"
            )
        print(cpu_line())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
