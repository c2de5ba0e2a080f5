"""seeme-bench: how fast the live estimator is on this machine, and what its settings cost in accuracy.

``seeme-bench live``: seeme_node runs in a process of its own (``python -m seeme_ros.ros.node --ros-args -p ...``, this
venv's python, this environment), fed from this process the way a headset driver feeds it: the demo's simulated
headset (30 fps images + pose), interactee estimator and latched scene cloud, and an observer
(``ros/demo_session.py``, ``NodeProcess``). Per configuration it prints what the feeding process saw (frames sent,
estimates, missing, latency = frame published -> estimate received, matched by stamp, frames after the first window
filled), what the node reported on /diagnostics (inference p50 / p95, window p95, governor level), the node's CPU %
and peak RSS and the whole machine's CPU % (psutil), the CPU model and the load average before and after. Then, in
this process once the node has stopped, the per-window time of the estimator for every available engine side by side
on the same window (the configuration's K and steps) and their ratio. Configurations:

- ``default``: the shipped checkpoint (or ``--checkpoint``) with the node's defaults (config/seeme_node.yaml).
- ``paper``: the paper-size model of config/model/paper.yaml with 50 DDIM steps. No trained paper-size checkpoint
  exists: the bench builds one with untrained weights (``seeme_ros.model``), which is fine for timing only.

``seeme-bench sweep``: latency (per-window estimator time, in this process) and MPJPE (a short seeme-eval: the
synthetic test split, a few sequences, the 'full' setting, through ``eval/runner``) against K, sampler steps, window
length (one point per ``--checkpoint`` window length) and scene points; prints a table and writes a PNG and JSON.

Subcommands are entries of ``SUBCOMMANDS`` (name -> (help, add_arguments, run)): a new one is one function pair and
one line there.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

CONFIGS = ("default", "paper")
PAPER_STEPS = 50
TARGET_P95_MS = 33.0  # issue 9: one frame period at 30 fps
TARGET_P99_MS = 50.0

ROWS = (  # (key, label, format)
    ("weights", "weights", "{}"),
    ("checkpoint", "checkpoint", "{}"),
    ("model_parameters_m", "parameters (M)", "{:.2f}"),
    ("node_engine", "node engine", "{}"),
    ("num_samples", "K (samples)", "{}"),
    ("steps", "DDIM steps", "{}"),
    ("guidance", "guidance", "{:g}"),
    ("stride", "stride", "{}"),
    ("latency_budget_ms", "latency budget (ms)", "{:.0f}"),
    ("window_frames", "window frames", "{}"),
    ("duration_s", "duration (s)", "{:.0f}"),
    ("frames_sent", "frames sent", "{}"),
    ("estimates", "estimates", "{}"),
    ("missing", "missing estimates", "{}"),
    ("input_rate_hz", "input rate (Hz)", "{:.1f}"),
    ("estimate_rate_hz", "estimate rate (Hz)", "{:.1f}"),
    ("latency_p50_ms", "latency p50 (ms)", "{:.0f}"),
    ("latency_p95_ms", "latency p95 (ms)", "{:.0f}"),
    ("latency_p99_ms", "latency p99 (ms)", "{:.0f}"),
    ("frames_overdue", "trigger frames overdue", "{}"),
    ("live_mpjpe_mm", "live MPJPE (mm)", "{:.1f}"),
    ("windows_done", "windows run", "{}"),
    ("dropped_steps", "dropped steps", "{}"),
    ("inference_p50_ms", "node inference p50 (ms)", "{:.0f}"),
    ("inference_p95_ms", "node inference p95 (ms)", "{:.0f}"),
    ("window_p95_ms", "node window p95 (ms)", "{:.0f}"),
    ("governor_level", "governor level (end/max)", "{}"),
    ("governor_sampling", "governor sampling (end)", "{}"),
    ("governor_at_level_0", "governor at level 0 (%)", "{:.0f}"),
    ("cpu_percent", "node CPU % (100 = 1 core)", "{:.0f}"),
    ("bench_cpu_percent", "feeder CPU % (this process)", "{:.0f}"),
    ("machine_cpu_percent", "machine CPU % (all cores)", "{:.0f}"),
    ("peak_rss_mb", "node peak RSS (MB)", "{:.0f}"),
    ("load_before", "load avg 1/5/15 before", "{}"),
    ("load_after", "load avg 1/5/15 after", "{}"),
    ("engine_torch_ms", "window ms, torch (eager)", "{:.1f}"),
    ("engine_onnx_ms", "window ms, onnx", "{:.1f}"),
    ("engine_ratio", "eager / onnx", "{:.2f}"),
    ("engine_torch_networks_ms", "networks ms, torch (eager)", "{:.1f}"),
    ("engine_onnx_networks_ms", "networks ms, onnx", "{:.1f}"),
    ("engine_ratio_networks", "eager / onnx, networks", "{:.2f}"),
    ("target_met", f"target (all, p95<={TARGET_P95_MS:.0f}, p99<={TARGET_P99_MS:.0f})", "{}"),
)


# --- machine -------------------------------------------------------------------------------------------------------


def cpu_model() -> str:
    """The CPU model name (lscpu's 'Model name', from /proc/cpuinfo)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or "unknown CPU"


def load_avg() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def machine_line() -> str:
    return f"machine: {cpu_model()}, {os.cpu_count()} cores, load avg {load_avg()} (1/5/15 min)"


class _Sampler:
    """psutil samples of this process's CPU time every ``period`` s."""

    def __init__(self, period: float = 0.25):
        import psutil

        self._proc = psutil.Process()
        self.period = period
        self.samples: list[tuple[float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="seeme-bench-sampler", daemon=True)

    def _loop(self) -> None:
        while not self._stop.is_set():
            t = self._proc.cpu_times()
            self.samples.append((time.monotonic(), t.user + t.system))
            self._stop.wait(self.period)

    def __enter__(self) -> _Sampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def cpu_percent(self, t0: float, t1: float) -> float | None:
        if len(self.samples) < 2 or t1 <= t0:
            return None
        a = min(self.samples, key=lambda s: abs(s[0] - t0))
        b = min(self.samples, key=lambda s: abs(s[0] - t1))
        return 100.0 * (b[1] - a[1]) / (b[0] - a[0]) if b[0] > a[0] else None


# --- engines -------------------------------------------------------------------------------------------------------


def available_engines() -> tuple[list[str], str]:
    """(the inference engines this machine can run, why onnx is not among them or "")."""
    from seeme_ros.model.engine import ENGINES

    try:
        import onnxruntime  # noqa: F401
    except ImportError as exc:
        return [e for e in ENGINES if e != "onnx"], f"onnx engine not available ({exc})"
    return list(ENGINES), ""


def load_estimator(checkpoint: str | None, engine: str = "torch"):
    """The estimator of ``checkpoint`` (None: the shipped one) on ``engine``; its ``engine`` attribute says which
    engine it really runs (an onnx export that fails falls back to torch)."""
    from seeme_ros.model.estimator import Estimator

    return Estimator.from_checkpoint(checkpoint or None, engine=engine)


def sample_window(est, seed: int = 0, scene_points: int | None = None):
    """One real canonical window of a synthetic test-split episode (headset pose, noisy interactee, scene)."""
    import numpy as np

    from seeme_ros.sim.world import synthetic_source
    from seeme_ros.window import make_window

    cfg = est.window_cfg
    if scene_points:
        from dataclasses import replace

        cfg = replace(cfg, scene_points=int(scene_points))
    F = cfg.frames
    src = synthetic_source(seed, (F + 2) / cfg.fps)
    return make_window(src.camera_pos[:F], src.camera_quat[:F], src.interactee.slice(0, F), src.scene_points, cfg,
                       np.random.default_rng(seed), src.interactee_valid[:F])  # fmt: skip


def window_times_ms(ests: dict, win, K: int, steps: int, guidance: float, repeats: int) -> dict[str, dict]:
    """Per-window time (ms: median, p90) of each estimator on the same window, interleaved (a change of load hits
    them alike), after one warm-up window each; ``parts``: the medians of the estimator's own split
    (``Estimator.last_timings_ms``), and ``networks`` = conditions + sampling + decode (what the engine runs, with
    the numpy step math; the numpy packaging after the decoder is the same code for both engines)."""
    import numpy as np

    times = {name: [] for name in ests}
    parts = {name: [] for name in ests}
    for e in ests.values():
        e.estimate(win, num_samples=K, steps=steps, guidance=guidance, seed=0)
    for r in range(repeats):
        for name, e in ests.items():
            t = time.perf_counter()
            e.estimate(win, num_samples=K, steps=steps, guidance=guidance, seed=r)
            times[name].append((time.perf_counter() - t) * 1e3)
            parts[name].append(dict(getattr(e, "last_timings_ms", {})))
    out = {}
    for n, v in times.items():
        split = {k: float(np.median([p[k] for p in parts[n]])) for k in (parts[n][0] if parts[n] else {})}
        nets = [p["conditions"] + p["sampling"] + p["decode"] for p in parts[n] if "decode" in p]
        out[n] = {"median": float(np.median(v)), "p90": float(np.percentile(v, 90)), "n": len(v), "parts": split,
                  "networks": float(np.median(nets)) if nets else None}  # fmt: skip
    return out


def engine_comparison(checkpoint, K: int, steps: int, guidance: float, repeats: int, threads: int = 1) -> dict:
    """Every available engine on the same window of ``checkpoint``, side by side in this process."""
    import torch

    torch.set_num_threads(max(1, threads))
    names, note = available_engines()
    ests, notes = {}, [note] if note else []
    for name in names:
        est = load_estimator(checkpoint, name)
        if est.engine != name:
            notes.append(f"{name} engine fell back to {est.engine}: {getattr(est, 'engine_error', '')}")
            continue
        ests[name] = est
    win = sample_window(next(iter(ests.values())))
    res = window_times_ms(ests, win, K, steps, guidance, repeats)
    out = {"engines": res, "notes": notes, "K": K, "steps": steps, "guidance": guidance, "repeats": repeats,
           "threads": threads}  # fmt: skip
    if "torch" in res and "onnx" in res:
        out["ratio"] = res["torch"]["median"] / res["onnx"]["median"]
        if res["torch"]["networks"] and res["onnx"]["networks"]:
            out["ratio_networks"] = res["torch"]["networks"] / res["onnx"]["networks"]
    return out


# --- live ----------------------------------------------------------------------------------------------------------


def build_paper_checkpoint(directory: Path) -> Path:
    """An untrained checkpoint of config/model/paper.yaml (timing only)."""
    import torch

    from seeme_ros.model import ModelConfig, SeeMe
    from seeme_ros.model.checkpoint import save_checkpoint

    torch.manual_seed(0)
    model = SeeMe(ModelConfig.load("paper"))
    return save_checkpoint(directory, model, {"note": "untrained paper-size model built by seeme-bench (timing only)",
                                              "untrained": True})  # fmt: skip


def run_config(spec: dict) -> dict:
    """One configuration: the node in its own process fed from this one; returns the row of the table."""
    from seeme_ros.eval.session_score import frame_series, score
    from seeme_ros.ros.demo_session import DemoError, SessionSettings, governor_summary, node_parameters, run_session

    overrides = dict(spec.get("params") or {})
    tmp = None
    row = {"config": spec["config"]}
    try:
        if spec["config"] == "paper":
            tmp = tempfile.TemporaryDirectory(prefix="seeme_bench_paper_")
            checkpoint = str(build_paper_checkpoint(Path(tmp.name) / "paper"))
            overrides.setdefault("num_inference_steps", PAPER_STEPS)
            row["weights"] = "untrained (paper.yaml; timing only)"
        else:
            checkpoint = spec.get("checkpoint")
            row["weights"] = "given checkpoint" if checkpoint else "shipped checkpoint"
        params = node_parameters(checkpoint, overrides)
        steps = params["num_inference_steps"]
        settings = SessionSettings(duration_s=spec["duration"], seed=spec.get("seed", 0), params=params,
                                   record_to=None, progress=False, node_process=True)  # fmt: skip
        row["load_before"] = load_avg()
        with _Sampler() as own:
            res = run_session(settings)
        row["load_after"] = load_avg()
        fs = frame_series(res)
        s = score(res, fs)
        steady_from = res.t_start + res.window_frames / res.fps  # after the first window filled
        usage = res.node_process.get("usage", {}) if res.node_process else {}
        gov = governor_summary(res.data.diagnostics_history, since=steady_from)
        lat = s["latency_ms"]
        row.update({
            "checkpoint": res.checkpoint_id,
            "model_parameters_m": res.model_parameters / 1e6 if res.model_parameters else None,
            "node_engine": params.get("engine", "torch"),
            "num_samples": params["num_samples"], "steps": steps, "guidance": params["guidance_scale"],
            "stride": params["stride"], "latency_budget_ms": params["latency_budget"] * 1e3,
            "window_frames": res.window_frames, "duration_s": res.t_end - res.t_start,
            "frames_sent": s["frames_sent"], "estimates": s["estimates_received"], "missing": s["missing"],
            "input_rate_hz": s["input_rate_hz"], "estimate_rate_hz": s["estimate_rate_hz"],
            "latency_p50_ms": lat["p50"], "latency_p95_ms": lat["p95"], "latency_p99_ms": lat["p99"],
            "latency_frames": lat["frames"], "node_latency_p95_ms": s["node_latency_ms"]["p95"],
            "windows_done": res.counters.get("windows_done"), "dropped_steps": res.counters.get("windows_superseded"),
            "frames_overdue": res.counters.get("frames_overdue"),
            "live_mpjpe_mm": (s.get("metrics") or {}).get("per_frame", {}).get("mpjpe_mm"),
            "inference_p50_ms": res.inference_p50_ms, "inference_p95_ms": res.inference_p95_ms,
            "window_p95_ms": res.window_p95_ms,
            "governor_level": "off (budget 0)" if not params["latency_budget"] else None if gov["level"] is None
            else f"{gov['level']}/{gov['max_level']} of {gov['levels'] - 1}",
            "governor_sampling": gov["sampling"],
            "governor_at_level_0": None if gov["at_level_0"] is None else 100.0 * gov["at_level_0"],
            "governor": gov,
            "cpu_percent": usage.get("cpu_percent"), "machine_cpu_percent": usage.get("machine_cpu_percent"),
            "bench_cpu_percent": own.cpu_percent(steady_from, res.t_end),
            "peak_rss_mb": usage.get("peak_rss_mb"),
            "node_errors": res.node_errors, "node_pid": (res.node_process or {}).get("pid"),
            "cpu_model": cpu_model(), "cpu_count": os.cpu_count(),
        })  # fmt: skip
        met = (s["missing"] == 0 and lat["p95"] is not None and lat["p95"] <= TARGET_P95_MS
               and lat["p99"] <= TARGET_P99_MS)  # fmt: skip
        row["target_met"] = "yes" if met else "no"
        if spec.get("engine_repeats", 0) > 0:
            eng = engine_comparison(params["checkpoint"], params["num_samples"], steps, params["guidance_scale"],
                                    spec["engine_repeats"], params.get("torch_threads") or 1)  # fmt: skip
            row["engine_comparison"] = eng
            row["engine_torch_ms"] = eng["engines"].get("torch", {}).get("median")
            row["engine_onnx_ms"] = eng["engines"].get("onnx", {}).get("median")
            row["engine_ratio"] = eng.get("ratio")
            row["engine_torch_networks_ms"] = eng["engines"].get("torch", {}).get("networks")
            row["engine_onnx_networks_ms"] = eng["engines"].get("onnx", {}).get("networks")
            row["engine_ratio_networks"] = eng.get("ratio_networks")
            row["engine_notes"] = eng["notes"]
    except DemoError as exc:
        row["error"] = str(exc)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return row


def format_table(rows: list[dict]) -> str:
    names = [r["config"] for r in rows]
    width = max(len(label) for _, label, _ in ROWS) + 2
    colw = max(14, *(len(str(r.get(k, ""))) + 2 for r in rows for k in ("checkpoint", "weights", "governor_sampling")))
    lines = ["".ljust(width) + "".join(n.ljust(colw) for n in names)]
    for key, label, fmt in ROWS:
        cells = []
        for r in rows:
            v = r.get(key)
            cells.append("-" if v is None else (fmt.format(v) if not isinstance(v, str) else v))
        lines.append(label.ljust(width) + "".join(c.ljust(colw) for c in cells))
    for r in rows:
        for note in r.get("engine_notes", []):
            lines.append(f"{r['config']}: {note}")
        if "error" in r:
            lines.append(f"{r['config']}: error: {r['error']}")
    return "\n".join(lines)


def add_live_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=float, default=30.0, help="seconds of input per configuration (default 30)")
    p.add_argument("--config", nargs="+", choices=CONFIGS, default=["default"],
                   help="configurations to run (default: default; 'paper' = untrained paper-size model)")
    p.add_argument("--checkpoint", default=None, help="checkpoint of the default config (default: the shipped one)")
    p.add_argument("--seed", type=int, default=0, help="synthetic episode seed")
    p.add_argument("-p", "--param", action="append", default=[], metavar="NAME=VALUE",
                   help="seeme_node parameter override for every config (repeatable), e.g. -p latency_budget:=0")
    p.add_argument("--engine-repeats", type=int, default=20,
                   help="windows per engine in the side-by-side engine timing after each run (0: skip; default 20)")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON")


def run_live(args) -> int:
    from seeme_ros.ros.demo_session import DemoError, node_parameters, parse_param

    if args.duration <= 0:
        print("seeme-bench: error: --duration must be > 0", file=sys.stderr)
        return 2
    try:
        params = dict(parse_param(t) for t in args.param)
        node_parameters(args.checkpoint, params)  # a bad name or value: say so before starting anything
    except (argparse.ArgumentTypeError, DemoError) as exc:
        print(f"seeme-bench: error: {exc}", file=sys.stderr)
        return 2
    print(machine_line(), flush=True)
    rows = []
    for config in args.config:
        spec = {"config": config, "duration": args.duration, "checkpoint": args.checkpoint, "seed": args.seed,
                "params": params, "engine_repeats": args.engine_repeats}  # fmt: skip
        print(f"seeme-bench: {config}: seeme_node in its own process, {args.duration:.0f} s of 30 fps input ...",
              file=sys.stderr, flush=True)  # fmt: skip
        rows.append(run_config(spec))
    print(format_table(rows))
    print(f"latency: frame published by this process -> estimate received here, frames after the first window; "
          f"node inference / window: its /diagnostics (last 300 windows); window ms per engine: this process, same "
          f"window, after the node stopped. After: {machine_line()}")  # fmt: skip
    if any(r["config"] == "paper" for r in rows):
        print("paper: untrained weights built from config/model/paper.yaml; its numbers are timing only.")
    if args.json:
        Path(args.json).write_text(json.dumps({"cpu_model": cpu_model(), "cpu_count": os.cpu_count(),
                                               "configs": rows}, indent=2, default=str) + "\n")  # fmt: skip
    return 0 if all("error" not in r for r in rows) else 1


# --- sweep ---------------------------------------------------------------------------------------------------------


def sweep_points(args, frames_by_ckpt: dict) -> list[dict]:
    """One axis at a time around the base (first --k, node steps, checkpoint scene points, first checkpoint)."""
    base = {"checkpoint": args.checkpoint[0], "K": args.base_k, "steps": args.base_steps, "scene_points": 0}
    pts = []

    def add(axis, **kw):
        p = {**base, **kw, "axis": axis}
        pts.append(p)

    for k in args.k:
        add("K", K=k)
    for s in args.steps:
        add("steps", steps=s)
    for n in args.scene_points:
        add("scene_points", scene_points=n)
    for c in args.checkpoint:
        add("window_frames", checkpoint=c)
    return pts


def add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    from seeme_ros.live import settings

    p.add_argument("--checkpoint", action="append", default=None, metavar="DIR",
                   help="checkpoint(s); one window-length point each (default: the shipped one)")
    p.add_argument("--k", type=int, nargs="+", default=[1, 2, 4], help="K values (default 1 2 4)")
    p.add_argument("--steps", type=int, nargs="+", default=[2, 5, 10, 20], help="sampler steps (default 2 5 10 20)")
    p.add_argument("--scene-points", type=int, nargs="+", default=[64, 256, 1024],
                   help="scene points per window (default 64 256 1024)")
    p.add_argument("--base-k", type=int, default=settings.default("num_samples"),
                   help="K of the other axes (default: the node's)")
    p.add_argument("--base-steps", type=int, default=settings.default("num_inference_steps") or 20,
                   help="steps of the other axes (default: the node's)")
    p.add_argument("--guidance", type=float, default=settings.default("guidance_scale"),
                   help="guidance scale (default: the node's)")
    p.add_argument("--sequences", type=int, default=8, help="synthetic test-split sequences for MPJPE (default 8)")
    p.add_argument("--repeats", type=int, default=8, help="timed windows per point (default 8)")
    p.add_argument("--engine", default="torch", help="inference engine (default torch; see available_engines)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default ./bench_out/sweep-<timestamp>)")


def run_sweep(args) -> int:
    import dataclasses

    import torch

    from seeme_ros.data import synthetic
    from seeme_ros.data.windows import load_episodes
    from seeme_ros.eval import inputs as ei
    from seeme_ros.eval.runner import EvalOptions, evaluate
    from seeme_ros.model.checkpoint import CheckpointError

    torch.set_num_threads(max(1, args.threads))
    bad = [f"{name} {v}" for name, vals in (("--k", args.k), ("--steps", args.steps)) for v in vals if v < 1]
    bad += [f"--scene-points {v}" for v in args.scene_points if v < 1]
    if bad or args.sequences < 1 or args.repeats < 1:
        print(f"seeme-bench: error: values must be >= 1 ({', '.join(bad) or '--sequences / --repeats'})",
              file=sys.stderr)  # fmt: skip
        return 2
    args.checkpoint = args.checkpoint or [None]
    engines, note = available_engines()
    if args.engine not in engines:
        print(f"seeme-bench: error: engine {args.engine!r} not available ({note or 'known: ' + ', '.join(engines)})",
              file=sys.stderr)  # fmt: skip
        return 2
    print(machine_line(), flush=True)
    t_start = time.monotonic()
    ests = {}
    try:
        for c in args.checkpoint:
            ests[c] = load_estimator(c, args.engine)
    except (CheckpointError, FileNotFoundError, ValueError) as exc:
        print(f"seeme-bench: error: {exc}", file=sys.stderr)
        return 2
    frames = {c: e.window_cfg.frames for c, e in ests.items()}
    cfg = synthetic.default_config()
    seqs = [ei.from_episode(e, f"synthetic-test-{e.seed}", "noisy", 0, cfg)
            for e in load_episodes("test", args.sequences, cfg)]  # fmt: skip
    rows, seen = [], {}
    for p in sweep_points(args, frames):
        est = ests[p["checkpoint"]]
        key = (p["checkpoint"], p["K"], p["steps"], p["scene_points"] or est.window_cfg.scene_points)
        if key not in seen:
            base_cfg = est.window_cfg
            if p["scene_points"]:
                est.window_cfg = dataclasses.replace(base_cfg, scene_points=p["scene_points"])
            try:
                win = sample_window(est)
                lat = window_times_ms({"e": est}, win, p["K"], p["steps"], args.guidance, args.repeats)["e"]
                res = evaluate(est, seqs, ["full"], EvalOptions(num_samples=p["K"], steps=p["steps"],
                                                                guidance=args.guidance, seed=0)).results  # fmt: skip
            finally:
                est.window_cfg = base_cfg
            full = res["settings"]["full"]
            seen[key] = {"latency_ms": lat["median"], "latency_p90_ms": lat["p90"], "mpjpe_mm": full.get("mpjpe_mm"),
                         "windows": full.get("model_windows"),
                         "scene_points_used": p["scene_points"] or base_cfg.scene_points}  # fmt: skip
        rows.append({**p, "checkpoint": est.checkpoint_id, "window_frames": frames[p["checkpoint"]], **seen[key]})
        r = rows[-1]
        print(f"  {r['axis']:<14} K={r['K']} steps={r['steps']} scene={r['scene_points_used']} F={r['window_frames']}"
              f": window {r['latency_ms']:.1f} ms (p90 {r['latency_p90_ms']:.1f}), MPJPE "
              f"{_fmt(r['mpjpe_mm'], '.1f')} mm", flush=True)  # fmt: skip
    notes = []
    if len(set(frames.values())) < 2:
        notes.append(f"window length: only one checkpoint window length ({next(iter(frames.values()))} frames) "
                     "exists here; pass --checkpoint DIR for each trained window length to sweep it")  # fmt: skip
    if note:
        notes.append(note)
    elapsed = time.monotonic() - t_start
    out = args.out or Path("bench_out") / f"sweep-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    doc = {"cpu_model": cpu_model(), "cpu_count": os.cpu_count(), "load_after": load_avg(), "engine": args.engine,
           "guidance": args.guidance, "sequences": args.sequences, "repeats": args.repeats, "threads": args.threads,
           "split": "test", "setting": "full", "elapsed_s": elapsed, "points": rows, "notes": notes}  # fmt: skip
    (out / "sweep.json").write_text(json.dumps(doc, indent=2, default=_json_default) + "\n")
    png = plot_sweep(rows, out / "sweep.png", f"seeme-bench sweep ({cpu_model()}, {os.cpu_count()} cores, load "
                                               f"{load_avg()}; {args.sequences} test sequences)")  # fmt: skip
    print(format_sweep(rows))
    for n in notes:
        print(n)
    print(f"latency: median per-window estimator time in this process ({args.engine}, {args.threads} thread(s), "
          f"{args.repeats} windows); MPJPE: 'full' setting, {args.sequences} synthetic test sequences, "
          f"guidance {args.guidance:g}. {machine_line()}; elapsed {elapsed:.0f} s")  # fmt: skip
    print(f"wrote {out / 'sweep.json'} and {png}")
    return 0


def _fmt(x, spec) -> str:
    return "-" if x is None else format(x, spec)


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    return str(o)


def format_sweep(rows: list[dict]) -> str:
    head = f"{'axis':<14}{'K':>4}{'steps':>7}{'scene':>7}{'F':>5}{'window ms':>11}{'p90 ms':>9}{'MPJPE mm':>10}"
    lines = [head]
    for r in rows:
        lines.append(f"{r['axis']:<14}{r['K']:>4}{r['steps']:>7}{r['scene_points_used']:>7}{r['window_frames']:>5}"
                     f"{r['latency_ms']:>11.1f}{r['latency_p90_ms']:>9.1f}{_fmt(r['mpjpe_mm'], '.1f'):>10}")
    return "\n".join(lines)


def plot_sweep(rows: list[dict], path: Path, title: str) -> Path:
    """One panel per axis: per-window latency (left axis) and MPJPE (right axis) against the swept value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = [("K", "K (samples)", "K"), ("steps", "sampler steps", "steps"),
            ("scene_points", "scene points", "scene_points_used"), ("window_frames", "window frames", "window_frames")]
    fig, panels = plt.subplots(1, len(axes), figsize=(4.2 * len(axes), 3.6), constrained_layout=True)
    for ax, (axis, label, key) in zip(panels, axes, strict=True):
        pts = sorted((r for r in rows if r["axis"] == axis), key=lambda r: r[key])
        if not pts:
            ax.set_visible(False)
            continue
        x = [r[key] for r in pts]
        ax.plot(x, [r["latency_ms"] for r in pts], "o-", color="tab:blue", label="window ms")
        ax.set_xlabel(label)
        ax.set_ylabel("per-window time (ms)", color="tab:blue")
        ax.set_ylim(bottom=0)
        ax2 = ax.twinx()
        ax2.plot(x, [r["mpjpe_mm"] if r["mpjpe_mm"] is not None else float("nan") for r in pts], "s--",
                 color="tab:red", label="MPJPE")  # fmt: skip
        ax2.set_ylabel("MPJPE (mm)", color="tab:red")
        if axis in ("scene_points",) and len(x) > 1:
            ax.set_xscale("log", base=2)
        ax.set_title(f"vs {label}" + (" (one window length only)" if axis == "window_frames" and len(x) < 2 else ""),
                     fontsize=9)  # fmt: skip
    fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# --- command line --------------------------------------------------------------------------------------------------

# name -> (help, add_arguments(parser), run(args) -> exit status)
SUBCOMMANDS = {
    "live": ("30 fps synthetic input from this process into seeme_node in its own process", add_live_arguments,
             run_live),
    "sweep": ("per-window latency and MPJPE against K, steps, window length and scene points (table + PNG)",
              add_sweep_arguments, run_sweep),
    "soak": ("seeme_node fed at --rate Hz for --minutes: estimates vs frames, latency per minute, RSS (ros/soak.py)",
             lambda p: _soak().add_arguments(p), lambda args: _soak().run(args)),
}  # fmt: skip


def _soak():
    from seeme_ros.ros import soak  # its own module (rclpy), imported when the subcommand runs

    return soak


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="seeme-bench", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    for name, (help_text, add_arguments, _) in SUBCOMMANDS.items():
        add_arguments(sub.add_parser(name, help=help_text, description=help_text))
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return SUBCOMMANDS[args.command][2](args)


if __name__ == "__main__":
    sys.exit(main())
