"""seeme-demo: the whole live pipeline, seeme_node in its own process, scored against the hidden ground truth.

seeme_node (the shipped checkpoint, config/seeme_node.yaml, ``-p`` overrides) runs in a process of its own, as a user
runs it, and this process feeds it the way a headset driver would: a synthetic headset (30 fps images + pose), a
simulated interactee estimator, the latched scene cloud and an observer on one SingleThreadedExecutor. The latency
printed is the one the feeding process sees (frame published -> estimate received); the node's counters and timings
come from its /diagnostics. ``--in-process`` puts the node on this process's executor instead (its internals, for
tests). The observer records every topic (inputs, outputs and ``/wearer/ground_truth``) into an MCAP rosbag2 and
compares each ``/wearer/estimate`` with the ground truth. With ``--bag`` the inputs (and the ground truth, when the
bag has it) are replayed from a rosbag2 instead.

Output folder: ``bag/`` (MCAP), ``summary.json``, ``skeletons.png`` (top and side views at several instants),
``error.png`` (error and latency over time). Exit status: 0 on success, 1 when the node produced no estimate, 2 for
bad arguments / inputs or a node that did not configure.

This module is the command line only: the session is ``ros/demo_session.py`` (with the ROS-free simulation in
``sim/``), scoring ``eval/session_score.py`` and the figures ``eval/session_figures.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from seeme_ros.eval.session_figures import figure_errors, figure_skeletons
from seeme_ros.eval.session_score import frame_series, score
from seeme_ros.ros.demo_session import (
    DEFAULT_DURATION_S,
    INPUT_TOPICS,
    DemoError,
    SessionSettings,
    fmt_value,
    node_parameters,
    parse_param,
    run_session,
)

__all__ = ["INPUT_TOPICS", "main", "parse_args"]


def parse_args(argv=None):
    from seeme_ros.data.synthetic import SCENARIOS

    p = argparse.ArgumentParser(prog="seeme-demo", description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=None,
                   help=f"seconds of headset stream (default {DEFAULT_DURATION_S:.0f}; with --bag: the whole bag)")
    p.add_argument("--seed", type=int, default=None,
                   help="synthetic episode seed (default: the first test-split episode, unseen in training)")
    p.add_argument("--scenario", choices=SCENARIOS, default=None, help="force the episode's scenario")
    p.add_argument("--bag", type=Path, default=None, help="replay the inputs from this rosbag2 instead")
    p.add_argument("--out", type=Path, default=None, help="output folder (default ./demo_out/<timestamp>)")
    p.add_argument("--checkpoint", default=None, help="checkpoint directory (default: the shipped checkpoint)")
    p.add_argument("--interactee-frame", choices=("headset", "world"), default="headset",
                   help="frame of the simulated interactee estimates (default headset, as a camera-side estimator)")
    p.add_argument("-p", "--param", action="append", type=parse_param, default=[], metavar="NAME=VALUE",
                   help="seeme_node parameter override (repeatable), e.g. -p num_inference_steps=10")
    p.add_argument("--in-process", action="store_true",
                   help="run seeme_node on this process's executor instead of in its own process")
    p.add_argument("--no-progress", action="store_true", help="no live progress line")
    args = p.parse_args(argv)
    if args.duration is not None and args.duration <= 0:
        p.error("--duration must be > 0")
    if args.bag is not None and args.scenario is not None:
        p.error("--scenario applies to the synthetic world, not to --bag")
    return args


def _install_signals(stop: threading.Event):
    if threading.current_thread() is not threading.main_thread():
        return {}
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        old[sig] = signal.signal(sig, lambda *_: stop.set())
    return old


def _restore_signals(old) -> None:
    for sig, handler in old.items():
        signal.signal(sig, handler)


def print_summary(summary: dict, out) -> None:
    lat, m = summary["latency_ms"], summary.get("metrics")
    lines = [
        f"seeme-demo: {summary['mode']} run, checkpoint {summary['checkpoint']}",
        f"  frames sent {summary['frames_sent']}, estimates {summary['estimates_received']}, "
        f"missing {summary['missing']}, estimate rate {fmt_value(summary['estimate_rate_hz'], '.1f', ' Hz')}",
        f"  latency (after the first window) p50 {fmt_value(lat['p50'], '.0f')} / p95 {fmt_value(lat['p95'], '.0f')} / "
        f"p99 {fmt_value(lat['p99'], '.0f')} ms; windows done {summary['node']['windows_done']}, "
        f"superseded {summary['node']['windows_superseded']}",
    ]
    if m:
        pf, w = m["per_frame"], m["windows"]
        lines.append(f"  MPJPE {pf['mpjpe_mm']:.0f} mm (pelvis-aligned), world joint error {pf['world_mpjpe_mm']:.0f} "
                     f"mm, world pelvis {pf['world_pelvis_mm']:.0f} mm over {m['frames']} frames")  # fmt: skip
        if w.get("count"):
            lines.append(f"  windows ({w['count']} x {w['window_frames']} frames): MPJPE {w['mpjpe_mm']:.0f} mm, "
                         f"PA-MPJPE {w['pa_mpjpe_mm']:.0f} mm, translation {w['translation_mm']:.0f} mm, "
                         f"orientation {w['orientation_error']:.3f}, accel {w['accel_mm_per_frame2']:.1f} mm/f^2")
    else:
        lines.append("  no /wearer/ground_truth: not scored")
    lines.append(f"  output: {summary['out']}")
    out.write("\n".join(lines) + "\n")
    out.flush()


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out_dir = args.out or Path("demo_out") / datetime.now().strftime("%Y%m%d-%H%M%S")
    stop = threading.Event()
    old = _install_signals(stop)
    created = False
    try:
        if out_dir.exists() and any(out_dir.iterdir()):
            raise DemoError(f"output folder {out_dir} exists and is not empty")
        params = node_parameters(args.checkpoint, dict(args.param))
        if args.seed is None:  # an episode the shipped model never saw in training
            from seeme_ros.data.synthetic import split_seeds

            args.seed = split_seeds("test", 1)[0]
        created = not out_dir.exists()
        out_dir.mkdir(parents=True, exist_ok=True)
        settings = SessionSettings(
            duration_s=args.duration, seed=args.seed, scenario=args.scenario, bag=args.bag,
            interactee_frame=args.interactee_frame, params=params, record_to=out_dir / "bag",
            progress=not args.no_progress, node_process=not args.in_process,
        )  # fmt: skip
        t0 = time.monotonic()
        where = "on this executor" if args.in_process else "in its own process"
        print(f"seeme-demo: {'replaying ' + str(args.bag) if args.bag else 'synthetic world'}, seeme_node {where} "
              f"-> {out_dir}", flush=True)  # fmt: skip
        res = run_session(settings, stop)
        fs = frame_series(res)
        summary = {
            "mode": res.mode,
            "checkpoint": res.checkpoint_id,
            "device": res.device,
            "source": res.source,
            **score(res, fs),
            "node": {**res.counters,
                     "inference_ms_p50": res.inference_p50_ms, "window_ms_p95": res.window_p95_ms,
                     "errors": res.node_errors, "rejected": res.node_rejected,
                     "diagnostics": res.data.diagnostics},  # fmt: skip
            "interactee_estimator": {"published": res.interactee_published, "dropped": res.interactee_dropped},
            "settings": {"duration_s": args.duration, "seed": args.seed, "scenario": args.scenario,
                         "window_frames": res.window_frames, "fps": res.fps, "node_parameters": res.params,
                         "driver_late_ticks": res.driver_late_ticks, "node_in_process": args.in_process},  # fmt: skip
            "recorded": dict(res.data.counts),
            "interrupted": res.interrupted,
            "wall_s": time.monotonic() - t0,
            "out": str(out_dir),
        }
        title = (f"seeme-demo {res.mode}: {res.source.get('scenario', res.source.get('bag'))}, "
                 f"checkpoint {res.checkpoint_id}")  # fmt: skip
        figs = [figure_skeletons(res, fs, out_dir / "skeletons.png", title),
                figure_errors(res, fs, out_dir / "error.png", title)]  # fmt: skip
        summary["figures"] = [p.name for p in figs if p is not None]
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
        print_summary(summary, sys.stdout)
        if summary["estimates_received"] == 0:
            diag = res.data.diagnostics_message or "no diagnostics received"
            raise DemoError(f"no estimates received from seeme_node ({res.counters['frames']} frames in, "
                            f"windows done {res.counters['windows_done']}, errors {res.node_errors}; "
                            f"node status: {diag})", code=1)  # fmt: skip
        if res.interrupted:
            print("seeme-demo: interrupted", file=sys.stderr)
            return 130
        return 0
    except DemoError as exc:
        print(f"seeme-demo: error: {exc}", file=sys.stderr)
        if created and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()  # nothing was written
        return exc.code
    finally:
        _restore_signals(old)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


if __name__ == "__main__":
    sys.exit(main())
