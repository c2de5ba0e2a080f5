"""seeme-replay BAG: play a rosbag2 (sqlite3 or MCAP) with its recorded timing and QoS (stand-in for ros2 bag play).

Messages are published as the raw CDR stored in the bag. Each topic's publisher offers the QoS recorded in the bag's
offered_qos_profiles, so a latched (transient-local) topic such as /scene/points stays latched. A damaged bag (a
recording that was killed, a truncated file) is a one-line error with the way out (exit code 2); --salvage plays
what is readable. Playback itself lives in ``seeme_ros.ros.playback``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading

from seeme_ros.data.bags import BagError, BagReader
from seeme_ros.ros.playback import UnknownMessageType, play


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
    p.add_argument("--salvage", action="store_true",
                   help="play what is readable from a damaged bag (no metadata.yaml, truncated MCAP): its complete "
                        "chunks; `seeme-bag reindex BAG` repairs the bag for good")  # fmt: skip
    args = p.parse_args(argv)
    if args.rate <= 0:
        p.error("--rate must be > 0")
    if args.start_offset < 0:
        p.error("--start-offset must be >= 0")
    if args.linger < 0:
        p.error("--linger must be >= 0")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with BagReader(args.bag, salvage=args.salvage) as reader:  # a bad bag fails here, before ROS starts
            if reader.salvaged is not None:
                print(f"seeme-replay: {reader.problem}", file=sys.stderr)
                print(f"seeme-replay: salvaged {reader.salvaged.summary()}", flush=True)
            return _run(args, reader, stop)
    except (BagError, UnknownMessageType) as exc:
        print(f"seeme-replay: {exc}", file=sys.stderr)
        return 2
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run(args, reader: BagReader, stop: threading.Event) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=sys.argv[:1], signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("seeme_replay")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        n = play(node, reader, args.rate, args.loop, args.topics, args.start_offset, args.delay, stop,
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
