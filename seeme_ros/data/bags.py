"""rosbag2 files (sqlite3 or MCAP) through the pure-Python ``rosbags`` library; no rclpy here.

The ``seeme_msgs`` types are registered in a Jazzy typestore from their ``.msg`` text, found (in this order) in the
installed interface package (``<prefix>/share/seeme_msgs/msg``), in the copy shipped with this package
(``<prefix>/share/seeme_ros/msg``) and in the source tree (``msg_schemas/msg``).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

SEEME_MSG_NAMES = ("SmplParams", "InteracteeBody", "WearerEstimate")  # dependency order
_SOURCE_MSG_DIR = Path(__file__).resolve().parents[2] / "msg_schemas" / "msg"


def msg_dirs() -> list[Path]:
    """Folders that may hold the seeme_msgs ``.msg`` files, most authoritative first."""
    prefixes = [Path(sys.prefix)]
    for var in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH"):
        prefixes += [Path(p) for p in os.environ.get(var, "").split(os.pathsep) if p]
    dirs = [p / "share" / "seeme_msgs" / "msg" for p in prefixes]
    dirs += [p / "share" / "seeme_ros" / "msg" for p in prefixes]
    dirs.append(_SOURCE_MSG_DIR)
    return dirs


def seeme_msg_texts() -> dict[str, str]:
    """``{"seeme_msgs/msg/Name": text}`` for every seeme_msgs message, from the first folder that has them all."""
    for d in msg_dirs():
        files = [d / f"{name}.msg" for name in SEEME_MSG_NAMES]
        if all(f.is_file() for f in files):
            return {f"seeme_msgs/msg/{f.stem}": f.read_text() for f in files}
    raise FileNotFoundError("seeme_msgs .msg files not found in: " + ", ".join(str(d) for d in msg_dirs()))


_TYPESTORE = None


def typestore():
    """The ROS 2 Jazzy typestore with seeme_msgs registered (built once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        store = get_typestore(Stores.ROS2_JAZZY)
        types = {}
        for name, text in seeme_msg_texts().items():
            types.update(get_types_from_msg(text, name))
        store.register(types)
        _TYPESTORE = store
    return _TYPESTORE


def storage_of(path: str | Path) -> str:
    """ "mcap" or "sqlite3": the storage of an existing bag folder (or single file)."""
    p = Path(path)
    files = [p] if p.is_file() else list(p.iterdir())
    if any(f.suffix == ".mcap" for f in files):
        return "mcap"
    if any(f.suffix == ".db3" for f in files):
        return "sqlite3"
    raise ValueError(f"{path}: no .mcap or .db3 file")


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    msgtype: str  # "pkg/msg/Name"
    count: int
    qos: list[Qos]  # offered_qos_profiles as recorded


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    timestamp_ns: int  # receive time as recorded
    rawdata: bytes  # CDR


class BagReader:
    """Read a bag's topics and raw messages in time order. Use as a context manager."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._reader = AnyReader([self.path], default_typestore=typestore())

    def __enter__(self) -> BagReader:
        self._reader.open()
        self.connections: list[Connection] = list(self._reader.connections)
        return self

    def __exit__(self, *exc) -> None:
        self._reader.close()

    @property
    def start_ns(self) -> int:
        return int(self._reader.start_time)

    @property
    def end_ns(self) -> int:
        return int(self._reader.end_time)

    def topics(self) -> dict[str, TopicInfo]:
        out: dict[str, TopicInfo] = {}
        for c in self.connections:
            qos = list(getattr(c.ext, "offered_qos_profiles", []) or [])
            prev = out.get(c.topic)
            if prev is None:
                out[c.topic] = TopicInfo(c.topic, c.msgtype, int(c.msgcount), qos)
            else:
                out[c.topic] = TopicInfo(c.topic, c.msgtype, prev.count + int(c.msgcount), prev.qos + qos)
        return out

    def messages(self, topics: Sequence[str] | None = None, start_ns: int | None = None) -> Iterator[BagMessage]:
        conns = [c for c in self.connections if topics is None or c.topic in topics]
        if not conns:  # rosbags treats an empty selection as "all connections"
            return
        for conn, ts, raw in self._reader.messages(connections=conns, start=start_ns):
            yield BagMessage(conn.topic, conn.msgtype, int(ts), bytes(raw))

    def deserialize(self, msg: BagMessage):
        """The rosbags dataclass of a message (for inspection and tests)."""
        return self._reader.deserialize(msg.rawdata, msg.msgtype)


class BagWriter:
    """Write raw CDR messages to a new bag (``path`` must not exist). Use as a context manager."""

    def __init__(self, path: str | Path, storage: str = "mcap"):
        if storage not in ("mcap", "sqlite3"):
            raise ValueError(f"storage must be 'mcap' or 'sqlite3', not {storage!r}")
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        self.path = Path(path)
        self._writer = Writer(self.path, version=9, storage_plugin=plugin)
        self._conns: dict[str, Connection] = {}
        self.count = 0

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def has_topic(self, topic: str) -> bool:
        return topic in self._conns

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Register a topic; ``msgtype`` like "sensor_msgs/msg/Image" (the definition comes from the typestore)."""
        if topic in self._conns:
            return
        self._conns[topic] = self._writer.add_connection(
            topic, msgtype, typestore=typestore(), offered_qos_profiles=list(qos)
        )

    def write(self, topic: str, timestamp_ns: int, rawdata: bytes | memoryview) -> None:
        self._writer.write(self._conns[topic], int(timestamp_ns), bytes(rawdata))
        self.count += 1

    def write_msg(self, topic: str, timestamp_ns: int, msg) -> None:
        """Serialize a rosbags dataclass message and write it."""
        conn = self._conns[topic]
        self.write(topic, timestamp_ns, typestore().serialize_cdr(msg, conn.msgtype))
