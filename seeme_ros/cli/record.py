"""seeme-record OUT: record topics to a rosbag2 (MCAP or sqlite3) as raw CDR (stand-in for ros2 bag record).

Subscribes with ``raw=True`` (the CDR bytes go straight to the bag) and a QoS compatible with every publisher seen
(transient local when all publishers are latched, so a latched cloud published before recording started is still
recorded). Message definitions come from the Jazzy typestore plus seeme_msgs. Topics appearing later are picked up.

Stopping. SIGINT / SIGTERM, at any moment from start-up on, close the bag cleanly: everything received is written
(an interrupt before the bag was created leaves none). A kill that gives no chance to close (SIGKILL, the OOM killer,
power loss) leaves a bag without metadata.yaml: every --flush-interval the recorder makes what it wrote durable
(complete MCAP chunk, sqlite3 commit, fsync), and `seeme-bag reindex OUT` rebuilds the bag from that.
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
    p.add_argument("--flush-interval", type=float, default=1.0, metavar="S",
                   help="make what was recorded durable every S seconds (default 1.0): at most the last S seconds "
                        "are lost to a SIGKILL or power loss (then run `seeme-bag reindex OUT`)")  # fmt: skip
    args = p.parse_args(argv)
    if args.flush_interval <= 0:
        p.error("--flush-interval must be > 0")
    return args


class Recorder:
    """Records into an open ``bags.BagWriter`` from ``node``; call ``discover()`` periodically and ``flush()`` to
    make what was written durable."""

    def __init__(self, node, writer, topics=None):
        self.node = node
        self.writer = writer
        self.topics = list(topics) if topics else None
        self._subs = {}
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}

    def discover(self) -> None:
        from rosbags.typesys import TypesysError

        from seeme_ros.ros.playback import UnknownMessageType, msg_class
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
            except UnknownMessageType:
                self.node.get_logger().warning(f"cannot record {topic}: message type {msgtype} not importable")
                self._subs[topic] = None
                continue
            profiles = [i.qos_profile for i in infos]
            try:
                with self._lock:
                    self.writer.add_topic(topic, msgtype, [qos_to_bag(p) for p in profiles])
            except TypesysError:  # importable here, but not in the bag's typestore (Jazzy + seeme_msgs)
                self.node.get_logger().warning(f"cannot record {topic}: no message definition for {msgtype}")
                self._subs[topic] = None
                continue
            self.counts[topic] = 0
            self._subs[topic] = self.node.create_subscription(
                cls, topic, lambda raw, t=topic: self._write(t, raw), subscription_qos_for(profiles), raw=True
            )

    def _write(self, topic: str, raw: bytes) -> None:
        with self._lock:
            self.writer.write(topic, time.time_ns(), raw)
            self.counts[topic] += 1

    def flush(self) -> None:
        with self._lock:
            self.writer.flush()


def main(argv=None) -> int:
    # Signals first: from here on SIGINT / SIGTERM only ask to stop, whatever start-up is doing (importing rclpy
    # takes most of a second), so an early interrupt is a clean exit, not a KeyboardInterrupt traceback.
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _main(parse_args(argv), stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _interrupted(out: str) -> int:
    print(f"seeme-record: interrupted before recording started; no bag written to {out}", flush=True)
    return 0


def _main(args, stop: threading.Event) -> int:
    if os.path.exists(args.out):
        print(f"seeme-record: {args.out} exists", file=sys.stderr)
        return 2
    print("seeme-record: starting (SIGINT / SIGTERM stop it cleanly from now on)", flush=True)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from rosbags.rosbag2 import WriterError

    from seeme_ros.data.bags import BagWriter

    if stop.is_set():
        return _interrupted(args.out)
    rclpy.init(args=sys.argv[:1], signal_handler_options=SignalHandlerOptions.NO)
    node = ex = writer = None
    try:
        node = rclpy.create_node("seeme_record")
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        if stop.is_set():
            return _interrupted(args.out)
        try:
            opened = BagWriter(args.out, args.storage)
            opened.__enter__()
        except (OSError, WriterError) as exc:
            print(f"seeme-record: cannot create {args.out}: {exc}", file=sys.stderr)
            return 2
        writer = opened  # the bag exists from here on; the finally below closes it whatever happens
        rec = Recorder(node, writer, args.topics)
        node.create_timer(0.2, rec.discover)
        rec.discover()
        print(f"seeme-record: recording to {args.out}", flush=True)
        now = time.monotonic()
        end = now + args.duration if args.duration > 0 else None
        next_flush = now + args.flush_interval
        while not stop.is_set() and (end is None or time.monotonic() < end):
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() >= next_flush:
                rec.flush()
                next_flush = time.monotonic() + args.flush_interval
        # drain what already arrived
        for _ in range(20):
            ex.spin_once(timeout_sec=0.0)
    finally:
        if writer is not None:
            writer.close()
        if ex is not None:
            ex.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    total = sum(rec.counts.values())
    print(f"seeme-record: wrote {total} messages on {len(rec.counts)} topics to {args.out}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
