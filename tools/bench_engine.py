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
    from seeme_ros.sim.world import random_window

    return random_window(est.window_cfg, seed, scene_points=2000)


def time_windows(ests, win, K, steps, guidance, repeats, fresh_scene):
    """Median / p90 ms per window for each estimator, interleaved. fresh_scene: perturb the scene and the interactee
    every call (no token-cache hit, as in a stream whose window frame moves)."""
    out = {e.engine: [] for e in ests}
    for e in ests:  # warm-up
        e.estimate(win, num_samples=K, steps=steps, guidance=guidance, seed=0)
    for r in range(repeats):
        w = win
        if fresh_scene:  # as in a stream: every window has a new canonical scene crop and interactee window
            from dataclasses import replace

            eps = np.float32(1e-4 * (r + 1))
            inter = replace(win.interactee, transl=win.interactee.transl + eps)
            w = replace(win, scene=win.scene + eps, interactee=inter)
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


def one_graph_vs_pieces(est, K: int, steps: int, guidance: float, repeats: int, tmp: Path) -> tuple[float, float]:
    """Median ms of the sampling loop + decoder for one window: onnx pieces (one denoiser call per step, numpy math
    between them) vs the whole unrolled sampler exported as one ONNX graph (timesteps baked in)."""
    import onnxruntime as ort
    from torch import nn

    from seeme_ros.model.engine import DecodeGraph

    model, sampler, lcm = est.model, est.sampler, est.consistency
    ts = [int(t) for t in sampler.timesteps(steps)]
    al = [float(a) for a in sampler.alphas]
    T = est.cfg.diffusion.train_steps
    cfg_guided = not lcm and guidance != 1.0

    class Unrolled(nn.Module):
        def __init__(self):
            super().__init__()
            self.den, self.dec = model.denoiser, DecodeGraph(model)

        def forward(self, noise, renoise, cond, uncond, w):
            x = noise
            ones = torch.ones_like(noise[:, 0, 0], dtype=torch.int64)
            for i, t in enumerate(ts):
                a = al[t]
                if cfg_guided:
                    e_c, e_u = self.den(
                        torch.cat([x, x]), torch.cat([ones, ones]) * t, torch.cat([cond, uncond])
                    ).chunk(2)
                    eps = e_u + w * (e_c - e_u)
                else:
                    eps = self.den(x, ones * t, cond, w.expand(x.shape[0]) if lcm else None)
                x0 = (x - (1 - a) ** 0.5 * eps) / a**0.5
                if lcm:
                    from seeme_ros.model.sampling import consistency_boundary

                    cs, co = (float(c) for c in consistency_boundary(t))
                    x0 = cs * x + co * x0
                    if i < len(ts) - 1:
                        an = al[ts[i + 1]]
                        x = an**0.5 * x0 + (1 - an) ** 0.5 * renoise[i]
                elif i < len(ts) - 1:
                    tp = t - T // steps
                    ap = al[tp] if tp >= 0 else al[0]
                    x = ap**0.5 * x0 + (1 - ap) ** 0.5 * eps
            return self.dec(x0)

    L, Dz = est.cfg.vae.latent_tokens, est.cfg.vae.latent_dim
    cond, _ = est._conditions(window(est), True, True)
    condK = np.repeat(cond, K, 0)
    uncK = np.repeat(est._unconditional(), K, 0)
    noise = np.random.default_rng(0).normal(size=(K, L, Dz)).astype(np.float32)
    ren = np.random.default_rng(1).normal(size=(max(1, steps - 1), K, L, Dz)).astype(np.float32)
    w = np.array(guidance, np.float32)
    path = tmp / f"unrolled_K{K}_S{steps}.onnx"
    mod = Unrolled().eval()
    with torch.no_grad():
        args = tuple(torch.from_numpy(a) for a in (noise, ren, condK, uncK, w))
        torch.onnx.export(mod, args, str(path), input_names=["noise", "renoise", "cond", "uncond", "w"],
                          output_names=["rot", "aa", "transl"], opset_version=17, dynamo=False)  # fmt: skip
    so = ort.SessionOptions()
    so.intra_op_num_threads = est.nets.threads
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    names = [i.name for i in sess.get_inputs()]
    feed = {
        n: a
        for n, a in zip(("noise", "renoise", "cond", "uncond", "w"), (noise, ren, condK, uncK, w), strict=True)
        if n in names
    }
    nets = est.nets
    gen = torch.Generator().manual_seed(0)
    wK = np.full(K, guidance, np.float32) if nets.guided_input else None

    def pieces():
        if cfg_guided:
            both = np.concatenate([condK, uncK])

            def den(x, t):
                e = nets.denoise(np.concatenate([x, x]), np.full(2 * K, t, np.int64), both)
                return e[K:] + guidance * (e[:K] - e[K:])
        else:

            def den(x, t):
                return nets.denoise(x, np.full(K, t, np.int64), condK, wK)

        return nets.decode(sampler.run(den, noise, steps, generator=gen))

    whole = lambda: sess.run(None, feed)  # noqa: E731
    res = []
    for f in (pieces, whole):
        f()
    tp, tw = [], []
    for _ in range(repeats):
        for f, acc in ((pieces, tp), (whole, tw)):
            t = time.perf_counter()
            f()
            acc.append((time.perf_counter() - t) * 1e3)
    res = (float(np.median(tp)), float(np.median(tw)))
    return res


def ort_share(est, win, K, steps, guidance, repeats=20) -> float:
    """Share of a window's wall time spent inside onnxruntime's InferenceSession.run (the GIL is released there)."""
    inside = [0.0]
    run = est.nets._run

    def timed(*a):
        t = time.perf_counter()
        try:
            return run(*a)
        finally:
            inside[0] += time.perf_counter() - t

    est.nets._run = timed
    try:
        t0 = time.perf_counter()
        for r in range(repeats):
            est.estimate(win, num_samples=K, steps=steps, guidance=guidance, seed=r)
        return inside[0] / (time.perf_counter() - t0)
    finally:
        est.nets._run = run


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--threads", type=int, default=1, help="torch threads and onnxruntime intra-op threads")
    p.add_argument("--guidance", type=float, default=3.0)
    p.add_argument("--ks", default="1,4")
    p.add_argument("--steps", default="1,2,4,20")
    p.add_argument("--no-gil", action="store_true")
    p.add_argument("--one-graph", action="store_true", help="also compare onnx pieces with one unrolled-sampler graph")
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
    print(f"guidance {g}; ms per window, median / p90 over {args.repeats} interleaved runs; new scene and interactee "
          "each run")  # fmt: skip
    print(f"{'K':>3} {'steps':>5} | {'torch':>15} | {'onnx':>15} | speed-up")
    for K in (int(k) for k in args.ks.split(",")):
        for S in (int(s) for s in args.steps.split(",")):
            r = time_windows([eager, onnx], win, K, S, g, args.repeats, fresh_scene=True)
            (tm, tp), (om, op) = r["torch"], r[onnx.engine]
            print(f"{K:>3} {S:>5} | {tm:7.2f} / {tp:6.2f} | {om:7.2f} / {op:6.2f} | {tm / om:5.2f}x", flush=True)
    print(cpu_line())
    if args.one_graph and onnx.engine == "onnx":
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            print("sampling loop + decoder only, ms (median): onnx pieces vs the whole sampler as one graph")
            for K in (int(k) for k in args.ks.split(",")):
                for S in (int(s) for s in args.steps.split(",")):
                    pc, wh = one_graph_vs_pieces(onnx, K, S, g, args.repeats, Path(tmp))
                    print(f"  K={K} steps={S}: pieces {pc:6.2f}, one graph {wh:6.2f}", flush=True)
        print(cpu_line())
    if not args.no_gil:
        for K, S in ((4, 4), (4, 20)):
            share = {e.engine: gil_share(e, win, K, S, g) for e in (eager, onnx)}
            if onnx.engine == "onnx":
                print(f"onnx, K={K}, steps={S}: {ort_share(onnx, win, K, S, g) * 100:.0f} % of the window inside "
                      "InferenceSession.run (GIL released)")  # fmt: skip
            print(
                f"GIL free while windows run (K={K}, steps={S}): a Python thread progresses at "
                + ", ".join(f"{k} {v * 100:.0f} %" for k, v in share.items())
                + " of its idle rate"
            )
        print(cpu_line())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
