"""Bag playback onto the ROS graph and message-class lookup (the rclpy side of ``data/bags.py``).

``play`` publishes a bag's raw CDR with its recorded timing, each topic offering the QoS recorded in the bag (a
latched /scene/points stays latched); ``msg_class`` maps "pkg/msg/Name" to the rclpy class. Used by seeme-replay,
seeme-record and the demo's recorder and replay.
"""

from __future__ import annotations

import importlib
import threading
import time
from pathlib import Path

from seeme_ros.data.bags import BagReader


class UnknownMessageType(ValueError):
    """A message type whose rclpy class cannot be imported here."""


def msg_class(msgtype: str):
    """ "pkg/msg/Name" -> the rclpy message class (rosidl_runtime_py is not available here). Raises
    ``UnknownMessageType`` when the interface package is not importable."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise UnknownMessageType(f"message type {msgtype!r} is not importable here ({exc}); build or source its "
                                 "interface package") from None  # fmt: skip


def play(node, bag: str | Path | BagReader, rate: float = 1.0, loop: bool = False, topics=None,
         start_offset: float = 0.0, delay: float = 0.0, stop: threading.Event | None = None, spin=None,
         on_publish=None, wait_subscribers: float = 0.0, linger: float = 0.0,
         salvage: bool = False) -> int:  # fmt: skip
    """Publish the bag from ``node``; returns the number of messages published. ``bag``: a path, or a ``BagReader``
    already entered (the caller checked it before starting ROS; it stays open). ``spin(timeout)`` keeps the
    caller's executor turning while waiting (default: sleep); ``on_publish(BagMessage)`` runs after each publish.
    ``wait_subscribers``: first wait up to this many seconds until every publisher has a subscriber (then
    ``delay``). ``linger``: after the last message keep the publishers up this long (a publisher destroyed right
    after its last message can take that message with it: a best-effort one is not acknowledged, and a reliable
    one not yet acknowledged is not resent); ends early once every publisher is reliable and fully acknowledged.
    ``salvage``: read a damaged bag's readable part (``BagReader(salvage=True)``). Raises ``bags.BagError`` for a
    bag that cannot be read and ``UnknownMessageType`` for a topic whose type is not importable."""
    if isinstance(bag, BagReader):
        return _play(node, bag, rate, loop, topics, start_offset, delay, stop, spin, on_publish, wait_subscribers,
                     linger)  # fmt: skip
    with BagReader(bag, salvage=salvage) as reader:
        return _play(node, reader, rate, loop, topics, start_offset, delay, stop, spin, on_publish, wait_subscribers,
                     linger)  # fmt: skip


def _play(node, reader: BagReader, rate, loop, topics, start_offset, delay, stop, spin, on_publish, wait_subscribers,
          linger) -> int:  # fmt: skip
    from seeme_ros.ros.qos import qos_from_bag

    stop = stop or threading.Event()
    wait = spin or time.sleep
    published = 0
    info = reader.topics()
    chosen = [t for t in info if topics is None or t in topics]
    missing = sorted(set(topics or ()) - set(info))
    if missing:
        node.get_logger().warning(f"not in the bag: {', '.join(missing)}")
    classes = {t: msg_class(info[t].msgtype) for t in chosen}  # every type checked before anything is published
    pubs = {t: node.create_publisher(classes[t], t, qos_from_bag(info[t].qos)) for t in chosen}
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
