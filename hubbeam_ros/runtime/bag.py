"""Bags: write rosbag2 directories as ``ros2 bag record`` does on Jazzy, read them into arrays.

Writing
-------
:class:`BagWriter` writes a rosbag2 directory (``metadata.yaml`` plus one
``.mcap`` or ``.db3`` file, metadata version 9, the Jazzy format) through
rosbags' :class:`rosbags.rosbag2.Writer`. Each topic records its offered QoS
profile as the Jazzy recorder does (history ``unknown``, depth 0, infinite
deadline/lifespan/lease: what DDS discovery reports), so ``ros2 bag play``
offers the same reliability and durability again.

Two fast paths keep 1 kHz x ~8 topics cheap:

- :func:`cdr_serializer` (from :mod:`hubbeam_ros.runtime.cdr`) compiles, per
  message type, a serializer built on one cached :class:`struct.Struct` per
  shape (string and sequence lengths); it is tested byte-for-byte against
  ``typestore.serialize_cdr``. Types it cannot flatten (sequences of
  messages) use rosbags' serializer.
- MCAP storage is written by :class:`hubbeam_ros.runtime.mcap.McapStorage`, a
  plain implementation of the MCAP spec (chunks, message indexes, summary
  with CRCs) plugged into rosbags' Writer in place of its own MCAP storage.

Reading
-------
:func:`read_bag` reads MCAP or sqlite3 bags with our typestore (types it does
not know, or knows with another hash, come from the bag's embedded
definitions) and returns :class:`BagData`: per topic, integer ``stamp_ns``
(header stamp; record time for types without a header), ``record_ns``,
``t`` = ``(stamp_ns - BagData.start_ns) * 1e-9`` seconds where ``start_ns`` is
the bag's earliest record time, and one numpy column per scalar field
(``strain_a``, ``x``, ``in_range``, ``voltage``, ...; ``position`` of joint
``'hub'`` for JointState). Any topic's deserialized messages are available
too (:meth:`TopicData.messages`, lazily). Plain MCAP bags are read by
:func:`hubbeam_ros.runtime.mcap.mcap_scan`, others through rosbags' Reader;
flat types are decoded column-wise by
:func:`hubbeam_ros.runtime.cdr.decode_columns`.

Damaged and unfinished bags
---------------------------
A bag reads as far as it can and says what is wrong, one warning per damaged
region (``warning: bag FILE: offset N: what``, logger ``hubbeam_ros.bag``,
also in ``BagData.warnings``/``damage``): an MCAP chunk that fails to
decompress or its CRC is skipped; a record that cannot be framed is skipped
to the next chunk that parses; a file cut mid-chunk yields the part that is
there. A bag without metadata.yaml, one whose recorder was killed
(metadata.yaml says ``hubbeam.state: recording``) or one rosbags cannot
open is read by scanning its storage files, as ``ros2 bag reindex`` would;
a damaged sqlite3 file is read by sqlite, else page by page. Only when
nothing at all can be read is :class:`~hubbeam_ros.errors.BagDamagedError`
raised (the CLI exits 2 with it).
"""

from __future__ import annotations

import functools
import logging
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Mapping, Sequence

import numpy as np
from rosbags.interfaces import (
    Connection,
    MessageDefinitionFormat,
    Nodetype,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionMode, Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore

from ..nodes import messages as M
from .cdr import cdr_serializer, decode_columns
from ..errors import (
    BagDamagedError,
    BagError,
    BagExistsError,
    BagNotFoundError,
    BagWriteError,
    EmptyTopicError,
    MessageDecodeError,
    NotABagError,
    TopicNotFoundError,
    TopicTypeError,
)
from .mcap import Damage, McapStorage, mcap_read, mcap_scan
from .mcap import _Unsupported as _McapUnsupported

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "BagWriter",
    "read_bag",
    "BagData",
    "TopicData",
    "cdr_serializer",
    "offered_qos",
    "QOS_PROFILES",
    "EXPECTED_TYPES",
    "DEFAULT_NAMESPACE",
    "STORAGES",
]

DEFAULT_NAMESPACE = "/hubbeam"
STORAGES = ("mcap", "sqlite3")

#: Message types of the project's topics, by name relative to the namespace
#: (absolute names start with '/'). read_bag checks them (``check_types``).
EXPECTED_TYPES: Mapping[str, str] = {
    "encoder": M.JOINT_STATE,
    "strain": M.STRAIN_GAUGES,
    "psd": M.PSD_SPOT,
    "motor/cmd": M.MOTOR_COMMAND,
    "plant/truth": M.PLANT_TRUTH,
    "pointing/status": M.POINTING_STATUS,
    "/diagnostics": M.DIAGNOSTIC_ARRAY,
}

# -- QoS --------------------------------------------------------------------------
#: RMW_DURATION_INFINITE as the Jazzy recorder writes it.
_INFINITE = QosTime(9223372036, 854775807)


def offered_qos(reliability: QosReliability, durability: QosDurability) -> Qos:
    """An offered QoS profile as ``ros2 bag record`` (Jazzy) stores it.

    DDS discovery does not report history and depth, so the recorder stores
    ``history: unknown, depth: 0``; ``ros2 bag play`` uses only reliability and
    durability of the recorded offers.
    """
    return Qos(
        QosHistory.UNKNOWN,
        0,
        reliability,
        durability,
        _INFINITE,
        _INFINITE,
        QosLiveliness.AUTOMATIC,
        _INFINITE,
        False,
    )


#: The QoS names of :mod:`hubbeam_ros.nodes.base` as recorded offers.
QOS_PROFILES: Mapping[str, Qos] = {
    "sensor": offered_qos(QosReliability.BEST_EFFORT, QosDurability.VOLATILE),
    "reliable": offered_qos(QosReliability.RELIABLE, QosDurability.VOLATILE),
    "latched": offered_qos(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL),
}


# =============================================================================
# BagWriter
# =============================================================================
class _Sqlite3Storage(Sqlite3Writer):
    """rosbags' sqlite3 storage, committing once per second of record time (and after
    each topic) instead of once at close: a recording killed mid-write keeps all but
    its last second."""

    COMMIT_NS = 1_000_000_000

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        self._last_commit: int | None = None

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        super().add_connection(connection, offered_qos_profiles)
        self.conn.commit()

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        super().write(connection, timestamp, data)
        last = self._last_commit
        if last is None:
            self._last_commit = timestamp
        elif abs(timestamp - last) >= self.COMMIT_NS:
            self.conn.commit()
            self._last_commit = timestamp


class _Rosbag2Writer(Writer):
    """rosbags' Writer with :class:`~hubbeam_ros.runtime.mcap.McapStorage` for MCAP and
    :class:`_Sqlite3Storage` for sqlite3."""

    def __init__(self, path: Path, *, storage_plugin: StoragePlugin, chunk_compression: str) -> None:
        super().__init__(path, version=9, storage_plugin=storage_plugin)
        self.STORAGE_PLUGINS = {  # type: ignore[misc]
            **Writer.STORAGE_PLUGINS,
            StoragePlugin.MCAP: functools.partial(McapStorage, chunk_compression=chunk_compression),
            StoragePlugin.SQLITE3: _Sqlite3Storage,
        }


#: custom_data key of the metadata.yaml written at open: the bag is being recorded
#: (or its recorder was killed); close() rewrites metadata.yaml without it.
STATE_KEY = "hubbeam.state"
#: custom_data key set by :meth:`BagWriter.abort`: why the recording stopped early.
INTERRUPTED_KEY = "hubbeam.interrupted"


_BAG_ARTEFACTS = (".mcap", ".db3", ".db3-shm", ".db3-wal", ".db3-journal", ".zstd", ".tmp")


def _prepare_dir(path: Path, overwrite: bool) -> None:
    if path.is_file():
        raise BagExistsError(f"{path} is a file; a bag is a directory")
    if not path.exists():
        return
    entries = list(path.iterdir())
    if entries and not overwrite:
        raise BagExistsError(
            f"{path} exists and is not empty ({len(entries)} entries); "
            "choose another path or pass overwrite=True"
        )
    strangers = [
        e.name for e in entries if e.is_dir() or not (e.name == "metadata.yaml" or e.name.endswith(_BAG_ARTEFACTS))
    ]
    if strangers:
        raise BagExistsError(
            f"refusing to overwrite {path}: it holds files that are not bag files ({', '.join(sorted(strangers)[:5])})"
        )
    shutil.rmtree(path)


class BagWriter:
    """Write a rosbag2 bag (MCAP or sqlite3), as ``ros2 bag record`` on Jazzy would.

    Parameters
    ----------
    path : path
        Bag directory to create; the storage file is ``<name>.mcap`` / ``<name>.db3``.
    storage : {'mcap', 'sqlite3'}
    typestore : rosbags Typestore, optional
        Default :func:`hubbeam_ros.nodes.messages.typestore`.
    overwrite : bool
        Replace an existing non-empty directory, but only one that holds
        nothing but bag files (metadata.yaml, .mcap, .db3).
    compression : {None, 'zstd'}
        MCAP chunk compression (readers: ros2 bag, rosbags, mcap with zstandard).
    custom_data : mapping of str to str, optional
        Stored in metadata.yaml ``custom_data``.

    A bag survives its recorder: metadata.yaml is written at open (marked
    ``hubbeam.state: recording``) and rewritten at close; MCAP chunks are
    flushed as they are closed (at most 1 s of record time each) and sqlite3
    commits once per second of record time, so a recording killed mid-write
    (SIGKILL) reads up to about a second before the cut (:func:`read_bag`
    scans a bag that was not closed). On an exception (Ctrl-C included) the
    bag is finished with what was recorded and marked ``hubbeam.interrupted``
    (:meth:`abort`). Use as a context manager::

        with BagWriter('out/run1') as bag:
            bag.add_topic('/hubbeam/strain', STRAIN_GAUGES, qos='sensor')
            bag.write('/hubbeam/strain', msg, t_ns)
    """

    def __init__(
        self,
        path: Path | str,
        storage: str = "mcap",
        typestore: Typestore | None = None,
        *,
        overwrite: bool = False,
        compression: str | None = None,
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        if storage not in STORAGES:
            raise BagError(f"storage must be one of {STORAGES}, got {storage!r}")
        if compression not in (None, "zstd"):
            raise BagError(f"compression must be None or 'zstd', got {compression!r}")
        if compression and storage != "mcap":
            raise BagError("compression is supported for MCAP storage only")
        self.path = Path(path)
        self.storage = storage
        self.typestore = typestore if typestore is not None else M.typestore()
        self.overwrite = overwrite
        self.compression = compression or ""
        self.custom_data = dict(custom_data or {})
        self._writer: _Rosbag2Writer | None = None
        self._meta_dirty = False
        # topic -> (connection, message class, serializer)
        self._topics: dict[str, tuple[Connection, type, Callable[[Any], bytes]]] = {}
        self._qos: dict[str, Qos] = {}
        self._closed = False
        self._direct = False

    # -- lifecycle
    def open(self) -> BagWriter:
        if self._writer is not None or self._closed:
            raise BagWriteError(f"bag {self.path} is already {'closed' if self._closed else 'open'}")
        _prepare_dir(self.path, self.overwrite)
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        try:
            writer = _Rosbag2Writer(self.path, storage_plugin=plugin, chunk_compression=self.compression)
            for k, v in self.custom_data.items():
                writer.set_custom_data(str(k), str(v))
            writer.open()
        except WriterError as exc:
            raise BagWriteError(f"cannot open bag {self.path}: {exc}") from None
        self._writer = writer
        self._meta_dirty = False
        self._write_open_metadata()
        # Write straight to the storage when rosbags' Writer keeps the
        # bookkeeping this module knows (rosbags 0.10.9 ... 0.11.x).
        self._direct = all(hasattr(writer, a) for a in ("storage", "counts", "min_timestamp", "max_timestamp")) and (
            getattr(writer, "compression_mode", None) in (None, CompressionMode.NONE)
        )
        return self

    def close(self) -> None:
        """Finish the storage file and write metadata.yaml."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        self._topics.clear()
        self._closed = True
        writer.close()

    def abort(self, reason: str = "the recording was interrupted before it was closed") -> None:
        """Stop early, keeping what was recorded: the storage is finished and metadata.yaml
        written, with ``custom_data['hubbeam.interrupted'] = reason`` (readers warn about it).
        If the storage cannot be finished, the file is left as it is (it reads up to its last
        flushed chunk or commit, as after a SIGKILL)."""
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        self._topics.clear()
        self._closed = True
        try:
            writer.set_custom_data(INTERRUPTED_KEY, str(reason)[:500] or "interrupted")
            writer.close()
        except Exception:  # noqa: BLE001 - a broken storage: leave what reached the file
            storage = writer.storage
            writer.storage = None
            if storage is not None and hasattr(storage, "abort"):
                try:
                    storage.abort()
                except Exception:  # noqa: BLE001
                    pass

    def _write_open_metadata(self) -> None:
        """metadata.yaml of a bag being recorded: its storage file and topics, no counts yet,
        ``hubbeam.state: recording``. Rewritten as topics are added; replaced at close."""
        from rosbags.rosbag2.metadata import dump_qos_v9
        import yaml

        w = self._writer
        if w is None:
            return
        name = f"{self.path.name}.{'mcap' if self.storage == 'mcap' else 'db3'}"
        zero = {"nanoseconds": 0}
        info = {
            "version": 9,
            "storage_identifier": self.storage,
            "relative_file_paths": [name],
            "duration": zero,
            "starting_time": {"nanoseconds_since_epoch": 0},
            "message_count": 0,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": c.topic,
                        "type": c.msgtype,
                        "serialization_format": c.ext.serialization_format,  # type: ignore[union-attr]
                        "offered_qos_profiles": dump_qos_v9(c.ext.offered_qos_profiles),  # type: ignore[union-attr]
                        "type_description_hash": c.digest,
                    },
                    "message_count": 0,
                }
                for c in getattr(w, "connections", [])
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": 0}, "duration": zero, "message_count": 0}],
            "custom_data": {**{str(k): str(v) for k, v in self.custom_data.items()}, STATE_KEY: "recording"},
            "ros_distro": "rosbags",
        }
        meta = self.path / "metadata.yaml"
        tmp = meta.with_suffix(".yaml.tmp")
        try:
            tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False), "utf8")
            tmp.replace(meta)
        except OSError as exc:
            raise BagWriteError(f"cannot write {meta}: {exc}") from None

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort(f"{exc_type.__name__}: {exc}" if str(exc) else exc_type.__name__)

    # -- topics
    @property
    def topics(self) -> dict[str, str]:
        """Topics added so far: name -> message type."""
        return {t: c.msgtype for t, (c, _, _) in self._topics.items()}

    def add_topic(self, topic: str, msgtype: str, qos: str | Qos = "reliable") -> None:
        """Declare a topic (absolute name) with its type and offered QoS.

        ``qos`` is 'sensor', 'reliable', 'latched' (see :data:`QOS_PROFILES`)
        or a rosbags ``Qos``. Adding the same topic again with the same type
        and QoS does nothing; with another, raises BagWriteError.
        """
        if self._writer is None:
            raise BagWriteError(f"bag {self.path} is not open; use 'with BagWriter(...)' or open()")
        if not topic.startswith("/"):
            raise BagWriteError(f"topic {topic!r} must be an absolute name (e.g. '/hubbeam/{topic}')")
        if isinstance(qos, str):
            try:
                profile = QOS_PROFILES[qos]
            except KeyError:
                raise BagWriteError(f"unknown QoS {qos!r}; use one of {sorted(QOS_PROFILES)}") from None
        else:
            profile = qos
        if topic in self._topics:
            have = self._topics[topic][0].msgtype
            if have != msgtype or self._qos[topic] != profile:
                raise BagWriteError(f"topic {topic!r} was added as {have} with other QoS; cannot add it as {msgtype}")
            return
        if msgtype not in self.typestore.types:
            raise BagWriteError(f"unknown message type {msgtype!r} for {topic!r} (not in the typestore)")
        conn = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=[profile]
        )
        self._topics[topic] = (conn, self.typestore.types[msgtype], cdr_serializer(msgtype, self.typestore))
        self._qos[topic] = profile
        # the open metadata is rewritten before the next message, not per topic: a graph declares its
        # dozen topics at once, and each YAML dump took ~50 ms here (half a second of start-up)
        self._meta_dirty = True

    # -- writing
    def write(self, topic: str, msg: Any, t_ns: int) -> None:
        """Serialize ``msg`` (CDR) and record it on ``topic`` at ``t_ns`` (integer ns)."""
        try:
            conn, cls, ser = self._topics[topic]
        except KeyError:
            raise self._unknown(topic) from None
        if type(msg) is not cls:
            if getattr(msg, "__msgtype__", None) != conn.msgtype:
                raise BagWriteError(
                    f"topic {topic!r} records {conn.msgtype}, got {getattr(msg, '__msgtype__', type(msg).__name__)}"
                )
            data = bytes(self.typestore.serialize_cdr(msg, conn.msgtype, little_endian=True))
        else:
            try:
                data = ser(msg)
            except (struct.error, AttributeError, TypeError, ValueError, UnicodeEncodeError) as exc:
                raise BagWriteError(f"cannot serialize {conn.msgtype} for {topic!r}: {exc}") from None
        self._write(conn, data, t_ns)

    def write_raw(self, topic: str, data: bytes, t_ns: int) -> None:
        """Record already CDR-serialized ``data`` on ``topic``."""
        try:
            conn = self._topics[topic][0]
        except KeyError:
            raise self._unknown(topic) from None
        self._write(conn, bytes(data), t_ns)

    def _write(self, conn: Connection, data: bytes, t_ns: int) -> None:
        if self._meta_dirty:
            self._write_open_metadata()
            self._meta_dirty = False
        t = int(t_ns)
        if t < 0:
            raise BagWriteError(f"record time must be >= 0 ns, got {t}")
        w = self._writer
        if self._direct:
            # rosbags' Writer.write without its per-call list search (same bookkeeping)
            w.storage.write(conn, t, data)  # type: ignore[union-attr]
            w.counts[conn.id] += 1  # type: ignore[union-attr]
            if t < w.min_timestamp:  # type: ignore[union-attr]
                w.min_timestamp = t  # type: ignore[union-attr]
            if t > w.max_timestamp:  # type: ignore[union-attr]
                w.max_timestamp = t  # type: ignore[union-attr]
        else:
            w.write(conn, t, data)  # type: ignore[union-attr]

    def _unknown(self, topic: str) -> BagWriteError:
        if self._writer is None:
            return BagWriteError(f"bag {self.path} is not open (closed or never opened)")
        return BagWriteError(
            f"topic {topic!r} was not added to {self.path}; call add_topic() first "
            f"(added: {', '.join(sorted(self._topics)) or 'none'})"
        )


# =============================================================================
# Reading
# =============================================================================
def _mcap_files(bagdir: Path) -> list[Path] | None:
    """The bag's MCAP files in order, if it is a plain (not file/message-compressed) MCAP bag."""
    import yaml

    try:
        meta = yaml.safe_load((bagdir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except Exception:  # noqa: BLE001 - rosbags has parsed it already; be conservative
        return None
    if meta.get("storage_identifier") != "mcap" or meta.get("compression_mode", "") not in ("", None):
        return None
    files = [bagdir / f for f in meta.get("relative_file_paths", [])]
    if not files or not all(f.suffix == ".mcap" and f.is_file() for f in files):
        return None
    return files


@dataclass
class TopicData:
    """One topic of a bag, as arrays.

    Attributes
    ----------
    topic : str
        Full topic name in the bag.
    msgtype : str
    stamp_ns : ndarray of int64
        Header stamps (record times for types without a header), record order.
    record_ns : ndarray of int64
        Bag record (log) times.
    t : ndarray of float64
        ``(stamp_ns - start_ns) * 1e-9``, seconds since the bag's first record.
    fields : dict of str to ndarray
        One column per non-header field: numeric and bool columns as numpy
        arrays, strings as object arrays, sequences as (n, k) arrays. Nested
        fields are named 'a.b'. JointState: ``position`` (and ``velocity``,
        ``effort`` when recorded) of joint ``'hub'`` as 1-D arrays when every
        message names it; otherwise ``name`` and (n, k) arrays.
    """

    topic: str
    msgtype: str
    stamp_ns: np.ndarray
    record_ns: np.ndarray
    t: np.ndarray
    fields: dict[str, np.ndarray]
    _raws: list[bytes] = field(repr=False, default_factory=list)
    _store: Any = field(repr=False, default=None)
    _messages: list[Any] | None = field(repr=False, default=None)

    def __len__(self) -> int:
        return len(self.record_ns)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.fields[name]
        except KeyError:
            raise KeyError(
                f"{self.topic} ({self.msgtype}) has no field {name!r}; fields: {', '.join(self.fields) or 'none'}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self.fields

    def messages(self) -> list[Any]:
        """The deserialized messages (typestore instances), in record order; cached."""
        if self._messages is None:
            self._messages = _deserialize(self._store, self._raws, self.msgtype, self.topic, range(len(self._raws)))
        return self._messages


@dataclass
class BagData:
    """The topics read from one bag (see :func:`read_bag`).

    ``data['encoder']`` resolves relative names under ``namespace``;
    ``data['/diagnostics']`` takes absolute names as they are.
    """

    path: Path
    storage: str
    namespace: str
    start_ns: int  #: earliest record time in the bag (all topics)
    end_ns: int  #: latest record time in the bag
    available: dict[str, str]  #: every topic in the bag -> message type
    topics: dict[str, TopicData]  #: the topics read, by full name
    damage: list[Damage] = field(default_factory=list)  #: damaged regions skipped (file, offset, what)
    warnings: list[str] = field(default_factory=list)  #: what a reader should be told (damage, interruption)

    def resolve(self, name: str) -> str:
        return _resolve(name, self.namespace)

    def __getitem__(self, name: str) -> TopicData:
        full = self.resolve(name)
        try:
            return self.topics[full]
        except KeyError:
            if full in self.available:
                raise TopicNotFoundError(f"{full} is in the bag but was not read (pass it in topics=)") from None
            raise _missing(full, self.path, self.available) from None

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self.resolve(name) in self.topics

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9

    def messages(self, name: str) -> list[Any]:
        """Deserialized messages of topic ``name``."""
        return self[name].messages()


def _resolve(name: str, namespace: str) -> str:
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def _missing(full: str, path: Path, available: Mapping[str, str]) -> TopicNotFoundError:
    have = ", ".join(f"{t} [{ty}]" for t, ty in sorted(available.items())) or "none"
    tail = full.rsplit("/", 1)[-1]
    near = [t for t in available if t.endswith("/" + tail)]
    rel = None
    hint = ""
    if near:
        hint = f"; did you mean {', '.join(sorted(near))}"
        for ns_rel in EXPECTED_TYPES:
            if not ns_rel.startswith("/") and full.endswith("/" + ns_rel):
                rel = ns_rel
        if rel:
            namespaces = sorted({t[: -len(rel) - 1] for t in available if t.endswith("/" + rel)})
            if namespaces:
                hint += f" (namespace={namespaces[0]!r})"
        hint += "?"
    return TopicNotFoundError(f"bag {path} has no topic {full}{hint} Topics in the bag: {have}")


def _bag_dir(path: Path) -> tuple[Path, bool]:
    """The bag directory of ``path`` and whether it has a metadata.yaml."""
    if not path.exists():
        raise BagNotFoundError(f"bag {path} does not exist")
    if path.is_file():
        if (path.parent / "metadata.yaml").is_file():
            return path.parent, True  # metadata.yaml or a storage file inside a bag directory
        if path.suffix in (".mcap", ".db3"):
            return path.parent, False
        raise NotABagError(f"{path} is a file, not a rosbag2 directory (nor its metadata.yaml, .mcap or .db3 file)")
    if not (path / "metadata.yaml").is_file():
        if _storage_files(path, None):
            return path, False
        raise NotABagError(f"{path} is not a rosbag2 directory (no metadata.yaml and no .mcap or .db3 file)")
    return path, True


def _detect_namespace(available: Mapping[str, str]) -> str:
    found = set()
    for rel, typ in EXPECTED_TYPES.items():
        if rel.startswith("/"):
            continue
        for t, ty in available.items():
            if t.endswith("/" + rel) and ty == typ:
                found.add(t[: -len(rel) - 1] or "/")
    if len(found) > 1:
        raise BagError(f"the bag holds several hubbeam namespaces ({', '.join(sorted(found))}); pass namespace=")
    return found.pop() if found else DEFAULT_NAMESPACE


def _reader_store(connections: Sequence[Connection], base: Typestore) -> tuple[Typestore, set[str]]:
    """The typestore to read with; types unknown to ``base`` (or hashed differently) come from the bag."""
    foreign = set()
    for c in connections:
        if c.msgtype not in base.fielddefs:
            foreign.add(c.msgtype)
        elif c.digest and c.digest.startswith("RIHS01_") and c.msgdef.format != MessageDefinitionFormat.NONE:
            try:
                if base.hash_rihs01(c.msgtype) != c.digest:
                    foreign.add(c.msgtype)
            except Exception:  # noqa: BLE001 - hashing is a check, not a requirement
                pass
    if not foreign:
        return base, foreign
    typs: dict = {}
    for c in connections:
        if c.msgtype not in foreign:
            continue
        if c.msgdef.format == MessageDefinitionFormat.NONE:
            if c.msgtype in base.fielddefs:
                foreign.discard(c.msgtype)
                continue
            raise NotABagError(f"the bag has no definition of {c.msgtype} (topic {c.topic}) and the typestore lacks it")
        try:
            if c.msgdef.format == MessageDefinitionFormat.MSG:
                typs.update(get_types_from_msg(c.msgdef.data, c.msgtype))
            else:
                sep = "=" * 80 + "\n"
                data = c.msgdef.data
                if data.startswith(f"{sep}IDL: "):
                    for part in data.split(sep)[1:]:
                        typs.update(get_types_from_idl(part.split("\n", 1)[1]))
                else:
                    typs.update(get_types_from_idl(data))
        except TypesysError as exc:
            raise NotABagError(f"cannot parse the bag's definition of {c.msgtype}: {exc}") from None
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(typs)
        # Every other type keeps its definition from the base store.
        store.register({k: v for k, v in base.fielddefs.items() if k not in store.fielddefs})
    except TypesysError as exc:
        raise NotABagError(f"cannot register the bag's message definitions: {exc}") from None
    return store, foreign


def read_bag(
    path: Path | str,
    topics: Iterable[str] | None = None,
    namespace: str | None = DEFAULT_NAMESPACE,
    *,
    typestore: Typestore | None = None,
    check_types: bool = True,
) -> BagData:
    """Read a rosbag2 bag (MCAP or sqlite3) into arrays.

    Parameters
    ----------
    path : path
        The bag directory (or its metadata.yaml or storage file).
    topics : iterable of str, optional
        Names relative to ``namespace`` (``'encoder'``, ``'motor/cmd'``) or
        absolute (``'/diagnostics'``). Default: every topic in the bag
        (empty ones included, with zero rows).
    namespace : str or None
        Namespace of relative names, default ``'/hubbeam'``; None detects it
        from the frozen topics in the bag (e.g. ``'/bench1/hubbeam'``).
    typestore : rosbags Typestore, optional
        Default :func:`hubbeam_ros.nodes.messages.typestore`.
    check_types : bool
        Check topics listed in :data:`EXPECTED_TYPES` have their expected type.

    Damaged and unfinished bags read as far as they can: a bag without
    metadata.yaml, or one whose recorder was killed (``hubbeam.state:
    recording``), or one rosbags cannot open, is read by scanning its storage
    files (MCAP records in file order; sqlite3 through sqlite, else page by
    page), as ``ros2 bag reindex`` would; MCAP chunks that fail to decompress
    or their CRC are skipped. Each damaged region is logged once as a
    warning (logger ``hubbeam_ros.bag``: ``warning: bag FILE: offset N: what``)
    and listed in ``BagData.damage``/``BagData.warnings``.

    Returns
    -------
    BagData

    Raises
    ------
    BagNotFoundError, NotABagError
        Missing path; not a readable rosbag2 directory.
    BagDamagedError
        (a NotABagError) the storage is so damaged that no message could be read.
    TopicNotFoundError
        A requested topic is absent (the message lists the bag's topics).
    TopicTypeError
        A topic has another type than expected (expected vs found).
    EmptyTopicError
        A requested topic holds no message.
    """
    bagdir, has_meta = _bag_dir(Path(path))
    base = typestore if typestore is not None else M.typestore()
    notes: list[str] = []
    meta: dict | None = None
    why = None
    if not has_meta:
        why = "metadata.yaml is missing"
    else:
        meta, problem = _load_metadata(bagdir)
        custom = (meta or {}).get("custom_data") or {}
        if problem:
            why = problem
        elif isinstance(custom, Mapping) and custom.get(STATE_KEY) == "recording":
            why = "it was not closed (its recorder was killed, or is still running)"
        elif isinstance(custom, Mapping) and custom.get(INTERRUPTED_KEY):
            notes.append(f"{bagdir}: the recording was interrupted ({custom[INTERRUPTED_KEY]}); "
                         "it holds what was recorded up to then")
    if why is None:
        try:
            reader = Reader(bagdir)
            reader.open()
        except (FileNotFoundError, ReaderError) as exc:
            why = f"it cannot be opened as it is ({exc})"
        except Exception as exc:  # noqa: BLE001 - a damaged storage raises whatever its library raises
            why = f"it cannot be opened as it is ({type(exc).__name__}: {exc})"
        else:
            try:
                return _finish(_read(_RosbagsSource(reader, bagdir), bagdir, topics, namespace, base, check_types), notes)
            except _StorageFailure as exc:
                why = f"reading it failed part way ({exc})"
            finally:
                reader.close()
    notes.append(f"{bagdir}: {why}; reading its storage files directly")
    src = _salvage(bagdir, meta)
    return _finish(_read(src, bagdir, topics, namespace, base, check_types), notes)


_log = logging.getLogger("hubbeam_ros.bag")
_warned: dict[str, None] = {}


def _finish(data: BagData, notes: list[str]) -> BagData:
    """Attach the notes and damage to ``data`` and log each line once per process."""
    data.warnings = [*notes, *(str(d) for d in data.damage)]
    for line in data.warnings:
        if line not in _warned:
            _warned[line] = None
            if len(_warned) > 4096:
                _warned.pop(next(iter(_warned)))
            _log.warning("warning: bag %s", line)
    return data


def _load_metadata(bagdir: Path) -> tuple[dict | None, str | None]:
    """(rosbag2_bagfile_information, None) or (None, why it cannot be used)."""
    import yaml

    mp = bagdir / "metadata.yaml"
    try:
        doc = yaml.safe_load(mp.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        return None, f"{mp} cannot be read ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        return None, f"{mp} has no rosbag2_bagfile_information"
    return info, None


class _StorageFailure(Exception):
    """Reading messages through rosbags failed part way (a damaged storage)."""


class _RosbagsSource:
    """A bag opened by rosbags: connections and times from metadata.yaml, messages by scan or rosbags."""

    def __init__(self, reader: Reader, bagdir: Path) -> None:
        self.reader = reader
        self.bagdir = bagdir
        self.connections = list(reader.connections)
        self.damage: list[Damage] = []
        self.start = reader.start_time if reader.message_count else 0
        self.end = reader.end_time - 1 if reader.message_count else 0  # rosbags: "after the latest message"

    def messages(self, wanted: list[str], conns: list[Connection]) -> dict[str, tuple[list[int], list[bytes]]]:
        per_topic = None
        files = _mcap_files(self.bagdir) if wanted else None
        if files:
            per_topic = mcap_scan(files, set(wanted), self.damage)
        if per_topic is None:
            per_topic = {t: ([], []) for t in wanted}
            if conns:
                try:
                    for c, t, raw in self.reader.messages(connections=conns):
                        lists = per_topic[c.topic]
                        lists[0].append(t)
                        lists[1].append(raw)
                except Exception as exc:  # noqa: BLE001 - sqlite/apsw/zstd errors of a damaged file
                    raise _StorageFailure(f"{type(exc).__name__}: {exc}") from None
        return per_topic


class _SalvageSource:
    """A bag read by scanning its storage files (no usable metadata.yaml, unfinished or damaged)."""

    def __init__(self, connections: list[Connection], per_topic: dict[str, tuple[list[int], list[bytes]]],
                 damage: list[Damage]) -> None:
        self.connections = connections
        self.per_topic = per_topic
        self.damage = damage
        firsts = [min(rec) for rec, _ in per_topic.values() if rec]
        lasts = [max(rec) for rec, _ in per_topic.values() if rec]
        self.start = min(firsts) if firsts else 0
        self.end = max(lasts) if lasts else 0

    def messages(self, wanted: list[str], conns: list[Connection]) -> dict[str, tuple[list[int], list[bytes]]]:
        return {t: self.per_topic.get(t, ([], [])) for t in wanted}


def _storage_files(bagdir: Path, meta: Mapping[str, Any] | None) -> list[Path]:
    files: list[Path] = []
    if meta:
        files = [bagdir / str(f) for f in meta.get("relative_file_paths") or [] if (bagdir / str(f)).is_file()]
    if not files:
        files = sorted(p for p in bagdir.iterdir() if p.is_file() and p.suffix in (".mcap", ".db3"))
    return files


def _connection(cid: int, topic: str, msgtype: str, fmt: str, msgdef: str, ser: str, qos: Any, count: int) -> Connection:
    from rosbags.interfaces import ConnectionExtRosbag2, MessageDefinition
    from rosbags.rosbag2.metadata import parse_qos

    form = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}.get(fmt)
    try:
        profiles = parse_qos(qos) if qos else []
    except Exception:  # noqa: BLE001 - QoS is informative when reading
        profiles = []
    return Connection(
        id=cid,
        topic=topic,
        msgtype=msgtype,
        msgdef=MessageDefinition(form, msgdef) if form else MessageDefinition(MessageDefinitionFormat.NONE, ""),
        digest="",
        msgcount=count,
        ext=ConnectionExtRosbag2(serialization_format=ser or "cdr", offered_qos_profiles=profiles),
        owner=None,
    )


def _meta_types(meta: Mapping[str, Any] | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for t in (meta or {}).get("topics_with_message_count") or []:
        try:
            out[str(t["topic_metadata"]["name"])] = str(t["topic_metadata"]["type"])
        except (KeyError, TypeError):
            continue
    return out


def _salvage(bagdir: Path, meta: Mapping[str, Any] | None) -> _SalvageSource:
    """Read every storage file of ``bagdir`` by scanning it; raise BagDamagedError if nothing is read."""
    files = _storage_files(bagdir, meta)
    damage: list[Damage] = []
    for name in (meta or {}).get("relative_file_paths") or []:
        if not (bagdir / str(name)).is_file():
            damage.append(Damage(str(bagdir / str(name)), -1, "listed in metadata.yaml but missing"))
    conns: list[Connection] = []
    per_topic: dict[str, tuple[list[int], list[bytes]]] = {}
    meta_types = _meta_types(meta)
    for f in files:
        try:
            if f.suffix == ".mcap":
                got = _salvage_mcap(f, meta_types, damage)
            elif f.suffix == ".db3":
                got = _salvage_sqlite(f, meta_types, damage)
            else:
                damage.append(Damage(str(f), 0, f"storage {f.suffix} is not MCAP or sqlite3; not read"))
                continue
        except NotABagError as exc:
            damage.append(Damage(str(f), 0, str(exc).replace(f"{f}: ", "").replace(f"{f} ", "")))
            continue
        except OSError as exc:
            damage.append(Damage(str(f), 0, f"cannot be read ({exc})"))
            continue
        fconns, fper = got
        conns.extend(fconns)
        for t, (rec, raws) in fper.items():
            lists = per_topic.setdefault(t, ([], []))
            lists[0].extend(rec)
            lists[1].extend(raws)
    if not any(rec for rec, _ in per_topic.values()):
        what = "; ".join(str(d) for d in damage) or "the storage files hold no message"
        hint = "" if (bagdir / "metadata.yaml").is_file() else (
            " (metadata.yaml is missing; hubbeam reads such bags by scanning their storage as 'ros2 bag reindex' does)")
        names = ", ".join(f.name for f in files) or "none"
        raise BagDamagedError(f"bag {bagdir}: no message could be read from its storage files ({names}){hint}: {what}",
                              tuple((d.file, d.offset, d.what) for d in damage))
    return _SalvageSource(conns, per_topic, damage)


def _salvage_mcap(f: Path, meta_types: Mapping[str, str], damage: list[Damage]):
    try:
        got = mcap_read(f, None)
    except _McapUnsupported as exc:
        raise NotABagError(f"{f}: chunks compressed with {exc}, which this reader cannot decompress") from None
    damage.extend(got.damage)
    conns = []
    per_topic: dict[str, tuple[list[int], list[bytes]]] = {}
    for cid, (topic, sid, enc, md) in got.channels.items():
        sch = got.schemas.get(sid)
        msgtype = sch[0] if sch else meta_types.get(topic)
        rec, raws = got.messages.get(topic, ([], []))
        if msgtype is None:
            if rec:
                damage.append(Damage(str(f), 0, f"topic {topic}: its schema record is missing and metadata.yaml does "
                                                f"not name its type; its {got.counts.get(cid, 0)} messages are skipped"))
            continue
        conns.append(_connection(cid, topic, msgtype, sch[1] if sch else "", sch[2].decode(errors="replace") if sch else "",
                                 enc, md.get("offered_qos_profiles", ""), got.counts.get(cid, 0)))
        per_topic[topic] = (rec, raws)
    return conns, per_topic


def _salvage_sqlite(f: Path, meta_types: Mapping[str, str], damage: list[Damage]):
    import sqlite3

    try:
        topics_rows, defs, msgs = _sqlite_query(f)
    except sqlite3.DatabaseError as exc:
        topics_rows, defs, msgs, note = _sqlite_pages(f)
        damage.append(Damage(str(f), note[0], f"sqlite cannot read it ({exc}){note[1]}; "
                                              f"{len(msgs)} messages recovered by scanning its pages"))
    names = {tid: (name, typ, ser, qos) for tid, name, typ, ser, qos in topics_rows}
    per_id: dict[int, tuple[list[int], list[bytes]]] = {}
    lost: dict[int, int] = {}
    for tid, ts, data in msgs:
        if tid not in names:
            lost[tid] = lost.get(tid, 0) + 1
            continue
        lists = per_id.setdefault(tid, ([], []))
        lists[0].append(int(ts))
        lists[1].append(bytes(data))
    if lost:
        damage.append(Damage(str(f), 0, "messages of topic ids without a topics row "
                                        f"({', '.join(f'{k}: {v}' for k, v in sorted(lost.items()))}); skipped"))
    conns = []
    per_topic: dict[str, tuple[list[int], list[bytes]]] = {}
    for tid, (name, typ, ser, qos) in names.items():
        fmt, text = defs.get(typ, ("", ""))
        rec, raws = per_id.get(tid, ([], []))
        conns.append(_connection(tid, name, typ, fmt, text, ser, qos, len(rec)))
        per_topic[name] = (rec, raws)
    return conns, per_topic


def _sqlite_query(f: Path):
    """topics, message definitions and messages through sqlite (read-only; a hot journal
    next to the file is rolled back in a temporary copy, never in the bag)."""
    import sqlite3
    import tempfile

    journal = f.with_name(f.name + "-journal")
    with tempfile.TemporaryDirectory(prefix="hubbeam-db3-") as tmp:
        db = f
        if journal.is_file() and journal.stat().st_size > 0:
            db = Path(tmp) / f.name
            shutil.copyfile(f, db)
            shutil.copyfile(journal, Path(tmp) / journal.name)
            conn = sqlite3.connect(str(db))
        else:
            conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if "topics" not in tables or "messages" not in tables:
                raise sqlite3.DatabaseError(f"no {'topics' if 'topics' not in tables else 'messages'} table")
            topics_rows = [tuple(r) for r in conn.execute(
                "SELECT id, name, type, serialization_format, offered_qos_profiles FROM topics")]
            defs: dict[str, tuple[str, str]] = {}
            if "message_definitions" in tables:
                for typ, enc, text in conn.execute(
                        "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"):
                    defs[typ] = (enc, text)
            msgs = [tuple(r) for r in conn.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id")]
        finally:
            conn.close()
    return topics_rows, defs, msgs


def _varint(b: bytes, p: int) -> tuple[int, int]:
    v = 0
    for i in range(8):
        c = b[p + i]
        v = (v << 7) | (c & 0x7F)
        if not c & 0x80:
            return v, p + i + 1
    return (v << 8) | b[p + 8], p + 9


def _sqlite_pages(f: Path):
    """Recover the rows of a damaged rosbag2 sqlite3 file page by page (table b-tree leaves),
    as sqlite's ``.recover`` does: (topics, definitions, messages, (offset, note))."""
    data = f.read_bytes()
    if not data.startswith(b"SQLite format 3\x00"):
        raise NotABagError(f"{f} is not an sqlite3 database (no sqlite header)")
    page = struct.unpack_from(">H", data, 16)[0] or 1
    page = 65536 if page == 1 else page
    usable = page - data[20]
    pages_hdr = struct.unpack_from(">I", data, 28)[0]
    expected = pages_hdr * page
    note = (len(data), f"; the file is cut: {len(data)} of {expected} bytes") if len(data) < expected else (0, "")
    topics: dict[int, tuple] = {}
    defs: dict[str, tuple[str, str]] = {}
    msgs: dict[int, tuple[int, int, bytes]] = {}
    max_local = usable - 35
    for pg in range((len(data) + page - 1) // page):
        off = pg * page
        h = off + (100 if pg == 0 else 0)
        if h + 8 > len(data) or data[h] != 0x0D:
            continue
        ncells = struct.unpack_from(">H", data, h + 3)[0]
        for i in range(ncells):
            try:
                cp = struct.unpack_from(">H", data, h + 8 + 2 * i)[0]
                p = off + cp
                plen, p = _varint(data, p)
                rowid, p = _varint(data, p)
                if plen > max_local or p + plen > min(off + page, len(data)):
                    continue  # overflow pages or cut: not recovered
                rec = data[p : p + plen]
                hlen, q = _varint(rec, 0)
                types = []
                while q < hlen:
                    t, q = _varint(rec, q)
                    types.append(t)
                vals: list[Any] = []
                q = hlen
                for t in types:
                    if t == 0:
                        vals.append(None)
                    elif 1 <= t <= 6:
                        n = (1, 2, 3, 4, 6, 8)[t - 1]
                        vals.append(int.from_bytes(rec[q : q + n], "big", signed=True))
                        q += n
                    elif t == 7:
                        vals.append(struct.unpack_from(">d", rec, q)[0])
                        q += 8
                    elif t in (8, 9):
                        vals.append(t - 8)
                    elif t >= 12:
                        n = (t - 12) // 2 if t % 2 == 0 else (t - 13) // 2
                        raw = rec[q : q + n]
                        vals.append(raw if t % 2 == 0 else raw.decode("utf-8", "replace"))
                        q += n
                    else:
                        raise ValueError("reserved serial type")
                if q > len(rec):
                    continue
            except (struct.error, IndexError, ValueError):
                continue
            if len(vals) == 4 and vals[0] is None and isinstance(vals[1], int) and isinstance(vals[2], int) \
                    and isinstance(vals[3], bytes):
                msgs[rowid] = (vals[1], vals[2], vals[3])
            elif len(vals) in (5, 6) and vals[0] is None and all(isinstance(v, str) for v in vals[1:]):
                if len(vals) == 5 and vals[2] in ("ros2msg", "ros2idl", "unknown", ""):
                    defs[vals[1]] = (vals[2], vals[3])
                elif vals[3] == "cdr" or len(vals) == 6:
                    topics[rowid] = (rowid, vals[1], vals[2], vals[3], vals[4])
    ordered = [msgs[k] for k in sorted(msgs)]
    return list(topics.values()), defs, ordered, note


def _read(
    src: Any,
    bagdir: Path,
    topics: Iterable[str] | None,
    namespace: str | None,
    base: Typestore,
    check_types: bool,
) -> BagData:
    by_topic: dict[str, list[Connection]] = {}
    for c in src.connections:
        by_topic.setdefault(c.topic, []).append(c)
    available: dict[str, str] = {}
    for t, conns in by_topic.items():
        types = sorted({c.msgtype for c in conns})
        if len(types) > 1:
            available[t] = " | ".join(types)
        else:
            available[t] = types[0]
    if namespace is None:
        ns = _detect_namespace(available)
    else:
        ns = "/" + namespace.strip("/")
    explicit = topics is not None
    wanted = [_resolve(t, ns) for t in topics] if topics is not None else sorted(available)
    wanted = list(dict.fromkeys(wanted))
    for full in wanted:
        if full not in available:
            raise _missing(full, bagdir, available)
        if " | " in available[full]:
            raise TopicTypeError(f"topic {full} has several message types in the bag: {available[full]}")
        if check_types:
            expected = _expected_type(full, ns)
            if expected and available[full] != expected:
                raise TopicTypeError(f"topic {full} has type {available[full]}, expected {expected}")
    conns = [c for t in wanted for c in by_topic[t]]
    counts = {t: sum(c.msgcount for c in by_topic[t]) for t in wanted}
    store, _ = _reader_store(conns, base)

    per_topic = src.messages(wanted, conns)
    damage = list(src.damage)
    if wanted and damage and not any(per_topic[t][0] for t in wanted):
        raise BagDamagedError(
            f"bag {bagdir}: none of {', '.join(wanted)} could be read: " + "; ".join(str(d) for d in damage),
            tuple((d.file, d.offset, d.what) for d in damage))
    start, end = src.start, src.end

    out: dict[str, TopicData] = {}
    for full in wanted:
        rec, data = per_topic[full]
        rec_ns = np.asarray(rec, dtype=np.int64)
        if len(rec_ns) > 1 and (np.diff(rec_ns) < 0).any():  # record-time order, as rosbags yields
            order = np.argsort(rec_ns, kind="stable")
            rec_ns = rec_ns[order]
            data = [data[i] for i in order]
        if explicit and not data:
            raise EmptyTopicError(
                f"topic {full} [{available[full]}] in bag {bagdir} holds no message"
                + (f" (metadata counts {counts[full]})" if counts[full] else "")
                + (f"; the bag is damaged: {'; '.join(str(d) for d in damage)}" if damage else "")
            )
        try:
            out[full] = _topic_data(full, available[full], rec_ns, data, store, start)
        except MessageDecodeError:
            # damaged payloads (a writer without chunk CRCs): keep the messages that deserialize
            keep, first = _decodable(store, data, available[full])
            damage.append(Damage(str(bagdir), -1, f"topic {full}: {len(data) - len(keep)} of {len(data)} messages cannot "
                                                  f"be deserialized as {available[full]} (first: {first}); skipped"))
            if explicit and not keep:
                raise
            idx = np.asarray(keep, dtype=np.int64)
            out[full] = _topic_data(full, available[full], rec_ns[idx], [data[i] for i in keep], store, start)
    return BagData(
        path=bagdir,
        storage=_storage_id(bagdir),
        namespace=ns,
        start_ns=int(start),
        end_ns=int(end),
        available=available,
        topics=out,
        damage=damage,
    )


def _expected_type(full: str, ns: str) -> str | None:
    if full in EXPECTED_TYPES:
        return EXPECTED_TYPES[full]
    prefix = ns.rstrip("/") + "/"
    if full.startswith(prefix):
        return EXPECTED_TYPES.get(full[len(prefix) :])
    return None


def _storage_id(bagdir: Path) -> str:
    if any(bagdir.glob("*.mcap*")):
        return "mcap"
    if any(bagdir.glob("*.db3*")):
        return "sqlite3"
    return "unknown"


def _has_header(store: Typestore, msgtype: str) -> bool:
    fields = store.get_msgdef(msgtype).fields
    return bool(fields) and fields[0][1][0] == Nodetype.NAME and fields[0][1][1] == M.HEADER


def _topic_data(
    topic: str, msgtype: str, record_ns: np.ndarray, raws: list[bytes], store: Typestore, start_ns: int
) -> TopicData:
    slow_path = functools.partial(_deserialize, store, raws, msgtype, topic)
    columns = decode_columns(store, msgtype, raws, slow_path) or {}
    if _has_header(store, msgtype):
        if columns:
            sec = columns["header.stamp.sec"].astype(np.int64)
            nsec = columns["header.stamp.nanosec"].astype(np.int64)
        else:  # non-flat type: the stamp is the first 8 bytes of every body
            head = np.frombuffer(b"".join([r[4:12] for r in raws]), dtype=np.dtype([("s", "<i4"), ("n", "<u4")]))
            sec, nsec = head["s"].astype(np.int64), head["n"].astype(np.int64)
        stamp = sec * 1_000_000_000 + nsec
    else:
        stamp = record_ns.copy()
    fields = {k: v for k, v in columns.items() if not k.startswith("header.")}
    if msgtype == M.JOINT_STATE:
        _joint_columns(fields, M.JOINT_NAME)
    return TopicData(
        topic=topic,
        msgtype=msgtype,
        stamp_ns=stamp,
        record_ns=record_ns,
        t=(stamp - int(start_ns)) * 1e-9,
        fields=fields,
        _raws=raws,
        _store=store,
    )


def _deserialize(store: Typestore, raws: Sequence[bytes], msgtype: str, topic: str, rows: Iterable[int]) -> list[Any]:
    de = store.deserialize_cdr
    out = []
    for i in rows:
        try:
            out.append(de(raws[i], msgtype))
        except (SerdeError, struct.error, ValueError, IndexError, UnicodeDecodeError) as exc:
            raise MessageDecodeError(f"{topic}: message {i} cannot be deserialized as {msgtype}: {exc}") from None
    return out


def _decodable(store: Typestore, raws: Sequence[bytes], msgtype: str) -> tuple[list[int], str]:
    """Indices of the payloads that deserialize as ``msgtype``, and the first failure."""
    keep: list[int] = []
    first = ""
    for i, raw in enumerate(raws):
        try:
            store.deserialize_cdr(raw, msgtype)
        except (SerdeError, struct.error, ValueError, IndexError, UnicodeDecodeError) as exc:
            first = first or f"message {i}: {exc}"
            continue
        keep.append(i)
    return keep, first


def _joint_columns(fields: dict[str, np.ndarray], joint: str) -> None:
    """Replace JointState's (n, k) position/velocity/effort by the 1-D column of ``joint``."""
    names = fields.get("name")
    if names is None or not len(names):
        for key in ("position", "velocity", "effort"):
            if key in fields and getattr(fields[key], "ndim", 1) == 2:
                fields[key] = fields[key][:, 0] if fields[key].shape[1] else np.empty(0)
        return
    idx = {tuple(x).index(joint) if joint in x else -1 for x in set(names)}
    if len(idx) != 1 or -1 in idx:
        return  # joint absent or moving around: keep the (n, k) arrays and 'name'
    i = idx.pop()
    del fields["name"]  # every message names the joint: its columns say it all
    for key in ("position", "velocity", "effort"):
        col = fields.get(key)
        if col is not None and getattr(col, "ndim", 1) == 2:
            if col.shape[1] > i:
                fields[key] = col[:, i]
            else:
                del fields[key]  # empty sequences (no velocity/effort)
