"""seeme-bench soak: seeme_node as its own process, fed at a fixed rate for minutes; estimates vs frames, latency per
minute, and the node's memory (RSS first / last / max).

The client publishes, every frame, a headset image (the clock), a headset pose walking a circle and one interactee in
front of it, all in ``--frame`` (default ``map``: the node's empty ``world_frame`` adopts it), and optionally a scene
cloud of ``--scene-points`` points re-published at ``--scene-hz`` (``--scene-changing``: a different cloud each time,
so that nothing is skipped as unchanged). Latency is the client's: a frame's image publish -> its /wearer/estimate at
the client (transport included). After the input stops the client waits for the node's flush (``flush_timeout``)
before counting missing estimates. ``--node-pythonpath`` runs the node from another source tree (before/after
comparisons with the same client). Not part of CI (minutes long); the reliability tests are test/test_reliability.py.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np

RSS_SAMPLE_S = 1.0


def add_arguments(p) -> None:
    """The options of ``seeme-bench soak`` on its subparser ``p``."""
    p.add_argument("--minutes", type=float, default=10.0, help="minutes of input (default 10)")
    p.add_argument("--rate", type=float, default=60.0, help="headset frames per second (default 60)")
    p.add_argument("--frame", default="map", help="frame_id of the pose, interactee and scene (default map)")
    p.add_argument("--scene-points", type=int, default=20_000, help="scene cloud points (0 = no scene)")
    p.add_argument("--scene-hz", type=float, default=0.0, help="re-publish the scene this often (0 = once, latched)")
    p.add_argument("--scene-changing", action="store_true", help="a different cloud at every re-publication")
    p.add_argument("--checkpoint", default=None, help="checkpoint directory (default: the shipped one)")
    p.add_argument("--node-pythonpath", default=None, help="PYTHONPATH of the node process (default: this one's)")
    p.add_argument("-p", "--param", action="append", default=[], metavar="NAME=VALUE",
                   help="seeme_node parameter (repeatable), e.g. -p num_inference_steps=4")  # fmt: skip


def rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def _pct(v, q) -> float:
    return float(np.percentile(v, q)) if len(v) else float("nan")


def run(args) -> int:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from seeme_msgs.msg import InteracteeBody, WearerEstimate
    from sensor_msgs.msg import Image, PointCloud2

    from seeme_ros.body.params import SmplSequence
    from seeme_ros.ros import conversions as cv
    from seeme_ros.ros import qos
    from seeme_ros.ros.diagnostics import values_of

    if args.minutes <= 0 or args.rate <= 0:
        print("seeme-bench soak: --minutes and --rate must be > 0", file=sys.stderr)
        return 2
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    cmd = [sys.executable, "-m", "seeme_ros.ros.node", "--ros-args"]
    for text in ([f"checkpoint:={args.checkpoint}"] if args.checkpoint else []) + [p.replace("=", ":=", 1)
                                                                                   for p in args.param]:  # fmt: skip
        cmd += ["-p", text]
    env, cwd = dict(os.environ), None
    if args.node_pythonpath:  # `python -m` puts the working directory first on sys.path: run it from there too
        env["PYTHONPATH"] = cwd = args.node_pythonpath
    node = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rclpy.init()
    drv = rclpy.create_node("seeme_soak_client")
    sent: dict[int, float] = {}  # stamp -> publish time (monotonic)
    got: dict[int, float] = {}  # stamp -> latency (ms)
    dup = [0]
    diag: list[dict] = [{}]

    def on_estimate(msg):
        s = cv.stamp_to_ns(msg.header.stamp)
        if s in got:
            dup[0] += 1
        elif s in sent:
            got[s] = (time.monotonic() - sent[s]) * 1e3

    def on_diag(msg):
        for st in msg.status:
            if st.name.startswith("seeme_node"):
                diag[0] = dict(values_of(st), message=st.message, level=int.from_bytes(st.level, "little")
                               if isinstance(st.level, bytes) else int(st.level))  # fmt: skip

    pub_img = drv.create_publisher(Image, "/headset/image", qos.IMAGE)
    pub_pose = drv.create_publisher(PoseStamped, "/headset/pose", qos.POSE)
    pub_body = drv.create_publisher(InteracteeBody, "/interactee/body", qos.INTERACTEE)
    pub_scene = drv.create_publisher(PointCloud2, "/scene/points", qos.SCENE_LATCHED)
    drv.create_subscription(WearerEstimate, "/wearer/estimate", on_estimate, qos.ESTIMATE)
    drv.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos.DIAGNOSTICS)
    ex = SingleThreadedExecutor()
    ex.add_node(drv)
    rng = np.random.default_rng(0)
    clouds = []
    if args.scene_points:
        base = rng.uniform([-5, -5, 0], [5, 5, 2.5], (args.scene_points, 3)).astype(np.float32)
        n_var = 4 if args.scene_changing else 1
        clouds = [base + rng.normal(scale=0.005, size=base.shape).astype(np.float32) * (k > 0) for k in range(n_var)]
    img = Image(height=8, width=8, encoding="rgb8", step=24)
    img.data = bytes(8 * 8 * 3)
    upright = np.array([np.pi / 2, 0.0, 0.0])
    rows, rss = [], []
    try:
        end = time.monotonic() + 90
        while drv.count_subscribers("/wearer/estimate") + drv.count_publishers("/wearer/estimate") == 0 \
                or drv.count_subscribers("/headset/image") == 0:  # fmt: skip
            if node.poll() is not None or time.monotonic() > end:
                print(f"seeme-bench soak: the node did not come up:\n{node.stdout.read()}", file=sys.stderr)
                return 1
            ex.spin_once(timeout_sec=0.1)
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        if drv.count_publishers("/wearer/estimate") > 1:
            print("seeme-bench soak: another seeme_node is on this ROS domain; set a free ROS_DOMAIN_ID",
                  file=sys.stderr)  # fmt: skip
            return 1
        dt = 1.0 / args.rate
        n_frames = int(round(args.minutes * 60 * args.rate))
        t0_ns = time.time_ns()
        start = time.monotonic()
        next_scene = start
        next_rss = start
        minute_stamps: list[list[int]] = [[]]
        scene_k = 0
        print(f"seeme-bench soak: {args.minutes:g} min at {args.rate:g} Hz ({n_frames} frames), node pid {node.pid}",
              file=sys.stderr, flush=True)  # fmt: skip
        for i in range(n_frames):
            due = start + i * dt
            while (now := time.monotonic()) < due:
                ex.spin_once(timeout_sec=max(0.0, min(due - now, 0.01)))
            stamp = t0_ns + int(i * dt * 1e9)
            header = cv.make_header(stamp, args.frame)
            a = 0.2 * i * dt
            cam = np.array([2.0 * np.cos(a), 2.0 * np.sin(a), 1.6])
            q = np.array([0.0, 0.0, np.sin((a + np.pi) / 2), np.cos((a + np.pi) / 2)])  # looking at the centre
            pub_pose.publish(PoseStamped(header=header, pose=cv.pose_to_msg(cam, q)))
            body = InteracteeBody(header=header, body_id="a", confidence=0.9)
            body.smpl = cv.smpl_to_msg(SmplSequence(upright[None], np.zeros((1, 23, 3)), [[0.0, 0.0, 1.0]]), 0,
                                       header)  # fmt: skip
            pub_body.publish(body)
            if clouds and now >= next_scene:
                pub_scene.publish(cv.xyz_to_cloud(clouds[scene_k % len(clouds)], header))
                scene_k += 1
                next_scene = now + (1.0 / args.scene_hz if args.scene_hz > 0 else float("inf"))
            img.header = cv.make_header(stamp, "headset_optical")
            sent[stamp] = time.monotonic()
            pub_img.publish(img)
            minute = int((now - start) // 60)
            while len(minute_stamps) <= minute:
                minute_stamps.append([])
            minute_stamps[minute].append(stamp)
            if now >= next_rss:
                rss.append(rss_mb(node.pid))
                next_rss = now + RSS_SAMPLE_S
            if node.poll() is not None:
                print("seeme-bench soak: the node exited", file=sys.stderr)
                break
        wait_end = time.monotonic() + 5.0  # the flush (flush_timeout) and the last windows
        while time.monotonic() < wait_end and len(got) < len(sent):
            ex.spin_once(timeout_sec=0.05)
        for _ in range(30):  # a fresh diagnostics report
            ex.spin_once(timeout_sec=0.05)
        rss.append(rss_mb(node.pid))
        for m, stamps in enumerate(minute_stamps):
            lat = [got[s] for s in stamps if s in got]
            rows.append((m + 1, len(stamps), len(lat), _pct(lat, 50), _pct(lat, 95), max(lat, default=float("nan"))))
    finally:
        ex.shutdown()
        drv.destroy_node()
        rclpy.try_shutdown()
        node.send_signal(signal.SIGINT)
        try:
            node.wait(20)
        except subprocess.TimeoutExpired:
            node.kill()
    rss_ok = [r for r in rss if r is not None]
    lat_all = list(got.values())
    print(f"{'minute':>6} {'frames':>7} {'estimates':>9} {'p50 ms':>8} {'p95 ms':>8} {'max ms':>8}")
    for m, nf, ne, p50, p95, mx in rows:
        print(f"{m:>6} {nf:>7} {ne:>9} {p50:>8.0f} {p95:>8.0f} {mx:>8.0f}")
    print(f"frames sent {len(sent)}, estimates {len(got)} (missing {len(sent) - len(got)}: lost in transport (images "
          f"are best-effort: the node's 'frames' below) or unestimated, duplicates {dup[0]}); "
          f"latency p50 {_pct(lat_all, 50):.0f} ms, p95 {_pct(lat_all, 95):.0f} ms, p99 {_pct(lat_all, 99):.0f} ms")
    order = sorted(sent)
    missing = [k for k, st in enumerate(order) if st not in got]
    if missing:
        runs, a = [], missing[0]
        for prev, cur in zip(missing, [*missing[1:], None], strict=True):
            if cur != prev + 1:
                runs.append(f"{a}-{prev}" if prev != a else str(a))
                a = cur
        print(f"missing frames (index from 0): {', '.join(runs[:20])}{' ...' if len(runs) > 20 else ''}")
    if rss_ok:
        print(f"node RSS (MB): first {rss_ok[0]:.0f}, last {rss_ok[-1]:.0f}, max {max(rss_ok):.0f}")
    d = diag[0]
    keys = ("frames", "frames published", "dropped frames", "dropped steps (superseded windows)", "window resets",
            "flushed windows (end of input)",
            "scene clouds prepared", "scene clouds unchanged (not prepared again)",
            "scene clouds skipped (rate limit: scene_min_interval)", "world frame", "inference p50 (ms)")  # fmt: skip
    print("node diagnostics: " + "; ".join(f"{k}: {d[k]}" for k in keys if k in d) + f"; status: {d.get('message')}")
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} cores, load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    return 0 if len(got) == len(sent) else 1
