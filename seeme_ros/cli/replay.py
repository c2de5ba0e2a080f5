"""seeme-replay BAG: play a rosbag2 (sqlite3 or MCAP) with its recorded timing and QoS (stand-in for ros2 bag play).

Messages are published as the raw CDR stored in the bag. Each topic's publisher offers the QoS recorded in the bag's
offered_qos_profiles, so a latched (transient-local) topic such as /scene/points stays latched.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
import time

from seeme_ros.data.bags import BagReader


def msg_class(msgtype: str):
    """ "pkg/msg/Name" -> the rclpy message class (rosidl_runtime_py is not available here)."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="seeme-replay", description=__doc__.splitlines()[0])
    p.add_argument("bag", help="rosbag2 folder (or .mcap / .db3 file)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1.0)")
    p.add_argument("--loop", action="store_true", help="play again from the start when the bag ends")
    p.add_argument("--topics", nargs="+", help="play only these topics")
    p.add_argument("--start-offset", type=float, default=0.0, help="skip the first S seconds of the bag")
    p.add_argument("--delay", type=float, default=0.0, help="wait S seconds after creating publishers (discovery)")
    p.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                   help="first wait up to S seconds until every played topic has a subscriber (0 = do not wait)")
    p.add_argument("--linger", type=float, default=1.0, metavar="S",
                   help="after the last message keep the publishers up for S seconds (default 1.0): subscribers "
                        "still take the last messages, late joiners still get latched topics; reliable publishers "
                        "end early once every subscriber acknowledged everything (0 = exit at once)")
    args = p.parse_args(argv)
    if args.rate <= 0:
        p.error("--rate must be > 0")
    if args.start_offset < 0:
        p.error("--start-offset must be >= 0")
    if args.linger < 0:
        p.error("--linger must be >= 0")
    return args


def play(node, bag: str, rate: float = 1.0, loop: bool = False, topics=None, start_offset: float = 0.0,
         delay: float = 0.0, stop: threading.Event | None = None, spin=None, on_publish=None,
         wait_subscribers: float = 0.0, linger: float = 0.0) -> int:  # fmt: skip
    """Publish the bag from ``node``; returns the number of messages published. ``spin(timeout)`` keeps the
    caller's executor turning while waiting (default: sleep); ``on_publish(BagMessage)`` runs after each publish.
    ``wait_subscribers``: first wait up to this many seconds until every publisher has a subscriber (then
    ``delay``). ``linger``: after the last message keep the publishers up this long (a publisher destroyed right
    after its last message can take that message with it: a best-effort one is not acknowledged, and a reliable
    one not yet acknowledged is not resent); ends early once every publisher is reliable and fully acknowledged."""
    from seeme_ros.ros.qos import qos_from_bag

    stop = stop or threading.Event()
    wait = spin or time.sleep
    published = 0
    with BagReader(bag) as reader:
        info = reader.topics()
        chosen = [t for t in info if topics is None or t in topics]
        missing = sorted(set(topics or ()) - set(info))
        if missing:
            node.get_logger().warning(f"not in the bag: {', '.join(missing)}")
        pubs = {t: node.create_publisher(msg_class(info[t].msgtype), t, qos_from_bag(info[t].qos)) for t in chosen}
        end = time.monotonic() + wait_subscribers
        while (time.monotonic() < end and not stop.is_set()
               and not all(p.get_subscription_count() > 0 for p in pubs.values())):  # fmt: skip
            wait(0.05)
        end = time.monotonic() + delay
        while time.monotonic() < end and not stop.is_set():
            wait(min(0.05, end - time.monotonic()))
        start_ns = reader.start_ns + int(start_offset * 1e9)
        while not stop.is_set():
            t_wall0 = time.monotonic()
            for m in reader.messages(chosen, start_ns=start_ns):
                due = t_wall0 + (m.timestamp_ns - start_ns) / 1e9 / rate
                while not stop.is_set() and (left := due - time.monotonic()) > 0:
                    wait(min(left, 0.05))
                if stop.is_set():
                    break
                pubs[m.topic].publish(m.rawdata)
                published += 1
                if on_publish is not None:
                    on_publish(m)
            if not loop:
                break
        end = time.monotonic() + linger
        pending = list(pubs.values())
        while not stop.is_set() and (left := end - time.monotonic()) > 0:
            pending = [p for p in pending if not _all_acked(p)]
            if not pending:
                break
            wait(min(left, 0.05))
    return published


def _all_acked(pub) -> bool:
    """A reliable publisher whose every matched subscription acknowledged everything; never a best-effort one (it
    gets no acknowledgements: only time lets its subscribers take the last messages)."""
    from rclpy.duration import Duration
    from rclpy.qos import ReliabilityPolicy

    return pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE and pub.wait_for_all_acked(Duration(seconds=0))


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=sys.argv[:1], signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = rclpy.create_node("seeme_replay")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        n = play(node, args.bag, args.rate, args.loop, args.topics, args.start_offset, args.delay, stop,
                 spin=lambda t: ex.spin_once(timeout_sec=t), wait_subscribers=args.wait_subscribers,
                 linger=args.linger)  # fmt: skip
        print(f"seeme-replay: published {n} messages from {args.bag}", flush=True)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
