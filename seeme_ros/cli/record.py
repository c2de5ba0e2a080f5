"""seeme-record OUT: record topics to a rosbag2 (MCAP or sqlite3) as raw CDR (stand-in for ros2 bag record).

Subscribes with ``raw=True`` (the CDR bytes go straight to the bag) and a QoS compatible with every publisher seen
(transient local when all publishers are latched, so a latched cloud published before recording started is still
recorded). Message definitions come from the Jazzy typestore plus seeme_msgs. Topics appearing later are picked up.
SIGINT / SIGTERM close the bag cleanly: everything received is written.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time

DEFAULT_EXCLUDE = ("/rosout", "/parameter_events")


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="seeme-record", description=__doc__.splitlines()[0])
    p.add_argument("out", help="bag folder to create (must not exist)")
    p.add_argument("--topics", nargs="+", help="topics to record (default: every topic, as it appears)")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    p.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0 = until SIGINT/SIGTERM)")
    return p.parse_args(argv)


class Recorder:
    """Records into an open ``bags.BagWriter`` from ``node``; call ``discover()`` periodically."""

    def __init__(self, node, writer, topics=None):
        self.node = node
        self.writer = writer
        self.topics = list(topics) if topics else None
        self._subs = {}
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}

    def discover(self) -> None:
        from seeme_ros.cli.replay import msg_class
        from seeme_ros.ros.qos import qos_to_bag, subscription_qos_for

        for topic, types in self.node.get_topic_names_and_types():
            if topic in self._subs or (self.topics is None and topic in DEFAULT_EXCLUDE):
                continue
            if self.topics is not None and topic not in self.topics:
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            msgtype = types[0]
            try:
                cls = msg_class(msgtype)
            except (ImportError, AttributeError, ValueError):
                self.node.get_logger().warning(f"cannot record {topic}: message type {msgtype} not importable")
                self._subs[topic] = None
                continue
            profiles = [i.qos_profile for i in infos]
            with self._lock:
                self.writer.add_topic(topic, msgtype, [qos_to_bag(p) for p in profiles])
            self.counts[topic] = 0
            self._subs[topic] = self.node.create_subscription(
                cls, topic, lambda raw, t=topic: self._write(t, raw), subscription_qos_for(profiles), raw=True
            )

    def _write(self, topic: str, raw: bytes) -> None:
        with self._lock:
            self.writer.write(topic, time.time_ns(), raw)
            self.counts[topic] += 1


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from seeme_ros.data.bags import BagWriter

    if os.path.exists(args.out):
        print(f"seeme-record: {args.out} exists", file=sys.stderr)
        return 2
    rclpy.init(args=sys.argv[:1], signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = rclpy.create_node("seeme_record")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    writer = BagWriter(args.out, args.storage)
    writer.__enter__()
    rec = Recorder(node, writer, args.topics)
    node.create_timer(0.2, rec.discover)
    rec.discover()
    print(f"seeme-record: recording to {args.out}", flush=True)
    end = time.monotonic() + args.duration if args.duration > 0 else None
    try:
        while not stop.is_set() and (end is None or time.monotonic() < end):
            ex.spin_once(timeout_sec=0.05)
        # drain what already arrived
        for _ in range(20):
            ex.spin_once(timeout_sec=0.0)
    finally:
        writer.close()
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    total = sum(rec.counts.values())
    print(f"seeme-record: wrote {total} messages on {len(rec.counts)} topics to {args.out}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
