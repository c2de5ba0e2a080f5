"""rosbag2 files (sqlite3 or MCAP) through the pure-Python ``rosbags`` library (and ``mcap`` for damaged MCAP
files); no rclpy here.

The ``seeme_msgs`` types are registered in a Jazzy typestore from their ``.msg`` text, found (in this order) in the
installed interface package (``<prefix>/share/seeme_msgs/msg``), in the copy shipped with this package
(``<prefix>/share/seeme_ros/msg``) and in the source tree (``msg_schemas/msg``).

Damaged bags. A recording that did not close (SIGKILL, OOM killer, power loss) has no ``metadata.yaml`` and, for MCAP,
no footer; a copied or cut file can be truncated anywhere. ``BagReader`` says so in one line (``BagError``) with the
way out: ``reindex`` (``seeme-bag reindex``) rebuilds a valid bag from everything still readable, the complete MCAP
chunks (read with the ``mcap`` library's non-seeking reader, which needs no footer) or the committed sqlite3 rows;
``BagReader(path, salvage=True)`` reads a damaged bag through such a rebuilt copy in a temporary folder.
``BagWriter.flush`` (called periodically by seeme-record) bounds what a kill can lose.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml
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
    files = storage_files(path)
    if any(f.suffix == ".mcap" for f in files):
        return "mcap"
    if any(f.suffix == ".db3" for f in files):
        return "sqlite3"
    raise BagError(f"{path}: no .mcap or .db3 file")


def storage_files(path: str | Path) -> list[Path]:
    """The .mcap / .db3 files of a bag folder (or the file itself), sorted."""
    p = Path(path)
    files = [p] if p.is_file() else sorted(p.iterdir()) if p.is_dir() else []
    return [f for f in files if f.suffix in (".mcap", ".db3") and f.is_file()]


# --- damaged bags --------------------------------------------------------------------------------------------------

MCAP_MAGIC = b"\x89MCAP0\r\n"


class BagError(ValueError):
    """A bag that cannot be read as it is. The message is one line: what is wrong and how to recover."""


def _one_line(exc: BaseException, limit: int = 160) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _recovery(path: Path) -> str:
    return f"rebuild it with `seeme-bag reindex {path}`, or pass --salvage to read what is readable"


def mcap_is_complete(f: Path) -> bool:
    """True when the MCAP file starts and ends with the MCAP magic (a writer that closed it wrote the footer)."""
    size = f.stat().st_size
    if size < 2 * len(MCAP_MAGIC):
        return False
    with f.open("rb") as fh:
        head = fh.read(len(MCAP_MAGIC))
        fh.seek(-len(MCAP_MAGIC), os.SEEK_END)
        return head == MCAP_MAGIC and fh.read() == MCAP_MAGIC


_METADATA_KEYS = ("version", "storage_identifier", "relative_file_paths", "duration", "starting_time",
                  "message_count", "topics_with_message_count")  # fmt: skip


def diagnose(path: str | Path) -> str | None:
    """None when ``path`` looks like a complete bag, else one line saying what is wrong and how to recover.

    Cheap structural checks only (the metadata parses and has the rosbag2 keys, every MCAP file has its footer);
    ``BagReader`` reports what rosbags finds beyond that."""
    p = Path(path)
    if not p.exists():
        return f"{p}: no such bag (no file or folder there)"
    files = storage_files(p)
    if not files:
        what = "an empty folder" if p.is_dir() and not any(p.iterdir()) else "not a rosbag2 bag"
        return f"{p}: {what} (no .mcap or .db3 file)"
    if p.is_dir():
        meta = p / "metadata.yaml"
        if not meta.is_file():
            return f"{p}: no metadata.yaml, the recording did not close (killed?); {_recovery(p)}"
        try:
            doc = yaml.safe_load(meta.read_text())
            info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
            if not isinstance(info, dict):
                raise ValueError("no rosbag2_bagfile_information mapping")
            missing = [k for k in _METADATA_KEYS if k not in info]
            if missing:
                raise ValueError(f"missing {', '.join(missing)}")
            listed = [p / Path(str(x)).name for x in info["relative_file_paths"]]
            if absent := [x.name for x in listed if not x.is_file()]:
                raise ValueError(f"lists {', '.join(absent)}, which is not there")
        except (yaml.YAMLError, UnicodeDecodeError, ValueError, TypeError, AttributeError) as exc:
            return f"{p}: metadata.yaml is not valid bag metadata ({_one_line(exc, 100)}); {_recovery(p)}"
        files = listed
    for f in files:
        if f.suffix == ".mcap" and not mcap_is_complete(f):
            return (f"{p}: {f.name} is truncated (no MCAP footer: its writer did not finish it); "
                    f"{_recovery(p)}")  # fmt: skip
    return None


@dataclass
class Recovered:
    """What ``recover`` / ``reindex`` could read from a damaged bag."""

    source: str  # the storage file read
    storage: str  # "mcap" or "sqlite3"
    counts: dict[str, int] = field(default_factory=dict)  # topic -> messages recovered
    bytes_read: int = 0  # MCAP: bytes up to the end of the last complete record
    bytes_total: int = 0
    bad_chunks: int = 0  # MCAP chunks skipped (unreadable content)
    skipped: dict[str, str] = field(default_factory=dict)  # topic -> why its messages were left out
    stopped: str = ""  # why reading stopped before the end ("" when it read to the end)

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> str:
        parts = [f"{self.messages} messages on {len(self.counts)} topics from {Path(self.source).name}"]
        if self.stopped:
            parts.append(f"read {self.bytes_read} of {self.bytes_total} bytes: {self.stopped}")
        if self.bad_chunks:
            parts.append(f"{self.bad_chunks} unreadable chunks skipped")
        if self.skipped:
            parts.append("left out: " + ", ".join(f"{t} ({why})" for t, why in sorted(self.skipped.items())))
        return "; ".join(parts)


@dataclass(frozen=True)
class _Topic:
    topic: str
    msgtype: str
    msgdef: str  # ros2msg or ros2idl text as stored in the bag ("" when it has none)
    digest: str  # RIHS01 type hash ("" when unknown)
    qos: tuple[Qos, ...]


def _definition(t: _Topic) -> tuple[str, str]:
    """(message definition, RIHS01 hash) to write for a recovered topic: the bag's own definition when it has one,
    else the typestore's. Raises KeyError for a type known to neither."""
    if t.msgdef and t.digest:
        return t.msgdef, t.digest
    if t.msgdef and not t.msgdef.startswith("=" * 80 + "\nIDL: "):
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(t.msgdef, t.msgtype))
        return t.msgdef, store.hash_rihs01(t.msgtype)
    store = typestore()
    if t.msgtype not in store.fielddefs:
        raise KeyError(t.msgtype)
    return store.generate_msgdef(t.msgtype, ros_version=2)[0], store.hash_rihs01(t.msgtype)


def _mcap_records(f: Path, rec: Recovered) -> Iterator[tuple[int, _Topic, int | None, bytes | None]]:
    """(channel id, topic, log time, CDR) for every message in the complete records of an MCAP file, footer or not;
    (channel id, topic, None, None) when a channel is declared. Stops at the first incomplete record."""
    from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk
    from rosbags.rosbag2.metadata import parse_qos

    schemas: dict[int, Schema] = {}
    topics: dict[int, _Topic] = {}
    rec.bytes_total = f.stat().st_size
    with f.open("rb") as fh:
        records = StreamReader(fh, emit_chunks=True, record_size_limit=1 << 31).records
        first = True
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001 - a damaged file can fail in any way; what came before stands
                if first:
                    raise BagError(f"{f}: not a readable MCAP file ({_one_line(exc, 100)})") from exc
                if rec.bytes_read == rec.bytes_total:
                    rec.stopped = "the file ends after its last complete record, without a footer"
                elif str(exc):
                    rec.stopped = _one_line(exc, 100)
                else:
                    rec.stopped = f"the record at byte {rec.bytes_read} is cut short ({type(exc).__name__})"
                break
            first = False
            rec.bytes_read = fh.tell()  # the record is read whole (the reader consumed its padding)
            if isinstance(record, (DataEnd, Footer)):  # the summary section after it repeats what was read
                break
            inner = [record]
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception:  # noqa: BLE001 - one bad chunk does not spoil the others
                    rec.bad_chunks += 1
                    continue
            for r in inner:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    s = schemas.get(r.schema_id)
                    try:
                        qos = tuple(parse_qos(r.metadata.get("offered_qos_profiles", "")))
                    except Exception:  # noqa: BLE001 - QoS is advisory; the messages matter
                        qos = ()
                    name = s.name if s is not None else ""
                    text = s.data.decode("utf-8", "replace") if s is not None and s.encoding == "ros2msg" else ""
                    topics[r.id] = _Topic(r.topic, name, text, "", qos)
                    yield r.id, topics[r.id], None, None
                elif isinstance(r, Message) and r.channel_id in topics:
                    yield r.channel_id, topics[r.channel_id], int(r.log_time), bytes(r.data)


def _sqlite_records(f: Path, rec: Recovered, read_only: bool) -> Iterator[tuple[int, _Topic, int | None, bytes | None]]:
    """The same for a sqlite3 file: its committed rows (a transaction a killed writer left open is rolled back)."""
    import sqlite3

    from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

    scratch = None
    sidecars = [f.with_name(f.name + x) for x in ("-journal", "-wal") if f.with_name(f.name + x).exists()]
    if sidecars and read_only:  # settle a copy, not the bag itself
        scratch = tempfile.TemporaryDirectory(prefix="seeme-sqlite-")
        for x in (f, *sidecars):
            shutil.copy2(x, Path(scratch.name) / x.name)
        f = Path(scratch.name) / f.name
    try:
        con = sqlite3.connect(f)
        try:  # SQLite's own recovery: an ordinary open rolls back a hot journal and merges a WAL file on close;
            con.execute("SELECT count(*) FROM sqlite_master").fetchone()  # rosbags opens immutable and does neither
        finally:
            con.close()
        reader = Sqlite3Reader(f)
        reader.open()
    except Exception as exc:  # noqa: BLE001
        if scratch is not None:
            scratch.cleanup()
        raise BagError(f"{rec.source}: not a readable rosbag2 sqlite3 file ({_one_line(exc, 100)})") from exc
    rec.bytes_total = rec.bytes_read = f.stat().st_size
    try:
        topics = {}
        for c in reader.connections:
            topics[c.id] = _Topic(c.topic, c.msgtype, c.msgdef.data, c.digest or "",
                                  tuple(getattr(c.ext, "offered_qos_profiles", ()) or ()))  # fmt: skip
            yield c.id, topics[c.id], None, None
        if topics:
            for c, ts, raw in reader.messages(reader.connections):
                yield c.id, topics[c.id], int(ts), bytes(raw)
    finally:
        reader.close()
        if scratch is not None:
            scratch.cleanup()


def recover(path: str | Path, dest: str | Path, read_only: bool = False) -> Recovered:
    """Write a complete bag at ``dest`` (must not exist; same storage) from everything readable in the damaged bag
    ``path`` (a folder with one .mcap or .db3 file, or the file): complete MCAP chunks, committed sqlite3 rows.
    A sqlite3 file left with a hot journal or WAL file is settled first (SQLite's own recovery), on a copy when
    ``read_only``."""
    files = storage_files(path)
    if len(files) != 1:
        raise BagError(f"{path}: expected one .mcap or .db3 file, found {len(files)}")
    f = files[0]
    storage = "mcap" if f.suffix == ".mcap" else "sqlite3"
    rec = Recovered(source=str(f), storage=storage)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(Path(dest), version=9, storage_plugin=plugin)
    writer.open()
    conns: dict[int, Connection | None] = {}
    ok = False
    try:
        source = _mcap_records(f, rec) if storage == "mcap" else _sqlite_records(f, rec, read_only)
        for key, t, ts, raw in source:
            if key not in conns:
                try:
                    msgdef, digest = _definition(t)
                    conns[key] = next((c for c in writer.connections if c.topic == t.topic and c.msgtype == t.msgtype),
                                      None) or writer.add_connection(t.topic, t.msgtype, msgdef=msgdef, rihs01=digest,
                                                                     offered_qos_profiles=list(t.qos))  # fmt: skip
                    rec.counts.setdefault(t.topic, 0)
                except Exception as exc:  # noqa: BLE001 - an unusable definition drops that topic only
                    conns[key] = None
                    rec.skipped[t.topic] = f"message definition of {t.msgtype or '?'} unusable: {_one_line(exc, 60)}"
            conn = conns[key]
            if ts is None or conn is None:
                continue
            writer.write(conn, ts, raw)
            rec.counts[t.topic] += 1
        ok = True
    finally:
        if ok:
            writer.close()
        else:
            writer.abort()
            shutil.rmtree(dest, ignore_errors=True)
    with AnyReader([Path(dest)], default_typestore=typestore()) as check:  # what was written reads back
        if check.message_count != rec.messages:
            raise BagError(f"{dest}: the rebuilt bag holds {check.message_count} messages, not {rec.messages}")
    return rec


def reindex(path: str | Path, keep_original: bool = True) -> Recovered:
    """Rebuild the bag folder ``path`` in place from what it still holds (``seeme-bag reindex``): a new storage file
    and metadata.yaml. The damaged storage file and metadata.yaml are kept beside it with the suffix ``.damaged``
    (``keep_original=False`` deletes them)."""
    p = Path(path)
    if not p.is_dir():
        raise BagError(f"{p}: not a bag folder")
    files = storage_files(p)
    if len(files) != 1:
        raise BagError(f"{p}: expected one .mcap or .db3 file, found {len(files)}")
    tmp = Path(tempfile.mkdtemp(prefix=f".{p.name}.reindex-", dir=p.parent))
    try:
        built = tmp / p.name
        rec = recover(p, built)
        if not rec.counts:
            raise BagError(f"{p}: nothing to rebuild from, not one complete topic record ({rec.summary()}); "
                           "the bag is left as it is")  # fmt: skip
        damaged = [files[0], *[x for x in (p / "metadata.yaml",) if x.exists()]]
        damaged += [x for x in p.iterdir() if x.name == files[0].name + "-journal"]
        for old in damaged:
            if keep_original:
                old.replace(old.with_name(old.name + ".damaged"))
            else:
                old.unlink()
        for new in built.iterdir():
            new.replace(p / new.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return rec


# --- reading and writing -------------------------------------------------------------------------------------------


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
    """Read a bag's topics and raw messages in time order. Use as a context manager.

    A bag that cannot be read raises ``BagError`` (one line: what is wrong and how to recover). ``salvage=True``:
    a damaged bag (see ``diagnose``) is first rebuilt by ``recover`` into a temporary folder (removed on exit) and
    read from there; ``salvaged`` then says what was recovered (None for an intact bag)."""

    def __init__(self, path: str | Path, salvage: bool = False):
        self.path = Path(path)
        self.salvage = salvage
        self.salvaged: Recovered | None = None
        self.problem: str | None = None
        self._tmp: tempfile.TemporaryDirectory | None = None
        self._reader: AnyReader | None = None

    def __enter__(self) -> BagReader:
        self.problem = diagnose(self.path)
        source = self.path
        if self.problem is not None:
            if not self.salvage or not storage_files(self.path):
                raise BagError(self.problem)
            self._tmp = tempfile.TemporaryDirectory(prefix="seeme-salvage-")
            source = Path(self._tmp.name) / (self.path.stem if self.path.is_file() else self.path.name)
            try:
                self.salvaged = recover(self.path, source, read_only=True)
            except BaseException:
                self._cleanup()
                raise
        try:
            self._reader = AnyReader([source], default_typestore=typestore())
            self._reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises several kinds for an unreadable file
            self._cleanup()
            raise BagError(f"{self.path}: cannot read the bag ({_one_line(exc, 120)}); {_recovery(self.path)}") from exc
        self.connections: list[Connection] = list(self._reader.connections)
        return self

    def __exit__(self, *exc) -> None:
        if self._reader is not None and self._reader.stack is not None:
            self._reader.close()
        self._cleanup()

    def _cleanup(self) -> None:
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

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
        n = 0
        try:
            for conn, ts, raw in self._reader.messages(connections=conns, start=start_ns):
                yield BagMessage(conn.topic, conn.msgtype, int(ts), bytes(raw))
                n += 1
        except Exception as exc:  # noqa: BLE001 - a file damaged past its index fails mid-way, in many ways
            raise BagError(f"{self.path}: damaged after {n} messages ({_one_line(exc, 100)}); "
                           f"{_recovery(self.path)}") from exc  # fmt: skip

    def deserialize(self, msg: BagMessage):
        """The rosbags dataclass of a message. Raises ValueError for bytes that do not parse as its type."""
        try:
            return self._reader.deserialize(msg.rawdata, msg.msgtype)
        except Exception as exc:  # noqa: BLE001 - rosbags' CDR decoder fails with several kinds on garbage
            raise ValueError(f"{msg.topic}: not a valid {msg.msgtype} ({_one_line(exc, 80)})") from exc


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

    def flush(self) -> None:
        """Make everything written so far survive a kill of this process and a power loss: after it, ``reindex``
        rebuilds the bag with at least these messages. MCAP: close the chunk rosbags holds in memory (up to 1 MiB) and
        fsync the file; sqlite3: commit (rosbags commits only on close). This reaches into rosbags' storage writers
        (``storage.close_chunk``, ``storage.bio``, ``storage.conn``; rosbags is pinned, test_bags_damaged checks it)."""
        storage = self._writer.storage
        if hasattr(storage, "close_chunk"):
            if storage.chunk.msgs:
                storage.close_chunk()
            storage.bio.flush()
            os.fsync(storage.bio.fileno())
        else:
            storage.conn.commit()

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
