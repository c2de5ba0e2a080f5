"""Where the live latency tail comes from: seeme_node in its own process, fed at 30 fps by this one (the same session
as ``seeme-bench live``), with the latency of the frames that start a window and of the frames between windows
printed apart, client side (published here -> estimate received here) and node side (WearerEstimate.latency_ms).

With ``stride: 2`` (the default) the frames alternate: one of each pair starts a window, the other does not; this tool
splits them by the parity of their index after the first window and needs stride 2.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python tools/latency_split.py -p frame_deadline=0.0
"""

from __future__ import annotations

import argparse

import numpy as np
import yaml

from seeme_ros.cli.bench import machine_line
from seeme_ros.ros.demo_session import SessionSettings, node_parameters, run_session


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("-p", "--param", action="append", default=[], metavar="NAME=VALUE")
    args = p.parse_args()
    over = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in args.param)}
    params = node_parameters(None, over)
    if params["stride"] != 2:
        p.error("the split by frame parity needs stride 2")
    print(machine_line())
    res = run_session(SessionSettings(duration_s=args.duration, seed=0, params=params, record_to=None,
                                      progress=False, node_process=True))  # fmt: skip
    d, steady = res.data, res.t_start + res.window_frames / res.fps
    rows = []
    for i, stamp in enumerate(sorted(d.estimates)):
        sent = res.sent_at.get(stamp) or d.images.get(stamp)
        if sent is not None and sent >= steady:
            e = d.estimates[stamp]
            rows.append((i % 2, (e.received - sent) * 1e3, e.node_latency_ms))
    a = np.array(rows)
    q = [50, 95, 99]
    print(f"frames {len(a)}: client p50/p95/p99 {np.percentile(a[:, 1], q).round(1)}, "
          f"node {np.percentile(a[:, 2], q).round(1)}")  # fmt: skip
    for parity in (0, 1):
        m = a[:, 0] == parity
        print(f"  parity {parity} ({m.sum()} frames): client p50/p95 {np.percentile(a[m, 1], q[:2]).round(1)}, "
              f"node {np.percentile(a[m, 2], q[:2]).round(1)}")  # fmt: skip
    print(machine_line())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
