"""seeme-bench live: 30 fps synthetic input through the real seeme_node; prints rate, latency, load and memory.

Each configuration runs in its own child process (so that peak RSS and CPU belong to one configuration): the demo's
synthetic headset, interactee estimator and scene cloud, seeme_node and an observer on one SingleThreadedExecutor,
without recording. Configurations:

- ``default``: the shipped checkpoint (or ``--checkpoint``) with the node's DDIM steps (config/seeme_node.yaml).
- ``paper``: the paper-size model of config/model/paper.yaml with 50 DDIM steps. No trained paper-size checkpoint
  exists: the bench builds one with untrained weights (``seeme_ros.model``), which is fine for timing only.

Latency: headset image arrival -> /wearer/estimate arrival at the observer, for frames after the first window filled.
Dropped steps: windows superseded by a newer one while the worker was busy (their frames are published by the next
window, so they do not cost estimates, only latency). CPU %: the process's CPU time over the streaming period (100 =
one core); machine %: all cores, every process (how loaded the machine was).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

CONFIGS = ("default", "paper")
PAPER_STEPS = 50
TARGET_P95_MS = 100.0

ROWS = (  # (key, label, format)
    ("weights", "weights", "{}"),
    ("checkpoint", "checkpoint", "{}"),
    ("model_parameters_m", "parameters (M)", "{:.2f}"),
    ("steps", "DDIM steps", "{}"),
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
    ("windows_done", "windows run", "{}"),
    ("dropped_steps", "dropped steps", "{}"),
    ("dropped_frames", "dropped frames", "{}"),
    ("inference_p50_ms", "inference p50 (ms)", "{:.0f}"),
    ("window_p95_ms", "window p95 (ms)", "{:.0f}"),
    ("cpu_percent", "CPU % (100 = 1 core)", "{:.0f}"),
    ("machine_cpu_percent", "machine CPU % (all)", "{:.0f}"),
    ("load_avg_1m", "load avg 1 min", "{:.2f}"),
    ("peak_rss_mb", "peak RSS (MB)", "{:.0f}"),
    ("target_met", f"target (all frames, p95<={TARGET_P95_MS:.0f})", "{}"),
)


class _Sampler:
    """psutil samples of this process (RSS, CPU times) and of the machine (CPU times), every ``period`` s."""

    def __init__(self, period: float = 0.2):
        import psutil

        self._proc = psutil.Process()
        self._psutil = psutil
        self.period = period
        self.samples: list[tuple[float, float, float, float]] = []  # (monotonic, own cpu s, machine busy s, rss)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="seeme-bench-sampler", daemon=True)

    def _sample(self) -> None:
        t = self._proc.cpu_times()
        m = self._psutil.cpu_times()
        busy = m.user + m.nice + m.system + getattr(m, "irq", 0.0) + getattr(m, "softirq", 0.0) + getattr(
            m, "steal", 0.0)  # fmt: skip
        self.samples.append((time.monotonic(), t.user + t.system, busy, float(self._proc.memory_info().rss)))

    def _loop(self) -> None:
        while not self._stop.is_set():
            self._sample()
            self._stop.wait(self.period)

    def __enter__(self) -> _Sampler:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._sample()

    def between(self, t0: float, t1: float) -> tuple[float | None, float | None]:
        """(own CPU %, machine CPU % of all cores) between two monotonic times (nearest samples)."""
        if not self.samples or t1 <= t0:
            return None, None
        a = min(self.samples, key=lambda s: abs(s[0] - t0))
        b = min(self.samples, key=lambda s: abs(s[0] - t1))
        dt = b[0] - a[0]
        if dt <= 0:
            return None, None
        ncpu = self._psutil.cpu_count() or 1
        return 100.0 * (b[1] - a[1]) / dt, 100.0 * (b[2] - a[2]) / dt / ncpu

    @property
    def peak_rss(self) -> float:
        return max((s[3] for s in self.samples), default=0.0)


def build_paper_checkpoint(directory: Path) -> Path:
    """An untrained checkpoint of config/model/paper.yaml (timing only)."""
    import torch

    from seeme_ros.model import ModelConfig, SeeMe
    from seeme_ros.model.checkpoint import save_checkpoint

    torch.manual_seed(0)
    model = SeeMe(ModelConfig.load("paper"))
    return save_checkpoint(directory, model, {"note": "untrained paper-size model built by seeme-bench (timing only)",
                                              "untrained": True})  # fmt: skip


def run_child(spec: dict) -> dict:
    """One configuration, in this process: returns the row of the table."""
    from seeme_ros.cli.demo import DemoError, SessionSettings, frame_series, node_parameters, run_session, score

    overrides = dict(spec.get("params") or {})
    tmp = None
    if spec["config"] == "paper":
        tmp = tempfile.TemporaryDirectory(prefix="seeme_bench_paper_")
        checkpoint = str(build_paper_checkpoint(Path(tmp.name) / "paper"))
        overrides.setdefault("num_inference_steps", PAPER_STEPS)
        weights = "untrained (paper.yaml; timing only)"
    else:
        checkpoint = spec.get("checkpoint")
        weights = "given checkpoint" if checkpoint else "shipped checkpoint"
    row = {"config": spec["config"], "weights": weights}
    try:
        params = node_parameters(checkpoint, overrides)
        settings = SessionSettings(duration_s=spec["duration"], seed=spec.get("seed", 0), params=params,
                                   record_to=None, progress=False)  # fmt: skip
        load0 = os.getloadavg()[0]
        with _Sampler() as sampler:
            res = run_session(settings)
        fs = frame_series(res)
        s = score(res, fs)
        cpu, machine = sampler.between(res.t_start, res.t_end)
        lat = s["latency_ms"]
        row.update({
            "checkpoint": res.checkpoint_id,
            "model_parameters_m": res.model_parameters / 1e6,
            "steps": params["num_inference_steps"],
            "window_frames": res.window_frames,
            "duration_s": res.t_end - res.t_start,
            "frames_sent": s["frames_sent"],
            "estimates": s["estimates_received"],
            "missing": s["missing"],
            "input_rate_hz": s["input_rate_hz"],
            "estimate_rate_hz": s["estimate_rate_hz"],
            "latency_p50_ms": lat["p50"],
            "latency_p95_ms": lat["p95"],
            "latency_p99_ms": lat["p99"],
            "node_latency_p95_ms": s["node_latency_ms"]["p95"],
            "windows_done": res.counters["windows_done"],
            "dropped_steps": res.counters["windows_superseded"],
            "dropped_frames": res.counters["frames_dropped"],
            "inference_p50_ms": _pct(res.inference_ms, 50),
            "window_p95_ms": _pct(res.window_ms, 95),
            "cpu_percent": cpu,
            "machine_cpu_percent": machine,
            "load_avg_1m": load0,
            "peak_rss_mb": sampler.peak_rss / 2**20,
            "cpu_count": os.cpu_count(),
            "target_met": "yes" if s["missing"] == 0 and lat["p95"] is not None and lat["p95"] <= TARGET_P95_MS
            else "no",
        })  # fmt: skip
    except DemoError as exc:
        row["error"] = str(exc)
    finally:
        if tmp is not None:
            tmp.cleanup()
    return row


def _pct(values, q):
    import numpy as np

    return float(np.percentile(values, q)) if len(values) else None


def format_table(rows: list[dict]) -> str:
    names = [r["config"] for r in rows]
    width = max(len(label) for _, label, _ in ROWS) + 2
    colw = max(12, *(len(str(r.get("checkpoint", ""))) + 2 for r in rows), *(len(str(r.get("weights", ""))) + 2
                                                                             for r in rows))  # fmt: skip
    lines = ["".ljust(width) + "".join(n.ljust(colw) for n in names)]
    for key, label, fmt in ROWS:
        cells = []
        for r in rows:
            v = r.get(key)
            cells.append("-" if v is None else (fmt.format(v) if not isinstance(v, str) else v))
        lines.append(label.ljust(width) + "".join(c.ljust(colw) for c in cells))
    for r in rows:
        if "error" in r:
            lines.append(f"{r['config']}: error: {r['error']}")
    return "\n".join(lines)


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="seeme-bench", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    live = sub.add_parser("live", help="30 fps synthetic input through seeme_node (default and paper configs)")
    live.add_argument("--duration", type=float, default=60.0, help="seconds of input per configuration (default 60)")
    live.add_argument("--config", nargs="+", choices=CONFIGS, default=list(CONFIGS),
                      help="configurations to run (default: default paper)")
    live.add_argument("--checkpoint", default=None, help="checkpoint of the default config (default: the shipped one)")
    live.add_argument("--seed", type=int, default=0, help="synthetic episode seed")
    live.add_argument("-p", "--param", action="append", default=[], metavar="NAME=VALUE",
                      help="seeme_node parameter override for every config (repeatable), e.g. -p torch_threads=1")
    live.add_argument("--json", action="store_true", help="print the results as JSON instead of the table")
    from seeme_ros.ros import soak  # seeme-bench soak: its own module

    soak.add_arguments(sub)
    child = sub.add_parser("_child", help=argparse.SUPPRESS)
    child.add_argument("spec")
    child.add_argument("result")
    args = p.parse_args(argv)
    if args.command == "live" and args.duration <= 0:
        p.error("--duration must be > 0")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.command == "soak":
        from seeme_ros.ros import soak

        return soak.run(args)
    if args.command == "_child":
        row = run_child(json.loads(args.spec))
        Path(args.result).write_text(json.dumps(row))
        return 0 if "error" not in row else 1
    from seeme_ros.cli.demo import parse_param

    try:
        params = dict(parse_param(t) for t in args.param)
    except argparse.ArgumentTypeError as exc:
        print(f"seeme-bench: error: {exc}", file=sys.stderr)
        return 2
    rows = []
    for config in args.config:
        spec = {"config": config, "duration": args.duration, "checkpoint": args.checkpoint, "seed": args.seed,
                "params": params}  # fmt: skip
        print(f"seeme-bench: {config}: {args.duration:.0f} s of 30 fps input ...", file=sys.stderr, flush=True)
        with tempfile.TemporaryDirectory(prefix="seeme_bench_") as tmp:
            result = Path(tmp) / "row.json"
            # the venv's python with this environment intact (the ROS wheels' bootstrapper needs it)
            proc = subprocess.run([sys.executable, "-m", "seeme_ros.cli.bench", "_child", json.dumps(spec),
                                   str(result)], env=dict(os.environ), stdout=subprocess.DEVNULL)  # fmt: skip
            if result.is_file():
                rows.append(json.loads(result.read_text()))
            else:
                rows.append({"config": config, "error": f"benchmark process exited with status {proc.returncode}"})
    machine = {"cpu_count": os.cpu_count(), "load_avg_1m_after": os.getloadavg()[0]}
    if args.json:
        print(json.dumps({"machine": machine, "configs": rows}, indent=2))
    else:
        print(format_table(rows))
        print(f"machine: {machine['cpu_count']} cores; 'machine CPU %' counts every process on it, so a value well "
              "above this process's share means the machine was shared while measuring.")  # fmt: skip
        if any(r["config"] == "paper" for r in rows):
            print("paper: untrained weights built from config/model/paper.yaml; its numbers are timing only.")
    return 0 if all("error" not in r for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
